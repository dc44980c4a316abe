"""Checkpoints: what last.pt and best.pt hold, writing them atomically, reading them back (weights only), and
the training state that --resume continues from."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from common.errors import UserError

from .config import REMOVED, TrainCfg, check_input_size
from .model import PoseNet


def os_error_text(e: OSError) -> str:
    """An OSError in one line: the file it names (both, for a rename) and the system's reason."""
    reason = e.strerror or str(e) or type(e).__name__
    names = [str(f) for f in (e.filename, e.filename2) if f is not None]
    return f"{' -> '.join(names)}: {reason}" if names else reason


def finite_weights(model) -> bool:
    """True when every floating-point tensor of the model's state (weights, BatchNorm statistics) is finite."""
    return all(
        bool(torch.isfinite(v).all()) for v in model.state_dict().values() if v.dtype.is_floating_point
    )


RESUME_KEYS = ("train_model", "optimizer", "step", "epoch")


def _config_diff(was: dict, now: dict) -> list[str]:
    """'key: checkpoint value -> now' for each differing key (loss weights one by one)."""
    out = []
    for k in sorted(set(was) | set(now)):
        a, b = was.get(k), now.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += [
                f"{k}.{x}: {a.get(x)!r} -> {b.get(x)!r}"
                for x in sorted(set(a) | set(b))
                if a.get(x) != b.get(x)
            ]
        elif a != b:
            out.append(f"{k}: {a!r} -> {b!r}")
    return out


def resume_state(p: Path, cfg: TrainCfg, obj_ids, model, opt, ema, scaler):
    """Load the training state of ``p`` (last.pt of the run) into the model, optimizer, EMA and scaler; returns
    (step, start_epoch, best, elapsed seconds). A checkpoint without the training state (best.pt, or weights
    saved without the optimizer) is refused by name: resuming only the weights would restart the schedule and
    the optimizer's momentum while looking like a continued run."""
    ck = load_dict(p)
    missing = [k for k in RESUME_KEYS if k not in ck] + (
        ["ema_updates"] if ema is not None and "ema_updates" not in ck else []
    )
    if missing:
        raise UserError(
            f"--resume: {p} has no training state (missing {', '.join(missing)}): it holds weights only "
            "(like best.pt), which cannot continue a run; start a new --out"
        )

    def same(c):  # threads, workers, validation and where the same images are read from do not change what a
        # step computes; removed keys were off
        return {
            k: v
            for k, v in (c if isinstance(c, dict) else {}).items()
            if k
            not in (
                "threads",
                "num_workers",
                "val_every",
                "tensorboard",
                "channels_last",
                "save_every_s",
                "data",
            )
            and k in TrainCfg.model_fields
        }

    was, now = same(ck.get("config")), same(cfg.record())
    if was != now or ck.get("obj_ids") != obj_ids:
        diff = _config_diff(was, now) if was != now else ["obj_ids (the dataset's objects)"]
        raise UserError(
            f"--resume: {p} was made with another config or dataset ({'; '.join(diff[:4])}"
            f"{'; ...' if len(diff) > 4 else ''}); resume with the same --config and --dataset (or start a new --out)"
        )
    try:
        model.load_state_dict(ck["train_model"])
        opt.load_state_dict(ck["optimizer"])
        if ema is not None:
            ema.model.load_state_dict(ck["model"])
            ema.updates = int(ck["ema_updates"])
        if "scaler" in ck and scaler is not None:
            scaler.load_state_dict(ck["scaler"])
        step, start_epoch, best = int(ck["step"]), int(ck["epoch"]) + 1, float(ck.get("best", -1.0))
        elapsed = float(ck.get("seconds", 0.0))
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError) as e:
        raise UserError(
            f"--resume: {p}: damaged training state ({type(e).__name__}: "
            f"{str(e).splitlines()[0][:150] if str(e) else ''})"
        ) from None
    if step < 0 or start_epoch < 1 or not math.isfinite(elapsed) or not math.isfinite(best):
        raise UserError(f"--resume: {p}: step {step}, epoch {start_epoch - 1} are not a run's position")
    if not finite_weights(model) or (ema is not None and not finite_weights(ema.model)):
        raise UserError(f"--resume: {p}: the weights are not finite (a diverged run); start a new --out")
    return step, start_epoch, best, elapsed


def class_obj_ids(classes: str, obj_ids) -> list[int]:
    """The obj_id reported for each class of the head: the training obj_ids, or [0] ("any variant") for a
    single-class model."""
    return [0] if classes == "single" else list(obj_ids)


def checkpoint_class_obj_ids(ck: dict) -> list[int]:
    """The obj_id reported for each class of a loaded checkpoint's head: :func:`class_obj_ids` of its config's
    ``classes`` (default per_object) and its ``obj_ids``."""
    return class_obj_ids(ck.get("config", {}).get("classes", "per_object"), ck["obj_ids"])


@dataclass(frozen=True)
class RunState:
    """Where a run stands, as a checkpoint records it besides the weights: ``best``, the best validation
    ADD-S@0.1d so far (-1: none), ``seconds`` trained, and for --resume (last.pt) the training state: the
    trained (not EMA) ``train_model``, its ``optimizer``, the ``ema`` (its update count) and the AMP ``scaler``
    (None: a weights-only checkpoint, as best.pt)."""

    best: float = -1.0
    seconds: float = 0.0
    train_model: Any = None
    optimizer: Any = None
    ema: Any = None
    scaler: Any = None


