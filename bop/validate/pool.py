"""The run: the dataset-level checks, then the scenes' images in this process or spread over a process pool
(Ctrl-C and SIGTERM stop the workers first, see common/pool_signals.py); parts merged in dataset order."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from common.errors import UserError
from common.pool_signals import check_interrupted

from .. import io as bop_io
from ..io import BopFormatError, is_id, read_json
from ..paths import check_dataset
from ..pixel_convention import BOP_OFFSET
from .checks import DATASET_PART, Report, ValidateOptions, Validation
from .images import DatasetInputs, _conclude_pixel_convention
from .models import _Models, check_models
from .scenes import _check_camera, _read_scene_files, _scene_checks, _validate_images, sample_ids


def _models_info(root: Path, opts: ValidateOptions) -> dict:
    """models_info.json as check_models reads it ({} when missing or unreadable; check_models reports why)."""
    p = root / opts.models_sub / "models_info.json"
    try:
        info = read_json(p) if p.is_file() else {}
    except BopFormatError:
        return {}
    return (
        {k: v for k, v in info.items() if is_id(k) and isinstance(v, dict)} if isinstance(info, dict) else {}
    )


def _models_task(root: Path, opts: ValidateOptions) -> Report:
    rep = Report()
    check_models(root, rep, opts)
    return rep


# One context per worker process (set by the pool's initializer): the options and the model cache, so each
# process loads each PLY once. Only worker processes write it.
_WORKER: dict = {}


def _worker_init(
    root: str, opts: ValidateOptions, info: dict, cam_global: dict | None, sampling: tuple
) -> None:
    from common.pool_signals import worker_ignores_sigint

    worker_ignores_sigint()  # Ctrl-C is the parent's: it stops the workers and returns (see common/pool_signals.py)
    _WORKER["inputs"] = DatasetInputs(opts, info, _Models(Path(root), opts.models_sub), cam_global, sampling)


def _images_task(sd: str, ids: list[int]) -> tuple[Report, int]:
    rep = Report()
    files = _read_scene_files(Path(sd), Report())  # read (and reported) once by the parent already
    return rep, _validate_images(Path(sd), ids, files, rep, _WORKER["inputs"])


def _results_or_signal(futs: list, sigs, poll: float = 0.1) -> list | None:
    """The futures' results in order, or None as soon as ``sigs`` recorded a signal (seen within ``poll``
    seconds: the handler only sets a flag, so the wait is not interrupted by it). A worker's error is raised."""
    from concurrent.futures import wait

    out = []
    for f in futs:
        while not wait([f], timeout=poll).done:
            if sigs.caught is not None:
                return None
        if sigs.caught is not None:
            return None
        out.append(f.result())
    return out


def _terminate(ex) -> None:
    """Stop a ProcessPoolExecutor's workers at once (their running chunks are dropped)."""
    if hasattr(ex, "terminate_workers"):  # Python 3.14+
        ex.terminate_workers()
        return
    procs = list((getattr(ex, "_processes", None) or {}).values())  # before shutdown() forgets them
    manager = getattr(ex, "_executor_manager_thread", None)  # the same
    for proc in procs:
        proc.terminate()
    ex.shutdown(wait=False, cancel_futures=True)
    # Let the pool's manager thread finish its teardown (it joins the dead workers and closes its wake-up
    # pipe). Left running, it can close that pipe while the executor's exit hook (``_python_exit``, run
    # as the interpreter exits) writes to it: Python 3.11 checks "closed" and writes without a lock, and
    # prints "Exception ignored ... OSError: [Errno 9] Bad file descriptor" under the interrupt message.
    if manager is not None and manager.is_alive():
        manager.join(timeout=5.0)


@dataclass
class ScenePlan:
    """One scene of the run: its folder, the report of its scene-level checks, its scene files and the ids
    of the images to check."""

    sd: Path
    rep: Report
    files: dict
    ids: list[int]


def _check_run_args(root: Path, opts: ValidateOptions, workers: int) -> None:
    """Refuse a run that cannot start: no dataset folder, a bad --sample or --workers, a path leaving it."""
    if not root.is_dir():
        raise BopFormatError(f"{root}: dataset folder does not exist")
    if not (0.0 < opts.sample <= 1.0):
        raise UserError(f"--sample must be a fraction in (0, 1], got {opts.sample}")
    if workers < 1:
        raise UserError(f"--workers must be at least 1, got {workers}")
    check_dataset(root, opts.split, opts.models_sub)  # nothing outside the dataset is read (bop/paths.py)


