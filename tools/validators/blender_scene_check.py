"""Headless Blender (PyPI bpy 5.0.1) check of a densebody scene (.glb or .usda).

usage: python blender_scene_check.py SCENE.(glb|usda) EXPECT.json

EXPECT.json (written by the Rust tests):
  people:      the avatars' names in the file (person0, person1, ...)
  heights_m:   each person's fitted height as the scene placed them (metres)
  floor_tol_m: how far apart the people's lowest points may be (default 0.03)
  height_tol_m: how far a measured height may be from the expected (default 0.02)
Imports the scene, evaluates every skinned mesh (armature modifier applied),
measures its lowest point and its height along Blender's +Z (the files' +Y up),
and checks that one armature and one skinned mesh came in per person, that the
lowest points agree (one floor) and the heights are the fitted ones and those of
people (1.0 to 2.3 m). Prints "DENSEBODY_REPORT {json}"; exits 1 on a failure.
"""
import json
import sys

import bpy


def person_of(obj, names):
    """The person an imported object belongs to, by its own or an ancestor's name."""
    o = obj
    while o is not None:
        for n in names:
            if o.name == n or o.name.startswith(n + "_") or o.name.startswith(n + "."):
                return n
        o = o.parent
    return None


def main():
    path, expect_path = sys.argv[-2], sys.argv[-1]
    exp = json.load(open(expect_path))
    names = exp["people"]
    floor_tol = exp.get("floor_tol_m", 0.03)
    height_tol = exp.get("height_tol_m", 0.02)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if path.endswith(".glb") or path.endswith(".gltf"):
        bpy.ops.import_scene.gltf(filepath=path)
    else:
        bpy.ops.wm.usd_import(filepath=path)
    fails = []
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    meshes = [o for o in bpy.data.objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    if len(arms) != len(names) or len(meshes) != len(names):
        fails.append(f"expected {len(names)} armatures and skinned meshes, got {len(arms)} and {len(meshes)}")
    dg = bpy.context.evaluated_depsgraph_get()
    people = {}
    for m in meshes:
        who = person_of(m, names)
        if who is None:
            # USD: the mesh "Body" sits under the person's SkelRoot prim.
            arm = next((md.object for md in m.modifiers if md.type == "ARMATURE"), None)
            who = person_of(arm, names) if arm is not None else None
        if who is None or who in people:
            fails.append(f"mesh {m.name}: no person of its own among {names}")
            continue
        ev = m.evaluated_get(dg)
        me = ev.to_mesh()
        zs = [(ev.matrix_world @ v.co).z for v in me.vertices]
        ev.to_mesh_clear()
        people[who] = {"lowest_m": min(zs), "height_m": max(zs) - min(zs)}
    missing = [n for n in names if n not in people]
    if missing:
        fails.append(f"people missing: {missing}")
    report = {"people": people}
    if people:
        lows = [p["lowest_m"] for p in people.values()]
        spread = max(lows) - min(lows)
        report["floor_spread_cm"] = spread * 100
        if spread > floor_tol:
            fails.append(f"lowest points {[round(z, 3) for z in lows]} spread {spread * 100:.1f} cm (> {floor_tol * 100} cm)")
    for n, want in zip(names, exp.get("heights_m", [])):
        got = people.get(n, {}).get("height_m")
        if got is None:
            continue
        if abs(got - want) > height_tol:
            fails.append(f"{n}: height {got:.3f} m in Blender, {want:.3f} m placed")
        if not 1.0 <= got <= 2.3:
            fails.append(f"{n}: height {got:.3f} m is no person's")
    report["ok"] = not fails
    report["fails"] = fails[:40]
    print("DENSEBODY_REPORT " + json.dumps(report))
    sys.exit(0 if not fails else 1)


if __name__ == "__main__":
    main()
