"""Headless Blender (PyPI bpy 5.0.1) import check of a densebody .glb or .usda.

usage: python blender_check.py AVATAR.(glb|usda) EXPECT.json

EXPECT.json (written by the Rust tests; glTF frame: metres, +Y up):
  bones:          [{name, parent (name or null), head [x,y,z] bind pose, dir [x,y,z]
                    unit direction head->child in the bind pose}]
  posed_vertices: [[x,y,z], ...] posed positions in glTF vertex order, or null
  frame:          scene frame to evaluate the pose at (null: current frame)
  shape_keys:     names that must exist as shape keys ([] for none)
  tolerance_m:    vertex / head tolerance (default 0.001)
Prints a JSON report; exits 1 if any check fails.
"""
import json
import math
import sys

import bpy
from mathutils import Vector, kdtree


def to_gltf(v):
    # Blender is Z-up; both importers map glTF/USD Y-up (x, y, z) to (x, -z, y).
    return (v[0], v[2], -v[1])


def main():
    path, expect_path = sys.argv[-2], sys.argv[-1]
    exp = json.load(open(expect_path))
    tol = exp.get("tolerance_m", 0.001)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if path.endswith(".glb") or path.endswith(".gltf"):
        bpy.ops.import_scene.gltf(filepath=path)
    else:
        bpy.ops.wm.usd_import(filepath=path)
    fails = []
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    # Only skinned meshes count (the glTF importer may add a bone-display shape mesh).
    meshes = [o for o in bpy.data.objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    if len(arms) != 1 or len(meshes) != 1:
        print("DENSEBODY_REPORT " + json.dumps({"ok": False, "fails": [f"expected 1 armature and 1 mesh, got {len(arms)} and {len(meshes)}"]}))
        sys.exit(1)
    arm, mesh = arms[0], meshes[0]
    bones = arm.data.bones
    mw = arm.matrix_world
    worst_head = 0.0
    worst_dir = 1.0
    want_names = [b["name"] for b in exp["bones"]]
    got_names = [b.name for b in bones]
    if sorted(want_names) != sorted(got_names):
        fails.append(f"bone names differ: missing {sorted(set(want_names) - set(got_names))[:10]}, extra {sorted(set(got_names) - set(want_names))[:10]}")
    for b in exp["bones"]:
        bb = bones.get(b["name"])
        if bb is None:
            continue
        parent = bb.parent.name if bb.parent else None
        if parent != b["parent"]:
            fails.append(f"bone {b['name']}: parent {parent}, expected {b['parent']}")
        head = to_gltf(mw @ bb.head_local)
        tail = to_gltf(mw @ bb.tail_local)
        dh = math.dist(head, b["head"])
        worst_head = max(worst_head, dh)
        if dh > tol:
            fails.append(f"bone {b['name']}: head {head} is {dh * 1000:.2f} mm from {b['head']}")
        d = Vector(tail) - Vector(head)
        if d.length < 1e-6:
            fails.append(f"bone {b['name']}: zero length")
            continue
        cosang = d.normalized().dot(Vector(b["dir"]))
        worst_dir = min(worst_dir, cosang)
        if cosang < 0.999:
            fails.append(f"bone {b['name']}: tail points {math.degrees(math.acos(max(-1, min(1, cosang)))):.1f} deg away from its child")
    report = {"bones": len(bones), "worst_head_mm": worst_head * 1000, "worst_tail_cos": worst_dir}
    if exp.get("frame") is not None:
        bpy.context.scene.frame_set(exp["frame"])
    keys = mesh.data.shape_keys
    key_names = [k.name for k in keys.key_blocks] if keys else []
    report["shape_keys"] = len(key_names)
    for k in exp.get("shape_keys", []):
        if k not in key_names:
            fails.append(f"shape key {k} missing (have {key_names[:5]}...)")
    if not exp.get("shape_keys") and len(key_names) > 0:
        fails.append(f"unexpected shape keys {key_names[:5]}")
    want = exp.get("posed_vertices")
    if want is not None:
        dg = bpy.context.evaluated_depsgraph_get()
        ev = mesh.evaluated_get(dg)
        me = ev.to_mesh()
        got = [to_gltf(ev.matrix_world @ v.co) for v in me.vertices]
        ev.to_mesh_clear()
        if len(got) == len(want):
            worst = max(math.dist(a, b) for a, b in zip(got, want))
            report["vertex_match"] = "by index"
        else:
            # The importer may merge or reorder vertices: compare nearest neighbours both ways.
            def nn_worst(src, dst):
                tree = kdtree.KDTree(len(dst))
                for i, p in enumerate(dst):
                    tree.insert(p, i)
                tree.balance()
                return max(tree.find(p)[2] for p in src)

            worst = max(nn_worst(got, want), nn_worst(want, got))
            report["vertex_match"] = f"nearest ({len(got)} vs {len(want)} vertices)"
        report["worst_vertex_mm"] = worst * 1000
        if worst > tol:
            fails.append(f"posed vertices differ by up to {worst * 1000:.3f} mm (tolerance {tol * 1000} mm)")
    report["ok"] = not fails
    report["fails"] = fails[:40]
    print("DENSEBODY_REPORT " + json.dumps(report))
    sys.exit(0 if not fails else 1)


if __name__ == "__main__":
    main()
