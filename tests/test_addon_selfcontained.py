"""The installed extension in a Python that has only numpy and bpy: every operator runs, and a preview
that cannot run the generator says why in the UI (pyyaml and pydantic blocked by a meta_path finder, in
this process and in the preview's child process)."""

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

BLOCKER = textwrap.dedent("""
    import sys

    class _Block:
        BLOCKED = ("yaml", "pydantic", "pydantic_core")

        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in self.BLOCKED:
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return None

    sys.meta_path.insert(0, _Block())
""")

SCRIPT = textwrap.dedent("""
    import sys
    sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__name__.lower()
                        and "editable" not in getattr(f, "__name__", "").lower()]
    sys.path[:] = [p for p in sys.path if p not in ("", {root!r})]
    import sitecustomize  # the blocker (also on PYTHONPATH for the preview's child process)
    for m in ("yaml", "pydantic"):
        try:
            __import__(m)
            raise SystemExit(m + " is importable")
        except ModuleNotFoundError:
            pass
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    r = bpy.ops.extensions.package_install_files(filepath={zip!r}, repo="user_default", enable_on_install=True)
    assert r == {{"FINISHED"}}, r
    import models
    assert {root!r} not in models.__file__, models.__file__
    bpy.context.preferences.addons[[k for k in bpy.context.preferences.addons.keys()
                                    if k.endswith("strawberry_synth")][0]].preferences.output_dir = {out!r}
    assert bpy.ops.strawberry.add_strawberry(variant="heart") == {{"FINISHED"}}
    assert bpy.ops.strawberry.vary_shape(seed=1) == {{"FINISHED"}}
    assert bpy.ops.strawberry.randomize_sepals(seed=2) == {{"FINISHED"}}
    assert bpy.ops.strawberry.apply_material() == {{"FINISHED"}}
    assert bpy.ops.strawberry.export_bop_model(directory={out!r} + "/bop") == {{"FINISHED"}}
    try:
        bpy.ops.strawberry.generate_preview(views=1, resolution="64x48", samples=1, wait=True)
        raise SystemExit("the preview should have failed without pyyaml / pydantic")
    except RuntimeError as e:
        print("WAIT_MESSAGE", str(e).replace(chr(10), " "))
    assert bpy.ops.strawberry.generate_preview(views=1, resolution="64x48", samples=1) == {{"FINISHED"}}
    from importlib import import_module
    mod = import_module([m for m in sys.modules if m.endswith("strawberry_synth.operators")][0])
    job_id = bpy.context.window_manager["strawberry_last_preview"]
    while mod.poll_preview_job(job_id) is not None:
        mod.preview_job(job_id)["proc"].wait(timeout=300)
    print("UI_STATUS", bpy.context.window_manager["strawberry_preview_status"])
    assert "yaml" not in sys.modules and "pydantic" not in sys.modules
    print("ALL_OPERATORS_RAN")
""")


def test_addon_runs_every_operator_without_pyyaml_or_pydantic(tmp_path):
    from generator.build_addon import build_addon

    z = build_addon(tmp_path / "dist", log=lambda *_: None)
    block = tmp_path / "block"
    block.mkdir()
    (block / "sitecustomize.py").write_text(BLOCKER)
    script = tmp_path / "run.py"
    script.write_text(SCRIPT.format(root=str(ROOT), zip=str(z), out=str(tmp_path / "out")))
    env = {"BLENDER_USER_RESOURCES": str(tmp_path / "user"), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path),
           "PYTHONPATH": str(block)}
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, cwd=tmp_path)
    out = r.stdout + r.stderr
    assert "ALL_OPERATORS_RAN" in r.stdout, out[-4000:]
    wait_msg = r.stdout.split("WAIT_MESSAGE", 1)[1].splitlines()[0]
    status = r.stdout.split("UI_STATUS", 1)[1].splitlines()[0]
    for m in (wait_msg, status):
        assert "Generate Preview failed" in m and "No module named 'yaml'" in m and "pip" in m, m
    assert (tmp_path / "out" / "bop" / "models" / "obj_000001.ply").is_file()
