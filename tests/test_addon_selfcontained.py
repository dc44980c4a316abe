"""The built extension zip is self-contained: installed the way Blender installs it into a Python that has
only numpy and bpy (an import gate refuses every other non-stdlib module, in this process and in the
preview's child process, unless it comes from the extension's own wheels), every operator the add-on
registers runs and does its job, the preview included; a failed background preview says why in the UI."""

import json
import os
import socket
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_runner import ROOT

pytestmark = pytest.mark.slow  # renders, installs or signals real processes: `make test` only

pytest.importorskip("bpy")


# sitecustomize.py for the test's Python and for every child process it starts (PYTHONPATH carries it).
GATE = textwrap.dedent('''
    """Import gate: a top-level module is admitted when it is in the standard library (by name or folder), named in
    STRAWBERRY_GATE_NAMES (numpy, bpy and what bpy requires), or found under one of STRAWBERRY_GATE_DIRS (bpy's
    own scripts, the Blender user folder that holds the installed extension and its wheels); anything else
    is "not installed". At exit each process writes what it admitted from those folders and what it refused."""
    import atexit, importlib.machinery, json, os, sys, sysconfig

    NAMES = set(os.environ["STRAWBERRY_GATE_NAMES"].split(","))
    DISTS = set(os.environ["STRAWBERRY_GATE_DISTS"].split(","))
    DIRS = [os.path.realpath(d) for d in os.environ["STRAWBERRY_GATE_DIRS"].split(os.pathsep)]
    STDLIB = {os.path.realpath(sysconfig.get_paths()[k]) for k in ("stdlib", "platstdlib")}
    LOG = os.environ["STRAWBERRY_GATE_LOG"]

    def _under(p, dirs):
        return any(p == d or p.startswith(d + os.sep) for d in dirs)

    def _inside(p):
        p = os.path.realpath(p or os.getcwd())
        parts = set(p.split(os.sep))
        return _under(p, DIRS) or (_under(p, STDLIB) and not parts & {"site-packages", "dist-packages"})

    def _where(spec):
        locs = list(spec.submodule_search_locations or [])
        return spec.origin if spec.origin not in (None, "namespace") else (locs[0] if locs else "")

    class Gate:
        def __init__(self, finders):
            self.finders, self.admitted, self.refused = finders, {}, set()

        def find_spec(self, name, path=None, target=None):
            free = path is not None or "." in name or name in NAMES or name in sys.stdlib_module_names \\
                or name in sys.builtin_module_names
            for f in self.finders:
                if not hasattr(f, "find_spec"):
                    continue
                if free:
                    spec = f.find_spec(name, path, target)
                elif f is importlib.machinery.PathFinder:
                    spec = f.find_spec(name, [p for p in sys.path if _inside(p)], target)
                else:
                    spec = f.find_spec(name, None, target)
                    if spec is not None and not (spec.origin in ("built-in", "frozen") or _inside(_where(spec))):
                        spec = None
                if spec is not None:
                    if not free:
                        self.admitted[name] = _where(spec)
                    return spec
            if not free:
                self.refused.add(name)
            return None

        def find_distributions(self, context=None):
            """importlib.metadata: only what the gate admits (bpy's own requirements, wheels in DIRS)."""
            import importlib.metadata as md

            context = context or md.DistributionFinder.Context()
            for f in self.finders:
                for d in getattr(f, "find_distributions", lambda _c: ())(context):
                    where = str(getattr(d, "_path", ""))
                    if _inside(where) or (d.metadata["Name"] or "").lower().replace("_", "-") in DISTS:
                        yield d

        def invalidate_caches(self):
            for f in self.finders:
                if hasattr(f, "invalidate_caches"):
                    f.invalidate_caches()

    _gate = Gate(list(sys.meta_path))
    sys.meta_path[:] = [_gate]

    @atexit.register
    def _write():
        with open(os.path.join(LOG, f"gate-{os.getpid()}.json"), "w") as fh:
            json.dump({"argv": sys.argv, "admitted": _gate.admitted, "refused": sorted(_gate.refused)}, fh)
''')

