"""Pose transfer from a densebody avatar onto an armature the user already has.

Bones are matched by name (Mixamo with any `mixamorig*:` prefix, CMU, or Rigify
through a table). For each matched bone the source's world-space rotation from
its rest to its pose is applied to the target bone, after first turning the
target's rest bone onto the source's rest direction: that compensates rest-pose
differences (an A-pose source on a T-pose target).
"""

import re

MIXAMO_PREFIX = re.compile(r"^mixamorig\d*:")

# Mixamo name (no prefix) -> Rigify candidates, FK controls of a generated rig
# first, then metarig / ORG / DEF names.
RIGIFY = {
    "Hips": ["torso", "hips", "spine", "ORG-spine", "DEF-spine"],
    "Spine": ["spine_fk.001", "spine.001", "ORG-spine.001", "DEF-spine.001"],
    "Spine1": ["spine_fk.002", "spine.002", "ORG-spine.002", "DEF-spine.002"],
    "Spine2": ["chest", "spine_fk.003", "spine.003", "ORG-spine.003", "DEF-spine.003"],
    "Neck": ["neck", "spine.004", "ORG-spine.004", "DEF-spine.004"],
    "Head": ["head", "spine.006", "ORG-spine.006", "DEF-spine.006"],
}
for side in ("L", "R"):
    full = "Left" if side == "L" else "Right"
    for mix, rig in (
        ("Shoulder", "shoulder"),
        ("Arm", "upper_arm"),
        ("ForeArm", "forearm"),
        ("Hand", "hand"),
        ("UpLeg", "thigh"),
        ("Leg", "shin"),
        ("Foot", "foot"),
        ("ToeBase", "toe"),
    ):
        fk = [] if rig == "shoulder" else [f"{rig}_fk.{side}"]
        if rig == "toe":
            fk = []
        RIGIFY[f"{full}{mix}"] = fk + [f"{rig}.{side}", f"ORG-{rig}.{side}", f"DEF-{rig}.{side}"]


def detect_scheme(bone_names):
    """'mixamo', 'cmu' or 'rigify' from an armature's bone names (None if unknown)."""
    names = set(bone_names)
    if any(MIXAMO_PREFIX.match(n) for n in names):
        return "mixamo"
    if names & {"LHipJoint", "RHipJoint", "LowerBack"}:
        return "cmu"
    if names & {"spine.001", "DEF-spine", "ORG-spine", "upper_arm_fk.L", "thigh.L", "DEF-thigh.L"}:
        return "rigify"
    if {"Hips", "LeftUpLeg", "LeftArm"} <= names:
        return "mixamo"
    return None


def export_rig_for(scheme):
    """The densebody --rig whose bone names the scheme maps from."""
    return "cmu" if scheme == "cmu" else "mixamo"


def bone_map(source_names, target_names, scheme):
    """target bone -> source bone, for the bones both rigs have."""
    src = {MIXAMO_PREFIX.sub("", n): n for n in source_names}
    out = {}
    if scheme == "rigify":
        tgt = set(target_names)
        for canon, candidates in RIGIFY.items():
            if canon not in src:
                continue
            for c in candidates:
                if c in tgt:
                    out[c] = src[canon]
                    break
        return out
    for t in target_names:
        key = MIXAMO_PREFIX.sub("", t)
        if key in src:
            out[t] = src[key]
    return out


def apply_pose(context, source, target, mapping):
    """Poses `target` like `source` for the mapped bones (see module doc)."""
    from mathutils import Matrix, Vector

    y = Vector((0.0, 1.0, 0.0))
    sw = source.matrix_world
    tw = target.matrix_world
    tw_inv = tw.inverted()
    # Parents before children: a child's armature-space matrix depends on them.
    order = [b.name for b in target.data.bones if b.name in mapping]
    depth = {b.name: len(b.parent_recursive) for b in target.data.bones}
    order.sort(key=lambda n: depth[n])
    for pb in target.pose.bones:
        pb.rotation_mode = "QUATERNION"
    for name in order:
        spb = source.pose.bones[mapping[name]]
        tpb = target.pose.bones[name]
        src_rest = (sw @ spb.bone.matrix_local).to_quaternion()
        src_pose = (sw @ spb.matrix).to_quaternion()
        delta = src_pose @ src_rest.inverted()
        tgt_rest = (tw @ tpb.bone.matrix_local).to_quaternion()
        src_dir = (src_rest @ y).normalized()
        tgt_dir = (tgt_rest @ y).normalized()
        align = tgt_dir.rotation_difference(src_dir)
        want_world = delta @ align @ tgt_rest
        want_arm = (tw_inv.to_quaternion() @ want_world).normalized()
        head = tpb.matrix.translation.copy()
        tpb.matrix = Matrix.LocRotScale(head, want_arm, None)
        context.view_layer.update()
    return len(order)
