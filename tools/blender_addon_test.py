#!/usr/bin/env python3
"""Headless test of the Blender add-on with the real densebody binary.

    tools/.venv-bpy/bin/python tools/blender_addon_test.py --zip ADDON.zip \
        --photo PHOTO.jpg (--densebody target/release/densebody | --expect-bundled) \
        --workdir DIR [--bvh F.bvh] [--group-photo TWO_PEOPLE.png]

Installs the add-on zip into a throw-away Blender user folder, runs
import_scene.densebody_photo on the photo and checks the armature (named after
the photo, selected), the mesh, its vertex groups and shape keys; then the error
path (a text file named .jpg), Pose from Photo on a CMU-named armature, and
Animate from BVH when --bvh is given; with --group-photo (a photo of several
people) the "All people" import: one armature per person, standing on one floor.
Prints a JSON summary; exit 0 = all passed.

--densebody sets the program's path in the add-on preferences (a zip without a
program). --expect-bundled is for the platform zip of tools/package.sh: no
densebody may be on PATH and the preferences stay empty, so every import runs the
program bundled in the zip, with its bundled model files; it also checks that the
preferences path overrides the bundled program and that a program that cannot run
is reported.
"""

import argparse
import json
import os
import shutil
import stat
import sys

ap = argparse.ArgumentParser()
ap.add_argument("--zip", required=True)
ap.add_argument("--photo", required=True)
ap.add_argument("--densebody")
ap.add_argument("--expect-bundled", action="store_true")
ap.add_argument("--workdir", required=True)
ap.add_argument("--bvh")
ap.add_argument("--group-photo")
args = ap.parse_args()
if bool(args.densebody) == args.expect_bundled:
    ap.error("give exactly one of --densebody and --expect-bundled")

# Blender reads these when bpy is imported: keep the user's own folders out of it.
os.environ["BLENDER_USER_RESOURCES"] = os.path.join(args.workdir, "blender-user")
os.environ["BLENDER_USER_CONFIG"] = os.path.join(args.workdir, "blender-user", "config")
os.environ["BLENDER_USER_SCRIPTS"] = os.path.join(args.workdir, "blender-user", "scripts")
os.environ["BLENDER_USER_EXTENSIONS"] = os.path.join(args.workdir, "blender-user", "extensions")

import bpy  # noqa: E402

summary = {"checks": [], "failures": []}


def check(name, ok, detail=""):
    summary["checks"].append(name)
    if not ok:
        summary["failures"].append(f"{name}: {detail}")
        print(f"FAIL {name}: {detail}", file=sys.stderr)


bpy.ops.wm.read_factory_settings(use_empty=True)

# Install: as an extension (Blender 4.2+), else as a legacy add-on.
module = None
try:
    bpy.ops.extensions.package_install_files(filepath=args.zip, repo="user_default", enable_on_install=True)
    module = "bl_ext.user_default.densebody_importer"
    summary["installed_as"] = "extension"
except Exception as e:  # noqa: BLE001
    summary["extension_install_error"] = str(e)
if module is None or module not in bpy.context.preferences.addons:
    bpy.ops.preferences.addon_install(filepath=args.zip, overwrite=True)
    bpy.ops.preferences.addon_enable(module="densebody_importer")
    module = "densebody_importer"
    summary["installed_as"] = "legacy add-on"
check("add-on enabled", module in bpy.context.preferences.addons, module)
check("operator registered", hasattr(bpy.ops.import_scene, "densebody_photo"))
prefs = bpy.context.preferences.addons[module].preferences
import importlib  # noqa: E402

runner = importlib.import_module(module + ".runner")
if args.densebody:
    prefs.densebody_path = os.path.abspath(args.densebody)
