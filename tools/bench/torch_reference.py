#!/usr/bin/env python3
"""PyTorch reference of the densebody network and its CPU benchmark.

The network is tools/bench/densebody_torch.py (the same module GPU training uses):
ResNet-18 encoder + 5 decoder stages + conv head, 12,749,267 parameters, 3.907 G
conv multiply-adds per 256^2 image, state-dict names of densebody's weights.
tools/bench/side_by_side.py runs this next to `densebody bench net`.

usage: torch_reference.py [info|fwd|train|onnx] [--variant default|cl] [--batch B]
           [--res R] [--reps N] [--warmup N] [--threads T] [--weights W]

  info   (default) parameter count, MACs, output shape; with --weights, loads them
         (strict state-dict names) and prints output statistics
  fwd    inference (eval mode, inference_mode), B images of R x R
  train  one training step: zero_grad, forward (batch statistics), MSE to a random
         target, backward, Adam (lr 1e-4) -- what `densebody bench net --train` times
  onnx   exports the eval-mode network to ONNX (opset 17) and times ONNX Runtime
         (needs onnx and onnxruntime); also reports its largest difference to torch

--variant cl runs model and input channels-last (fwd / train); default is eager
NCHW. --threads (default 2) sets torch's intra-op threads and ONNX Runtime's.
Each timed mode prints one line `RESULT {json}` with min / median / mean / times
in seconds, plus params, macs_per_image, peak_rss_mb.
"""
import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
import warnings

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import densebody_torch as dbt  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

DEFAULT_THREADS = 2


def _net(a, train):
    torch.manual_seed(0)
    if getattr(a, "weights", None):
        net, _ = dbt.open_weights(a.weights)
    else:
        net = dbt.DenseBody()
    # The input the network takes (21 channels for the shipped rgb+pose weights).
    a.channels = net.encoder.conv1.in_channels
    net.train(train)
    if a.variant == "cl":
        net = net.to(memory_format=torch.channels_last)
    return net


def _input(a, seed=1):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(a.batch, getattr(a, "channels", 3), a.res, a.res, generator=g)
    if a.variant == "cl":
        x = x.contiguous(memory_format=torch.channels_last)
    return x


def _report(a, mode, times, net, **extra):
    d = dict(fw="torch", mode=mode, variant=a.variant, batch=a.batch, res=a.res,
             threads=torch.get_num_threads(), torch=torch.__version__, reps=len(times),
             min=min(times), median=statistics.median(times), mean=statistics.fmean(times),
             times=times, params=dbt.num_params(net), macs_per_image=dbt.conv_macs(net, a.res),
             peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    d.update(extra)
    print("RESULT " + json.dumps(d), flush=True)
    return d


def _check(a):
    if a.res <= 0 or a.res % 32:
        sys.exit(f"--res must be a positive multiple of 32, got {a.res}")
    if a.batch < 1 or a.reps < 1:
        sys.exit("--batch and --reps must be at least 1")
    if a.variant not in ("default", "cl"):
        sys.exit(f"unknown --variant {a.variant!r} (default, cl)")


def bench_fwd(a):
    """Inference timing; `a` needs variant, batch, res, reps (warmup, weights optional)."""
    _check(a)
    net, x = _net(a, train=False), _input(a)
    times = []
    with torch.inference_mode():
        for i in range(getattr(a, "warmup", 2) + a.reps):
            t0 = time.perf_counter()
            y = net(x)
            dt = time.perf_counter() - t0
            if i >= getattr(a, "warmup", 2):
                times.append(dt)
    assert y.shape == (a.batch, 3, a.res, a.res), y.shape
    return _report(a, "fwd", times, net)


def bench_train(a):
    """Training-step timing; `a` needs variant, batch, res, reps (warmup optional)."""
    _check(a)
    net, x, target = _net(a, train=True), _input(a, 1), _input(a, 2)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    times, loss = [], None
    for i in range(getattr(a, "warmup", 1) + a.reps):
        t0 = time.perf_counter()
        opt.zero_grad(set_to_none=False)
        loss = F.mse_loss(net(x), target)
        loss.backward()
        opt.step()
        dt = time.perf_counter() - t0
        if i >= getattr(a, "warmup", 1):
            times.append(dt)
    return _report(a, "train", times, net, last_loss=loss.item())


def bench_onnx(a):
    """Exports the eval-mode network and times ONNX Runtime on it."""
    _check(a)
    try:
        import numpy as np
        import onnxruntime as ort
    except ImportError as e:
        sys.exit(f"onnx mode needs onnx and onnxruntime: {e}")
    a.variant = "default"
    net, x = _net(a, train=False), _input(a)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "densebody.onnx")
        kw = dict(input_names=["image"], output_names=["map"], opset_version=17)
        with warnings.catch_warnings():  # the TorchScript exporter is deprecated, still fine here
            warnings.simplefilter("ignore")
            try:
                torch.onnx.export(net, (x,), path, dynamo=False, **kw)
            except TypeError:  # torch without the dynamo switch
                torch.onnx.export(net, (x,), path, **kw)
        so = ort.SessionOptions()
        so.intra_op_num_threads = torch.get_num_threads()
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    feed = {"image": x.numpy()}
    times = []
    for i in range(getattr(a, "warmup", 2) + a.reps):
        t0 = time.perf_counter()
        (y,) = sess.run(None, feed)
        dt = time.perf_counter() - t0
        if i >= getattr(a, "warmup", 2):
            times.append(dt)
    with torch.inference_mode():
        ref = net(x).numpy()
    diff = float(np.abs(y - ref).max() / max(float(np.abs(ref).max()), 1e-12))
    return _report(a, "onnx", times, net, onnxruntime=ort.__version__, rel_max_diff_vs_torch=diff)


def info(a):
    _check(a)
    net = _net(a, train=False)
    params = dbt.num_params(net)
    macs = dbt.conv_macs(net, a.res)
    with torch.inference_mode():
        y = net(_input(a))
    print(f"{dbt.ARCHITECTURE}: {params:,} parameters ({params / 1e6:.2f} M), "
          f"{len(net.state_dict())} state-dict entries")
    print(f"conv multiply-adds per {a.res}^2 image: {macs / 1e9:.3f} G; "
          f"output {tuple(y.shape)} for input {(a.batch, 3, a.res, a.res)}")
    extra = {}
    if getattr(a, "weights", None):
        extra = dict(weights=a.weights, out_mean=y.mean().item(), out_std=y.std().item(),
                     out_finite=bool(torch.isfinite(y).all()))
        print(f"weights {a.weights}: loaded (strict); output mean {extra['out_mean']:.4f}, "
              f"std {extra['out_std']:.4f}, finite {extra['out_finite']}")
    print("RESULT " + json.dumps(dict(fw="torch", mode="info", architecture=dbt.ARCHITECTURE, params=params,
                                      macs_per_image=macs, res=a.res, batch=a.batch, **extra)), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", nargs="?", default="info", choices=["info", "fwd", "train", "onnx"])
    ap.add_argument("--variant", default="default", help="default (NCHW eager) or cl (channels-last)")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=None, help="untimed runs first (fwd/onnx 2, train 1)")
    ap.add_argument("--threads", type=int, default=DEFAULT_THREADS)
    ap.add_argument("--weights", help="densebody .safetensors to load (strict names)")
    a = ap.parse_args(argv)
    if a.warmup is None:
        del a.warmup  # each mode's own default
    torch.set_num_threads(max(1, a.threads))
    {"info": info, "fwd": bench_fwd, "train": bench_train, "onnx": bench_onnx}[a.mode](a)


if __name__ == "__main__":
    main()