def _select_scenes(root: Path, opts: ValidateOptions) -> tuple[list[Path], list[Path], str | None]:
    """(the scene folders to check, misnamed folders, why the split cannot be listed or None). Raises a
    BopFormatError when --scenes names a scene the split does not have (checking nothing must not pass)."""
    err: str | None = None
    try:
        scenes, misnamed = bop_io.list_scene_dirs(root, opts.split)
    except BopFormatError as e:
        err, scenes, misnamed = str(e), [], []
    if opts.scenes:
        want = set(opts.scenes)
        missing = sorted(want - {int(s.name) for s in scenes})
        if missing:
            raise BopFormatError(f"--scenes: scene(s) {missing[:10]} not found in {root / opts.split}")
        scenes = [s for s in scenes if int(s.name) in want]
    return scenes, misnamed, err


def _plan(scenes: list[Path], opts: ValidateOptions) -> tuple[list[ScenePlan], int]:
    """The scene-level checks (cheap: JSON and folder listings) and each scene's sample of image ids; with
    the number of images before sampling."""
    plans = []
    n_total = 0
    for sd in scenes:
        check_interrupted()
        srep = Report()
        files = _read_scene_files(sd, srep)
        ids = _scene_checks(sd, srep, opts, files)
        n_total += len(ids)
        plans.append(ScenePlan(sd, srep, files, sample_ids(ids, opts.sample, opts.seed, int(sd.name))))
    return plans, n_total


def _run_here(root: Path, inputs: DatasetInputs, plans: list[ScenePlan]) -> tuple[Report, list]:
    """(the models report, per scene [(images report, instances)]) computed in this process."""
    models_rep = _models_task(root, inputs.opts)
    image_parts = []
    for p in plans:
        r = Report()
        image_parts.append([(r, _validate_images(p.sd, p.ids, p.files, r, inputs))])
    return models_rep, image_parts


def _run_pool(root: Path, inputs: DatasetInputs, plans: list[ScenePlan], workers: int) -> tuple[Report, list]:
    """As :func:`_run_here`, over a spawn pool of ``workers`` processes: the models check and chunks of 8
    images. Ctrl-C and SIGTERM stop the workers first, then are raised (KeyboardInterrupt, the CLI's SIGTERM
    exception); a worker's error stops the others and is raised."""
    import multiprocessing
    from concurrent.futures import Future, ProcessPoolExecutor

    from common.pool_signals import DeferredSignals, sigint_blocked

    check_interrupted()  # one that came (and was swallowed) before: not into the pool's record
    chunk = 8
    ctx = multiprocessing.get_context("spawn")  # no fork of a threaded parent; the same on every OS
    ex = None
    stopped = False
    sigs = DeferredSignals()  # until the pool is stopped, Ctrl-C and SIGTERM are only recorded (see there)
    with sigs:
        try:
            with sigint_blocked():  # every worker (submit starts them on demand) starts with SIGINT blocked
                ex = ProcessPoolExecutor(
                    workers,
                    mp_context=ctx,
                    initializer=_worker_init,
                    initargs=(str(root), inputs.opts, inputs.info, inputs.cam_global, inputs.sampling),
                )
                futs: list[Future] = [ex.submit(_models_task, root, inputs.opts)]
                n_chunks = [0] * len(plans)
                for k, p in enumerate(plans):
                    for i in range(0, len(p.ids), chunk):
                        futs.append(ex.submit(_images_task, str(p.sd), p.ids[i : i + chunk]))
                        n_chunks[k] += 1
            results = _results_or_signal(futs, sigs)
        except BaseException:  # a worker's error or a killed worker: stop the workers now
            if ex is not None:
                _terminate(ex)
                stopped = True
            if sigs.caught is None:
                raise
            # else: the workers died of the same signal (a SIGTERM to the group); the signal is raised below
        if sigs.caught is not None and ex is not None and not stopped:
            _terminate(ex)  # the one place where a signal stops the run: the workers first, ...
            stopped = True
    if sigs.caught is not None:  # ... then, with the handlers restored, the signal itself
        if ex is not None and not stopped:  # (it came as the handlers were restored)
            _terminate(ex)
        sigs.raise_caught()  # KeyboardInterrupt (the CLI exits 130), the CLI's SIGTERM exception (143)
    assert ex is not None and results is not None  # else an error or a signal was raised above
    ex.shutdown()
    rest = iter(results[1:])
    return results[0], [[next(rest) for _ in range(n)] for n in n_chunks]