SCRIPT = textwrap.dedent("""
    import json, sys
    from importlib import import_module
    from pathlib import Path

    import numpy as np
    for m in ("yaml", "pydantic", "scipy", "trimesh", "PIL", "OpenEXR", "models", "generator"):
        try:
            __import__(m)
            raise SystemExit(m + " is importable before the extension is installed")
        except ModuleNotFoundError:
            pass
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    r = bpy.ops.extensions.package_install_files(filepath={zip!r}, repo="user_default", enable_on_install=True)
    assert r == {{"FINISHED"}}, r
    import models, scipy, yaml
    for mod in (models, scipy, yaml):
        assert mod.__file__.startswith({user!r}), mod.__file__  # from the extension's wheels
    key = [k for k in bpy.context.preferences.addons.keys() if k.endswith("strawberry_synth")][0]
    prefs = bpy.context.preferences.addons[key].preferences
    prefs.output_dir = {out!r}
    result = {{"operators": sorted(n for n in dir(bpy.ops.strawberry))}}

    def verts(o, world=True):
        v = np.empty(len(o.data.vertices) * 3)
        o.data.vertices.foreach_get("co", v)
        M = np.array(o.matrix_world) if world else np.eye(4)
        return v.reshape(-1, 3) @ M[:3, :3].T + M[:3, 3]

    assert bpy.ops.strawberry.add_strawberry(variant="heart", ripeness=0.5) == {{"FINISHED"}}
    obj = bpy.context.active_object
    result["added"] = [obj.name, len(obj.data.vertices), len(obj.data.polygons),
                       [s.material.name for s in obj.material_slots]]
    v0 = verts(obj)
    assert bpy.ops.strawberry.vary_shape(seed=1, strength_mm=2.0, radius_mm=8.0) == {{"FINISHED"}}
    v1 = verts(obj)
    result["vary_moved_mm"] = float(np.linalg.norm(v1 - v0, axis=1).max() * 1000)
    assert bpy.ops.strawberry.randomize_sepals(seed=2) == {{"FINISHED"}}
    result["sepals_moved"] = int((np.linalg.norm(verts(obj) - v1, axis=1) > 1e-7).sum())
    assert bpy.ops.strawberry.apply_material(ripeness=0.2, subsurface="RANDOM_WALK") == {{"FINISHED"}}
    panel = import_module([m for m in sys.modules if m.endswith("strawberry_synth.panel")][0])
    g = panel.skin_group_node(obj)
    result["materials"] = [[s.material.name for s in obj.material_slots], g.inputs["Ripeness"].default_value,
                           g.node_tree.nodes["Skin BSDF"].subsurface_method]
    assert bpy.ops.strawberry.export_bop_model(directory={out!r} + "/bop") == {{"FINISHED"}}
    result["vertices_mm"] = (verts(obj, world=False) * 1000).tolist()  # the model frame, as exported

    ops = import_module([m for m in sys.modules if m.endswith("strawberry_synth.preview_process")][0])
    wm = bpy.context.window_manager
    # the preview, blocking (for scripts) and in the background (a timer polls the child process)
    assert bpy.ops.strawberry.generate_preview(views=1, resolution="64x48", samples=1, wait=True) == {{"FINISHED"}}
    job = ops.preview_job(wm["strawberry_last_preview"])
    img = bpy.data.images[job["image"]]
    result["wait"] = [job["returncode"], job["out"], list(img.size), wm["strawberry_preview_status"]]
    bpy.data.images.remove(img)
    assert bpy.ops.strawberry.generate_preview(views=1, resolution="64x48", samples=1) == {{"FINISHED"}}
    job_id = wm["strawberry_last_preview"]
    assert ops.preview_job(job_id)["done"] is False
    while ops.poll_preview_job(job_id) is not None:
        ops.preview_job(job_id)["proc"].wait(timeout=300)
    job = ops.preview_job(job_id)
    result["background"] = [job["returncode"], job["out"], list(bpy.data.images[job["image"]].size),
                            wm["strawberry_preview_status"]]
    # a preview that fails in the background: the generator's message reaches the panel's status line
    Path({out!r}, "bad.yaml").write_text("render:\\n  samplez: 4\\n")
    prefs.config_path = str(Path({out!r}, "bad.yaml"))
    assert bpy.ops.strawberry.generate_preview(views=1, resolution="64x48", samples=1) == {{"FINISHED"}}
    job_id = wm["strawberry_last_preview"]
    while ops.poll_preview_job(job_id) is not None:
        ops.preview_job(job_id)["proc"].wait(timeout=300)
    result["failed"] = [ops.preview_job(job_id)["returncode"], wm["strawberry_preview_status"]]
    try:  # blocking, for scripts: the operator reports the same message as an error
        bpy.ops.strawberry.generate_preview(views=1, resolution="64x48", samples=1, wait=True)
        result["failed_wait"] = "no error"
    except RuntimeError as e:
        result["failed_wait"] = str(e)
    print("RESULT", json.dumps(result), flush=True)
    # exit as Python would (the gate's log, bpy's own exit), then without joining threads: under bpy 4.5.18 this
    # process finished Blender's exit and then never ended, waiting on a thread it did not start
    import atexit, os, threading
    atexit._run_exitfuncs()
    left = sorted(t.name for t in threading.enumerate() if not t.daemon and t is not threading.main_thread())
    print("THREADS LEFT", left, file=sys.stderr, flush=True)
    os._exit(0)
""")


