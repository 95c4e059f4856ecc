"""Rig export: parents, sparse skin weights, the body rig's end joints, SMPL-24."""
from __future__ import annotations

import numpy as np

# End joints appended to the `body` rig (zero skin weight; they only carry the
# SMPL hand / foot points, rigidly attached to their parent): name, parent, and the
# default-rig bones whose heads (and tails) they average.
BODY_END_JOINTS = [
    ("knuckles.L", "wrist.L", [f"finger{i}-1.L" for i in (2, 3, 4, 5)], [f"finger{i}-3.L" for i in (2, 3, 4, 5)]),
    ("knuckles.R", "wrist.R", [f"finger{i}-1.R" for i in (2, 3, 4, 5)], [f"finger{i}-3.R" for i in (2, 3, 4, 5)]),
    ("toes.L", "foot.L", [f"toe{i}-1.L" for i in range(1, 6)], ["toe1-2.L"] + [f"toe{i}-3.L" for i in range(2, 6)]),
    ("toes.R", "foot.R", [f"toe{i}-1.R" for i in range(1, 6)], ["toe1-2.R"] + [f"toe{i}-3.R" for i in range(2, 6)]),
]


def sparse_skin(indices: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Per vertex: merge duplicate joints, drop zeros, sort descending, renormalise,
    pad to the max influence count (unused: joint 0, weight 0). Returns joints (u16),
    weights (f32) and the largest weight-sum deviation from 1 before renormalising."""
    v, m = indices.shape
    n_j = int(indices.max()) + 1
    dense = np.zeros((v, n_j))
    np.add.at(dense, (np.repeat(np.arange(v), m), indices.reshape(-1)), weights.reshape(-1))
    sums = dense.sum(axis=1)
    deviation = float(np.abs(sums - 1.0).max())
    dense /= sums[:, None]
    dense[dense < 1e-7] = 0.0
    dense /= dense.sum(axis=1, keepdims=True)
    order = np.argsort(-dense, axis=1, kind="stable")
    max_inf = int((dense > 0).sum(axis=1).max())
    order = order[:, :max_inf]
    w = np.take_along_axis(dense, order, axis=1)
    j = np.where(w > 0, order, 0)
    return j.astype(np.uint16), w.astype(np.float32), deviation


def check_tree(parents: list[int]) -> None:
    if parents[0] != -1 or any(p < 0 for p in parents[1:]):
        raise RuntimeError("rig must have a single root at index 0")
    if any(p >= i for i, p in enumerate(parents) if i > 0):
        raise RuntimeError("rig parents must precede children")


def smpl24_terms(names: list[str], joints: np.ndarray) -> tuple[list[list[list]], dict]:
    """The 24 SMPL-named joints as weighted sums of body-rig joints (template `joints`, glTF).

    Spine1/2/3 sit at fixed fractions of the hip-centre -> neck-base height, placed on
    the spine chain by linear interpolation between the two bracketing joints (the
    fractions are those of the SMPL skeleton: 0.22, 0.48, 0.60).
    """
    idx = {n: i for i, n in enumerate(names)}

    def one(name):
        return [[idx[name], 1.0]]

    def mid(a, b):
        return [[idx[a], 0.5], [idx[b], 0.5]]

    chain = ["root", "spine05", "spine04", "spine03", "spine02", "spine01", "neck01"]
    hip_c = 0.5 * (joints[idx["upperleg01.L"]] + joints[idx["upperleg01.R"]])
    neck_y = joints[idx["neck01"]][1]

    def on_spine(frac):
        y = hip_c[1] + frac * (neck_y - hip_c[1])
        ys = [joints[idx[c]][1] for c in chain]
        for a, b, ya, yb in zip(chain[:-1], chain[1:], ys[:-1], ys[1:]):
            if ya <= y <= yb:
                t = (y - ya) / (yb - ya)
                return [[idx[a], round(1.0 - t, 6)], [idx[b], round(t, 6)]]
        raise RuntimeError(f"spine height {y} is outside the spine chain")

    side = {"left": "L", "right": "R"}
    terms = {
        "pelvis": mid("upperleg01.L", "upperleg01.R"),
        "spine1": on_spine(0.22),
        "spine2": on_spine(0.48),
        "spine3": on_spine(0.60),
        "neck": one("neck01"),
        "head": one("head"),
    }
    for s, x in side.items():
        terms[f"{s}_hip"] = one(f"upperleg01.{x}")
        terms[f"{s}_knee"] = one(f"lowerleg01.{x}")
        terms[f"{s}_ankle"] = one(f"foot.{x}")
        terms[f"{s}_foot"] = one(f"toes.{x}")
        terms[f"{s}_collar"] = one(f"clavicle.{x}")
        terms[f"{s}_shoulder"] = one(f"upperarm01.{x}")
        terms[f"{s}_elbow"] = one(f"lowerarm01.{x}")
        terms[f"{s}_wrist"] = one(f"wrist.{x}")
        terms[f"{s}_hand"] = one(f"knuckles.{x}")
    readable = {k: [[names[j], w] for j, w in v] for k, v in terms.items()}
    return terms, readable
