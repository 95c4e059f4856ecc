"""Operators and preferences of the DenseBody add-on."""

import os
import tempfile

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from . import retarget, runner

RIGS = [
    ("full", "Full", "The model's full rig (fingers, toes)"),
    ("mixamo", "Mixamo", "Mixamo bone names"),
    ("game-engine", "Game engine", "Unreal-mannequin-like bone names"),
    ("cmu", "CMU", "CMU motion-capture bone names (matches CMU BVH files)"),
]
REST_POSES = [
    ("a", "A-pose", "Bind the skin in the model's A-pose; the photo's pose is the armature's pose"),
    ("t", "T-pose", "Bind the skin in a T-pose; the photo's pose is the armature's pose"),
    ("fitted", "Fitted", "The photo's pose is the rest pose"),
]


def addon_prefs(context):
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon else None


def binary(context):
    """The densebody program to run (preferences path, else the bundled one, else
    PATH), checked with `densebody --version`; raises runner.DensebodyNotFound."""
    prefs = addon_prefs(context)
    path, _version, _problem = runner.resolve(prefs.densebody_path if prefs else "")
    return path


class DensebodyPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    densebody_path: StringProperty(
        name="densebody program",
        description="Path to a densebody program to use instead of the one bundled with the add-on "
        "(empty: the bundled program, else densebody on PATH)",
        subtype="FILE_PATH",
        default="",
    )

    def draw(self, _context):
        layout = self.layout
        layout.prop(self, "densebody_path")
        ok, text = runner.status(self.densebody_path)
        box = layout.box()
        if ok:
            box.label(text=f"Using {text}", icon="CHECKMARK")
        else:
            box.alert = True
            box.label(text="The densebody program cannot be used:", icon="ERROR")
            for line in _wrap(text, 90):
                box.label(text=line)


def _wrap(text, width):
    lines, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return lines + ([line] if line else [])


def import_glb(context, path, name):
    """Imports a densebody .glb; names the armature after the photo and selects it."""
    before = set(bpy.data.objects)
    bpy.ops.import_scene.gltf(filepath=path)
    new = [o for o in bpy.data.objects if o not in before]
    arm = next((o for o in new if o.type == "ARMATURE"), None)
    if arm is None:
        raise RuntimeError(f"{path}: no armature in the imported file")
    arm.name = name
    arm.data.name = name
    arm["densebody_glb"] = path
    for o in new:
        if o.type == "MESH":
            o.name = f"{name}_body"
    for o in context.view_layer.objects:
        o.select_set(False)
    arm.select_set(True)
    context.view_layer.objects.active = arm
    return arm, new


def import_scene_glb(context, path, name, person_glbs):
    """Imports a densebody scene (every person of a photo, placed as in it); names
    each armature `<name>_person<N>` and its mesh `<name>_person<N>_body`, keeps
    each person's own .glb for Animate from BVH, and selects them all."""
    before = set(bpy.data.objects)
    bpy.ops.import_scene.gltf(filepath=path)
    new = [o for o in bpy.data.objects if o not in before]
    arms = []
    for o in new:
        if o.type != "ARMATURE" or not o.name.startswith("person"):
            continue
        index = o.name[len("person"):].split(".")[0]
        if not index.isdigit():
            continue
        i = int(index)
        label = f"{name}_person{i}"
        o.name = label
        o.data.name = label
        if i < len(person_glbs):
            o["densebody_glb"] = person_glbs[i]
        for child in o.children:
            if child.type == "MESH":
                child.name = f"{label}_body"
        arms.append((i, o))
    if not arms:
        raise RuntimeError(f"{path}: no person in the imported scene")
    for o in context.view_layer.objects:
        o.select_set(False)
    arms.sort(key=lambda a: a[0])
    for _, arm in arms:
        arm.select_set(True)
    context.view_layer.objects.active = arms[0][1]
    return [a for _, a in arms], new