else:
    # The platform zip: its own program and model files, nothing from PATH.
    check("no densebody on PATH", shutil.which("densebody") is None, str(shutil.which("densebody")))
    check("preferences path empty", prefs.densebody_path == "", prefs.densebody_path)
    bundled = runner.bundled_binary()
    summary["bundled_binary"] = bundled
    user_dir = os.path.realpath(os.environ["BLENDER_USER_RESOURCES"])
    installed = os.path.realpath(os.path.dirname(runner.__file__))
    summary["installed_at"] = installed
    check("add-on installed in the throw-away user folder", installed.startswith(user_dir + os.sep), installed)
    check("program bundled in the installed add-on", bool(bundled) and os.path.realpath(bundled) == os.path.join(installed, "bin", runner.EXE_NAME), str(bundled))
    try:
        path, version, problem = runner.resolve("")
        summary["bundled_version"] = version
        check("the bundled program is the one used", path == bundled, f"{path} != {bundled}")
        check("the bundled program runs (--version)", version.startswith("densebody "), version)
        check("its model files are bundled", problem == "", problem)
    except runner.DensebodyNotFound as e:
        check("the bundled program runs (--version)", False, str(e))
    ok, text = runner.status("")
    summary["preferences_status"] = text
    check("preferences panel says the bundled program is used", ok and "bundled" in text, text)

# 1. Import a photo: mixamo rig with shape keys.
name = os.path.splitext(os.path.basename(args.photo))[0]
res = bpy.ops.import_scene.densebody_photo(filepath=os.path.abspath(args.photo), rig="mixamo", shape_keys=True)
check("import finished", res == {"FINISHED"}, str(res))
arm = bpy.data.objects.get(name)
check("armature named after the photo", arm is not None and arm.type == "ARMATURE", str(arm))
if arm is not None:
    check("armature selected and active", arm.select_get() and bpy.context.view_layer.objects.active == arm)
    bones = [b.name for b in arm.data.bones]
    summary["bones"] = len(bones)
    check("mixamo bones", "mixamorig:Hips" in bones and len(bones) >= 50, f"{len(bones)} bones: {bones[:5]}")
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    check("a mesh", len(meshes) >= 1, str(meshes))
    if meshes:
        m = meshes[0]
        groups = {g.name for g in m.vertex_groups}
        summary["vertex_groups"] = len(groups)
        check("vertex groups are bones", len(groups) > 10 and groups <= set(bones), f"{len(groups)} groups")
        skinned = m.find_armature() == arm or any(md.type == "ARMATURE" and md.object == arm for md in m.modifiers)
        check("mesh skinned to the armature", skinned)
        keys = m.data.shape_keys.key_blocks if m.data.shape_keys else []
        summary["shape_keys"] = len(keys)
        check("shape keys", len(keys) > 1, f"{len(keys)} key blocks")
        summary["vertices"] = len(m.data.vertices)

# 2. Without shape keys: none.
before = set(bpy.data.objects)
res = bpy.ops.import_scene.densebody_photo(filepath=os.path.abspath(args.photo), rig="cmu", rest_pose="t", shape_keys=False)
new = [o for o in bpy.data.objects if o not in before]
cmu = next((o for o in new if o.type == "ARMATURE"), None)
check("second import (cmu rig)", res == {"FINISHED"} and cmu is not None, str(res))
new_mesh = next((o for o in new if o.type == "MESH"), None)
check("no shape keys unless asked", new_mesh is not None and new_mesh.data.shape_keys is None)

# 2b. Several photos at once (files + directory, as the file browser passes them).
multi = os.path.join(args.workdir, "multi")
os.makedirs(multi, exist_ok=True)
for n in ("alice", "bob"):
    shutil.copy(args.photo, os.path.join(multi, n + os.path.splitext(args.photo)[1]))
names = sorted(os.listdir(multi))
res = bpy.ops.import_scene.densebody_photo(directory=multi + os.sep, files=[{"name": n} for n in names], rig="full")
got = [o.name for o in bpy.data.objects if o.type == "ARMATURE" and o.name in ("alice", "bob")]
check("several photos at once", res == {"FINISHED"} and sorted(got) == ["alice", "bob"], f"{res} {got}")
for n in ("alice", "bob"):
    for o in [o for o in bpy.data.objects if o.name == n or o.name == f"{n}_body"]:
        bpy.data.objects.remove(o, do_unlink=True)

