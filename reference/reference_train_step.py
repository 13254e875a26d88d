#!/usr/bin/env python3
"""PyTorch eager reference of one monoba training step, for `crates/core/benches/train_step.rs`.

The same step as `monoba_core::objective` + Adam(0.9, 0.999), lr 1e-4: SfMLearner's DispNet with
the super-resolution layer (4 scales: 2x, 1x, 1/2, 1/4 by 2x2 average pooling), the pose CNN on
consecutive pairs (axis-angle, (tx,ty,tz,rx,ry,rz), scale 0.01), DDVO-normalised inverse depth,
photometric (0.85 SSIM + 0.15 L1, monodepth2's SSIM) forward and backward, depth consistency
|z - d| / (z + d) for every (t, t+n) both ways, edge-aware smoothness, clip loss at the 95th
percentile, scale weights 1 / 2^s, alpha = 1, beta = 0.01.

Usage: python3 reference/reference_train_step.py [--batch 4] [--frames 3] [--height 128]
       [--width 416] [--steps 3] [--threads N] [--device cpu|cuda]
Prints one line: `reference_train_step seconds_per_step=<mean> min=<fastest step> torch=<version>
threads=<n> device=<device>` (on CUDA also `peak_memory_mib=<allocated peak>`).
Needs `pip install torch` (PyPI); used only by the benchmark.
"""

import argparse
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

DISP_SCALING = 10.0
MIN_DISP = 0.01


def conv(cin, cout, k, stride):
    return nn.Conv2d(cin, cout, k, stride, padding=k // 2)


def upconv(cin, cout):
    return nn.ConvTranspose2d(cin, cout, 3, 2, padding=1, output_padding=1)


class DispNet(nn.Module):
    def __init__(self, super_resolution=True):
        super().__init__()
        chans = [32, 64, 128, 256, 512, 512, 512]
        kernels = [7, 5, 3, 3, 3, 3, 3]
        self.enc = nn.ModuleList()
        cin = 3
        for c, k in zip(chans, kernels):
            self.enc.append(nn.ModuleList([conv(cin, c, k, 2), conv(c, c, k, 1)]))
            cin = c
        dec = [512, 512, 256, 128, 64, 32, 16]
        skips = [512, 512, 256, 128, 64, 32, 0]
        self.up = nn.ModuleList()
        self.iconv = nn.ModuleList()
        prev = 512
        for i, c in enumerate(dec):
            self.up.append(upconv(prev, c))
            self.iconv.append(conv(c + skips[i] + (1 if i >= 4 else 0), c, 3, 1))
            prev = c
        heads = [128, 64, 32] if super_resolution else [128, 64, 32, 16]
        self.heads = nn.ModuleList([conv(c, 1, 3, 1) for c in heads])
        self.sr = upconv(19, 1) if super_resolution else None

    def forward(self, image):
        h, w = image.shape[2:]
        skips = []
        x = image
        for a, b in self.enc:
            x = F.relu(b(F.relu(a(x))))
            skips.append(x)
        outs = []
        coarse = None
        for level in range(7):
            th, tw = skips[5 - level].shape[2:] if level < 6 else (h, w)
            up = F.relu(self.up[level](x))[:, :, :th, :tw]
            parts = [up]
            if level < 6:
                parts.append(skips[5 - level])
            if coarse is not None:
                d = F.interpolate(coarse, scale_factor=2, mode="bilinear", align_corners=False)
                parts.append(d[:, :, :th, :tw])
                coarse = None
            x = F.relu(self.iconv[level](torch.cat(parts, 1)))
            if level >= 3 and level - 3 < len(self.heads):
                disp = DISP_SCALING * torch.sigmoid(self.heads[level - 3](x)) + MIN_DISP
                coarse = disp
                outs.append(disp)
        outs.reverse()
        if self.sr is None:
            return outs
        finest = DISP_SCALING * torch.sigmoid(self.sr(torch.cat([image, x], 1))) + MIN_DISP
        disps = [finest]
        for _ in range(3):
            disps.append(F.avg_pool2d(disps[-1], 2))
        return disps


class PoseNet(nn.Module):
    def __init__(self):
        super().__init__()
        chans = [16, 32, 64, 128, 256, 256, 256]
        kernels = [7, 5, 3, 3, 3, 3, 3]
        layers = []
        cin = 6
        for c, k in zip(chans, kernels):
            layers.append(conv(cin, c, k, 2))
            cin = c
        self.convs = nn.ModuleList(layers)
        self.pred = nn.Conv2d(256, 6, 1)

    def forward(self, a, b):
        x = torch.cat([a, b], 1)
        for c in self.convs:
            x = F.relu(c(x))
        return 0.01 * self.pred(x).mean((2, 3))


def skew(r):
    z = torch.zeros_like(r[:, 0])
    x, y, w = r[:, 0], r[:, 1], r[:, 2]
    return torch.stack([z, -w, y, w, z, -x, -y, x, z], 1).view(-1, 3, 3)


def pose_to_mat(p):
    t, r = p[:, :3], p[:, 3:]
    theta = torch.sqrt((r * r).sum(1, keepdim=True) + 1e-12)
    a = (torch.sin(theta) / theta)[:, :, None]
    half = theta / 2
    c = (0.5 * (torch.sin(half) / half) ** 2)[:, :, None]
    k = skew(r)
    rot = torch.eye(3, dtype=p.dtype)[None] + a * k + c * (k @ k)
    top = torch.cat([rot, t[:, :, None]], 2)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=p.dtype).view(1, 1, 4).expand(p.shape[0], 1, 4)
    return torch.cat([top, bottom], 1)


