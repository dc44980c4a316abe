"""Runners: the sequential run in this process, local worker processes, and (in executors.py) Dask. The
child processes all run the command line that ``worker_command`` builds."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from bop import io as bop_io
from bop.errors import UserError

from .config import Config
from .dataset_layout import (
    WORKER_CONFIG,
    WORKER_ENV,
    check_resumable,
    clear_stale_tmp,
    count_done_views,
    is_complete,
    is_worker,
    prepare_output,
    split_dir,
    untouched_on_failure,
)
from .model_cache import ModelCache
from .outlock import HELD_ENV, locked


def worker_command(
    config_json: Path | str, out: Path | str, start: int, end: int, threads: int | None = None
) -> list[str]:
    """``python -m generator generate`` for scenes [start, end) of a resolved config (JSON), quietly."""
    cmd = [
        sys.executable,
        "-m",
        "generator",
        "generate",
        "--config",
        str(config_json),
        "--out",
        str(out),
        "--scenes",
        f"{start}:{end}",
    ]
    if threads is not None:
        cmd += ["--threads", str(threads)]
    return cmd + ["--quiet"]


def write_resolved_config(cfg: Config, path: Path) -> Path:
    """The config with every override applied, as JSON (YAML's superset): what the child commands read."""
    bop_io.atomic_write_bytes(path, json.dumps(cfg.model_dump(mode="json")).encode())
    return path


def parse_scene_range(scenes: str | None, shard: str | None, default_n: int) -> range:
    try:
        if scenes is None:
            r = range(0, default_n)
        elif ":" in scenes:
            a, b = scenes.split(":")
            r = range(int(a), int(b))
        else:
            r = range(0, int(scenes))
    except ValueError:
        raise UserError(f"--scenes must be N or START:END, got {scenes!r}") from None
    if r.start < 0 or len(r) == 0:
        raise UserError(f"--scenes must give a non-empty range of scene ids >= 0, got {scenes!r}")
    if shard:
        try:
            i, n = (int(x) for x in shard.split("/"))
        except ValueError:
            raise UserError(f"--shard must be I/N, got {shard!r}") from None
        if not (n >= 1 and 0 <= i < n):
            raise UserError(f"--shard I/N needs 0 <= I < N, got {shard!r}")
        ids = list(r)
        lo, hi = len(ids) * i // n, len(ids) * (i + 1) // n
        r = range(r.start + lo, r.start + hi)
    return r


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
    """The sequential runner: every scene of ``scene_ids`` in this process (resumes what is done)."""
    out = Path(out)
    from .interrupts import install

    with locked(out, log):  # one run at a time per --out (a second one stops here, having written nothing)
        cache = ModelCache(cfg)
        install()
        with untouched_on_failure(out, cfg):
            return _generate(
                cfg, out, scene_ids, cache, progress, log, write_instance_ids, progress_lines, save_blend
            )


def _generate(
    cfg: Config,
    out: Path,
    scene_ids: range,
    cache: ModelCache,
    progress: bool,
    log,
    write_instance_ids: bool,
    progress_lines: bool | None,
    save_blend: Path | None,
) -> dict:
    from .devices import resolve_device
    from .preflight import preflight
    from .scene_stages import render_scene

    resolve_device(cfg.render.device, log)  # a named GPU backend that is absent stops here, before any write
    preflight(cfg, cache, out)
    check_resumable(out, cfg, scene_ids)  # before the first write (clearing a killed run's temporary files)
    if not is_worker():  # a --workers child: its siblings may be writing there right now
        clear_stale_tmp(out)
    prepare_output(out, cfg, cache, log, scene_ids)
    split_dir(out, cfg).mkdir(exist_ok=True)
    todo = [s for s in scene_ids if not is_complete(out, cfg, s)]
    n_views = len(todo) * cfg.dataset.views_per_scene - count_done_views(out, cfg, todo)  # partials count
    if save_blend is not None and not todo:
        log(f"--save-blend {save_blend}: not written, every scene is complete (nothing is built)")
    log(
        f"generate: {len(scene_ids)} scenes ({len(scene_ids) - len(todo)} already complete), "
        f"{n_views} views to render at {cfg.camera.width}x{cfg.camera.height}, {cfg.render.samples} samples -> {out}"
    )
    totals: dict[str, float] = {}
    t_start = time.perf_counter()
    bar = None
    if progress and n_views:
        from tqdm import tqdm

        bar = tqdm(total=n_views, unit="img", file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
    done = [0]
    from .operators_view import ProgressLines

    # one line per finished view for farm logs; the CLI turns it on (--quiet, or stdout not a terminal)
    lines = ProgressLines(n_views, enabled=bool(progress_lines))

    def on_view(scene_id, im):
        done[0] += 1
        lines.view_done(scene_id, im)
        if bar is not None:
            el = time.perf_counter() - t_start
            bar.set_postfix_str(f"{60 * done[0] / max(el, 1e-9):.1f} img/min")
            bar.update(1)

    try:
        for s in todo:
            tim = render_scene(
                cfg,
                out,
                s,
                cache,
                on_view=on_view,
                write_instance_ids=write_instance_ids,
                save_blend=save_blend,
            )
            save_blend = None  # only the first scene built in this run
            for k, v in tim.items():
                totals[k] = totals.get(k, 0.0) + v
            if bar is not None:
                bar.update(0)
    finally:
        if bar is not None:
            bar.close()
    el = time.perf_counter() - t_start
    from bop.targets import is_test_split, write_test_targets

    if is_test_split(cfg.dataset.split):
        n19, _ = write_test_targets(out, cfg.dataset.split)
        log(f"generate: test targets for the scenes in {out} ({n19} BOP19 targets)")
    if done[0]:
        log(
            f"generate: {done[0]} images in {el:.1f} s ({60 * done[0] / el:.1f} images/min); "
            + ", ".join(f"{k} {v:.1f} s" for k, v in totals.items() if k != "physics_frames")
        )
    else:
        log("generate: nothing to do, every scene is complete")
    return {"images": done[0], "seconds": el, "timings": totals}


def generate_workers(
    cfg: Config, out: Path, scene_ids: range, workers: int, progress: bool = True, log=print
) -> int:
    """N processes (one bpy each), contiguous scene ranges, render threads split between them."""
    out = Path(out)
    if len(scene_ids) == 0:  # an empty shard: nothing to render, nothing to start
        generate(cfg, out, scene_ids, progress=False, log=log)
        return 0
    with locked(out, log):
        return _generate_workers(cfg, out, scene_ids, workers, progress, log)


def _generate_workers(cfg: Config, out: Path, scene_ids: range, workers: int, progress: bool, log) -> int:
    import subprocess

    from .preflight import preflight

    cache = ModelCache(cfg)
    preflight(cfg, cache, out)
    check_resumable(out, cfg, scene_ids)
    clear_stale_tmp(out)  # before any worker starts (the workers leave the shared folders alone)
    prepare_output(out, cfg, cache, log, scene_ids)
    n = min(workers, len(scene_ids))
    threads = (
        max(1, (os.cpu_count() or 2) // n) if not cfg.render.threads else max(1, cfg.render.threads // n)
    )
    cfg_path = write_resolved_config(cfg, out / WORKER_CONFIG)
    ids = list(scene_ids)
    procs = []
    for i in range(n):
        lo, hi = len(ids) * i // n, len(ids) * (i + 1) // n
        if lo == hi:
            continue
        procs.append(
            subprocess.Popen(
                worker_command(cfg_path, out, ids[lo], ids[hi - 1] + 1, threads),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
                env={**os.environ, WORKER_ENV: "1", HELD_ENV: "1"},
            )
        )
    total = len(ids) * cfg.dataset.views_per_scene
    log(f"generate: {len(procs)} workers x {threads} render threads over scenes {ids[0]}..{ids[-1]}")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=total,
            unit="img",
            file=sys.stderr,
            dynamic_ncols=True,
            initial=count_done_views(out, cfg, ids),
        )
    t0 = time.perf_counter()
    try:
        while any(p.poll() is None for p in procs):
            time.sleep(1.0)
            if bar is not None:
                bar.n = count_done_views(out, cfg, ids)
                bar.refresh()
    finally:
        for p in procs:  # interrupted: stop the workers too (each resumes on the next run)
            if p.poll() is None:
                p.terminate()
        for p in procs:
            p.wait()
        if bar is not None:
            bar.n = count_done_views(out, cfg, ids)
            bar.close()
    bad = []
    for p in procs:
        assert p.stderr is not None  # started with stderr=PIPE
        if p.returncode != 0:
            bad.append((p.returncode, p.stderr.read()[-1500:]))
    if bad:
        raise UserError("a worker failed (re-run the same command to resume):\n" + bad[0][1])
    el = time.perf_counter() - t0
    log(
        f"generate: {total} images with {len(procs)} workers in {el:.1f} s ({60 * total / max(el, 1e-9):.1f} images/min)"
    )
    return 0


def generate_dask(
    cfg: Config, out: Path, scene_ids: range, address: str, scenes_per_task: int, local_workers: int
) -> int:
    """Scene ranges as Dask tasks, then a merge into ``out`` (see executors.py)."""
    from .executors import run_dask
    from .preflight import preflight

    preflight(cfg, ModelCache(cfg), Path(out))
    return 0 if run_dask(cfg, Path(out), scene_ids, address, scenes_per_task, max(local_workers, 1)) else 1
