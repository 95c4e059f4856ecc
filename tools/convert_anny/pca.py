"""PCA of the rest-shape population, computed in anny's blendshape-coefficient space.

Rest vertices are x = t + B^T c (B: C x 3V blendshapes, c: coefficients), so the
population matrix X = (c - c_mean) B is never formed: with B^T = Q R (thin QR),
X = [(c - c_mean) R^T] Q^T and the SVD of the small N x C matrix gives the PCA.
"""
from __future__ import annotations

import numpy as np


class ShapePca:
    def __init__(self, coeffs: np.ndarray, verts0: np.ndarray, verts_bs: np.ndarray):
        n, c = coeffs.shape
        self.n = n
        self.verts0 = verts0
        self.basis = verts_bs.reshape(c, -1)  # C x 3V
        self.c_mean = coeffs.mean(axis=0)
        q, r = np.linalg.qr(self.basis.T)  # 3V x C, C x C
        self.q, self.r = q, r
        u, s, wt = np.linalg.svd((coeffs - self.c_mean) @ r.T, full_matrices=False)
        self.eigvals = s**2 / (n - 1)
        # Unit principal directions in vertex space, as coefficients of Q's columns.
        self.w = wt.T  # C x C
        self.rank = int(np.sum(s > s[0] * 1e-9))
        # Training scores, beta ~ N(0, 1).
        self.train_beta = u * np.sqrt(n - 1)

    @property
    def mean_verts(self) -> np.ndarray:
        return (self.verts0.reshape(-1) + self.c_mean @ self.basis).reshape(-1, 3)

    def shape_dirs(self, k: int) -> np.ndarray:
        """K x V x 3 directions scaled by sqrt(eigenvalue)."""
        d = (self.q @ self.w[:, :k]) * np.sqrt(self.eigvals[:k])[None, :]
        return d.T.reshape(k, -1, 3)

    def project(self, coeffs: np.ndarray, k: int) -> np.ndarray:
        """Least-squares beta (B, k) of the bodies with anny coefficients `coeffs`."""
        return ((coeffs - self.c_mean) @ self.r.T @ self.w[:, :k]) / np.sqrt(self.eigvals[:k])[None, :]

    def vertex_errors(self, coeffs: np.ndarray, k: int, batch: int = 100) -> np.ndarray:
        """Per-vertex reconstruction error (B, V) in metres for bodies `coeffs` at rank k."""
        dirs = self.shape_dirs(k).reshape(k, -1)
        out = []
        for i in range(0, len(coeffs), batch):
            c = coeffs[i : i + batch]
            true = (c - self.c_mean) @ self.basis
            rec = self.project(c, k) @ dirs
            out.append(np.linalg.norm((true - rec).reshape(len(c), -1, 3), axis=-1))
        return np.concatenate(out)


def regress_points(beta: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares affine fit points ~ p0 + beta @ dirs over a population.

    beta (N, K), points (N, P, 3) -> p0 (P, 3), dirs (K, P, 3). Joints move linearly
    with the rest shape, so this is exact up to PCA truncation (checked on held-out
    bodies by the caller).
    """
    n, k = beta.shape
    a = np.concatenate([np.ones((n, 1)), beta], axis=1)
    sol, *_ = np.linalg.lstsq(a, points.reshape(n, -1), rcond=None)
    p = points.shape[1]
    return sol[0].reshape(p, 3), sol[1:].reshape(k, p, 3)
