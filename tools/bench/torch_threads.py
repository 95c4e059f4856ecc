#!/usr/bin/env python3
"""Runs ../shared/bench/torch_reference.py's fwd / train benchmark with a chosen
thread count (the reference pins 2). Used by side_by_side.py --threads N: with one
thread per framework a busy shared machine slows both about equally, whereas two
OpenMP threads stall whenever one of them is descheduled.

usage: python torch_threads.py THREADS MODE [reference options...]
"""
import os, sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(os.path.dirname(ROOT), "shared", "bench"))

import torch  # noqa: E402
import torch_reference as ref  # noqa: E402


def main():
    import argparse
    threads = int(sys.argv[1])
    torch.set_num_threads(threads)  # after the reference's own set_num_threads(2)
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["fwd", "train"])
    ap.add_argument("--variant", default="default")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--reps", type=int, default=5)
    a = ap.parse_args(sys.argv[2:])
    {"fwd": ref.bench_fwd, "train": ref.bench_train}[a.mode](a)


if __name__ == "__main__":
    main()