def _bpy_requirements() -> tuple[set[str], set[str]]:
    """(top-level modules, distributions) of bpy, numpy and what bpy requires (its wheel's Requires-Dist,
    recursively): what a Python with bpy installed has besides the standard library."""
    from importlib import metadata

    from packaging.requirements import Requirement

    tops: dict[str, set[str]] = {}
    for mod, dists in metadata.packages_distributions().items():
        for d in dists:
            tops.setdefault(d.lower().replace("_", "-"), set()).add(mod)
    seen, todo = set(), ["bpy", "numpy"]
    while todo:
        d = todo.pop().lower().replace("_", "-")
        if d in seen:
            continue
        seen.add(d)
        for line in metadata.requires(d) or []:
            req = Requirement(line)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return {m for d in seen for m in tops.get(d, ())}, seen


def _pypi_reachable() -> bool:
    try:
        socket.create_connection(("pypi.org", 443), timeout=5).close()
        return True
    except OSError:
        return False


@pytest.fixture(scope="session")
def addon_zip(request, tmp_path_factory):
    """The zip for this platform; its wheels come from a cache kept between runs (pytest's cache folder)."""
    from common.errors import UserError
    from generator.build_addon import PINS, ROOTS, build_addon, check_platforms, this_platform

    pytest_cache = getattr(request.config, "cache", None)  # None with -p no:cacheprovider
    cache = (
        Path(pytest_cache.mkdir("addon_wheels")) if pytest_cache else tmp_path_factory.mktemp("addon_wheels")
    )
    try:
        check_platforms([this_platform()])
    except UserError as e:
        pytest.skip(f"no Blender platform for this machine: {e}")
    cached = all((cache / this_platform() / f"{d}-{PINS[d]}").is_dir() for d in ROOTS)
    if not cached and not _pypi_reachable():
        pytest.skip("build-addon downloads the add-on's wheels from PyPI, which is unreachable from here")
    try:
        return build_addon(tmp_path_factory.mktemp("dist"), wheel_cache=cache, log=lambda *_: None)[0]
    except UserError as e:
        if "cannot reach the package index" in str(e):
            pytest.skip(str(e))
        raise


def test_built_zip_lists_its_wheels_and_platform(addon_zip):
    from generator.build_addon import PINS, PLATFORM_TAGS, this_platform

    z = zipfile.ZipFile(addon_zip)
    wheels = sorted(
        n[len("wheels/") :] for n in z.namelist() if n.startswith("wheels/") and n.endswith(".whl")
    )
    man = z.read("blender_manifest.toml").decode()
    assert f'platforms = ["{this_platform()}"]' in man
    for w in wheels:
        assert f'"./wheels/{w}"' in man  # every bundled wheel is listed, so Blender installs it
    dists = {w.split("-")[0].lower().replace("_", "-"): w.split("-")[1] for w in wheels}
    assert "numpy" not in dists  # Blender's own
    assert dists.pop("strawberry-synth") == "0.1.0"
    windows = this_platform().startswith("windows")
    assert dists == {d: v for d, v in PINS.items() if d != "colorama" or windows}  # colorama: Windows only
    for w in wheels:  # CPython 3.11 (or pure Python) builds for this platform
        py, abi, plat = w[:-4].split("-")[-3:]
        assert py in ("py3", "cp311") and abi in ("none", "cp311", "abi3"), w
        assert plat == "any" or set(plat.split(".")) & set(PLATFORM_TAGS[this_platform()]), w


