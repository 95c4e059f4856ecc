#!/usr/bin/env python3
"""Converts CMU motion capture, as republished in five public GitHub repositories,
into a BVH pose corpus for `densebody synth --pose-corpus DIR` (docs/poses.md).

Usage:
  tools/poses/cmu_corpus.py --out data/poses/cmu \\
      --source acrnn=GITDIR --source cmu-asfamc=GITDIR --source convseq=GITDIR \\
      --source przestr=GITDIR --source jump=GITDIR [--threshold-cm 5] [--check]

GITDIR is a git directory (a bare mirror, or a clone's .git or work tree) that
holds the pinned commit listed in SOURCES below; files are read with `git show
COMMIT:PATH`, so the work tree need not be checked out. Sources can be left out
(the manifest says which were read); files the copy lacks are skipped and listed.
tools/poses/fetch_cmu.sh clones the repositories and runs this end to end.

Output (written to OUT.tmp, then renamed over OUT: no partial corpus):
  OUT/{train,val,test}/SOURCE__CLIP.bvh  CMU joint names (Hips, LHipJoint,
      LeftUpLeg, ... LowerBack, Spine1, Neck, Head, LeftShoulder, LeftArm, ...),
      metres, Y up, facing +Z; channels Zrotation Yrotation Xrotation. Only
      distinct frames: a frame is kept when some joint (root-relative) moved at
      least --threshold-cm from the last kept frame. Frames are therefore not
      evenly spaced in time; the header says 0.1 s per frame so that `--poses`
      keeps every one.
  OUT/manifest.json  sources (repository, commit, licence), the split (CMU
      subject ids per split), per clip: file, split, subject, source file,
      frames read and kept; counts per source and split.

The split is by CMU subject: test and val subjects never appear in train. Two
sources do not name subjects (acrnn: salsa / indian / martial folders; convseq:
action folders); they go to train unless --unknown-subjects drop (docs/poses.md).
The same CMU trial republished by several sources is converted once (first
source in SOURCES order wins). Requires numpy (tools/poses/requirements.txt).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT = "densebody-pose-corpus/1"
NOTICE = (
    "Converted from the CMU Graphics Lab Motion Capture Database (mocap.cs.cmu.edu), "
    "created with funding from NSF EIA-0196217. Free for use in research projects; "
    "may be included in commercially sold products, but may not be resold directly, "
    "even in converted form. Do not redistribute these files."
)

# name -> (repository, pinned commit, licence of the repository's own files)
SOURCES = {
    "cmu-asfamc": (
        "cyun9601/CMU-MOCAP-Data",
        "2bedcd3b002488f7053d2b8c42690beddbf6620a",
        "no licence file (CMU data under the CMU terms)",
    ),
    "przestr": (
        "Przestr/motion-capture",
        "c200c31036a2b8cd2182ddbc85756b2dd79d70d2",
        "no licence file (CMU data, cgspeed BVH conversion, under the CMU terms)",
    ),
    "jump": ("arpspoof/Jump", "1c9c1bd5c499e24bab25eb7decaa772b60798794", "MIT"),
    "acrnn": (
        "papagina/Auto_Conditioned_RNN_motion",
        "fbb7f6414035fc5c6752e1c21b8d8c1f777b0eb8",
        "MIT",
    ),
    "convseq": (
        "chaneyddtt/Convolutional-Sequence-to-Sequence-Model-for-Human-Dynamics",
        "f27ccb4ed5b0568cde2b7cf096dd2683c901b4d8",
        "MIT",
    ),
}

# CMU subjects held out (never in train). Chosen among subjects whose ids the
# sources give, away from the actions of the sources without ids (salsa, Indian
# dance, martial arts, basketball, soccer, traffic, window washing, walking,
# running, jumping): 03 walks on uneven terrain, 05 modern dance, 12 tai chi,
# 88 acrobatics, 140 getting up; val: 14 and 43, 139.
TEST_SUBJECTS = ["03", "05", "12", "88", "140"]
VAL_SUBJECTS = ["14", "43", "139"]

FRAME_TIME = 0.1
INCH = 0.0254
ASF_UNIT = INCH / 0.45  # metres per ASF/AMC length unit ("length 0.45")
CGSPEED_UNIT = ASF_UNIT  # the CMU BVH conversions keep the ASF scale

# The joints the dedup measures and the output keeps a name for (CMU BVH names).
CMU_BODY = [
    "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase",
]
# Leaves that only steer nothing of ours are dropped (fingers, thumbs, eyes).

ASF_TO_CMU = {
    "root": "Hips", "lhipjoint": "LHipJoint", "lfemur": "LeftUpLeg", "ltibia": "LeftLeg",
    "lfoot": "LeftFoot", "ltoes": "LeftToeBase", "rhipjoint": "RHipJoint", "rfemur": "RightUpLeg",
    "rtibia": "RightLeg", "rfoot": "RightFoot", "rtoes": "RightToeBase", "lowerback": "LowerBack",
    "upperback": "Spine", "thorax": "Spine1", "lowerneck": "Neck", "upperneck": "Neck1",
    "head": "Head", "lclavicle": "LeftShoulder", "lhumerus": "LeftArm", "lradius": "LeftForeArm",
    "lwrist": "LeftHand", "lhand": "LeftFingerBase", "rclavicle": "RightShoulder",
    "rhumerus": "RightArm", "rradius": "RightForeArm", "rwrist": "RightHand",
    "rhand": "RightFingerBase",
}
# cgspeed "Daz-friendly" BVH (acrnn, przestr).
DAZ_TO_CMU = {
    "hip": "Hips", "abdomen": "LowerBack", "chest": "Spine1", "neck": "Neck", "head": "Head",
    "lCollar": "LeftShoulder", "lShldr": "LeftArm", "lForeArm": "LeftForeArm", "lHand": "LeftHand",
    "lMid1": "LeftFingerBase", "rCollar": "RightShoulder", "rShldr": "RightArm",
    "rForeArm": "RightForeArm", "rHand": "RightHand", "rMid1": "RightFingerBase",
    "lButtock": "LHipJoint", "lThigh": "LeftUpLeg", "lShin": "LeftLeg", "lFoot": "LeftFoot",
    "rButtock": "RHipJoint", "rThigh": "RightUpLeg", "rShin": "RightLeg", "rFoot": "RightFoot",
}
# Rest directions for the cgspeed Daz-friendly skeleton's offsets (unit vectors;
# lengths stay the file's). cgspeed put the CMU rotations on a Daz figure whose rest
# limbs differ from CMU's (elbows bent 17 degrees, collars, hands), so with the file's
# offsets the forearms come out 20 degrees off. These directions were fitted (mean
# over frames, tools/poses/cmu_corpus.py --calibrate-daz) so that the Daz bones point
# where the original ASF/AMC bones of the same trials point: subject 02's trials
# 02_01-02_04 (cmu-asfamc vs przestr). Checked on subject 03 (03_01, 03_02): mean
# bone-direction error forearm/hand 20 -> 2-3 degrees, upper arm 34 -> 5, collar
# 17 -> 3, neck 8 -> 3; shins, feet and chest keep the file's (calibration did not help).
DAZ_REST_DIRECTIONS = {
    "neck": (0.0086, 1.0000, 0.0025),
    "head": (0.0248, 0.9581, -0.2855),
    "rCollar": (0.0086, 1.0000, 0.0025),
    "rShldr": (-0.9714, 0.2189, -0.0917),
    "rForeArm": (-0.9907, -0.1358, -0.0022),
    "rHand": (-0.9902, -0.1394, 0.0042),
    "rMid1": (-0.9903, -0.1392, 0.0047),
    "lCollar": (0.0086, 1.0000, 0.0025),
    "lShldr": (0.9698, 0.2394, -0.0472),
    "lForeArm": (0.9891, -0.1474, 0.0033),
    "lHand": (0.9891, -0.1473, 0.0067),
    "lMid1": (0.9887, -0.1499, 0.0047),
    "rThigh": (-0.6451, -0.7220, 0.2502),
    "lThigh": (0.6556, -0.7134, 0.2472),
}
# tools/poses/deepmimic_to_bvh.py's SMPL names (jump).
DEEPMIMIC_TO_CMU = {
    "pelvis": "Hips", "spine1": "LowerBack", "neck": "Neck", "right_hip": "RightUpLeg",
    "right_knee": "RightLeg", "right_ankle": "RightFoot", "right_shoulder": "RightArm",
    "right_elbow": "RightForeArm", "left_hip": "LeftUpLeg", "left_knee": "LeftLeg",
    "left_ankle": "LeftFoot", "left_shoulder": "LeftArm", "left_elbow": "LeftForeArm",
}
# convseq's 38-joint table: (CMU name or None for an end point, parent index, offset).
# The tree and offsets are those of the cgspeed CMU BVH (forward_kinematics_cmu.py).
CONVSEQ_JOINTS = [
    ("Hips", -1, (0, 0, 0)),
    ("LHipJoint", 0, (0, 0, 0)),
    ("LeftUpLeg", 1, (1.65674, -1.80282, 0.62477)),
    ("LeftLeg", 2, (2.5972, -7.13576, 0)),
    ("LeftFoot", 3, (2.49236, -6.8477, 0)),
    ("LeftToeBase", 4, (0.19704, -0.54136, 2.14581)),
    (None, 5, (0, 0, 1.11249)),
    ("RHipJoint", 0, (0, 0, 0)),
    ("RightUpLeg", 7, (-1.6107, -1.80282, 0.62476)),
    ("RightLeg", 8, (-2.59502, -7.12977, 0)),
    ("RightFoot", 9, (-2.4678, -6.78024, 0)),
    ("RightToeBase", 10, (-0.23024, -0.63258, 2.13368)),
    (None, 11, (0, 0, 1.11569)),
    ("LowerBack", 0, (0, 0, 0)),
    ("Spine", 13, (0.01961, 2.0545, -0.14112)),
    ("Spine1", 14, (0.01021, 2.06436, -0.05921)),
    ("Neck", 15, (0, 0, 0)),
    ("Neck1", 16, (0.00713, 1.56711, 0.14968)),
    ("Head", 17, (0.03429, 1.56041, -0.10006)),
    (None, 18, (0.01305, 1.6256, -0.05265)),
    ("LeftShoulder", 15, (0, 0, 0)),
    ("LeftArm", 20, (3.54205, 0.90436, -0.17364)),
    ("LeftForeArm", 21, (4.86513, 0, 0)),
    ("LeftHand", 22, (3.35554, 0, 0)),
    ("LeftFingerBase", 23, (0, 0, 0)),
    ("LeftHandIndex1", 24, (0.66117, 0, 0)),
    (None, 25, (0.53306, 0, 0)),
    ("LThumb", 23, (0, 0, 0)),
    (None, 27, (0.5412, 0, 0.5412)),
    ("RightShoulder", 15, (0, 0, 0)),
    ("RightArm", 29, (-3.49802, 0.75994, -0.32616)),
    ("RightForeArm", 30, (-5.02649, 0, 0)),
    ("RightHand", 31, (-3.36431, 0, 0)),
    ("RightFingerBase", 32, (0, 0, 0)),
    ("RightHandIndex1", 33, (-0.73041, 0, 0)),
    (None, 34, (-0.58887, 0, 0)),
    ("RThumb", 32, (0, 0, 0)),
    (None, 36, (-0.59786, 0, 0.59786)),
]


class ConvertError(Exception):
    """A source file that cannot be converted; the message names it."""


@dataclass
class Motion:
    """A skeleton in its rest pose (BVH semantics: rest frames world-aligned, each
    joint rotates its children's offsets) and its frames."""

    names: list[str]
    parents: list[int]  # parents precede children; -1: root
    offsets: np.ndarray  # (J, 3) metres
    end_sites: dict[int, np.ndarray]  # joint -> (3,) metres
    rot: np.ndarray  # (F, J, 3, 3) local rotations
    root: np.ndarray  # (F, 3) root position, metres
    fps: float | None = None


@dataclass
class Clip:
    source: str
    path: str  # path inside the repository
    subject: str | None
    trial: str | None  # "SS_TT" where the source gives it
    group: str  # subject id, or the source's folder where it gives none
    motion: Motion | None = None
    error: str | None = None
    stats: dict = field(default_factory=dict)


# ---------------------------------------------------------------- rotations


def axis_rot(axis: str, deg: np.ndarray) -> np.ndarray:
    """(N,) angles in degrees about x, y or z -> (N, 3, 3)."""
    a = np.radians(np.asarray(deg, dtype=np.float64))
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    if axis == "x":
        m = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == "y":
        m = [[c, z, s], [z, o, z], [-s, z, c]]
    else:
        m = [[c, -s, z], [s, c, z], [z, z, o]]
    return np.moveaxis(np.array(m), [0, 1], [-2, -1])


def expmap(r: np.ndarray) -> np.ndarray:
    """(N, 3) axis-angle vectors -> (N, 3, 3) rotations (Rodrigues)."""
    theta = np.linalg.norm(r, axis=1)
    k = r / np.maximum(theta, 1e-12)[:, None]
    kx = np.zeros((len(r), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2] = -k[:, 2], k[:, 1]
    kx[:, 1, 0], kx[:, 1, 2] = k[:, 2], -k[:, 0]
    kx[:, 2, 0], kx[:, 2, 1] = -k[:, 1], k[:, 0]
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def euler_zyx(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) -> (N, 3) degrees (z, y, x) with R = Rz Ry Rx."""
    cb = np.hypot(r[:, 0, 0], r[:, 1, 0])
    b = np.arctan2(-r[:, 2, 0], cb)
    lock = cb < 1e-9
    a = np.where(lock, np.arctan2(-r[:, 0, 1], r[:, 1, 1]), np.arctan2(r[:, 1, 0], r[:, 0, 0]))
    c = np.where(lock, 0.0, np.arctan2(r[:, 2, 1], r[:, 2, 2]))
    return np.degrees(np.stack([a, b, c], axis=1))


def compose_zyx(e: np.ndarray) -> np.ndarray:
    return axis_rot("z", e[:, 0]) @ axis_rot("y", e[:, 1]) @ axis_rot("x", e[:, 2])


def forward(m: Motion, frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (F, J, 3, 3) and joint positions (F, J, 3)."""
    rot = m.rot if frames is None else m.rot[frames]
    root = m.root if frames is None else m.root[frames]
    nf, nj = rot.shape[0], rot.shape[1]
    w = np.empty_like(rot)
    p = np.empty((nf, nj, 3))
    for j, par in enumerate(m.parents):
        if par < 0:
            w[:, j] = rot[:, j]
            p[:, j] = root + m.offsets[j]
        else:
            w[:, j] = w[:, par] @ rot[:, j]
            p[:, j] = p[:, par] + w[:, par] @ m.offsets[j]
    return w, p


# ---------------------------------------------------------------- readers


def parse_bvh(text: str, origin: str, unit: float) -> Motion:
    tok = text.split()
    pos = 0

    def nxt() -> str:
        nonlocal pos
        if pos >= len(tok):
            raise ConvertError(f"{origin}: unexpected end of file")
        pos += 1
        return tok[pos - 1]

    def expect(word: str) -> None:
        t = nxt()
        if t.lower() != word.lower():
            raise ConvertError(f"{origin}: expected '{word}', found '{t}'")

    names, parents, offsets, channels, ends = [], [], [], [], {}

    def joint(parent: int) -> None:
        name = nxt()
        expect("{")
        expect("OFFSET")
        off = [float(nxt()) for _ in range(3)]
        ch = []
        if tok[pos].upper() == "CHANNELS":
            nxt()
            ch = [nxt().lower() for _ in range(int(nxt()))]
        j = len(names)
        names.append(name)
        parents.append(parent)
        offsets.append(off)
        channels.append(ch)
        while True:
            t = nxt()
            if t.upper() == "JOINT":
                joint(j)
            elif t.upper() == "END":
                expect("Site")
                expect("{")
                expect("OFFSET")
                ends[j] = np.array([float(nxt()) for _ in range(3)]) * unit
                expect("}")
            elif t == "}":
                return
            else:
                raise ConvertError(f"{origin}: unexpected '{t}' in joint {name}")

    try:
        expect("HIERARCHY")
        expect("ROOT")
        joint(-1)
        expect("MOTION")
        expect("Frames:")
        nf = int(nxt())
        expect("Frame")
        expect("Time:")
        frame_time = float(nxt())
        nch = sum(len(c) for c in channels)
        vals = np.array(tok[pos:pos + nf * nch], dtype=np.float64)
    except (ValueError, IndexError) as e:
        raise ConvertError(f"{origin}: malformed BVH ({e})") from e
    if vals.size != nf * nch or nf == 0:
        raise ConvertError(f"{origin}: {vals.size} channel values for {nf} frames of {nch}")
    vals = vals.reshape(nf, nch)
    nj = len(names)
    rot = np.tile(np.eye(3), (nf, nj, 1, 1))
    root = np.zeros((nf, 3))
    col = 0
    for j, ch in enumerate(channels):
        for c in ch:
            v = vals[:, col]
            col += 1
            if c.endswith("position"):
                if parents[j] >= 0:
                    continue  # positional offsets of non-root joints: ignored
                root[:, "xyz".index(c[0])] = v * unit
            elif c.endswith("rotation"):
                rot[:, j] = rot[:, j] @ axis_rot(c[0], v)
            else:
                raise ConvertError(f"{origin}: unknown channel '{c}'")
    return Motion(names, parents, np.array(offsets) * unit, ends, rot, root,
                  1.0 / frame_time if frame_time > 0 else None)


def parse_asf(text: str, origin: str):
    """-> (bones {name: dict}, hierarchy {parent: [children]}, unit, root order)."""
    bones: dict[str, dict] = {}
    children: dict[str, list[str]] = {}
    unit = ASF_UNIT
    root_order = ["tx", "ty", "tz", "rx", "ry", "rz"]
    root_axis = "xyz"
    section = None
    cur: dict | None = None
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith(":"):
            parts = line[1:].split()
            section = parts[0].lower()
            continue
        w = line.split()
        key = w[0].lower()
        if section == "units" and key == "length":
            unit = INCH / float(w[1])
        elif section == "root" and key == "order":
            root_order = [x.lower() for x in w[1:]]
        elif section == "root" and key == "axis":
            root_axis = w[1].lower()
        elif section == "bonedata":
            if key == "begin":
                cur = {"dof": [], "axis": (np.zeros(3), "xyz")}
            elif key == "end" and cur is not None:
                bones[cur["name"]] = cur
                cur = None
            elif cur is not None and key == "name":
                cur["name"] = w[1]
            elif cur is not None and key == "direction":
                cur["direction"] = np.array([float(x) for x in w[1:4]])
            elif cur is not None and key == "length":
                cur["length"] = float(w[1])
            elif cur is not None and key == "axis":
                cur["axis"] = (np.array([float(x) for x in w[1:4]]), w[4].lower())
            elif cur is not None and key == "dof":
                cur["dof"] = [x.lower() for x in w[1:]]
        elif section == "hierarchy" and key not in ("begin", "end"):
            children.setdefault(w[0], []).extend(w[1:])
    for b in bones.values():
        if "name" not in b or "direction" not in b or "length" not in b:
            raise ConvertError(f"{origin}: a bone lacks its name, direction or length")
    return bones, children, unit, root_order, root_axis


def euler_in_order(order: str, angles: dict[str, np.ndarray], n: int) -> np.ndarray:
    """Rotation applying the axes in `order` (e.g. 'xyz': x first): Rz Ry Rx."""
    r = np.tile(np.eye(3), (n, 1, 1))
    for ax in order:
        r = axis_rot(ax, angles.get(ax, np.zeros(n))) @ r
    return r


def asf_amc_motion(asf: str, amc: str, origin: str) -> Motion:
    bones, children, unit, root_order, root_axis = parse_asf(asf, origin)
    order = ["root"]
    for name in order:
        order.extend(children.get(name, []))
    for name in order[1:]:
        if name not in bones:
            raise ConvertError(f"{origin}: hierarchy names unknown bone '{name}'")
    index = {n: i for i, n in enumerate(order)}
    parent_of = {c: p for p, cs in children.items() for c in cs}
    # Frames: {bone: list of value lists}
    frames: list[dict[str, list[float]]] = []
    for raw in amc.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ":")):
            continue
        w = line.split()
        if len(w) == 1 and w[0].isdigit():
            frames.append({})
            continue
        if not frames:
            raise ConvertError(f"{origin}: values before the first frame number")
        try:
            frames[-1][w[0]] = [float(x) for x in w[1:]]
        except ValueError as e:
            raise ConvertError(f"{origin}: bad AMC line '{line[:60]}'") from e
    nf = len(frames)
    if nf == 0:
        raise ConvertError(f"{origin}: no frames")
    nj = len(order)
    rot = np.tile(np.eye(3), (nf, nj, 1, 1))
    root = np.zeros((nf, 3))
    offsets = np.zeros((nj, 3))
    ends: dict[int, np.ndarray] = {}
    for j, name in enumerate(order):
        if name == "root":
            vals = np.array([f.get("root", [0.0] * 6) for f in frames])
            if vals.shape[1] != len(root_order):
                raise ConvertError(f"{origin}: root has {vals.shape[1]} values, order has {len(root_order)}")
            ang = {}
            for k, ch in enumerate(root_order):
                if ch.startswith("t"):
                    root[:, "xyz".index(ch[1])] = vals[:, k] * unit
                else:
                    ang[ch[1]] = vals[:, k]
            rot[:, 0] = euler_in_order(root_axis, ang, nf)
            continue
        b = bones[name]
        par = parent_of[name]
        if par != "root":
            pb = bones[par]
            offsets[j] = pb["direction"] * pb["length"] * unit
        if not children.get(name):
            ends[j] = b["direction"] * b["length"] * unit
        if not b["dof"]:
            continue
        vals = np.array([f.get(name, [0.0] * len(b["dof"])) for f in frames])
        if vals.shape[1] != len(b["dof"]):
            raise ConvertError(f"{origin}: bone {name} has {vals.shape[1]} values, {len(b['dof'])} dof")
        ang = {d[1]: vals[:, k] for k, d in enumerate(b["dof"]) if d.startswith("r")}
        axis_deg, axis_order = b["axis"]
        c = euler_in_order(axis_order, {a: np.full(1, axis_deg[k]) for k, a in enumerate("xyz")}, 1)[0]
        m = euler_in_order(axis_order, ang, nf)
        rot[:, j] = c @ m @ c.T
    parents = [-1] + [index[parent_of[n]] for n in order[1:]]
    return Motion(order, parents, offsets, ends, rot, root, 120.0)


