#!/usr/bin/env python3
"""PyTorch eager reference for `crates/core/benches/conv_layers.rs`.

For each layer in the JSON list the benchmark writes (name, transposed, batch, cin, cout, k,
stride, pad, out_pad, h, w), times the forward convolution, the input gradient and the weight
gradient (`aten.convolution_backward`, one gradient at a time, as autograd calls it), then
DispNet + SR inference (`reference_train_step.DispNet`, no grad) at batch 1 and 8.

Usage: python3 reference/reference_conv_layers.py --layers LAYERS.json [--repeats 3]
       [--height 128] [--width 416] [--threads N]
Prints `torch <version> threads=<n>`, then one tab-separated line per layer: name, forward,
input-gradient and weight-gradient seconds (fastest of the repeats after a warm-up), then
`inference<batch>\t<seconds>`.
Needs `pip install torch` (PyPI); used only by the benchmark.
"""

import argparse
import json
import os
import sys
import time

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from reference_train_step import DispNet  # noqa: E402


def fastest(repeats, f):
    f()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def time_layer(layer, repeats):
    g = torch.Generator().manual_seed(0)
    b, cin, cout, k = layer["batch"], layer["cin"], layer["cout"], layer["k"]
    s, p, op = layer["stride"], layer["pad"], layer["out_pad"]
    x = torch.rand(b, cin, layer["h"], layer["w"], generator=g) - 0.5
    if layer["transposed"]:
        w = torch.rand(cin, cout, k, k, generator=g) - 0.5
        y = F.conv_transpose2d(x, w, None, s, p, op)
    else:
        w = torch.rand(cout, cin, k, k, generator=g) - 0.5
        y = F.conv2d(x, w, None, s, p)
    dy = torch.rand(y.shape, generator=g) - 0.5

    def forward():
        if layer["transposed"]:
            F.conv_transpose2d(x, w, None, s, p, op)
        else:
            F.conv2d(x, w, None, s, p)

    def grad(mask):
        torch.ops.aten.convolution_backward(
            dy, x, w, None, [s, s], [p, p], [1, 1], layer["transposed"], [op, op], 1, mask
        )

    return (
        fastest(repeats, forward),
        fastest(repeats, lambda: grad([True, False, False])),
        fastest(repeats, lambda: grad([False, True, False])),
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--layers", required=True)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--width", type=int, default=416)
    ap.add_argument("--threads", type=int, default=0)
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__} threads={torch.get_num_threads()}")
    with open(args.layers) as f:
        layers = json.load(f)
    with torch.no_grad():
        for layer in layers:
            t = time_layer(layer, args.repeats)
            print("\t".join([layer["name"]] + [f"{v:.6f}" for v in t]), flush=True)
        net = DispNet().eval()
        for batch in (1, 8):
            image = torch.rand(batch, 3, args.height, args.width)
            t = fastest(args.repeats, lambda: net(image))
            print(f"inference{batch}\t{t:.6f}", flush=True)


if __name__ == "__main__":
    main()
