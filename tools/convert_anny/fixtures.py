"""Golden posing fixtures computed by the anny package's own kinematics and skinning.

The rest shape of every fixture is our PCA body for `beta` (the asset's float32
arrays), so a Rust test can reproduce it; posing uses anny's
`kinematics.forward_kinematic` ('local-ref': per-joint rotations in world-aligned
axes about the joint, the root's translation its posed head) and anny's dense LBS,
with anny's own skin weights of the rig.
"""
from __future__ import annotations

import numpy as np
import torch
from anny_source import TO_GLTF


def package_pose(parents, rest_joints, rest_verts, dense_weights, theta, translation):
    """Poses with anny's code. All inputs glTF-frame float64 numpy; returns (verts, joints)."""
    import anny.skinning.skinning as skinning
    import anny.utils.kinematics as kinematics
    import roma

    j = len(parents)
    chain = kinematics.get_kinematic_chain(parents)
    rest = torch.eye(4, dtype=torch.float64).repeat(1, j, 1, 1)
    rest[0, :, :3, 3] = torch.as_tensor(rest_joints)
    delta = torch.eye(4, dtype=torch.float64).repeat(1, j, 1, 1)
    delta[0, :, :3, :3] = roma.rotvec_to_rotmat(torch.as_tensor(theta, dtype=torch.float64))
    delta[0, 0, :3, 3] = torch.as_tensor(rest_joints[0] + translation)
    transforms, poses = kinematics.forward_kinematic(chain, rest, delta, "local-ref", None)
    verts = skinning.dense_linear_blend_skinning(
        torch.as_tensor(rest_verts)[None], torch.as_tensor(dense_weights), transforms
    )
    return verts[0].numpy(), poses[0, :, :3, 3].numpy()


def dense_weights_of(model, n_joints: int) -> np.ndarray:
    """anny's own (V, n_joints) skin weights of a model (extra end joints: zero)."""
    import anny.skinning.skinning as skinning

    w = skinning.dense_bone_weights(model.vertex_bone_weights, model.vertex_bone_indices, model.bone_count).numpy()
    if n_joints > w.shape[1]:
        w = np.concatenate([w, np.zeros((w.shape[0], n_joints - w.shape[1]))], axis=1)
    return w


def check_against_model_forward(model, phenotype, rest_verts, rest_joints, parents, theta, translation) -> float:
    """Max distance (m) between anny's full `model.forward` (exact rest shape of
    `phenotype`, pose given in the anny frame) and `package_pose` in the glTF frame:
    proves that our SMPL-style chain is what anny computes for this rig."""
    import roma

    a = TO_GLTF
    j = len(parents)
    rot_g = roma.rotvec_to_rotmat(torch.as_tensor(theta, dtype=torch.float64)).numpy()
    rot_a = np.einsum("ij,njk,kl->nil", a.T, rot_g, a)
    delta = np.tile(np.eye(4), (1, j, 1, 1))
    delta[0, :, :3, :3] = rot_a
    delta[0, 0, :3, 3] = a.T @ (rest_joints[0] + translation)
    # Only the root's rest orientation differs between rigs; ours is the identity.
    saved = model.root_identity_orientation
    model.root_identity_orientation = True
    with torch.no_grad():
        out = model.forward(
            torch.as_tensor(delta), phenotype_kwargs=torch.as_tensor(phenotype)[None], pose_parameterization="local-ref"
        )
    model.root_identity_orientation = saved
    ref = out["vertices"][0].numpy() @ a.T
    w = dense_weights_of(model, j)
    ours, _ = package_pose(parents, rest_joints, rest_verts, w, theta, translation)
    return float(np.abs(ref - ours).max())


def random_pose(rng, n_joints: int, sigma: float):
    theta = rng.normal(0.0, sigma, size=(n_joints, 3))
    theta[0] = rng.normal(0.0, 0.6, size=3)
    translation = rng.normal(0.0, 0.3, size=3)
    return theta, translation