def convseq_motion(text: str, origin: str) -> Motion:
    try:
        rows = np.array(
            [[float(x) for x in ln.strip().rstrip(",").split(",")] for ln in text.splitlines() if ln.strip()]
        )
    except ValueError as e:
        raise ConvertError(f"{origin}: not a CSV of numbers ({e})") from e
    if rows.ndim != 2 or rows.shape[1] != 117:
        raise ConvertError(f"{origin}: expected 117 columns, found {rows.shape}")
    nf = len(rows)
    names = [n if n else "" for n, _, _ in CONVSEQ_JOINTS]
    parents = [p for _, p, _ in CONVSEQ_JOINTS]
    offsets = np.array([o for _, _, o in CONVSEQ_JOINTS], dtype=np.float64) * CGSPEED_UNIT
    rot = np.empty((nf, len(names), 3, 3))
    for j in range(len(names)):
        # Row-vector forward kinematics in the source: the column-vector local
        # rotation is the transpose of the exponential map's matrix.
        rot[:, j] = np.swapaxes(expmap(rows[:, 3 + 3 * j:6 + 3 * j]), 1, 2)
    root = rows[:, [2, 1, 0]] * CGSPEED_UNIT
    # End points become end sites of their parents.
    keep = [j for j, n in enumerate(names) if n]
    ends = {parents[j]: offsets[j] for j, n in enumerate(names) if not n}
    named = subset(Motion(names, parents, offsets, ends, rot, root, None), keep)
    return to_cmu_names(named, {}, origin)