def save_checkpoint(
    path: Path, model, cfg: TrainCfg, obj_ids, epoch, step, models_info=None, run: RunState | None = None
) -> None:
    """Write ``model``'s weights with the config, obj_ids, epoch, step, ``models_info`` entries and ``run``
    (RunState) to ``path``, atomically (a temporary file renamed). Plain tensors and containers only, so
    ``torch.load(weights_only=True)`` reads it back. Raises UserError naming the file when it cannot be
    written (the previous one, if any, kept)."""
    run = run if run is not None else RunState()
    tmp = Path(str(path) + ".tmp")
    ck = {
        "model": model.state_dict(),
        "size": cfg.model,
        "num_classes": 1 if cfg.classes == "single" else len(obj_ids),
        "allocentric": cfg.allocentric,
        "config": cfg.record(),
        "obj_ids": list(obj_ids),
        "epoch": epoch,
        "step": step,
        "best": run.best,
        "seconds": run.seconds,
        "models_info": models_info or {},
    }
    if run.train_model is not None:
        ck["train_model"] = run.train_model.state_dict()
        ck["optimizer"] = run.optimizer.state_dict()
        ck["ema_updates"] = run.ema.updates if run.ema is not None else 0
        if run.scaler is not None:
            ck["scaler"] = run.scaler.state_dict()
    try:
        torch.save(ck, tmp)
        tmp.replace(path)
    except (OSError, RuntimeError) as e:  # torch reports a failed write (a full disk) as a RuntimeError
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        why = os_error_text(e) if isinstance(e, OSError) else str(e).strip().splitlines()[-1][:150]
        raise UserError(
            f"{path}: cannot write the checkpoint ({why}); "
            + ("the previous one is kept" if path.exists() else "nothing was written")
        ) from None


def load_dict(path: Path) -> dict:
    """A checkpoint file loaded with ``torch.load(weights_only=True)`` (no arbitrary pickled objects) and its
    structure checked: keys model, size, num_classes, config and obj_ids; config a mapping, obj_ids a
    non-empty list of ids >= 0, num_classes between 1 and their count. Raises UserError naming the file when
    it is missing, empty, unreadable or not such a checkpoint."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{p}: weights file does not exist")
    if p.stat().st_size == 0:
        raise UserError(f"{p}: weights file is empty (0 bytes)")
    try:
        ck = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # corrupt zip, truncated file, or a pickle that asks for more than tensors
        msg = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
        raise UserError(
            f"{p}: not a readable strawberry-pose checkpoint (loaded with weights_only=True, "
            f"which refuses arbitrary pickled objects): {msg}"
        ) from None
    need = ("model", "size", "num_classes", "config", "obj_ids")
    if not isinstance(ck, dict) or any(k not in ck for k in need):
        raise UserError(f"{p}: not a strawberry-pose checkpoint (needs keys {list(need)})")
    ids = ck["obj_ids"]
    if (
        not isinstance(ck["config"], dict)
        or not isinstance(ids, list)
        or not ids
        or not all(isinstance(o, int) and not isinstance(o, bool) and o >= 0 for o in ids)
        or not isinstance(ck["num_classes"], int)
        or not 1 <= ck["num_classes"] <= max(len(ids), 1)
    ):
        raise UserError(
            f"{p}: damaged strawberry-pose checkpoint (config must be a mapping, obj_ids a list of "
            "ids >= 0, num_classes between 1 and their count)"
        )
    return ck


def checkpoint_input_size(ck: dict, p: Path) -> tuple[int, int]:
    """The input size a checkpoint was trained at (its config's input_size), checked as a config's is."""
    v = ck["config"].get("input_size")
    if not (
        isinstance(v, (list, tuple))
        and len(v) == 2
        and all(isinstance(x, int) and not isinstance(x, bool) for x in v)
    ):
        raise UserError(f"{p}: config.input_size must be [W, H], got {str(v)[:40]}; pass --input-size")
    try:
        return check_input_size(v, "config.input_size")
    except UserError as e:
        raise UserError(f"{p}: {e}") from None


def load_checkpoint(path: Path):
    """(model, checkpoint dict) of a checkpoint file: the :class:`PoseNet` it describes with its weights, in
    eval mode, with the BatchNorm settings it was trained with. Raises UserError naming the file for what
    :func:`load_dict` refuses, a removed head option, weights that do not fit the model, or weights that are
    not finite."""
    p = Path(path)
    ck = load_dict(p)
    c = ck.get("config") or {}  # the BatchNorm eps the weights were trained with (momentum: training only)
    on = [k for k in ("rot_tower", "variant_experts", "box_depth") if c.get(k)]
    if on:
        raise UserError(
            f"{p}: trained with {on[0]}, a head option this version removed ({REMOVED[on[0]]}); "
            "train again without it"
        )
    try:
        model = PoseNet(
            ck["size"],
            int(ck["num_classes"]),
            bool(ck.get("allocentric", False)),
            bn_eps=float(c.get("bn_eps", 1e-3)),
            bn_momentum=float(c.get("bn_momentum", 0.03)),
        )
        model.load_state_dict(ck["model"])
    except (ValueError, RuntimeError, TypeError, KeyError, AttributeError) as e:
        raise UserError(
            f"{p}: weights do not fit the model it names ({str(e).splitlines()[0][:200]})"
        ) from None
    if not finite_weights(model):
        raise UserError(
            f"{p}: the weights are not finite (NaN or inf: a diverged run); use an earlier checkpoint"
        )
    return model.eval(), ck