class _JobRunner:
    """Runs a list of (job args, label, on_done) one after the other: modal with a
    timer in the UI (the UI stays responsive), plain waiting when Blender runs in
    the background (no event loop there)."""

    _timer = None

    def run_jobs(self, context, specs):
        self._specs = list(specs)
        self._index = 0
        self._job = None
        self._failed = 0
        if bpy.app.background:
            for args, label, done in self._specs:
                job = runner.Job(args, label)
                job.wait()
                self._finish(context, job, done)
            return {"FINISHED"} if self._failed < len(self._specs) else {"CANCELLED"}
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        self._start_next()
        return {"RUNNING_MODAL"}

    def _start_next(self):
        args, label, _ = self._specs[self._index]
        self._job = runner.Job(args, label)

    def _finish(self, context, job, done):
        if job.returncode != 0:
            self._failed += 1
            self.report({"ERROR"}, f"{job.label}: {job.error_text()}")
            return
        try:
            done(context, job)
        except Exception as e:  # noqa: BLE001 - any import failure goes to the user
            self._failed += 1
            self.report({"ERROR"}, f"{job.label}: {e}")

    def modal(self, context, event):
        if event.type == "ESC":
            self._job.cancel()
            self._end(context)
            self.report({"WARNING"}, "DenseBody: cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        n = len(self._specs)
        job = self._job
        total = (self._index + job.progress) / n
        context.window_manager.progress_update(int(100 * total))
        context.workspace.status_text_set(f"DenseBody: {job.label}: {job.stage} ({self._index + 1}/{n}, Esc cancels)")
        if not job.poll():
            return {"PASS_THROUGH"}
        self._finish(context, job, self._specs[self._index][2])
        self._index += 1
        if self._index < n:
            self._start_next()
            return {"PASS_THROUGH"}
        self._end(context)
        return {"FINISHED"} if self._failed < n else {"CANCELLED"}

    def _end(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        context.workspace.status_text_set(None)


def photo_paths(op):
    if op.files and op.directory and any(f.name for f in op.files):
        return [os.path.join(op.directory, f.name) for f in op.files if f.name]
    return [op.filepath]


class IMPORT_SCENE_OT_densebody_photo(_JobRunner, bpy.types.Operator, ImportHelper):
    """Reconstruct a rigged body from each photo with densebody and import it"""

    bl_idname = "import_scene.densebody_photo"
    bl_label = "Body from Photo"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".jpg"
    filter_glob: StringProperty(default="*.jpg;*.jpeg;*.png;*.JPG;*.JPEG;*.PNG", options={"HIDDEN"})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement, options={"HIDDEN", "SKIP_SAVE"})
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    rig: EnumProperty(name="Rig", items=RIGS, default="full")
    rest_pose: EnumProperty(name="Rest pose", items=REST_POSES, default="a")
    shape_keys: BoolProperty(name="Shape keys", description="Add the body shape directions as shape keys", default=False)
    texture: BoolProperty(name="Texture", description="Project the photo onto the body as its texture", default=False)
    all_people: BoolProperty(
        name="All people",
        description="Import every person in the photo (not only the largest), standing together "
        "on one floor at their places and sizes in the photo",
        default=False,
    )

    def execute(self, context):
        try:
            exe = binary(context)
        except runner.DensebodyNotFound as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        out_dir = tempfile.mkdtemp(prefix="densebody-")
        specs = []
        for photo in photo_paths(self):
            if not os.path.isfile(photo):
                self.report({"ERROR"}, f"{photo}: no such file")
                continue
            name = os.path.splitext(os.path.basename(photo))[0] or "densebody"
            glb = os.path.join(out_dir, f"{name}.glb")
            args = [exe, "reconstruct", photo, "-o", glb, "--rig", self.rig, "--rest-pose", self.rest_pose, "--progress-lines"]
            if self.shape_keys:
                args.append("--shape-keys")
            if self.texture:
                args.append("--texture")
            if self.all_people:
                args += ["--people", "all", "--scene"]

            def done(ctx, _job, glb=glb, name=name, all_people=self.all_people):
                if not all_people:
                    import_glb(ctx, glb, name)
                    return
                base = os.path.splitext(glb)[0]
                people = []
                while os.path.isfile(f"{base}.person{len(people)}.glb"):
                    people.append(f"{base}.person{len(people)}.glb")
                import_scene_glb(ctx, f"{base}.scene.glb", name, people)

            specs.append((args, os.path.basename(photo), done))
        if not specs:
            return {"CANCELLED"}
        return self.run_jobs(context, specs)


def active_armature(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "ARMATURE" else None


def remove_objects(objs):
    for o in objs:
        data = o.data
        bpy.data.objects.remove(o, do_unlink=True)
        if data is not None and data.users == 0:
            if isinstance(data, bpy.types.Armature):
                bpy.data.armatures.remove(data)
            elif isinstance(data, bpy.types.Mesh):
                bpy.data.meshes.remove(data)


class DENSEBODY_OT_animate_bvh(_JobRunner, bpy.types.Operator, ImportHelper):
    """Animate the selected densebody avatar with a BVH motion (densebody animate)"""

    bl_idname = "densebody.animate_bvh"
    bl_label = "Animate from BVH"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        arm = active_armature(context)
        return arm is not None and "densebody_glb" in arm

    def execute(self, context):
        arm = active_armature(context)
        if arm is None or "densebody_glb" not in arm:
            self.report({"ERROR"}, "select an armature imported with Body from Photo")
            return {"CANCELLED"}
        try:
            exe = binary(context)
        except runner.DensebodyNotFound as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        avatar = arm["densebody_glb"]
        out = os.path.join(tempfile.mkdtemp(prefix="densebody-"), f"{arm.name}_animated.glb")
        args = [exe, "animate", avatar, "--bvh", self.filepath, "-o", out]
        target = arm.name

        def done(ctx, _job):
            tgt = bpy.data.objects[target]
            before = set(bpy.data.objects)
            bpy.ops.import_scene.gltf(filepath=out)
            new = [o for o in bpy.data.objects if o not in before]
            src = next((o for o in new if o.type == "ARMATURE" and o.animation_data and o.animation_data.action), None)
            if src is None:
                remove_objects(new)
                raise RuntimeError(f"{out}: the animated file has no animation")
            action = src.animation_data.action
            action.name = f"{target}_{os.path.splitext(os.path.basename(self.filepath))[0]}"
            tgt.animation_data_create()
            tgt.animation_data.action = action
            if hasattr(src.animation_data, "action_slot") and hasattr(tgt.animation_data, "action_slot"):
                # Blender 4.4+ slotted actions: bind the target to the imported slot.
                tgt.animation_data.action_slot = src.animation_data.action_slot
            start, end = action.frame_range
            ctx.scene.frame_start, ctx.scene.frame_end = int(start), int(end)
            remove_objects(new)

        return self.run_jobs(context, [(args, os.path.basename(self.filepath), done)])


class DENSEBODY_OT_pose_from_photo(_JobRunner, bpy.types.Operator, ImportHelper):
    """Pose the selected armature (Mixamo, Rigify or CMU bone names) like the person in a photo"""

    bl_idname = "densebody.pose_from_photo"
    bl_label = "Pose from Photo"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".jpg"
    filter_glob: StringProperty(default="*.jpg;*.jpeg;*.png;*.JPG;*.JPEG;*.PNG", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return active_armature(context) is not None

    def execute(self, context):
        arm = active_armature(context)
        if arm is None:
            self.report({"ERROR"}, "select the armature to pose")
            return {"CANCELLED"}
        scheme = retarget.detect_scheme([b.name for b in arm.data.bones])
        if scheme is None:
            self.report({"ERROR"}, f"{arm.name}: cannot tell its bone names (Mixamo, Rigify or CMU expected)")
            return {"CANCELLED"}
        try:
            exe = binary(context)
        except runner.DensebodyNotFound as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        glb = os.path.join(tempfile.mkdtemp(prefix="densebody-"), "pose.glb")
        rig = retarget.export_rig_for(scheme)
        args = [exe, "reconstruct", self.filepath, "-o", glb, "--rig", rig, "--rest-pose", "a", "--progress-lines"]
        target = arm.name

        def done(ctx, _job):
            tgt = bpy.data.objects[target]
            before = set(bpy.data.objects)
            bpy.ops.import_scene.gltf(filepath=glb)
            new = [o for o in bpy.data.objects if o not in before]
            src = next((o for o in new if o.type == "ARMATURE"), None)
            try:
                if src is None:
                    raise RuntimeError(f"{glb}: no armature")
                mapping = retarget.bone_map([b.name for b in src.data.bones], [b.name for b in tgt.data.bones], scheme)
                if not mapping:
                    raise RuntimeError(f"{target}: no bone matches the {scheme} names")
                ctx.view_layer.objects.active = tgt
                n = retarget.apply_pose(ctx, src, tgt, mapping)
                self.report({"INFO"}, f"{target}: posed {n} bones from {os.path.basename(self.filepath)}")
            finally:
                remove_objects(new)
                for o in ctx.view_layer.objects:
                    o.select_set(False)
                tgt.select_set(True)
                ctx.view_layer.objects.active = tgt

        return self.run_jobs(context, [(args, os.path.basename(self.filepath), done)])


CLASSES = (
    DensebodyPreferences,
    IMPORT_SCENE_OT_densebody_photo,
    DENSEBODY_OT_animate_bvh,
    DENSEBODY_OT_pose_from_photo,
)