def subset(m: Motion, keep: list[int]) -> Motion:
    """Keeps joints `keep` (closed under parents); a kept joint whose children are all
    dropped gets its first dropped child's offset as end site if it has none."""
    ks = set(keep)
    for j in keep:
        p = m.parents[j]
        while p >= 0:
            if p not in ks:
                raise ConvertError(f"joint {m.names[j]} kept without its parent {m.names[p]}")
            p = m.parents[p]
    keep = sorted(ks)
    new = {old: i for i, old in enumerate(keep)}
    ends = {}
    for j in keep:
        if j in m.end_sites:
            ends[new[j]] = m.end_sites[j]
        elif not any(m.parents[c] == j and c in ks for c in range(len(m.names))):
            kids = [c for c in range(len(m.names)) if m.parents[c] == j]
            if kids:
                ends[new[j]] = m.offsets[kids[0]]
    return Motion(
        [m.names[j] for j in keep],
        [new[m.parents[j]] if m.parents[j] >= 0 else -1 for j in keep],
        m.offsets[keep],
        ends,
        m.rot[:, keep],
        m.root,
        m.fps,
    )


def daz_rest(m: Motion) -> Motion:
    """Turns the Daz skeleton's offsets onto DAZ_REST_DIRECTIONS (lengths kept)."""
    off = m.offsets.copy()
    for j, n in enumerate(m.names):
        if n in DAZ_REST_DIRECTIONS:
            off[j] = np.array(DAZ_REST_DIRECTIONS[n]) * np.linalg.norm(off[j])
    return Motion(m.names, m.parents, off, m.end_sites, m.rot, m.root, m.fps)