def invert(m):
    r = m[:, :3, :3].transpose(1, 2)
    t = -(r @ m[:, :3, 3:])
    top = torch.cat([r, t], 2)
    return torch.cat([top, m[:, 3:]], 1)


def scale_k(k, sx, sy):
    s = torch.tensor([[sx, 0, 0.5 * (sx - 1)], [0, sy, 0.5 * (sy - 1)], [0, 0, 1]], dtype=k.dtype)
    return s[None] @ k


def pixel_grid(h, w):
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    return torch.stack([u.reshape(-1), v.reshape(-1), torch.ones(h * w)], 0)[None]


def warp_coords(depth, k, kinv, m, grid):
    b, _, h, w = depth.shape
    pts = (kinv @ grid) * depth.view(b, 1, -1)
    pts = m[:, :3, :3] @ pts + m[:, :3, 3:]
    uvw = k @ pts
    z = pts[:, 2:3]
    px = uvw[:, :2] / uvw[:, 2:3].clamp(min=1e-3)
    g = torch.cat([(2 * px[:, :1] + 1) / w - 1, (2 * px[:, 1:2] + 1) / h - 1], 1)
    g = g.transpose(1, 2).reshape(b, h, w, 2)
    with torch.no_grad():
        u, v = px[:, 0], px[:, 1]
        valid = (z[:, 0] > 1e-3) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    return g, z.view(b, 1, h, w), valid.float().view(b, 1, h, w)


def ssim(x, y):
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    mx, my = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sx = F.avg_pool2d(x * x, 3, 1) - mx * mx
    sy = F.avg_pool2d(y * y, 3, 1) - my * my
    sxy = F.avg_pool2d(x * y, 3, 1) - mx * my
    n = (2 * mx * my + 0.01**2) * (2 * sxy + 0.03**2)
    d = (mx * mx + my * my + 0.01**2) * (sx + sy + 0.03**2)
    return torch.clamp((1 - n / d) / 2, 0, 1)


def rho(costs, masks, q=95.0):
    c = torch.cat(costs, 0)
    m = torch.cat(masks, 0)
    with torch.no_grad():
        tau = torch.quantile(c[m > 0.5].double(), q / 100.0).item() if m.sum() > 0 else None
    if tau is not None:
        keep = (c.detach() <= tau).float()
        c = c * keep + (1 - keep) * tau
    return (c * m).sum() / m.sum().clamp(min=1)


