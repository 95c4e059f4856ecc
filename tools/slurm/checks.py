#!/usr/bin/env python3
"""Checks for tools/slurm/test.sh: shard reports, outputs, resume, the k8s Job.

Each subcommand prints what it found and exits 1 on the first failed check.
Standard library only, except `k8s` (PyYAML).
"""
import json
import os
import shlex
import sys

PHOTO_EXT = (".jpg", ".jpeg", ".png")


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def shard_key(rel):
    """docs/scale-out.md: 64-bit FNV-1a of the relative path, '/' separators."""
    h = 0xCBF29CE484222325
    for b in rel.encode():
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def photos(in_dir):
    out = []
    for root, dirs, files in os.walk(in_dir):
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        for f in files:
            if not f.startswith(".") and f.lower().endswith(PHOTO_EXT):
                out.append(os.path.relpath(os.path.join(root, f), in_dir).replace(os.sep, "/"))
    return sorted(out)


def files_under(d):
    """Every file under d and every hidden folder (temp folders), relative."""
    out = []
    for root, dirs, files in os.walk(d):
        for n in dirs + files:
            p = os.path.relpath(os.path.join(root, n), d)
            if n.startswith(".") or n in files:
                out.append(p)
    return sorted(out)


def outputs_of(out_dir, rel, formats):
    stem = rel.rsplit(".", 1)[0]
    return [os.path.join(out_dir, f"{stem}.{f}") for f in formats]