def calibrate_daz(asf_repo: Repo, daz_repo: Repo, trials: list[str], check: list[str]) -> None:
    """Prints DAZ_REST_DIRECTIONS fitted on `trials` (SS_TT, in both repositories) and
    the mean bone-direction error (degrees) on `check`, file offsets vs fitted."""

    def pair(t: str):
        s = t.split("_")[0]
        asf = asf_repo.read(f"data/CMU/asfamc/subjects/{s}/{s}.asf")
        amc = asf_repo.read(f"data/CMU/asfamc/subjects/{s}/{t}.amc")
        bvh = daz_repo.read(f"data/{s}/{t}.bvh")
        if asf is None or amc is None or bvh is None:
            raise ConvertError(f"trial {t} is not in both repositories")
        a = to_cmu_names(asf_amc_motion(asf, amc, t), ASF_TO_CMU, t)
        d = parse_bvh(bvh, t, 0.01)  # the Daz files start with one extra (T-pose) frame
        nf = min(a.rot.shape[0], d.rot.shape[0] - 1)
        _, pa = forward(a)
        wd, _ = forward(d)
        ia = {n: i for i, n in enumerate(a.names)}
        out = {}
        for j, n in enumerate(d.names):
            par = d.parents[j]
            cn, cp = DAZ_TO_CMU.get(n), DAZ_TO_CMU.get(d.names[par]) if par >= 0 else None
            if not cn or not cp or cn not in ia or cp not in ia:
                continue
            u = pa[:nf, ia[cn]] - pa[:nf, ia[cp]]
            ln = np.linalg.norm(u, axis=1)
            if ln.max() < 1e-4:
                continue
            u = u / np.maximum(ln, 1e-9)[:, None]
            out[n] = (u, wd[1:nf + 1, par], d.offsets[j])
        return out

    acc: dict[str, list[np.ndarray]] = {}
    for t in trials:
        for n, (u, w, _) in pair(t).items():
            acc.setdefault(n, []).append(np.einsum("fji,fj->fi", w, u))
    fit = {}
    for n, ls in acc.items():
        v = np.concatenate(ls).mean(axis=0)
        fit[n] = v / np.linalg.norm(v)
        print(f'    "{n}": ({fit[n][0]:.4f}, {fit[n][1]:.4f}, {fit[n][2]:.4f}),')
    for t in check:
        for n, (u, w, off) in pair(t).items():
            def err(d, w=w, u=u):
                cos = (np.einsum("fij,j->fi", w, d / np.linalg.norm(d)) * u).sum(axis=1)
                return float(np.degrees(np.arccos(np.clip(cos, -1, 1))).mean())

            print(f"{t} {n:>9}: file offsets {err(off):5.1f}, fitted {err(fit[n]):5.1f} degrees")


