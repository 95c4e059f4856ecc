#!/usr/bin/env python3
"""Side-by-side CPU benchmark: `densebody bench net` vs the PyTorch reference
(tools/bench/torch_reference.py) in the same run, interleaved so both see the
same machine load. Prints min / median per framework and the ratios.

usage: python3 tools/bench/side_by_side.py [--torch-python PY] [--densebody BIN]
           [--reps N] [--train-reps N] [--skip-train] [--onnx [--onnx-res 128,256]] [--json OUT]
           [--threads N] [--cases infer,train128,...] [--weights W]
--weights W: both frameworks load W (its input channels) for the inference cases;
the training cases keep the freshly initialised RGB network.
--threads N runs both frameworks with N threads (RAYON_NUM_THREADS for ours,
torch_reference.py --threads N for torch and ONNX Runtime); the default is the
reference's 2.
The torch interpreter needs torch (and onnxruntime for --onnx); default
tools/.venv-torch/bin/python (set up: python3 -m venv tools/.venv-torch &&
tools/.venv-torch/bin/pip install torch onnx onnxruntime; a few GB). The densebody binary defaults to target/release/densebody.
Ratios are densebody time / torch time (< 1 means densebody is faster).
"""
import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TORCH_REF = os.path.join(ROOT, "tools", "bench", "torch_reference.py")


def results(cmd, env=None):
    load = os.getloadavg()[0]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if p.returncode != 0:
        sys.exit(f"command failed ({p.returncode}): {' '.join(cmd)}\n{p.stderr[-2000:]}")
    out = []
    for line in p.stdout.splitlines():
        line = line.strip()
        if line.startswith("RESULT "):
            line = line[len("RESULT "):]
        if line.startswith("{"):
            d = json.loads(line)
            d["load_before"] = load
            out.append(d)
    if not out:
        sys.exit(f"no results from {' '.join(cmd)}:\n{p.stdout[-2000:]}")
    return out


THREADS = None


WEIGHTS = None


def ours(binary, mode, res, batch, reps):
    cmd = [binary, "bench", "net", "--resolution", str(res), "--batch", str(batch), "--reps", str(reps), "--json"]
    if WEIGHTS and mode != "train":
        cmd += ["--weights", WEIGHTS]
    if mode == "train":
        cmd.append("--train")
    env = None
    if THREADS:
        env = dict(os.environ, RAYON_NUM_THREADS=str(THREADS))
    d = results(cmd, env)[0]
    return dict(min=d["min_ms"] / 1e3, median=d["median_ms"] / 1e3, rss=d.get("peak_rss_mb"), load=d["load_before"])