def load(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def check_shards(in_dir, out_dir, reports, n, bad, formats, allow_skipped=()):
    """All N shard reports together: every photo exactly once, in the shard its
    key names; good ones converted (outputs complete), bad ones failed (exit 3);
    the output folder holds exactly the good photos' outputs. Returns per-shard
    (size, failed) and the report entries."""
    all_photos = photos(in_dir)
    seen = {}
    per_shard = []
    for i in range(n):
        path = os.path.join(reports, f"shard-{i}.json")
        check(os.path.isfile(path), f"no report {path}")
        r = load(path)
        check(r.get("version") == 1, f"{path}: version {r.get('version')}")
        check(r["shard"] == {"index": i, "count": n}, f"{path}: shard {r['shard']}, expected {i}/{n}")
        expect = sorted(p for p in all_photos if shard_key(p) % n == i)
        got = sorted(e["input"] for e in r["files"])
        check(got == expect, f"{path}: photos {got}, the shard key says {expect}")
        failed = 0
        for e in r["files"]:
            rel = e["input"]
            check(rel not in seen, f"{rel} is in shard {seen.get(rel)} and shard {i}")
            seen[rel] = i
            outs = outputs_of(out_dir, rel, formats)
            check(sorted(e["outputs"]) == sorted(outs), f"{rel}: outputs {e['outputs']}, expected {outs}")
            if rel in bad:
                check(e["status"] == "failed", f"corrupt {rel}: status {e['status']}, expected failed")
                check(e["exit_code"] == 3, f"corrupt {rel}: exit_code {e['exit_code']}, expected 3")
                check(os.path.basename(rel) in (e["error"] or ""), f"corrupt {rel}: error {e['error']!r} does not name it")
                for o in outs:
                    check(not os.path.exists(o), f"corrupt {rel} has an output {o}")
                failed += 1
            else:
                ok = ("ok", "skipped") if i in allow_skipped else ("ok",)
                check(e["status"] in ok, f"{rel}: status {e['status']} ({e.get('error')}), expected {' or '.join(ok)}")
                for o in outs:
                    check(os.path.isfile(o) and os.path.getsize(o) > 0, f"{rel}: output {o} missing or empty")
                glb = [o for o in outs if o.endswith(".glb")]
                for g in glb:
                    with open(g, "rb") as f:
                        check(f.read(4) == b"glTF", f"{g} is not a binary glTF")
                js = [o for o in outs if o.endswith(".json")]
                for j in js:
                    check(isinstance(load(j).get("fit_residual_mm"), (int, float)), f"{j}: no fit_residual_mm")
        check(r["failed"] == failed, f"{path}: failed={r['failed']}, counted {failed}")
        check(r["ok"] + r["skipped"] + r["failed"] == len(expect), f"{path}: counts {r['ok']}+{r['skipped']}+{r['failed']} != {len(expect)}")
        per_shard.append((len(expect), failed, r))
    check(sorted(seen) == all_photos, f"photos in no report: {sorted(set(all_photos) - set(seen))}")
    want = sorted(
        os.path.relpath(o, out_dir)
        for p in all_photos
        if p not in bad
        for o in outputs_of(out_dir, p, formats)
    )
    # Folders mirrored from the input are fine; no other file, no hidden entry.
    got = files_under(out_dir)
    check(got == want, f"output folder: extra {sorted(set(got) - set(want))}, missing {sorted(set(want) - set(got))}")
    return per_shard


def cmd_shards(a):
    """shards IN OUT REPORTS N FORMATS BAD...: prints 'I SIZE FAILED' per shard."""
    in_dir, out_dir, reports, n, formats = a[0], a[1], a[2], int(a[3]), a[4].split(",")
    bad = set(a[5:])
    per = check_shards(in_dir, out_dir, reports, n, bad, formats)
    for i, (size, failed, _) in enumerate(per):
        print(i, size, failed)


def cmd_outputs(a):
    """outputs REPORTS I: the outputs of shard I's photos, one per line."""
    r = load(os.path.join(a[0], f"shard-{a[1]}.json"))
    for e in r["files"]:
        for o in e["outputs"]:
            print(o)


def cmd_snapshot(a):
    """snapshot DIR FILE: mtimes of the visible files under DIR."""
    snap = {}
    for p in files_under(a[0]):
        full = os.path.join(a[0], p)
        if os.path.isfile(full) and not any(c.startswith(".") for c in p.split(os.sep)):
            snap[full] = os.stat(full).st_mtime_ns
    with open(a[1], "w", encoding="utf-8") as f:
        json.dump(snap, f)
    print(len(snap))


def cmd_resumed(a):
    """resumed IN OUT REPORTS N FORMATS K BEFORE.json BAD...: after the kill and
    the requeue, shard K is complete, photos finished before the kill were
    skipped, not redone, and no other shard's output changed."""
    in_dir, out_dir, reports, n, formats, k, before = a[0], a[1], a[2], int(a[3]), a[4].split(","), int(a[5]), a[6]
    bad = set(a[7:])
    per = check_shards(in_dir, out_dir, reports, n, bad, formats, allow_skipped=(k,))
    r = per[k][2]
    snap = load(before)
    done_before = [
        e["input"] for e in r["files"]
        if e["input"] not in bad and all(o in snap for o in e["outputs"])
    ]
    skipped = [e["input"] for e in r["files"] if e["status"] == "skipped"]
    check(sorted(skipped) == sorted(done_before), f"shard {k}: skipped {skipped}, complete before the kill {done_before}")
    changed = [p for p, t in snap.items() if not os.path.isfile(p) or os.stat(p).st_mtime_ns != t]
    check(not changed, f"outputs rewritten or removed by the requeued task: {changed}")
    print(f"shard {k}: {len(skipped)} photos complete before the kill skipped, {r['ok']} redone, {r['failed']} failed")


def normalise(argv, i, n):
    """A densebody batch argv with its paths and shard replaced by placeholders."""
    v = list(argv)
    check(len(v) > 3 and os.path.basename(v[0]) == "densebody" and v[1] == "batch", f"not a densebody batch line: {v}")
    v[0] = "densebody"
    v[2] = "{in}"
    for flag, name in (("-o", "{out}"), ("--report", None), ("--shard", None)):
        check(v.count(flag) == 1, f"{flag} given {v.count(flag)} times in {v}")
        j = v.index(flag) + 1
        if flag == "--report":
            v[j] = "{reports}/" + os.path.basename(v[j])
        elif flag == "--shard":
            check(v[j] == f"{i}/{n}", f"--shard {v[j]}, expected {i}/{n}")
            v[j] = "{i}/{n}"
        else:
            v[j] = name
    return v


def cmd_k8s(a):
    """k8s JOB.yaml SLURM_LOG I N [EXTRA...]: the Job parses, is an Indexed Job
    with completions = the /N of its command, and its densebody argv (pod I)
    equals the one Slurm array task I logged (paths and N aside; EXTRA: the
    test-only options the test appended to the Slurm task's command)."""
    import yaml  # PyYAML

    path, log, i, n_slurm, extra = a[0], a[1], int(a[2]), int(a[3]), a[4:]
    with open(path, encoding="utf-8") as f:
        docs = list(yaml.safe_load_all(f))
    check(len(docs) == 1, f"{path}: {len(docs)} YAML documents")
    job = docs[0]
    check(job.get("apiVersion") == "batch/v1" and job.get("kind") == "Job", f"{path}: not a batch/v1 Job")
    spec = job["spec"]
    check(spec.get("completionMode") == "Indexed", "completionMode is not Indexed")
    n = spec["completions"]
    check(isinstance(n, int) and n > 0, f"completions {n!r}")
    check(0 < spec.get("parallelism", 1) <= n, f"parallelism {spec.get('parallelism')}")
    pod = spec["template"]["spec"]
    check(pod.get("restartPolicy") == "Never", "restartPolicy must be Never (podFailurePolicy, per-index backoff)")
    (c,) = pod["containers"]
    check(c["command"] == ["/bin/sh", "-c"] and len(c["args"]) == 1, f"command {c['command']} args {c['args']}")
    line = c["args"][0]
    for var in ("${JOB_COMPLETION_INDEX}", "$(JOB_COMPLETION_INDEX)", "$JOB_COMPLETION_INDEX"):
        line = line.replace(var, str(i))
    check("$" not in line, f"unexpanded variable left in {line!r}")
    k8s = shlex.split(line)
    mounts = [m["mountPath"].rstrip("/") + "/" for m in c.get("volumeMounts", [])]
    for flag_pos in (2, k8s.index("-o") + 1, k8s.index("--report") + 1):
        p = k8s[flag_pos]
        check(any(p.startswith(m) for m in mounts), f"{p} is on no mounted volume {mounts}")
    rules = spec.get("podFailurePolicy", {}).get("rules", [])
    fail_index = [r for r in rules if r.get("action") == "FailIndex"]
    check(any(4 in r["onExitCodes"]["values"] for r in fail_index), "exit code 4 does not fail the index")
    check("backoffLimitPerIndex" in spec, "no backoffLimitPerIndex (FailIndex needs it)")
    with open(log, encoding="utf-8", errors="replace") as f:
        lines = [line for line in f if line.startswith("densebody-argv: ")]
    check(lines, f"{log}: no densebody-argv line")
    slurm = shlex.split(lines[0][len("densebody-argv: "):])
    if extra:
        check(slurm[-len(extra):] == extra, f"Slurm's command {slurm} does not end with {extra}")
        slurm = slurm[: -len(extra)]
    ns, nk = normalise(slurm, i, n_slurm), normalise(k8s, i, n)
    check(ns == nk, f"Slurm ran {ns}\n      k8s runs  {nk}")
    print(f"k8s Job: {n} indexed completions, pod {i} runs: {' '.join(nk)} (as Slurm task {i})")


def cmd_docs(a):
    """docs DOC.md FILE...: each FILE appears verbatim as a fenced block of DOC.md,
    so the documented script is the tested one."""
    doc = a[0]
    with open(doc, encoding="utf-8") as f:
        lines = f.read().split("\n")
    blocks, cur = [], None
    for line in lines:
        if line.startswith("```"):
            if cur is None:
                cur = []
            else:
                blocks.append("\n".join(cur).strip("\n"))
                cur = None
        elif cur is not None:
            cur.append(line)
    for path in a[1:]:
        with open(path, encoding="utf-8") as f:
            want = f.read().strip("\n")
        check(want in blocks, f"{doc} has no code block identical to {path}: copy the file into it")
    print(f"{doc} shows {', '.join(os.path.basename(p) for p in a[1:])} verbatim")


if __name__ == "__main__":
    cmds = {"shards": cmd_shards, "outputs": cmd_outputs, "snapshot": cmd_snapshot,
            "resumed": cmd_resumed, "k8s": cmd_k8s, "docs": cmd_docs}
    if len(sys.argv) < 2 or sys.argv[1] not in cmds:
        sys.exit(f"usage: {sys.argv[0]} {{{','.join(cmds)}}} ...")
    cmds[sys.argv[1]](sys.argv[2:])