def to_cmu_names(m: Motion, table: dict[str, str], origin: str) -> Motion:
    """Renames joints by `table`, keeping only joints with a CMU body name and their
    ancestors (an unnamed ancestor keeps a neutral name)."""
    names = []
    for n in m.names:
        names.append(table.get(n, n) if table else n)
    wanted = {j for j, n in enumerate(names) if n in CMU_BODY}
    keep = set()
    for j in wanted:
        while j >= 0 and j not in keep:
            keep.add(j)
            j = m.parents[j]
    for j in keep:
        if names[j] not in CMU_BODY:
            names[j] = f"x_{m.names[j]}"
    missing = [n for n in ("Hips", "LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg",
                           "LeftArm", "RightArm", "LeftForeArm", "RightForeArm", "Neck")
               if n not in names]
    if missing:
        raise ConvertError(f"{origin}: joints not found: {', '.join(missing)}")
    if names.count("Hips") != 1 or names[0] != "Hips":
        raise ConvertError(f"{origin}: the root is not the hips")
    m = Motion(names, m.parents, m.offsets, m.end_sites, m.rot, m.root, m.fps)
    return subset(m, sorted(keep))


# ---------------------------------------------------------------- dedup / write


def distinct_frames(m: Motion, threshold: float) -> np.ndarray:
    """Indices of the frames kept: the first, then each frame where some body joint,
    relative to the root, moved at least `threshold` metres from the last kept."""
    body = [j for j, n in enumerate(m.names) if n in CMU_BODY]
    _, p = forward(m)
    rel = p[:, body] - p[:, :1]
    kept = [0]
    last = rel[0]
    for f in range(1, len(rel)):
        d = np.sqrt(((rel[f] - last) ** 2).sum(axis=1)).max()
        if d >= threshold:
            kept.append(f)
            last = rel[f]
    return np.array(kept)