def _split_listing(
    ds_rep: Report, root: Path, split: str, scenes: list, misnamed: list, err: str | None
) -> None:
    """Report the split's listing into the dataset part: misnamed folders, an unlistable or empty split."""
    for p in misnamed:  # as every other command refuses them: by name (and not silently skipped)
        ds_rep["structure.files"].fail(bop_io.misnamed_scene(p))
    if err:
        ds_rep["structure.files"].fail(err)
    elif not scenes:
        ds_rep["structure.files"].fail(f"{root / split}: no scene folders ({{scene_id:06d}}/) to check")


def _near_occluded_warning(total: Report, opts: ValidateOptions) -> list[str]:
    """The run-level warning about instances with a surface up to delta in front of them ([] if none)."""
    near = total.near_occluded
    if not near:
        return []
    return [
        f"{len(near)} instance(s) show a surface up to delta ({opts.delta:g} mm) in front of the model at "
        "their visible pixels: an occluder that is not annotated (a leaf lying on a berry) is visible under "
        "BOP's delta test, or the pose is too far; their depth error is not counted as a failure; "
        f"first: {near[0]}"
    ]


def run_validation(root: Path, opts: ValidateOptions | None = None, workers: int = 1) -> Validation:
    """Check the dataset; ``workers`` > 1 spreads the models check and chunks of images over that many
    processes. Parts are merged in dataset order, so the report is the same for any number of workers.
    Returns the Validation; raises BopFormatError, UserError or UnsafePathError for a run that cannot start."""
    opts = opts or ValidateOptions()
    root = Path(root)
    _check_run_args(root, opts, workers)
    t0 = time.perf_counter()
    ds_rep = Report()
    cam_global = _check_camera(root, ds_rep, opts.max_pixels)
    info = _models_info(root, opts)
    scenes, misnamed, scenes_err = _select_scenes(root, opts)
    plans, n_total = _plan(scenes, opts)
    models = _Models(root, opts.models_sub)
    conv, sampling, warnings = _pixel_convention(plans, models, cam_global, opts, ds_rep)
    inputs = DatasetInputs(opts, info, models, cam_global, sampling)
    run = _run_here(root, inputs, plans) if workers == 1 else _run_pool(root, inputs, plans, workers)
    models_rep, image_parts = run
    # dataset order: camera, models, the split listing, then each scene (its files, then its images)
    ds_rep.merge(models_rep)
    _split_listing(ds_rep, root, opts.split, scenes, misnamed, scenes_err)
    parts = {DATASET_PART: ds_rep}
    total = Report()
    total.merge(ds_rep)
    n_img = n_inst = 0
    for p, chunks in zip(plans, image_parts, strict=True):
        for r, n in chunks:
            p.rep.merge(r)
            n_inst += n
        n_img += len(p.ids)
        _conclude_pixel_convention(p.rep)  # per scene: "consistently half a pixel off" is judged per scene
        parts[p.sd.name] = p.rep
        total.merge(p.rep)
    return Validation(
        root=root,
        opts=opts,
        report=total,
        parts=parts,
        scenes=len(scenes),
        images=n_img,
        images_total=n_total,
        instances=n_inst,
        seconds=time.perf_counter() - t0,
        pixel_convention=conv,
        warnings=[*warnings, *_near_occluded_warning(total, opts)],
    )


def _pixel_convention(plans, models: _Models, cam_global: dict | None, opts: ValidateOptions, ds_rep: Report):
    """The dataset's mask sampling convention (bop/pixel_convention.py): (it, the offsets the checks sample
    the masks' and the depth's pixels at, warnings). A named tool's convention is a warning, and the checks
    use it; with ``--strict-pixels`` it fails geometry.pixel_convention and the checks keep bop_toolkit's.
    Masks half a pixel off fail geometry.pixel_convention at any setting."""
    from ..pixel_convention import estimate

    W = H = None
    if cam_global is not None:
        W, H = int(cam_global["width"]), int(cam_global["height"])
    conv = estimate([(p.sd, p.files, p.ids) for p in plans], models, W, H, opts.min_iou, opts.min_px)
    if conv.is_bop:
        return conv, (BOP_OFFSET, BOP_OFFSET), []
    if not conv.accepted:  # half a pixel off: an error at any setting
        ds_rep["geometry.pixel_convention"].fail(conv.message())
        return conv, (BOP_OFFSET, BOP_OFFSET), []
    if opts.strict_pixels:
        ds_rep["geometry.pixel_convention"].fail(
            f"{conv.message()}; --strict-pixels accepts bop_toolkit's "
            "convention only (the masks are checked under it)"
        )
        return conv, (BOP_OFFSET, BOP_OFFSET), []
    return (
        conv,
        (conv.offset, conv.depth_offset),
        [
            f"geometry.pixel_convention: {conv.message()}; masks, pixel counts, boxes and depth are checked under it "
            "(--strict-pixels fails on it)"
        ],
    )
