#!/usr/bin/env python3
"""PyTorch reference of one gradient all-reduce, for `crates/train/benches/all_reduce.rs`.

`torch.distributed.all_reduce` (sum, the gloo backend, as DistributedDataParallel on CPUs) of
one float32 buffer of `--floats` values among `--ranks` processes on 127.0.0.1, `--repeat`
times after one warm-up. Prints one line: `reference_all_reduce seconds=<mean> min=<fastest>
torch=<version> ranks=<n> floats=<n>`. Needs `pip install torch` (PyPI); used only by the
benchmark.
"""

import argparse
import os
import time

import torch
import torch.distributed as dist
import torch.multiprocessing as mp


def rank_main(rank, args, port, out):
    os.environ["MASTER_ADDR"] = "127.0.0.1"
    os.environ["MASTER_PORT"] = str(port)
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=args.ranks)
    buf = torch.full((args.floats,), float(rank + 1))
    dist.all_reduce(buf)
    times = []
    for _ in range(args.repeat):
        dist.barrier()
        t0 = time.perf_counter()
        dist.all_reduce(buf)
        times.append(time.perf_counter() - t0)
    if rank == 0:
        out.put((sum(times) / len(times), min(times)))
    dist.destroy_process_group()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--floats", type=int, default=2_078_177)
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--port", type=int, default=29517)
    args = ap.parse_args()
    ctx = mp.get_context("spawn")
    out = ctx.SimpleQueue()
    mp.start_processes(rank_main, args=(args, args.port, out), nprocs=args.ranks, start_method="spawn")
    mean, fastest = out.get()
    print(
        f"reference_all_reduce seconds={mean:.5f} min={fastest:.5f} torch={torch.__version__} "
        f"ranks={args.ranks} floats={args.floats}"
    )


if __name__ == "__main__":
    main()