def torch(py, mode, res, batch, reps, variant="default"):
    m = {"infer": "fwd", "train": "train", "onnx": "onnx"}[mode]
    cmd = [py, TORCH_REF, m, "--variant", variant, "--batch", str(batch), "--res", str(res), "--reps", str(reps)]
    if THREADS:
        cmd += ["--threads", str(THREADS)]
    if WEIGHTS and mode != "train":
        cmd += ["--weights", WEIGHTS]
    d = results(cmd)[0]
    return dict(min=d["min"], median=d["median"], load=d["load_before"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--torch-python", default=os.path.join(ROOT, "tools", ".venv-torch", "bin", "python"))
    ap.add_argument("--densebody", default=os.path.join(ROOT, "target", "release", "densebody"))
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--train-reps", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds per case")
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--onnx", action="store_true")
    ap.add_argument("--onnx-res", default="256", help="resolutions of the ONNX Runtime comparison, comma separated (the shipped weights are 128)")
    ap.add_argument("--json", help="also write all figures to this file")
    ap.add_argument("--threads", type=int, help="threads for both frameworks (default: the reference's 2)")
    ap.add_argument("--weights", help="densebody .safetensors both frameworks load for the inference cases "
                    "(e.g. the shipped assets/weights/densebody_default.safetensors: 21 input channels)")
    ap.add_argument("--cases", default="infer,infer-cl,infer8,train128,train256",
                    help="comma-separated subset of infer,infer-cl,infer8,train128,train256")
    a = ap.parse_args()
    global THREADS, WEIGHTS
    THREADS = a.threads
    WEIGHTS = a.weights
    for f in (a.densebody, TORCH_REF, a.torch_python):
        if not os.path.exists(f):
            sys.exit(f"missing {f}")

    all_cases = {"infer": ("infer", 256, 1, a.reps, "default"), "infer-cl": ("infer", 256, 1, a.reps, "cl"),
                 "infer8": ("infer", 256, 8, max(2, a.reps // 3), "default"),
                 "train128": ("train", 128, 16, a.train_reps, "default"),
                 "train256": ("train", 256, 16, a.train_reps, "default")}
    names = [c for c in a.cases.split(",") if c]
    for c in names:
        if c not in all_cases:
            sys.exit(f"unknown case {c!r}; known: {', '.join(all_cases)}")
    cases = [all_cases[c] for c in names if not (a.skip_train and c.startswith("train"))]
    rows = []
    for mode, res, batch, reps, variant in cases:
        best = {"ours": [], "torch": []}
        for _ in range(a.rounds):
            best["ours"].append(ours(a.densebody, mode, res, batch, reps))
            best["torch"].append(torch(a.torch_python, mode, res, batch, reps, variant))
        o = dict(min=min(r["min"] for r in best["ours"]), median=sorted(r["median"] for r in best["ours"])[len(best["ours"]) // 2],
                 rss=max((r["rss"] or 0) for r in best["ours"]), load=max(r["load"] for r in best["ours"] + best["torch"]))
        t = dict(min=min(r["min"] for r in best["torch"]), median=sorted(r["median"] for r in best["torch"])[len(best["torch"]) // 2])
        rows.append(dict(mode=mode, res=res, batch=batch, torch_variant=variant, ours=o, torch=t,
                         ratio_min=o["min"] / t["min"], ratio_median=o["median"] / t["median"]))
        print(f"{mode:5} {res}^2 b{batch:<2} vs torch {variant:7}: densebody {o['min']*1e3:8.1f} / {o['median']*1e3:8.1f} ms, "
              f"torch {t['min']*1e3:8.1f} / {t['median']*1e3:8.1f} ms (min / median), ratio {rows[-1]['ratio_min']:.2f} / "
              f"{rows[-1]['ratio_median']:.2f}, {batch / o['min']:.2f} vs {batch / t['min']:.2f} img/s, "
              f"densebody peak RSS {o['rss']:.0f} MiB, load <= {o['load']:.1f}", flush=True)
    for res in [int(r) for r in a.onnx_res.split(",") if r] if a.onnx else []:
        # Interleaved rounds, as above: both see the same machine load.
        runs = {"ours": [], "onnx": []}
        for _ in range(a.rounds):
            runs["ours"].append(ours(a.densebody, "infer", res, 1, a.reps))
            runs["onnx"].append(torch(a.torch_python, "onnx", res, 1, a.reps))
        def med(k, runs=runs):
            return sorted(r["median"] for r in runs[k])[len(runs[k]) // 2]

        o = dict(min=min(r["min"] for r in runs["ours"]), median=med("ours"))
        t = dict(min=min(r["min"] for r in runs["onnx"]), median=med("onnx"))
        print(f"infer {res}^2 b1 vs onnxruntime: densebody {o['min']*1e3:.1f} / {o['median']*1e3:.1f} ms, "
              f"onnxruntime {t['min']*1e3:.1f} / {t['median']*1e3:.1f} ms (min / median), "
              f"ratio {o['min'] / t['min']:.2f} / {o['median'] / t['median']:.2f}", flush=True)
        rows.append(dict(mode="infer-onnx", res=res, batch=1, ours=o, onnx=t, ratio_min=o["min"] / t["min"],
                         ratio_median=o["median"] / t["median"]))
    if a.json:
        with open(a.json + ".tmp", "w") as f:
            json.dump(dict(date=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), cpus=os.cpu_count(),
                           threads=THREADS or 2, loadavg_end=os.getloadavg(), rows=rows), f, indent=1)
        os.replace(a.json + ".tmp", a.json)


if __name__ == "__main__":
    main()
