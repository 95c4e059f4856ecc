"""Topology, UVs, UV islands, part labels and the mirror table of the body mesh."""
from __future__ import annotations

from pathlib import Path

import numpy as np

PART_NAMES = ["body", "head", "hand_l", "hand_r", "foot_l", "foot_r", "cavity"]
# Our part -> labels of anny's UV segmentation image (data/segmentation). ".L" is the
# subject's left (+X in the glTF frame; checked by the caller).
PART_SOURCES = {
    "body": ["body"],
    "head": ["head"],
    "hand_l": ["hand.L"],
    "hand_r": ["hand.R"],
    "foot_l": ["foot.L"],
    "foot_r": ["foot.R"],
    "cavity": ["eye_cavity.L", "eye_cavity.R", "mouth_cavity"],
}


def signed_volume(verts: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


class UnionFind:
    def __init__(self, n: int):
        self.p = np.arange(n)

    def find(self, x: int) -> int:
        p = self.p
        root = x
        while p[root] != root:
            root = p[root]
        while p[x] != root:
            p[x], x = root, p[x]
        return root

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.p[max(ra, rb)] = min(ra, rb)


def compact_uvs(uv: np.ndarray, face_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drops UV coordinates no face uses; keeps their original order."""
    used = np.unique(face_uv)
    remap = np.full(len(uv), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return uv[used], remap[face_uv]


def uv_islands(face_uv: np.ndarray, n_uv: int) -> np.ndarray:
    """UV island per face: faces sharing a UV corner are connected. Islands are
    numbered by decreasing face count (ties: lowest first face)."""
    uf = UnionFind(n_uv)
    for a, b, c in face_uv:
        uf.union(a, b)
        uf.union(a, c)
    roots = np.array([uf.find(int(f[0])) for f in face_uv])
    labels, inverse, counts = np.unique(roots, return_inverse=True, return_counts=True)
    first = np.array([np.argmax(inverse == i) for i in range(len(labels))])
    order = sorted(range(len(labels)), key=lambda i: (-counts[i], first[i]))
    rank = np.empty(len(labels), dtype=np.int64)
    rank[order] = np.arange(len(labels))
    return rank[inverse]


def face_parts(model) -> tuple[np.ndarray, int]:
    """Part label per face from anny's UV segmentation; returns labels and the number
    of faces no segmentation colour matched (labelled 'body')."""
    from anny.face_segmentation import get_face_segmentation_mask

    labels = np.full(len(model.faces), -1, dtype=np.int64)
    for i, name in enumerate(PART_NAMES):
        mask = get_face_segmentation_mask(model, PART_SOURCES[name]).cpu().numpy()
        if np.any(labels[mask] >= 0):
            raise RuntimeError(f"faces with two part labels ({name})")
        labels[mask] = i
    unmatched = int(np.sum(labels < 0))
    labels[labels < 0] = 0
    return labels, unmatched


def vertex_parts(faces: np.ndarray, face_label: np.ndarray, n_verts: int) -> np.ndarray:
    """Majority part label of each vertex's faces (ties: the lower label)."""
    votes = np.zeros((n_verts, len(PART_NAMES)), dtype=np.int64)
    for corner in range(3):
        np.add.at(votes, (faces[:, corner], face_label), 1)
    return np.argmax(votes, axis=1).astype(np.uint8)


def mirror_table(mirror_file: Path, base_indices: np.ndarray) -> np.ndarray:
    """Maps hm08.mirror (base-mesh vertex -> mirror vertex) onto our vertex indices."""
    base_mirror = {}
    for line in mirror_file.read_text().split("\n"):
        parts = line.split()
        if parts:
            base_mirror[int(parts[0])] = int(parts[1])
    inverse = {int(b): i for i, b in enumerate(base_indices)}
    out = np.empty(len(base_indices), dtype=np.int64)
    for i, b in enumerate(base_indices):
        m = base_mirror[int(b)]
        if m not in inverse:
            raise RuntimeError(f"mirror of base vertex {b} ({m}) is not in the topology")
        out[i] = inverse[m]
    return out
