"""Strawberry Synth for Blender: procedural strawberries, the paper's skin shader, BOP export, previews.

A thin layer over the project's ``models`` and ``materials`` packages (shipped as a wheel in the
extension zip): what you make here is what the headless generator makes from the same parameters.
"""

from . import operators, panel, prefs

_CLASSES = (prefs.StrawberryPreferences, *operators.CLASSES, panel.VIEW3D_PT_strawberry)


def _menu_add(self, context):
    self.layout.operator(operators.STRAWBERRY_OT_add_strawberry.bl_idname, icon="MESH_UVSPHERE")


def register():
    import bpy

    for c in _CLASSES:
        bpy.utils.register_class(c)
    bpy.types.VIEW3D_MT_mesh_add.append(_menu_add)


def unregister():
    import bpy

    bpy.types.VIEW3D_MT_mesh_add.remove(_menu_add)
    for c in reversed(_CLASSES):
        bpy.utils.unregister_class(c)