# 2c. All people: every person of a group photo, placed as in the photo.
if args.group_photo:
    gname = os.path.splitext(os.path.basename(args.group_photo))[0]
    before = set(bpy.data.objects)
    res = bpy.ops.import_scene.densebody_photo(filepath=os.path.abspath(args.group_photo), all_people=True)
    group_new = [o for o in bpy.data.objects if o not in before]
    group = sorted((o for o in group_new if o.type == "ARMATURE"), key=lambda o: o.name)
    group_names = [o.name for o in group]
    summary["all_people"] = group_names
    check("all people imported", res == {"FINISHED"} and group_names == [f"{gname}_person{i}" for i in range(len(group_names))] and len(group_names) >= 2, f"{res} {group_names}")
    check("all people selected", all(o.select_get() for o in group) and bpy.context.view_layer.objects.active in group)
    check("each person keeps their own .glb", all(os.path.isfile(o.get("densebody_glb", "")) for o in group), str([o.get("densebody_glb") for o in group]))
    dg = bpy.context.evaluated_depsgraph_get()
    lows, heights = [], []
    for person in group:
        body = bpy.data.objects.get(f"{person.name}_body")
        skinned = body is not None and any(md.type == "ARMATURE" and md.object == person for md in body.modifiers)
        check(f"{person.name}: its own skinned mesh", skinned, str(body))
        if not skinned:
            continue
        ev = body.evaluated_get(dg)
        me = ev.to_mesh()
        zs = [(ev.matrix_world @ v.co).z for v in me.vertices]
        ev.to_mesh_clear()
        lows.append(min(zs))
        heights.append(max(zs) - min(zs))
    if lows:
        spread = max(lows) - min(lows)
        summary["all_people_floor_spread_cm"] = spread * 100
        summary["all_people_heights_m"] = heights
        check("all people stand on one floor", spread < 0.03, f"lowest points {lows}")
        check("all people are of people's heights", all(1.0 <= h <= 2.3 for h in heights), str(heights))
    for n in [o.name for o in group_new]:
        if n in bpy.data.objects:
            bpy.data.objects.remove(bpy.data.objects[n], do_unlink=True)

# 3. An error from the binary reaches the user.
bad = os.path.join(args.workdir, "not_a_photo.jpg")
with open(bad, "w") as f:
    f.write("plain text")
try:
    bpy.ops.import_scene.densebody_photo(filepath=bad)
    check("bad photo reported", False, "no error raised")
except RuntimeError as e:
    msg = str(e)
    summary["bad_photo_error"] = msg
    check("bad photo reported", "not_a_photo.jpg" in msg and "not a JPEG or PNG" in msg, msg)

# 4. Pose from Photo onto the CMU-named armature bound in a T-pose (the source is
# A-pose bound): after resetting it to its rest pose, posing it from the same photo
# must bring every limb back to the direction the fitted import had.
LIMBS = ["LeftArm", "LeftForeArm", "RightArm", "RightForeArm", "LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg", "Spine1", "Neck"]


def limb_dirs(a):
    bpy.context.view_layer.update()
    mw = a.matrix_world
    return {n: (mw @ a.pose.bones[n].tail - mw @ a.pose.bones[n].head).normalized() for n in LIMBS if n in a.pose.bones}


if cmu is not None:
    fitted = limb_dirs(cmu)
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    cmu.select_set(True)
    bpy.context.view_layer.objects.active = cmu
    for pb in cmu.pose.bones:
        pb.rotation_mode = "QUATERNION"
        pb.rotation_quaternion = (1, 0, 0, 0)
    reset = limb_dirs(cmu)
    import math

    rest_err = max(math.degrees(fitted[n].angle(reset[n])) for n in fitted)
    summary["rest_vs_fitted_max_deg"] = round(rest_err, 2)
    check("the reset really changes the pose", rest_err > 10.0, f"{rest_err:.2f} deg")
    objects_before = set(bpy.data.objects)
    res = bpy.ops.densebody.pose_from_photo(filepath=os.path.abspath(args.photo))
    moved = sum(1 for pb in cmu.pose.bones if abs(pb.rotation_quaternion.angle) > 1e-3)
    summary["posed_bones"] = moved
    check("pose from photo", res == {"FINISHED"} and moved > 5, f"{res}, {moved} bones rotated")
    import math

    after = limb_dirs(cmu)
    errs = {n: math.degrees(fitted[n].angle(after[n])) for n in fitted}
    summary["pose_from_photo_limb_error_deg"] = {n: round(e, 2) for n, e in errs.items()}
    check("pose from photo matches the fitted limbs (T-pose target, A-pose source)", len(errs) >= 8 and max(errs.values()) < 10.0, str(errs))
    check("pose from photo leaves no extra objects", set(bpy.data.objects) == objects_before)

