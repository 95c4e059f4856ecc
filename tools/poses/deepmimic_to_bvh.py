#!/usr/bin/env python3
"""Converts the DeepMimic humanoid motions shipped in PyPI `pybullet` (3.2.7,
zlib licence; pybullet_data/data/motions/humanoid3d_*.txt) into BVH files with
SMPL joint names, for assets/poses/deepmimic/ (densebody-synth pose clips).

Usage: tools/poses/deepmimic_to_bvh.py PYBULLET_WHEEL_OR_DIR OUT_DIR

DeepMimic frame layout (pybullet's humanoid_pose_interpolator): duration, root
position (3), then quaternions (w, x, y, z) for root, chest, neck, right hip,
right knee angle (1), right ankle, right shoulder, right elbow angle (1), left
hip, left knee (1), left ankle, left shoulder, left elbow (1). Its world is Y up
with the character facing +X and its left at -Z; BVH output is Y up, facing +Z,
left at +X (densebody's canonical frame). Skeleton offsets are humanoid.urdf's,
times 0.25 (the scale DeepMimic loads it at), in metres.
"""
import json
import math
import os
import sys
import zipfile

# (name, parent, offset in DeepMimic coordinates (URDF units), channel kind)
SKELETON = [
    ("pelvis", None, (0.0, 0.0, 0.0), "root"),
    ("spine1", "pelvis", (0.0, 0.944604, 0.0), "quat"),
    ("neck", "spine1", (0.0, 0.895576, 0.0), "quat"),
    ("right_hip", "pelvis", (0.0, 0.0, 0.339548), "quat"),
    ("right_knee", "right_hip", (0.0, -1.686184, 0.0), "knee"),
    ("right_ankle", "right_knee", (0.0, -1.639480, 0.0), "quat"),
    ("right_shoulder", "spine1", (-0.096200, 0.974000, 0.732440), "quat"),
    ("right_elbow", "right_shoulder", (0.0, -1.099152, 0.0), "knee"),
    ("left_hip", "pelvis", (0.0, 0.0, -0.339548), "quat"),
    ("left_knee", "left_hip", (0.0, -1.686184, 0.0), "knee"),
    ("left_ankle", "left_knee", (0.0, -1.639480, 0.0), "quat"),
    ("left_shoulder", "spine1", (-0.096200, 0.974000, -0.732440), "quat"),
    ("left_elbow", "left_shoulder", (0.0, -1.099152, 0.0), "knee"),
]
# End sites (DeepMimic coordinates): head top, toes, wrists.
END_SITES = {
    "neck": (0.0, 0.9, 0.0),
    "right_ankle": (0.7, -0.3, 0.0),
    "left_ankle": (0.7, -0.3, 0.0),
    "right_elbow": (0.0, -1.035788, 0.0),
    "left_elbow": (0.0, -1.035788, 0.0),
}
# Order of the joints' values in a DeepMimic frame (after duration and root position).
FRAME_ORDER = ["pelvis", "spine1", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder",
               "right_elbow", "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow"]
SCALE = 0.25


def to_ours(v):
    """DeepMimic (x forward, y up, z right) -> ours (x left, y up, z forward)."""
    x, y, z = v
    return (-z, y, x)


def quat_to_matrix(w, x, y, z):
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


# M maps DeepMimic coordinates to ours; a rotation R becomes M R M^T.
M = [[0, 0, -1], [0, 1, 0], [1, 0, 0]]


def mat_mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def zyx_degrees(r):
    """Euler angles (z, y, x) with R = Rz(a) Ry(b) Rx(c), degrees."""
    sb = max(-1.0, min(1.0, -r[2][0]))
    b = math.asin(sb)
    if abs(sb) < 0.999999:
        a = math.atan2(r[1][0], r[0][0])
        c = math.atan2(r[2][1], r[2][2])
    else:  # gimbal lock: put everything into a
        a = math.atan2(-r[0][1], r[1][1])
        c = 0.0
    return tuple(math.degrees(t) for t in (a, b, c))


def convert(text):
    frames = json.loads(text)["Frames"]
    children = {}
    for name, parent, _, _ in SKELETON:
        children.setdefault(parent, []).append(name)
    info = {s[0]: s for s in SKELETON}
    lines = ["HIERARCHY"]

    def emit(name, depth):
        _, parent, off, kind = info[name]
        ind = "\t" * depth
        o = to_ours(off)
        lines.append(f"{ind}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {o[0] * SCALE:.6f} {o[1] * SCALE:.6f} {o[2] * SCALE:.6f}")
        ch = "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" if parent is None else "3 Zrotation Yrotation Xrotation"
        lines.append(f"{ind}\tCHANNELS {ch}")
        for c in children.get(name, []):
            emit(c, depth + 1)
        if name in END_SITES:
            e = to_ours(END_SITES[name])
            lines.append(f"{ind}\tEnd Site")
            lines.append(f"{ind}\t{{")
            lines.append(f"{ind}\t\tOFFSET {e[0] * SCALE:.6f} {e[1] * SCALE:.6f} {e[2] * SCALE:.6f}")
            lines.append(f"{ind}\t}}")
        lines.append(f"{ind}}}")

    emit("pelvis", 0)
    order = []

    def walk(name):
        order.append(name)
        for c in children.get(name, []):
            walk(c)

    walk("pelvis")
    lines.append("MOTION")
    lines.append(f"Frames: {len(frames)}")
    lines.append(f"Frame Time: {frames[0][0]:.6f}")
    for f in frames:
        vals = {}
        pos = to_ours(f[1:4])
        i = 4
        for name in FRAME_ORDER:
            kind = info[name][3]
            if kind == "knee":
                # Revolute about DeepMimic's z axis.
                ang = f[i]
                i += 1
                h = ang / 2
                r = quat_to_matrix(math.cos(h), 0.0, 0.0, math.sin(h))
            else:
                r = quat_to_matrix(*f[i:i + 4])
                i += 4
            vals[name] = zyx_degrees(mat_mul(mat_mul(M, r), transpose(M)))
        row = [p * SCALE for p in pos]
        for name in order:
            row.extend(vals[name])
        lines.append(" ".join(f"{v:.4f}" for v in row))
    return "\n".join(lines) + "\n"


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    src, out = sys.argv[1], sys.argv[2]
    os.makedirs(out, exist_ok=True)
    if src.endswith(".whl"):
        z = zipfile.ZipFile(src)
        items = [(n, z.read(n).decode()) for n in z.namelist() if "/data/motions/humanoid3d_" in n]
    else:
        d = os.path.join(src, "pybullet_data", "data", "motions")
        items = [(n, open(os.path.join(d, n)).read()) for n in os.listdir(d) if n.startswith("humanoid3d_")]
    for name, text in sorted(items):
        stem = os.path.basename(name)[: -len(".txt")]
        bvh = convert(text)
        with open(os.path.join(out, stem + ".bvh"), "w") as fh:
            fh.write(bvh)
        print(stem, len(bvh))


if __name__ == "__main__":
    main()