def test_installed_zip_runs_every_operator_with_only_numpy_and_bpy(addon_zip, tmp_path):
    from bop.validate.checks import Report, ValidateOptions
    from bop.validate.models import check_models

    user = tmp_path / "user"
    out = tmp_path / "out"
    gate_dir, log_dir = tmp_path / "gate", tmp_path / "gatelog"
    gate_dir.mkdir()
    log_dir.mkdir()
    (gate_dir / "sitecustomize.py").write_text(GATE)
    script = tmp_path / "run.py"
    script.write_text(SCRIPT.format(zip=str(addon_zip), out=str(out), user=str(user)))
    from importlib import metadata

    bpy_dir = str(Path(metadata.distribution("bpy").locate_file("bpy")).resolve())  # the wheel's bpy/ folder
    names, dists = _bpy_requirements()
    assert "numpy" in names and "bpy" in names and "scipy" not in names and "yaml" not in names
    env = {
        "BLENDER_USER_RESOURCES": str(user),
        "PATH": "/usr/bin:/bin",
        "HOME": str(tmp_path),
        "PYTHONPATH": str(gate_dir),
        "STRAWBERRY_GATE_NAMES": ",".join(sorted(names)),
        "STRAWBERRY_GATE_DISTS": ",".join(sorted(dists)),
        "STRAWBERRY_GATE_DIRS": os.pathsep.join([bpy_dir, str(user)]),
        "STRAWBERRY_GATE_LOG": str(log_dir),
    }
    r = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600
    )
    assert "RESULT" in r.stdout, (r.stdout + r.stderr)[-5000:]
    res = json.loads(r.stdout.split("RESULT", 1)[1].splitlines()[0])

    # every operator the add-on registers ran
    assert res["operators"] == [
        "add_strawberry",
        "apply_material",
        "export_bop_model",
        "generate_preview",
        "randomize_sepals",
        "vary_shape",
    ]
    name, n_verts, n_faces, mats = res["added"]
    assert name.startswith("Strawberry_heart") and n_verts > 1000 and n_faces > 1000
    assert [m.split("_")[-1] for m in mats] == ["skin", "achene", "leaf"]
    assert res["vary_moved_mm"] == pytest.approx(2.0, rel=1e-3)
    assert 0 < res["sepals_moved"] < n_verts
    names2, ripeness, subsurface = res["materials"]
    assert [m.split("_")[-1].split(".")[0] for m in names2] == ["skin", "achene", "leaf"] and names2 != mats
    assert ripeness == pytest.approx(0.2) and subsurface == "RANDOM_WALK"

    # the BOP export: models/ and models_eval/ in BOP layout, the PLY is the object's mesh in mm
    import trimesh

    bop_dir = out / "bop"
    rep = Report()
    check_models(bop_dir, rep, ValidateOptions(), log=lambda *_: None)
    assert rep["models.info"].passed and rep["models.files"].passed
    assert set(json.loads((bop_dir / "models" / "models_info.json").read_text())) == {"1"}
    assert (bop_dir / "models_eval" / "obj_000001.ply").is_file()
    ply = trimesh.load(bop_dir / "models" / "obj_000001.ply", process=False)
    assert np.allclose(np.asarray(ply.vertices), np.asarray(res["vertices_mm"]), atol=1e-3)

    # the previews: the generator ran in a child process, wrote one BOP view, the image came back 64x48
    from PIL import Image

    for rc, ds, size, status in (res["wait"], res["background"]):
        assert rc == 0 and size == [64, 48] and status.startswith("preview loaded as"), (rc, size, status)
        scene = Path(ds) / "train_pbr" / "000000"
        for sub in ("rgb", "depth", "mask", "mask_visib"):
            assert any((scene / sub).iterdir()), sub
        gt = json.loads((scene / "scene_gt.json").read_text())
        assert list(gt) == ["0"] and {g["obj_id"] for g in gt["0"]} == {1}
        cam = json.loads((scene / "scene_camera.json").read_text())
        assert "depth_scale" in cam["0"] and len(cam["0"]["cam_K"]) == 9
        assert Image.open(next((scene / "rgb").iterdir())).size == (64, 48)

    rc, status = res["failed"]
    assert rc == 2 and status.startswith("Generate Preview failed") and "samplez" in status, status
    assert res["failed_wait"].startswith("Error: Generate Preview failed") and "samplez" in res["failed_wait"]

    # the gate was active in this process and in the preview's children, which took the project and every
    # bundled wheel from the extension's site-packages (nothing bundled in vain)
    logs = [json.loads(p.read_text()) for p in log_dir.glob("gate-*.json")]
    children = [g for g in logs if "generate" in g["argv"]]
    assert len(logs) >= 5 and len(children) == 4, [g["argv"] for g in logs]
    site = (
        user
        / "extensions"
        / ".local"
        / "lib"
        / f"python{sys.version_info[0]}.{sys.version_info[1]}"
        / "site-packages"
    )
    loaded = set()
    for g in children:
        for mod, where in g["admitted"].items():
            if where.startswith(str(site)):
                loaded.add(mod)
    with zipfile.ZipFile(addon_zip) as z:
        wheels = [n for n in z.namelist() if n.startswith("wheels/") and n.endswith(".whl")]
        for w in wheels:
            with zipfile.ZipFile(z.open(w)) as wz:
                tops = {
                    n.split("/")[0].split(".")[0]
                    for n in wz.namelist()
                    if ".dist-info/" not in n and ".data/" not in n and not n.split("/")[0].endswith(".libs")
                }
            assert tops & loaded, (w, tops, sorted(loaded))
    assert {
        "models",
        "generator",
        "bop",
        "common",
        "yaml",
        "pydantic",
        "scipy",
        "trimesh",
        "imageio",
        "PIL",
        "OpenEXR",
        "tqdm",
    } <= loaded