def smooth(disp, img):
    d = disp / (disp.mean((2, 3), keepdim=True) + 1e-7)
    dx = (d[:, :, :, :-1] - d[:, :, :, 1:]).abs()
    dy = (d[:, :, :-1] - d[:, :, 1:]).abs()
    ix = (img[:, :, :, :-1] - img[:, :, :, 1:]).abs().mean(1, keepdim=True)
    iy = (img[:, :, :-1] - img[:, :, 1:]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def objective(depth_net, pose_net, frames, k):
    b, n, _, h, w = frames.shape
    disps = depth_net(frames.transpose(0, 1).reshape(n * b, 3, h, w))
    a = frames[:, :-1].transpose(0, 1).reshape((n - 1) * b, 3, h, w)
    c = frames[:, 1:].transpose(0, 1).reshape((n - 1) * b, 3, h, w)
    pose = pose_to_mat(pose_net(a, c))
    nfc = [pose[i * b:(i + 1) * b] for i in range(n - 1)]
    total = 0.0
    for s, disp in enumerate(disps):
        hs, ws = disp.shape[2:]
        f = ws / w
        dn = disp / disp.mean((2, 3), keepdim=True)
        depth = 1.0 / dn
        ks = scale_k(k, ws / w, hs / h)
        kinv = torch.linalg.inv(ks)
        with torch.no_grad():
            x = frames.reshape(b * n, 3, h, w)
            if f > 1:
                x = F.interpolate(x, size=(hs, ws), mode="bilinear", align_corners=False)
            while x.shape[3] > ws:
                x = F.avg_pool2d(x, 2)
            imgs = x.view(b, n, 3, hs, ws)
        grid = pixel_grid(hs, ws)
        D = [depth[i * b:(i + 1) * b] for i in range(n)]
        I = [imgs[:, i] for i in range(n)]

        def photo(t, src, m):
            g, _, valid = warp_coords(D[t], ks, kinv, m, grid)
            rec = F.grid_sample(I[src], g, mode="bilinear", padding_mode="zeros", align_corners=False)
            l1 = (rec - I[t]).abs().mean(1, keepdim=True)
            return 0.85 * ssim(rec, I[t]).mean(1, keepdim=True) + 0.15 * l1, valid

        def dc(t, o, m):
            g, z, valid = warp_coords(D[t], ks, kinv, m, grid)
            z = z.clamp(min=1e-3)
            sd = F.grid_sample(D[o], g, mode="bilinear", padding_mode="zeros", align_corners=False)
            return (z - sd).abs() / (z + sd).clamp(min=1e-6), valid

        sw = 1.0 / 2**s
        fw = [photo(i, i + 1, nfc[i]) for i in range(n - 1)]
        bw = [photo(i + 1, i, invert(nfc[i])) for i in range(n - 1)]
        total = total + sw * (rho(*zip(*fw)) + rho(*zip(*bw)))
        dcf, dcb = [], []
        for t in range(n):
            for t2 in range(t + 1, n):
                m = torch.eye(4)[None].expand(b, 4, 4)
                for i in range(t, t2):
                    m = nfc[i] @ m
                dcf.append(dc(t, t2, m))
                dcb.append(dc(t2, t, invert(m)))
        total = total + sw * (rho(*zip(*dcf)) + rho(*zip(*dcb)))
        sm = sum(smooth(dn[i * b:(i + 1) * b], I[i]) for i in range(n)) / n
        total = total + sw * 0.01 * sm
    return total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--width", type=int, default=416)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--device", default="cpu", help="cpu or cuda (every tensor is made there)")
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    # Factory calls without a device (the objective's grids, eyes) land on this one too.
    torch.set_default_device(args.device)
    torch.manual_seed(0)
    depth_net, pose_net = DispNet(), PoseNet()
    params = list(depth_net.parameters()) + list(pose_net.parameters())
    opt = torch.optim.Adam(params, lr=1e-4, betas=(0.9, 0.999))
    b, n, h, w = args.batch, args.frames, args.height, args.width
    frames = torch.rand(b, n, 3, h, w)
    fx = w / 2.0
    k = torch.tensor([[fx, 0, (w - 1) / 2], [0, fx, (h - 1) / 2], [0, 0, 1.0]]).expand(b, 3, 3)

    def step():
        opt.zero_grad()
        loss = objective(depth_net, pose_net, frames, k)
        loss.backward()
        opt.step()
        return loss.item()

    step()  # warm-up
    times = []
    for _ in range(args.steps):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    mean = sum(times) / len(times)
    memory = ""
    if args.device.startswith("cuda"):
        memory = f" peak_memory_mib={torch.cuda.max_memory_allocated() / 2**20:.0f}"
    print(
        f"reference_train_step seconds_per_step={mean:.4f} min={min(times):.4f} "
        f"torch={torch.__version__} threads={torch.get_num_threads()} device={args.device}{memory}"
    )


if __name__ == "__main__":
    main()
