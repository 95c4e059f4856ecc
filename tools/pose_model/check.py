#!/usr/bin/env python3
"""Compare converted ONNX models with the original .tflite under the TFLite interpreter.

Usage: check.py [--image PNG] TFLITE ONNX [TFLITE ONNX ...]

For each pair, runs both on the same inputs (3 seeded random tensors in the
model's input range, plus the image, if given, resized to the input size) and
prints the max abs difference of every output.  For the landmark model it also
splits Identity (39 x [x, y, z, visibility, presence], crop pixels) into x/y
pixels and z, and Identity_4 (39 x [x, y, z] metres) for the world landmarks.
Identity_2 (segmentation logits, |x| up to ~1600) is also compared after the
sigmoid (mask_prob).  Exits non-zero when landmarks differ by more than
2e-3 px or world landmarks by 1e-4 m.
"""
import argparse
import sys

import numpy as np
import onnxruntime as ort
from tflite_runtime.interpreter import Interpreter, OpResolverType

# auto = TFLite's default CPU path (XNNPACK delegate, what MediaPipe uses);
# builtin = TFLite's own optimised kernels; ref = TFLite's reference kernels.
RESOLVERS = {"auto": OpResolverType.AUTO,
             "builtin": OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES,
             "ref": OpResolverType.BUILTIN_REF}

LANDMARK_PX_TOL = 2e-3  # float32 reordering noise measured up to 1.1e-3 px on random inputs
WORLD_M_TOL = 1e-4


def run_tflite(path, x, resolver):
    it = Interpreter(model_path=path, num_threads=2, experimental_op_resolver_type=RESOLVERS[resolver])
    it.allocate_tensors()
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    return {d["name"]: it.get_tensor(d["index"]).copy() for d in it.get_output_details()}


def inputs_for(shape, image):
    n, h, w, c = shape
    detector = h == 224  # detector takes [-1, 1], landmark model [0, 1]
    lo = -1.0 if detector else 0.0
    rng = np.random.default_rng(20240611)
    xs = [("random%d" % k, rng.uniform(lo, 1.0, shape).astype(np.float32)) for k in range(3)]
    if image is not None:
        import cv2
        img = cv2.cvtColor(cv2.imread(image, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        if detector:
            img = img * 2.0 - 1.0
        xs.append(("image", img[None]))
    return xs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--image")
    ap.add_argument("--resolver", choices=sorted(RESOLVERS), default="auto")
    ap.add_argument("pairs", nargs="+")
    a = ap.parse_args()
    if len(a.pairs) % 2:
        sys.exit("give TFLITE ONNX pairs")
    ok = True
    for tfl, onx in zip(a.pairs[::2], a.pairs[1::2]):
        sess = ort.InferenceSession(onx, providers=["CPUExecutionProvider"])
        inp = sess.get_inputs()[0]
        print("== %s vs %s" % (tfl, onx))
        worst = {}
        for label, x in inputs_for(inp.shape, a.image):
            ref = run_tflite(tfl, x, a.resolver)
            got = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, {inp.name: x})))
            for name, r in sorted(ref.items()):
                g = got[name]
                assert g.shape == r.shape, (name, g.shape, r.shape)
                d = np.abs(g.astype(np.float64) - r)
                parts = {name: d.max()}
                if name == "Identity" and r.shape == (1, 195):
                    d5 = d.reshape(39, 5)
                    parts = {"landmarks_xy_px": d5[:, :2].max(), "landmarks_z": d5[:, 2].max(),
                             "visibility_presence_logits": d5[:, 3:].max()}
                elif name == "Identity_2":
                    prob = np.abs(1 / (1 + np.exp(-np.clip(g, -80, 80))) - 1 / (1 + np.exp(-np.clip(r, -80, 80))))
                    parts = {"mask_logits": d.max(), "mask_prob": prob.max()}
                elif name == "Identity_4":
                    parts = {"world_m": d.max()}
                line = "  %-8s %-11s max|diff| %-9.3g (|ref| max %.3g)" % (label, name, d.max(), np.abs(r).max())
                for k, v in parts.items():
                    worst[k] = max(worst.get(k, 0.0), float(v))
                    if k != name:
                        line += "  %s %.3g" % (k, v)
                print(line)
        print("  worst: " + ", ".join("%s %.3g" % kv for kv in sorted(worst.items())))
        if worst.get("landmarks_xy_px", 0) > LANDMARK_PX_TOL or worst.get("world_m", 0) > WORLD_M_TOL:
            print("  FAIL: above tolerance (%g px, %g m)" % (LANDMARK_PX_TOL, WORLD_M_TOL))
            ok = False
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
