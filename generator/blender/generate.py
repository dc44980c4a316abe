"""The sequential runner: every scene of a range rendered in this Blender process (what ``generate`` runs, and
what each worker process of ``generator.run.runners`` and ``executors`` runs), resuming what is done."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..run.dataset_layout import (
    check_resumable,
    clear_stale_tmp,
    count_done_views,
    is_complete,
    is_worker,
    prepare_output,
    split_dir,
)
from ..run.outlock import locked
from ..run.preflight import untouched_on_failure
from ..spec.config import Config
from .meshes import BlenderModelCache


@dataclass(frozen=True)
class RunOptions:
    """How a sequential run reports and what it writes besides the dataset: a progress bar (stderr), one line
    per finished view (``progress_lines``), the instance-id images, and a .blend of the first scene built."""

    progress: bool = True
    progress_lines: bool | None = None
    write_instance_ids: bool = False
    save_blend: Path | None = None


def generate(
    cfg: Config,
    out: Path,
    scene_ids: range,
    progress: bool = True,
    log=print,
    write_instance_ids: bool = False,
    progress_lines: bool | None = None,
    save_blend: Path | None = None,
) -> dict:
    """The sequential runner: every scene of ``scene_ids`` in this process (resumes what is done). Returns
    {"images": views rendered, "seconds": wall time, "timings": seconds per stage}; raises UserError (from
    the preflight and the resume checks) before writing anything when the run cannot start."""
    out = Path(out)
    from ..run.interrupts import install

    opts = RunOptions(progress, progress_lines, write_instance_ids, save_blend)
    with locked(out, log):  # one run at a time per --out (a second one stops here, having written nothing)
        cache = BlenderModelCache(cfg)
        install()
        with untouched_on_failure(out, cfg):
            return _generate(cfg, out, scene_ids, cache, opts, log)


def _generate(
    cfg: Config, out: Path, scene_ids: range, cache: BlenderModelCache, opts: RunOptions, log
) -> dict:
    todo, n_views = _prepare(cfg, out, scene_ids, cache, log)
    if opts.save_blend is not None and not todo:
        log(f"--save-blend {opts.save_blend}: not written, every scene is complete (nothing is built)")
    log(
        f"generate: {len(scene_ids)} scenes ({len(scene_ids) - len(todo)} already complete), "
        f"{n_views} views to render at {cfg.camera.width}x{cfg.camera.height}, {cfg.render.samples} samples -> {out}"
    )
    t_start = time.perf_counter()
    counter = _ViewCounter(n_views, opts, t_start)
    try:
        totals = _render_scenes(cfg, out, todo, cache, (opts, counter))
    finally:
        counter.close()
    el = time.perf_counter() - t_start
    _finish(cfg, out, log, (counter.done, el, totals))
    return {"images": counter.done, "seconds": el, "timings": totals}


def _prepare(
    cfg: Config, out: Path, scene_ids: range, cache: BlenderModelCache, log
) -> tuple[list[int], int]:
    """Every check before the first write, then the output's layout; returns the scenes still to do and the
    views still to render (a killed run's partial scenes count what they have)."""
    from ..run.preflight import preflight
    from .devices import resolve_device

    resolve_device(cfg.render.device, log)  # a named GPU backend that is absent stops here, before any write
    preflight(cfg, cache, out)
    check_resumable(out, cfg, scene_ids)  # before the first write (clearing a killed run's temporary files)
    if not is_worker():  # a --workers child: its siblings may be writing there right now
        clear_stale_tmp(out)
    prepare_output(out, cfg, cache, log, scene_ids)
    split_dir(out, cfg).mkdir(exist_ok=True)
    todo = [s for s in scene_ids if not is_complete(out, cfg, s)]
    n_views = len(todo) * cfg.dataset.views_per_scene - count_done_views(out, cfg, todo)  # partials count
    return todo, n_views


class _ViewCounter:
    """Counts the finished views and shows them: a tqdm bar with images per minute (``opts.progress``) and
    one line per view for farm logs (``opts.progress_lines``: the CLI turns it on with --quiet, or when
    stdout is not a terminal)."""

    def __init__(self, n_views: int, opts: RunOptions, t_start: float):
        from ..run.progress import ProgressLines

        self.done = 0
        self.t_start = t_start
        self.bar = None
        if opts.progress and n_views:
            from tqdm import tqdm

            self.bar = tqdm(total=n_views, unit="img", file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
        self.lines = ProgressLines(n_views, enabled=bool(opts.progress_lines))

    def view_done(self, scene_id: int, im: int) -> None:
        """One more view of ``scene_id`` written (image id ``im``)."""
        self.done += 1
        self.lines.view_done(scene_id, im)
        if self.bar is not None:
            el = time.perf_counter() - self.t_start
            self.bar.set_postfix_str(f"{60 * self.done / max(el, 1e-9):.1f} img/min")
            self.bar.update(1)

    def refresh(self) -> None:
        """Redraw the bar (after a scene, whose last stages count no view)."""
        if self.bar is not None:
            self.bar.update(0)

    def close(self) -> None:
        """Close the bar."""
        if self.bar is not None:
            self.bar.close()


def _render_scenes(cfg: Config, out: Path, todo: list[int], cache: BlenderModelCache, run: tuple) -> dict:
    """Render the scenes of ``todo`` in order; ``run`` is (RunOptions, _ViewCounter). Returns the seconds
    spent per stage, summed over the scenes."""
    from .scene_stages import render_scene

    opts, counter = run
    save_blend = opts.save_blend
    totals: dict[str, float] = {}
    for s in todo:
        tim = render_scene(
            cfg,
            out,
            s,
            cache,
            on_view=counter.view_done,
            write_instance_ids=opts.write_instance_ids,
            save_blend=save_blend,
        )
        save_blend = None  # only the first scene built in this run
        for k, v in tim.items():
            totals[k] = totals.get(k, 0.0) + v
        counter.refresh()
    return totals


def _finish(cfg: Config, out: Path, log, result: tuple[int, float, dict]) -> None:
    """A test split's targets, and the run's summary line; ``result`` is (views done, seconds, timings)."""
    from bop.targets import is_test_split, write_test_targets

    done, el, totals = result
    if is_test_split(cfg.dataset.split):
        n19, _ = write_test_targets(out, cfg.dataset.split)
        log(f"generate: test targets for the scenes in {out} ({n19} BOP19 targets)")
    if done:
        log(
            f"generate: {done} images in {el:.1f} s ({60 * done / el:.1f} images/min); "
            + ", ".join(f"{k} {v:.1f} s" for k, v in totals.items() if k != "physics_frames")
        )
    else:
        log("generate: nothing to do, every scene is complete")