def sanity(m: Motion) -> dict:
    """Knee and elbow flexion (degrees) and the share of frames with the left hip on
    the body's left: garbage from axis-order mistakes shows here."""
    idx = {n: j for j, n in enumerate(m.names)}
    _, p = forward(m)

    def flex(a, b, c):
        u = p[:, idx[b]] - p[:, idx[a]]
        v = p[:, idx[c]] - p[:, idx[b]]
        cos = (u * v).sum(1) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-9)
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    out = {}
    for side in ("Left", "Right"):
        foot = f"{side}Foot"
        if foot in idx:
            k = flex(f"{side}UpLeg", f"{side}Leg", foot)
            out[f"{side.lower()}_knee_p50_p99"] = [round(float(np.percentile(k, 50)), 1),
                                                    round(float(np.percentile(k, 99)), 1)]
        if f"{side}Hand" in idx:
            e = flex(f"{side}Arm", f"{side}ForeArm", f"{side}Hand")
            out[f"{side.lower()}_elbow_p50_p99"] = [round(float(np.percentile(e, 50)), 1),
                                                     round(float(np.percentile(e, 99)), 1)]
    # Left of the body: the hips' world rotation maps +X (rest left) ...
    lhip = p[:, idx["LeftUpLeg"]] - p[:, idx["RightUpLeg"]]
    w, _ = forward(m)
    left = w[:, 0] @ np.array([1.0, 0.0, 0.0])
    out["left_side_ok"] = round(float(((lhip * left).sum(1) > 0).mean()), 3)
    head = idx.get("Head", idx["Neck"])
    up = p[:, head, 1] - p[:, 0, 1]
    out["head_above_hips"] = round(float((up > 0).mean()), 3)
    return out


