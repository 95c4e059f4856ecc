#!/usr/bin/env python3
"""The converted MoveNet ONNX against the original TF.js graph model.

Feeds identical inputs (3 seeded random RGB images, the public-domain
astronaut.png subsampled to 256x256 by taking every second pixel, and any
--image, letterboxed) to
  * the TF.js model, run by @tensorflow/tfjs's pure-JS CPU backend in node
    (movenet_tfjs.js), and
  * the ONNX file in onnxruntime,
and prints the largest absolute difference of each of the six heads. Fails
above --tolerance (relative to each head's largest value, at least 1).

With --golden OUT.json it also writes, for the astronaut input, TF.js's own
decoded output ([6, 56]: 17 x (y, x, score), box ymin/xmin/ymax/xmax, score,
normalised to the 256-pixel input): the Rust decoder's test compares with it.

usage: check_movenet.py MODEL.json MODEL.onnx --astronaut PNG [--image IMG ...]
       [--golden OUT.json] [--node-modules DIR]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import onnxruntime as ort
from PIL import Image

SIDE = 256
HEADS = ["center", "keypoint_heatmap", "keypoint_regression", "keypoint_offset", "box_scale",
         "box_offset"]
HERE = os.path.dirname(os.path.abspath(__file__))


def letterbox(path):
    im = Image.open(path).convert("RGB")
    s = SIDE / max(im.size)
    w, h = max(1, round(im.size[0] * s)), max(1, round(im.size[1] * s))
    out = Image.new("RGB", (SIDE, SIDE))
    out.paste(im.resize((w, h), Image.BILINEAR), ((SIDE - w) // 2, (SIDE - h) // 2))
    return np.asarray(out, np.uint8)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model_json")
    ap.add_argument("onnx")
    ap.add_argument("--astronaut", required=True)
    ap.add_argument("--image", action="append", default=[])
    ap.add_argument("--golden")
    ap.add_argument("--node-modules", default=os.path.join(HERE, ".cache/tfjs/node_modules"))
    ap.add_argument("--tolerance", type=float, default=1e-4)
    a = ap.parse_args()

    rng = np.random.default_rng(0)
    names = ["random0", "random1", "random2", "astronaut"] + [os.path.basename(p)
                                                                for p in a.image]
    inputs = [rng.integers(0, 256, (SIDE, SIDE, 3), dtype=np.uint8) for _ in range(3)]
    astro = np.asarray(Image.open(a.astronaut).convert("RGB"), np.uint8)
    if astro.shape != (2 * SIDE, 2 * SIDE, 3):
        sys.exit("%s: expected 512x512 pixels" % a.astronaut)
    inputs.append(np.ascontiguousarray(astro[::2, ::2]))
    inputs += [letterbox(p) for p in a.image]

    sess = ort.InferenceSession(a.onnx, providers=["CPUExecutionProvider"])
    out_names = [o.name for o in sess.get_outputs()]
    if sorted(out_names) != sorted(HEADS):
        sys.exit("ONNX outputs %s, expected %s" % (out_names, HEADS))

    worst_all = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        raw = os.path.join(tmp, "in.u8")
        np.stack(inputs).tofile(raw)
        env = dict(os.environ, NODE_PATH=a.node_modules)
        subprocess.run(["node", os.path.join(HERE, "movenet_tfjs.js"), a.model_json, raw,
                        str(len(inputs)), tmp], check=True, env=env)
        for i, (name, x) in enumerate(zip(names, inputs)):
            got = dict(zip(out_names, sess.run(None, {"input": x[None].astype(np.float32)})))
            line = []
            for h in HEADS:
                want = np.fromfile(os.path.join(tmp, "%d_%s.f32" % (i, h)), np.float32)
                g = got[h].ravel()
                if g.shape != want.shape:
                    sys.exit("%s %s: %s values vs TF.js %s" % (name, h, g.shape, want.shape))
                diff = float(np.abs(g - want).max())
                scale = max(1.0, float(np.abs(want).max()))
                worst_all = max(worst_all, diff / scale)
                line.append("%s %.2e (max %.3g)" % (h, diff, float(np.abs(want).max())))
            print("%-12s %s" % (name, "; ".join(line)))
            if name == "astronaut" and a.golden:
                final = np.fromfile(os.path.join(tmp, "%d_final.f32" % i), np.float32)
                doc = {
                    "source": "TF.js @tensorflow/tfjs CPU backend, original MoveNet MultiPose "
                              "graph model incl. its decoder (tools/pose_model/check_movenet.py)",
                    "input": "tests/data/astronaut.png, every second pixel (x, y even) -> "
                             "256x256, RGB 0..255",
                    "people": final.reshape(6, 56).round(6).tolist(),
                }
                with open(a.golden, "w") as fh:
                    json.dump(doc, fh, indent=1)
                    fh.write("\n")
    print("worst relative difference %.2e (tolerance %.0e)" % (worst_all, a.tolerance))
    if worst_all > a.tolerance:
        sys.exit(1)


if __name__ == "__main__":
    main()
