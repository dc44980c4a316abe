"""Add-on preferences: default output folder and generator config."""

import tempfile
from pathlib import Path

import bpy
from bpy.props import StringProperty


class StrawberryPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    output_dir: StringProperty(
        name="Output Folder",
        subtype="DIR_PATH",
        default=str(Path(tempfile.gettempdir()) / "strawberry_synth"),
        description="where BOP exports and generator previews are written",
    )
    config_path: StringProperty(
        name="Generator Config",
        subtype="FILE_PATH",
        default="",
        description="YAML config for previews (empty: the embedded quickstart)",
    )

    def draw(self, context):
        self.layout.prop(self, "output_dir")
        self.layout.prop(self, "config_path")


class _Defaults:
    output_dir = str(Path(tempfile.gettempdir()) / "strawberry_synth")
    config_path = ""


def get_prefs(context):
    """The add-on's preferences, or defaults when it is registered outside the extension system."""
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon is not None and addon.preferences is not None else _Defaults()
