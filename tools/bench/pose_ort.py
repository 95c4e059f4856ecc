#!/usr/bin/env python3
"""ONNX Runtime reference for the pose stage: times the person detector and the
landmark model from the same ONNX files densebody runs through tract, on inputs of
their fixed shapes, with the given intra-op threads. `densebody bench pipeline
--reference` runs it in the same session as its own figures.

usage: pose_ort.py POSE_DIR [--threads T] [--reps N] [--warmup N] [--models a,b]

--models picks among detector, landmarks (the default pair) and movenet
(movenet_multipose.onnx, input RGB 0..255: `cargo run --release -p
densebody-pose --example movenet_bench` runs it beside its own figures).

Prints one line `RESULT {json}`: per model min / median / times in ms, the input
shape, the threads, onnxruntime's version. Needs onnxruntime (pip install
onnxruntime==1.32.0, e.g. into tools/.venv-bench).
"""
import argparse
import json
import os
import statistics
import time

import numpy as np
import onnxruntime as ort

MODELS = {"detector": "pose_detection.onnx", "landmarks": "pose_landmark_heavy.onnx",
          "movenet": "movenet_multipose.onnx"}
# Input range per model (the detector takes [-1, 1] but times the same on [0, 1)).
INPUT_SCALE = {"movenet": 255.0}


def time_model(path, threads, reps, warmup, scale=1.0):
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    shape = [d if isinstance(d, int) else 1 for d in inp.shape]
    x = np.random.default_rng(0).random(shape, dtype=np.float32) * np.float32(scale)
    for _ in range(warmup):
        sess.run(None, {inp.name: x})
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        sess.run(None, {inp.name: x})
        times.append((time.perf_counter() - t) * 1e3)
    return {"min_ms": min(times), "median_ms": statistics.median(times), "times_ms": times,
            "input": shape}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("pose_dir")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--models", default="detector,landmarks")
    a = ap.parse_args()
    out = {"threads": a.threads, "onnxruntime": ort.__version__}
    for name in a.models.split(","):
        if name not in MODELS:
            ap.error("unknown model %r (known: %s)" % (name, ", ".join(MODELS)))
        out[name] = time_model(os.path.join(a.pose_dir, MODELS[name]), a.threads, a.reps,
                               a.warmup, INPUT_SCALE.get(name, 1.0))
    print("RESULT " + json.dumps(out))


if __name__ == "__main__":
    main()