FARM_INSTALL = textwrap.dedent("""
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    r = bpy.ops.extensions.package_install_files(filepath={zip!r}, repo="user_default", enable_on_install=True)
    assert r == {{"FINISHED"}}, r
    bpy.ops.wm.save_userpref()  # what `blender -c extension install-file -e` does after installing
""")


def _gate_env(tmp_path: Path, user: Path) -> dict[str, str]:
    """The environment of a process that sees only the standard library, numpy, bpy (and what bpy requires) and
    the Blender user folder ``user`` (the installed extension and its wheels): a farm image without pip."""
    from importlib import metadata

    gate_dir, log_dir = tmp_path / "gate", tmp_path / "gatelog"
    gate_dir.mkdir(exist_ok=True)
    log_dir.mkdir(exist_ok=True)
    (gate_dir / "sitecustomize.py").write_text(GATE)
    names, dists = _bpy_requirements()
    return {
        "BLENDER_USER_RESOURCES": str(user),
        "PATH": "/usr/bin:/bin",
        "HOME": str(tmp_path),
        "PYTHONPATH": str(gate_dir),
        "STRAWBERRY_GATE_NAMES": ",".join(sorted(names)),
        "STRAWBERRY_GATE_DISTS": ",".join(sorted(dists)),
        "STRAWBERRY_GATE_DIRS": os.pathsep.join(
            [str(Path(metadata.distribution("bpy").locate_file("bpy")).resolve()), str(user)]
        ),
        "STRAWBERRY_GATE_LOG": str(log_dir),
    }


def test_farm_recipe_generate_py_from_the_installed_extension(addon_zip, tmp_path):
    """docs/farms.md's recipe: the extension installed once (one process), then, in a fresh process that has no
    project and no pip-installed package, the extension's own generate.py renders a valid BOP dataset."""
    from bop.validate.report import validate_dataset

    user, out = tmp_path / "user", tmp_path / "out"
    env = _gate_env(tmp_path, user)
    install = tmp_path / "install.py"
    install.write_text(FARM_INSTALL.format(zip=str(addon_zip)))
    r = subprocess.run([sys.executable, str(install)], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    script = user / "extensions" / "user_default" / "strawberry_synth" / "generate.py"
    assert script.is_file()
    tiny = tmp_path / "tiny.yaml"
    tiny.write_text((ROOT / "tests" / "data" / "tiny.yaml").read_text())
    argv = [str(script), "--", "--config", str(tiny), "--out", str(out), "--views", "1", "--quiet"]
    r = subprocess.run(
        [sys.executable, *argv], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600
    )
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    assert validate_dataset(out, log=lambda *_: None)
    # the gate ran and the generator came from the extension's wheel, not from this checkout
    logs = [json.loads(p.read_text()) for p in (tmp_path / "gatelog").glob("gate-*.json")]
    run = [g for g in logs if str(script) in g["argv"]]
    assert len(run) == 1 and run[0]["admitted"]["generator"].startswith(str(user / "extensions")), run
