"""The add-on's preview: the generator run in a child process (background Blender, or this Python with the
bpy module), its jobs, the timer that loads the first image when the child ends, and the one-line error the UI
shows when it fails. The operator (``operators.STRAWBERRY_OT_generate_preview``) only starts a job here."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import bpy

_JOBS: dict[str, dict] = {}


@dataclass(frozen=True)
class PreviewRequest:
    """What the preview renders: the generator config (a path, or "" for the defaults), the views of its one
    scene, the resolution ("WxH") and the samples."""

    config: str
    views: int
    resolution: str
    samples: int


def new_job_id() -> str:
    """A job id unique to this process and moment (also the name of the preview's output folder)."""
    return time.strftime("%Y%m%d-%H%M%S") + f"-{os.getpid()}-{len(_JOBS)}"


def preview_site_dirs() -> list[str]:
    """Where the preview's child finds the project and the extension's wheels: the folder this process
    imported the project from (Blender installs an extension's wheels into one site-packages folder,
    ``extensions/.local/lib/pythonX.Y/site-packages`` of the user's resources), then that folder itself."""
    import models

    dirs = [str(Path(models.__file__).resolve().parent.parent)]
    try:
        ext = (
            Path(bpy.utils.user_resource("EXTENSIONS"))
            / ".local"
            / "lib"
            / ("python{}.{}".format(*sys.version_info[:2]))
            / "site-packages"
        )
    except (RuntimeError, ValueError, TypeError):
        ext = None
    if ext is not None and ext.is_dir() and str(ext.resolve()) not in dirs:
        dirs.append(str(ext.resolve()))
    return dirs


def preview_command(assets: Path, out: Path, request: PreviewRequest, site_dirs=()) -> list[str]:
    """The child's command line: ``strawberry-synth generate`` of one scene of ``request`` with the assets at
    ``assets`` into ``out``, in background Blender (``site_dirs`` put on its sys.path) or this Python."""
    args = [
        "--out",
        str(out),
        "--assets",
        str(assets),
        "--scenes",
        "1",
        "--views",
        str(request.views),
        "--resolution",
        request.resolution,
        "--samples",
        str(request.samples),
        "--quiet",
    ]
    if request.config:
        args += ["--config", request.config]
    if bpy.app.binary_path:  # a Blender binary: run the generator in background Blender
        # Blender's Python ignores PYTHONPATH unless --python-use-system-env: put the wheels' folder on sys.path
        expr = (
            f"import sys; sys.path[:0] = {list(site_dirs)!r}; from generator.cli import main; "
            "sys.exit(main(['generate'] + sys.argv[sys.argv.index('--') + 1:]))"
        )
        return [bpy.app.binary_path, "-b", "--python-expr", expr, "--", *args]
    return [sys.executable, "-m", "generator", "generate", *args]  # the bpy module from PyPI (PYTHONPATH)


def start_preview_job(job_id: str, assets: Path, out: Path, request: PreviewRequest) -> dict:
    """Start the generator for ``request`` in a child process writing into ``out`` (its log beside it, as
    generator.log); returns the job, registered under ``job_id``. Raises OSError when the log cannot be
    written or the child cannot start."""
    # the child must find the project and its dependencies where this process found them (the add-on's wheels)
    site_dirs = preview_site_dirs()
    cmd = preview_command(assets, out, request, site_dirs)
    log = out.parent / "generator.log"
    fh = open(log, "w")  # noqa: SIM115 - the child process writes to it after we return
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        site_dirs + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and p not in site_dirs]
    )
    proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=tempfile.gettempdir())
    _JOBS[job_id] = {"proc": proc, "out": str(out), "log": str(log), "done": False, "cmd": cmd}
    return _JOBS[job_id]


def wait_for_job(job_id: str) -> dict:
    """Block until job ``job_id``'s child ends and load its image (``poll_preview_job``); returns the job."""
    _JOBS[job_id]["proc"].wait()
    poll_preview_job(job_id)
    return _JOBS[job_id]


def poll_in_background(job_id: str) -> None:
    """Have a Blender timer poll job ``job_id`` every half second until its child ends; returns None."""
    bpy.app.timers.register(lambda: poll_preview_job(job_id), first_interval=0.5)


def poll_preview_job(job_id: str):
    """Timer callback: load the first image when the process ends. Returns None to stop polling."""
    job = _JOBS.get(job_id)
    if job is None:
        return None
    rc = job["proc"].poll()
    if rc is None:
        return 0.5
    job["returncode"] = rc
    out = Path(job["out"])
    imgs = sorted((out / "train_pbr" / "000000" / "rgb").glob("000000.*"))
    if rc == 0 and imgs:
        name = "Strawberry Preview"
        old = bpy.data.images.get(name)
        if old is not None:
            bpy.data.images.remove(old)
        img = bpy.data.images.load(str(imgs[0]))
        img.name = name
        job["image"] = img.name
        for win in getattr(bpy.context.window_manager, "windows", []):
            for area in win.screen.areas:
                if area.type == "IMAGE_EDITOR":
                    area.spaces.active.image = img
    else:
        job["error"] = Path(job["log"]).read_text()[-2000:] if Path(job["log"]).exists() else "no log"
        job["message"] = preview_failure_message(job["error"], job["log"])
        _show_in_ui(job["message"])
    job["done"] = True
    wm = getattr(bpy.context, "window_manager", None)
    if wm is not None:
        wm["strawberry_preview_status"] = job.get("message") or f"preview loaded as '{job.get('image')}'"
    return None


def preview_failure_message(log_text: str, log_path) -> str:
    """One line for the UI from the generator's log: its error, plus what to do when a module is missing."""
    lines = [ln.strip() for ln in (log_text or "").splitlines() if ln.strip()]
    at = next((i for i in range(len(lines) - 1, -1, -1) if "error" in lines[i].lower()), len(lines) - 1)
    # the error line and the detail lines after it (a config error names the key on the next line)
    err = "; ".join(lines[at : at + 4])[-400:] if lines else "no output"
    msg = f"Generate Preview failed: {err}"
    if "No module named" in err:
        msg += (
            " - the generator needs its Python dependencies (pyyaml, pydantic, scipy, trimesh, OpenEXR, "
            "imageio, pillow, tqdm): install the extension zip that `strawberry-synth build-addon --platform "
            "<this platform>` builds (it carries their wheels), or pip install them into this Blender's Python"
        )
    return msg + f" (log: {log_path})"


def _show_in_ui(message: str) -> None:
    """A timer cannot report(): show an error popup in the window, and print it to the console."""
    print(message, file=sys.stderr)
    wm = getattr(bpy.context, "window_manager", None)
    if bpy.app.background or wm is None or not getattr(wm, "windows", None):
        return  # no UI (a popup there crashes the bpy module); the panel shows the status line
    try:
        wm.popup_menu(
            lambda menu, _ctx: menu.layout.label(text=message[:300]), title="Strawberry", icon="ERROR"
        )
    except (RuntimeError, AttributeError):
        pass


def preview_job(job_id: str) -> dict | None:
    """The job started under ``job_id`` (its process, output folder, log, and once done its return code,
    image or error), or None."""
    return _JOBS.get(job_id)
