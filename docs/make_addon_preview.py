"""Make docs/addon_preview.png: strawberries made with the add-on's operators, rendered by its preview.

    python docs/make_addon_preview.py

Registers the add-on in the bpy module, adds three strawberries (two edited with Vary Shape and
Randomize Sepals), then runs Generate Preview (the generator in a background process) and saves the first
view next to this script.
"""

import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main():
    import bpy

    import blender_addon
    from blender_addon import prefs
    from blender_addon.preview_process import preview_job

    bpy.ops.wm.read_homefile(use_empty=True)
    blender_addon.register()
    prefs._Defaults.output_dir = tempfile.mkdtemp()
    bpy.ops.strawberry.add_strawberry(variant="heart", ripeness=0.95)
    bpy.ops.strawberry.vary_shape(seed=4, strength_mm=3.0, radius_mm=10.0)
    bpy.ops.strawberry.add_strawberry(variant="SEEDED", seed=11, ripeness=0.5, size=1.1)
    bpy.ops.strawberry.randomize_sepals(seed=3)
    bpy.ops.strawberry.add_strawberry(variant="long_conic", ripeness=0.1)
    for o in bpy.context.scene.objects:
        o.select_set(True)
    bpy.ops.strawberry.generate_preview(views=1, resolution="640x480", samples=16, wait=True)
    job = preview_job(bpy.context.window_manager["strawberry_last_preview"])
    src = next((Path(job["out"]) / "train_pbr" / "000000" / "rgb").glob("000000.*"))
    from PIL import Image

    Image.open(src).save(ROOT / "docs" / "addon_preview.png")
    shutil.rmtree(prefs._Defaults.output_dir, ignore_errors=True)
    print("wrote", ROOT / "docs" / "addon_preview.png")


if __name__ == "__main__":
    main()
