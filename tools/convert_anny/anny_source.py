"""Loading the anny package's models, sampling the shape population, frame conversion.

Only the MakeHuman-topology code paths of anny are used (never its smpl/smplx
topologies, which depend on non-commercial data).
"""
from __future__ import annotations

import numpy as np
import torch

TOPOLOGY = "anny-noeyes-notongue"

# Our rig name -> anny rig spec. The anny-based rigs use the "blender" bone
# orientation variant only because it keeps bone tails; the bones and skin weights
# are the same as the package defaults (its rest orientations are not used: our
# joint frames are world-aligned at rest).
RIG_SPECS = {
    "body": "anny-blender-noeyes-notoes-nohands",
    "default": "anny-blender",
    "mixamo": "mixamo",
    "game_engine": "game_engine",
    "cmu_mb": "cmu_mb",
}

# anny data is Z-up, facing -Y, metres; glTF is Y-up, facing +Z: (x, y, z) -> (x, z, -y).
TO_GLTF = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def to_gltf(points: np.ndarray) -> np.ndarray:
    """Rotates anny-frame points (..., 3) into the glTF frame."""
    return points @ TO_GLTF.T


def load_models() -> dict:
    import anny

    models = {}
    for name, spec in RIG_SPECS.items():
        models[name] = anny.Anny(rig=spec, topology=TOPOLOGY, skinning_method="lbs")
    return models


def sample_phenotypes(model, n: int, seed: int, child_fraction: float, uniform_fraction: float) -> torch.Tensor:
    """An adult-heavy phenotype population, (n, 6) in model.phenotype_labels order.

    Three groups: adults 18-80 years from the package's WHO-calibrated
    SimpleShapeDistribution, adults with uniform sliders (age 0.67-0.9, i.e. about
    16-85 years, every other slider uniform in [0, 1]) for variety, and children /
    teenagers 6-17 years from the calibrated distribution.
    """
    from anny.shape_distribution import SimpleShapeDistribution

    torch.manual_seed(seed)
    dt = model.dtype
    n_child = int(round(n * child_fraction))
    n_uni = int(round(n * uniform_fraction))
    n_cal = n - n_child - n_uni
    labels = model.phenotype_labels

    def calibrated(count, lo, hi):
        dist = SimpleShapeDistribution(
            model, morphological_age_distribution=torch.distributions.Uniform(torch.tensor(lo, dtype=dt), torch.tensor(hi, dtype=dt))
        )
        _, kw = dist.sample(count)
        return torch.stack([kw[k].to(dt) for k in labels], dim=1)

    groups = [calibrated(n_cal, 18.0, 80.0)]
    uni = torch.rand(n_uni, len(labels), dtype=dt)
    uni[:, labels.index("age")] = 0.67 + 0.23 * torch.rand(n_uni, dtype=dt)
    groups.append(uni)
    groups.append(calibrated(n_child, 6.0, 17.0))
    pop = torch.cat(groups, dim=0).clamp(0.0, 1.0)
    perm = torch.randperm(n)
    return pop[perm]


def blend_coeffs(model, phenotypes: torch.Tensor) -> torch.Tensor:
    """The model's blendshape coefficients for phenotypes (no local changes, no facial actions)."""
    b = phenotypes.shape[0]
    zero = torch.zeros(b, 0, dtype=model.dtype)
    lc = torch.zeros(b, len(model.local_change_labels), dtype=model.dtype)
    fa = torch.zeros(b, len(model.facial_action_labels), dtype=model.dtype)
    with torch.no_grad():
        return model._get_phenotype_blendshape_coefficients(phenotypes, lc if lc.shape[1] else zero, fa if fa.shape[1] else zero)


def linear_parts(model) -> dict:
    """Template + blendshape matrices (glTF frame, float64 numpy) of vertices, heads, tails."""
    def conv(t):
        return to_gltf(t.detach().cpu().numpy().astype(np.float64))

    return {
        "verts0": conv(model.template_vertices),
        "verts_bs": conv(model.blendshapes),
        "heads0": conv(model.template_bone_heads),
        "heads_bs": conv(model.bone_heads_blendshapes),
        "tails0": conv(model.template_bone_tails),
        "tails_bs": conv(model.bone_tails_blendshapes),
    }


def evaluate(parts: dict, coeffs: np.ndarray, what: str) -> np.ndarray:
    """Rest positions (B, N, 3) of `what` ('verts', 'heads', 'tails') for coefficients (B, C)."""
    return parts[what + "0"][None] + np.einsum("cpd,bc->bpd", parts[what + "_bs"], coeffs)
