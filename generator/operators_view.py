"""What a farm operator sees: --dry-run plans, --set overrides, parseable progress lines, --version.

Nothing here imports bpy: a dry run answers "what would this command render?" on a submit host that has
no Blender, and the progress lines are plain text a farm log (Deadline, OpenJD, SLURM) can grep.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from bop.errors import UserError

# Set by the Open Job Description runtime (openjd-sessions) in every action's environment; documented
# there as public API. Inside such a job we also print "openjd_progress: <0-100>" lines.
OPENJD_ENV = "OPENJD_SESSION_WORKING_DIR"


def version() -> str:
    try:
        from importlib.metadata import version as _v

        return _v("strawberry-synth")
    except Exception:  # running from a source tree that was never installed
        import re

        pp = Path(__file__).resolve().parent.parent / "pyproject.toml"
        m = re.search(r'^version\s*=\s*"([^"]+)"', pp.read_text(), re.M) if pp.is_file() else None
        return m.group(1) if m else "unknown"


# ------------------------------------------------------------------------------------------------------------
# --set key.path=value


def parse_set_args(items) -> dict:
    """``["render.samples=64", "camera.radius_m=[0.2, 0.4]"]`` -> {dotted key: YAML-parsed value}."""
    import yaml

    from bop.yamlsafe import safe_load

    out = {}
    for item in items or ():
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not p for p in key.split(".")):
            raise UserError(f"--set {item!r}: expected KEY.PATH=VALUE, e.g. --set render.samples=64")
        try:
            val = safe_load(raw, f"--set {key}") if raw.strip() else ""  # bounded alias expansion
        except yaml.YAMLError as e:
            raise UserError(f"--set {key}: value {raw!r} is not valid YAML ({e})") from None
        out[key] = val
    return out


def apply_set_overrides(cfg, sets: dict):
    """Apply --set overrides on a validated config; errors say the key came from --set."""
    from pydantic import ValidationError

    from .config import Config, _format_error

    if not sets:
        return cfg
    data = cfg.model_dump(mode="json")
    for key, val in sets.items():
        node = data
        parts = key.split(".")
        for i, part in enumerate(parts[:-1]):
            nxt = node.get(part) if isinstance(node, dict) else None
            if nxt is None and isinstance(node, dict) and part not in node:
                nxt = node.setdefault(part, {})  # unknown section: let the schema name it
            if not isinstance(nxt, dict):
                raise UserError(f"--set {key}: {'.'.join(parts[: i + 1])} is a value, not a section")
            node = nxt
        node[parts[-1]] = val
    try:
        return Config.model_validate(data)
    except ValidationError as e:
        names = ", ".join(f"{k}={v!r}" for k, v in sets.items())
        raise UserError(
            _format_error(f"--set ({names})", e).replace(
                ": invalid config", ": invalid override (from --set)", 1
            )
        ) from None


# ------------------------------------------------------------------------------------------------------------
# --dry-run


def plan(cfg, out: Path, scene_ids) -> dict:
    """Which views of which scenes are done and which are missing, from the files alone (no bpy).

    A folder a real run would refuse raises the same UserError (see ``dataset_layout.check_resumable``)."""
    from .dataset_layout import SceneFiles, check_resumable, check_view_records, is_complete, partial_dir

    out = Path(out)
    n = cfg.dataset.views_per_scene
    digest = cfg.digest()
    status = check_resumable(out, cfg, scene_ids)
    scenes = []
    for sid in scene_ids:
        if is_complete(out, cfg, sid):
            done = list(range(n))
        else:
            done = sorted(check_view_records(SceneFiles(partial_dir(out, cfg, sid)), n))
        scenes.append({"scene_id": int(sid), "done": done, "missing": [i for i in range(n) if i not in done]})
    return {
        "out": str(out),
        "config_digest": digest,
        "status": status,
        "views_per_scene": n,
        "scenes": scenes,
    }


def print_plan(p: dict, cfg, log=print) -> None:
    sc = p["scenes"]
    missing = sum(len(s["missing"]) for s in sc)
    log(
        f"dry-run: {p['out']}: {p['status']}; config digest {p['config_digest']}; "
        f"{cfg.camera.width}x{cfg.camera.height}, {cfg.render.samples} samples, render.device {cfg.render.device}"
    )
    for s in sc:
        if not s["missing"]:
            log(f"scene {s['scene_id']:06d}: complete ({len(s['done'])} views)")
        else:
            log(
                f"scene {s['scene_id']:06d}: {len(s['done'])} of {p['views_per_scene']} views done; to render: "
                + " ".join(str(i) for i in s["missing"])
            )
    log(
        f"dry-run: {len(sc)} scenes, {len(sc) * p['views_per_scene']} views; "
        f"{sum(1 for s in sc if not s['missing'])} scenes complete; {missing} views to render in "
        f"{sum(1 for s in sc if s['missing'])} scenes; nothing was written"
    )


# ------------------------------------------------------------------------------------------------------------
# progress lines


class ProgressLines:
    """One flushed line per finished view, parseable by a farm log; plus OpenJD progress inside OpenJD jobs.

    ``progress: scene 000003 view 000001 | 5/12 images (41.7%) | 3.2 images/min | eta 131 s``
    """

    def __init__(self, total: int, enabled: bool = True, stream=None, env=None):
        self.total = max(int(total), 0)
        self.enabled = enabled
        self.stream = stream or sys.stdout
        self.openjd = OPENJD_ENV in (os.environ if env is None else env)
        self.done = 0
        self.t0 = time.perf_counter()

    def view_done(self, scene_id: int, im: int) -> None:
        self.done += 1
        if not (self.enabled or self.openjd):
            return
        el = max(time.perf_counter() - self.t0, 1e-9)
        rate = 60.0 * self.done / el
        pct = 100.0 * self.done / self.total if self.total else 100.0
        eta = (self.total - self.done) * el / self.done
        lines = []
        if self.enabled:
            lines.append(
                f"progress: scene {scene_id:06d} view {im:06d} | {self.done}/{self.total} images "
                f"({pct:.1f}%) | {rate:.2f} images/min | eta {eta:.0f} s"
            )
        if self.openjd:
            lines.append(f"openjd_progress: {min(pct, 100.0):.1f}")
        self.stream.write("\n".join(lines) + "\n")
        self.stream.flush()