def bvh_text(m: Motion, frames: np.ndarray) -> str:
    children: dict[int, list[int]] = {}
    for j, p in enumerate(m.parents):
        children.setdefault(p, []).append(j)
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        ind = "  " * depth
        o = m.offsets[j]
        lines.append(f"{ind}{'ROOT' if m.parents[j] < 0 else 'JOINT'} {m.names[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
        if m.parents[j] < 0:
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
        else:
            lines.append(f"{ind}  CHANNELS 3 Zrotation Yrotation Xrotation")
        for c in children.get(j, []):
            emit(c, depth + 1)
        if j in m.end_sites:
            e = m.end_sites[j]
            lines.extend([f"{ind}  End Site", f"{ind}  {{",
                          f"{ind}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}", f"{ind}  }}"])
        lines.append(f"{ind}}}")

    emit(0, 0)
    # Depth-first order of the written joints (channels follow it).
    order: list[int] = []

    def walk(j: int) -> None:
        order.append(j)
        for c in children.get(j, []):
            walk(c)

    walk(0)
    nf = len(frames)
    rot = m.rot[frames][:, order]
    eul = euler_zyx(rot.reshape(-1, 3, 3))
    err = np.abs(compose_zyx(eul) - rot.reshape(-1, 3, 3)).max()
    if err > 1e-5:
        raise ConvertError(f"Euler round trip error {err}")
    eul = eul.reshape(nf, len(order) * 3)
    vals = np.concatenate([m.root[frames], eul], axis=1)
    lines += ["MOTION", f"Frames: {nf}", f"Frame Time: {FRAME_TIME:.6f}"]
    lines += [" ".join(f"{v:.4f}" for v in row) for row in vals]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- sources


class Repo:
    def __init__(self, name: str, gitdir: str):
        self.name = name
        self.repo, self.commit, self.licence = SOURCES[name]
        self.gitdir = gitdir
        r = self._git("cat-file", "-e", f"{self.commit}^{{commit}}", check=False)
        if r.returncode != 0:
            raise ConvertError(
                f"{gitdir}: does not hold commit {self.commit} of {self.repo} "
                f"(git clone https://github.com/{self.repo} and check it out)"
            )

    def _git(self, *args: str, check: bool = True) -> subprocess.CompletedProcess:
        d = self.gitdir
        flag = ["-C", d] if os.path.isdir(os.path.join(d, ".git")) else ["--git-dir", d]
        return subprocess.run(["git", *flag, *args], capture_output=True, check=check)

    def files(self) -> list[str]:
        out = self._git("ls-tree", "-r", "--name-only", self.commit).stdout.decode()
        return sorted(out.split("\n")[:-1])

    def read(self, path: str) -> str | None:
        r = self._git("show", f"{self.commit}:{path}", check=False)
        if r.returncode != 0:
            return None
        return r.stdout.decode("utf-8", "replace")


TRIAL = re.compile(r"(\d{2,3})_(\d{2})")


def trial_of(path: str) -> tuple[str | None, str | None]:
    m = TRIAL.search(os.path.basename(path))
    if not m:
        return None, None
    subj = m.group(1).lstrip("0").rjust(2, "0")
    return subj, f"{subj}_{m.group(2)}"


def load_deepmimic_converter():
    here = Path(__file__).resolve().parent / "deepmimic_to_bvh.py"
    spec = importlib.util.spec_from_file_location("deepmimic_to_bvh", here)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.convert


def source_clips(repo: Repo) -> list[tuple[Clip, callable]]:
    """(clip, loader) pairs of a source; the loader returns the CMU-named Motion."""
    out = []
    files = repo.files()
    name = repo.name
    if name == "cmu-asfamc":
        for f in files:
            if f.endswith(".amc"):
                subj, trial = trial_of(f)
                asf_path = f"{os.path.dirname(f)}/{subj}.asf"

                def load(f=f, asf_path=asf_path):
                    asf, amc = repo.read(asf_path), repo.read(f)
                    if asf is None or amc is None:
                        return None
                    return to_cmu_names(asf_amc_motion(asf, amc, f), ASF_TO_CMU, f)

                out.append((Clip(name, f, subj, trial, subj), load))
    elif name in ("przestr", "acrnn"):
        for f in files:
            if not f.endswith(".bvh") or f.endswith("standard.bvh"):
                continue
            if name == "przestr":
                subj, trial = trial_of(f)
                group = subj
            else:
                subj, trial = None, None
                group = f"acrnn-{f.split('/')[-2]}"

            def load(f=f):
                t = repo.read(f)
                if t is None:
                    return None
                return to_cmu_names(daz_rest(parse_bvh(t, f, 0.01)), DAZ_TO_CMU, f)

            out.append((Clip(name, f, subj, trial, group), load))
    elif name == "jump":
        convert = load_deepmimic_converter()
        for f in files:
            if f.startswith("data/vae/txt/cmu") and f.endswith(".txt"):
                subj, trial = trial_of(f)

                def load(f=f):
                    t = repo.read(f)
                    if t is None:
                        return None
                    try:
                        bvh = convert(t)
                    except (ValueError, KeyError, IndexError) as e:
                        raise ConvertError(f"{f}: not a DeepMimic motion ({e})") from e
                    return to_cmu_names(parse_bvh(bvh, f, 1.0), DEEPMIMIC_TO_CMU, f)

                out.append((Clip(name, f, subj, trial, subj), load))
    elif name == "convseq":
        for f in files:
            if f.startswith("data/cmu_mocap/") and f.endswith(".txt"):
                action = f.split("/")[-2]

                def load(f=f):
                    t = repo.read(f)
                    if t is None:
                        return None
                    return convseq_motion(t, f)

                out.append((Clip(name, f, None, None, f"convseq-{action}"), load))
    return out


def split_of(subject: str | None, unknown: str) -> str | None:
    if subject is None:
        return "train" if unknown == "train" else None
    if subject in TEST_SUBJECTS:
        return "test"
    if subject in VAL_SUBJECTS:
        return "val"
    return "train"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="output folder (e.g. data/poses/cmu)")
    ap.add_argument("--list-sources", action="store_true",
                    help="print NAME REPOSITORY COMMIT per source (for fetch_cmu.sh) and exit")
    ap.add_argument("--source", action="append", default=[], metavar="NAME=GITDIR",
                    help=f"a source's git directory; NAME one of {', '.join(SOURCES)}")
    ap.add_argument("--threshold-cm", type=float, default=5.0,
                    help="keep a frame when some joint moved this far from the last kept (default 5)")
    ap.add_argument("--unknown-subjects", choices=["train", "drop"], default="train",
                    help="clips of sources that name no CMU subject: train (default) or drop")
    ap.add_argument("--limit", type=int, default=0, help="at most this many clips per source (tests)")
    ap.add_argument("--calibrate-daz", action="store_true",
                    help="print DAZ_REST_DIRECTIONS fitted on 02_01-02_04 (needs cmu-asfamc and "
                         "przestr), checked on 03_01, 03_02; writes nothing")
    args = ap.parse_args(argv)
    if args.list_sources:
        for name, (repo, commit, _) in SOURCES.items():
            print(name, repo, commit)
        return 0
    if args.out is None and not args.calibrate_daz:
        ap.error("--out is required")

    repos = []
    for s in args.source:
        name, sep, d = s.partition("=")
        if not sep or name not in SOURCES:
            ap.error(f"--source {s}: expected NAME=GITDIR with NAME one of {', '.join(SOURCES)}")
        try:
            repos.append(Repo(name, d))
        except ConvertError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    if not repos:
        ap.error("no --source given")
    repos.sort(key=lambda r: list(SOURCES).index(r.name))
    if args.calibrate_daz:
        by = {r.name: r for r in repos}
        if "cmu-asfamc" not in by or "przestr" not in by:
            ap.error("--calibrate-daz needs --source cmu-asfamc=... and --source przestr=...")
        try:
            calibrate_daz(by["cmu-asfamc"], by["przestr"], ["02_01", "02_02", "02_03", "02_04"],
                          ["03_01", "03_02"])
        except ConvertError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return 0

    out = args.out
    tmp = out.with_name(out.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    for sp in ("train", "val", "test"):
        (tmp / sp).mkdir(parents=True)
    threshold = args.threshold_cm / 100.0
    seen_trials: dict[str, str] = {}
    clips_out, sources_out = [], []
    totals: dict[str, dict[str, dict[str, int]]] = {}
    for repo in repos:
        src = {"name": repo.name, "repo": f"https://github.com/{repo.repo}", "commit": repo.commit,
               "licence": repo.licence, "clips": 0, "frames_read": 0, "frames": 0,
               "missing_files": [], "duplicate_trials": [], "dropped_unknown_subject": 0,
               "errors": []}
        pairs = source_clips(repo)
        if args.limit:
            pairs = pairs[: args.limit]
        for clip, load in pairs:
            sp = split_of(clip.subject, args.unknown_subjects)
            if sp is None:
                src["dropped_unknown_subject"] += 1
                continue
            if clip.trial and clip.trial in seen_trials:
                src["duplicate_trials"].append(f"{clip.trial} (from {seen_trials[clip.trial]})")
                continue
            try:
                m = load()
            except ConvertError as e:
                src["errors"].append(str(e))
                print(f"warning: {e}", file=sys.stderr)
                continue
            if m is None:
                src["missing_files"].append(clip.path)
                continue
            if clip.trial:
                seen_trials[clip.trial] = repo.name
            kept = distinct_frames(m, threshold)
            parts = os.path.splitext(clip.path)[0].split("/")[-3:]
            stem = re.sub(r"[^A-Za-z0-9_-]+", "-", "-".join(parts))
            rel = f"{sp}/{repo.name}__{stem}.bvh"
            try:
                text = bvh_text(m, kept)
            except ConvertError as e:
                src["errors"].append(f"{clip.path}: {e}")
                print(f"warning: {clip.path}: {e}", file=sys.stderr)
                continue
            (tmp / rel).write_text(text)
            check = sanity(subset_frames(m, kept))
            nread = int(m.rot.shape[0])
            clips_out.append({"file": rel, "split": sp, "subject": clip.subject, "group": clip.group,
                              "trial": clip.trial, "source": repo.name, "source_path": clip.path,
                              "frames_read": nread, "frames": len(kept), "check": check})
            src["clips"] += 1
            src["frames_read"] += nread
            src["frames"] += len(kept)
            t = totals.setdefault(repo.name, {}).setdefault(sp, {"clips": 0, "frames_read": 0, "frames": 0})
            t["clips"] += 1
            t["frames_read"] += nread
            t["frames"] += len(kept)
            print(f"{rel}: {nread} -> {len(kept)} frames  {check}", file=sys.stderr)
        sources_out.append(src)
    splits = {}
    for sp in ("train", "val", "test"):
        cs = [c for c in clips_out if c["split"] == sp]
        splits[sp] = {
            "subjects": sorted({c["subject"] for c in cs if c["subject"]}, key=lambda s: int(s)),
            "groups_without_subject": sorted({c["group"] for c in cs if not c["subject"]}),
            "clips": len(cs),
            "frames_read": sum(c["frames_read"] for c in cs),
            "frames": sum(c["frames"] for c in cs),
        }
    manifest = {
        "format": FORMAT,
        "notice": NOTICE,
        "converted_by": "tools/poses/cmu_corpus.py",
        "threshold_cm": args.threshold_cm,
        "unknown_subjects": args.unknown_subjects,
        "test_subjects": TEST_SUBJECTS,
        "val_subjects": VAL_SUBJECTS,
        "sources": sources_out,
        "splits": splits,
        "per_source_split": totals,
        "clips": clips_out,
    }
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    (tmp / "NOTICE.txt").write_text(NOTICE + "\n")
    old = out.with_name(out.name + ".old")
    if out.exists():
        if old.exists():
            shutil.rmtree(old)
        out.rename(old)
    tmp.rename(out)
    if old.exists():
        shutil.rmtree(old)
    print(json.dumps({"splits": splits, "per_source_split": totals}, indent=1))
    return 0


def subset_frames(m: Motion, frames: np.ndarray) -> Motion:
    return Motion(m.names, m.parents, m.offsets, m.end_sites, m.rot[frames], m.root[frames], m.fps)


if __name__ == "__main__":
    sys.exit(main())
