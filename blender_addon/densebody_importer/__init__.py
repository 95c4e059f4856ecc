"""DenseBody: one photo of a person in, a rigged avatar out.

A thin front-end to the `densebody` program: File > Import > Body from Photo runs
`densebody reconstruct` on the chosen photos (in a background process, the UI stays
responsive) and imports the resulting .glb. The platform zip
(densebody_importer-<version>-<platform>.zip, tools/package.sh) bundles the program
(bin/) and its model files (share/densebody/); the add-on uses that program unless
the preferences name another, else `densebody` on PATH, and checks that it runs
(`densebody --version`): the preferences panel says which one is used or why none
can be. Also: Animate from BVH (`densebody
animate`) and Pose from Photo (the photo's fitted pose applied to an armature you
already have, Mixamo, Rigify or CMU bone names).

Works as a Blender 4.2+ extension (blender_manifest.toml) and as a legacy add-on
(bl_info below).
"""

bl_info = {
    "name": "DenseBody: Body from Photo",
    "author": "densebody developers",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "File > Import > Body from Photo; 3D View > Object > DenseBody",
    "description": "Import a rigged, shaped, posed body reconstructed from one photo",
    "category": "Import-Export",
}

if "bpy" in locals():
    import importlib

    importlib.reload(runner)  # noqa: F821
    importlib.reload(retarget)  # noqa: F821
    importlib.reload(operators)  # noqa: F821
else:
    from . import operators, retarget, runner  # noqa: F401

import bpy  # noqa: E402 (after the reload block: Blender's add-on reload idiom)

classes = operators.CLASSES


def menu_import(self, _context):
    self.layout.operator(operators.IMPORT_SCENE_OT_densebody_photo.bl_idname, text="Body from Photo (.jpg, .png)")


def menu_object(self, _context):
    self.layout.separator()
    self.layout.operator(operators.DENSEBODY_OT_animate_bvh.bl_idname, text="DenseBody: Animate from BVH")
    self.layout.operator(operators.DENSEBODY_OT_pose_from_photo.bl_idname, text="DenseBody: Pose from Photo")


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.TOPBAR_MT_file_import.append(menu_import)
    bpy.types.VIEW3D_MT_object.append(menu_object)


def unregister():
    bpy.types.VIEW3D_MT_object.remove(menu_object)
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