# 5. Animate from BVH.
if args.bvh and arm is not None:
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    arm.select_set(True)
    bpy.context.view_layer.objects.active = arm
    try:
        res = bpy.ops.densebody.animate_bvh(filepath=os.path.abspath(args.bvh))
        act = arm.animation_data.action if arm.animation_data else None
        check("animate from bvh", res == {"FINISHED"} and act is not None, str(res))
        if act is not None:
            summary["animation_frames"] = list(act.frame_range)
    except RuntimeError as e:
        check("animate from bvh", False, str(e))

# 6. The background runner (the modal UI path polls it): progress lines are parsed,
# the program's error line is what the user sees.
fake = os.path.join(args.workdir, "fake_densebody.sh")
with open(fake, "w") as f:
    f.write("#!/bin/sh\necho 'progress: 0.50 fitting' >&2\necho 'warning: x' >&2\necho 'error: photo p.jpg is broken' >&2\nexit 3\n")
os.chmod(fake, os.stat(fake).st_mode | stat.S_IEXEC)
job = runner.Job([fake], "p.jpg")
while not job.poll():
    pass
check("runner parses progress", job.progress == 0.5 and job.stage == "fitting", f"{job.progress} {job.stage}")
check("runner reports the error line", job.returncode == 3 and job.error_text() == "error: photo p.jpg is broken", job.error_text())
try:
    runner.find_binary(os.path.join(args.workdir, "missing-densebody"))
    check("missing binary reported", False, "no error")
except runner.DensebodyNotFound as e:
    check("missing binary reported", "missing-densebody" in str(e), str(e))

if args.expect_bundled:
    # The preferences path overrides the bundled program.
    other = os.path.join(args.workdir, "other_densebody.sh")
    with open(other, "w") as f:
        f.write("#!/bin/sh\necho 'densebody 9.9.9'\n")
    os.chmod(other, os.stat(other).st_mode | stat.S_IEXEC)
    prefs.densebody_path = other
    ok, text = runner.status(prefs.densebody_path)
    check("preferences path overrides the bundled program", ok and "9.9.9" in text and "preferences" in text, text)
    # A program that cannot run (here: not an executable format) is reported, in the
    # panel and by the import.
    broken = os.path.join(args.workdir, "broken_densebody")
    with open(broken, "wb") as f:
        f.write(b"\x00not a program\x00" * 8)
    os.chmod(broken, 0o755)
    prefs.densebody_path = broken
    ok, text = runner.status(prefs.densebody_path)
    summary["broken_program_status"] = text
    check("a program that cannot run is reported in the preferences", not ok and "broken_densebody" in text and "run" in text, text)
    try:
        bpy.ops.import_scene.densebody_photo(filepath=os.path.abspath(args.photo))
        check("a program that cannot run is reported by the import", False, "no error raised")
    except RuntimeError as e:
        check("a program that cannot run is reported by the import", "broken_densebody" in str(e) and "run" in str(e), str(e))
    prefs.densebody_path = ""
    # A zip without a program (tools/build_addon.py alone) and nothing on PATH: the
    # message says what to install.
    bare = os.path.join(args.workdir, "bare_addon")
    os.makedirs(bare, exist_ok=True)
    try:
        runner.find_binary("", addon_dir=bare)
        check("no program at all is reported", False, "no error")
    except runner.DensebodyNotFound as e:
        check("no program at all is reported", "none bundled" in str(e) and "preferences" in str(e), str(e))

print(json.dumps(summary, indent=2))
sys.exit(1 if summary["failures"] else 0)
