"""`strawberry-pose`: train, evaluate, predict, export-onnx, benchmark."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path

from common.cli import check_path_length, say
from common.errors import UserError, parse_cli


def _say(msg: str) -> None:
    print(msg, file=sys.stderr)


def _split(a, dataset_flag="dataset", split_flag="split") -> str:
    """--split, or the dataset's only split (said on stderr), or an error naming the splits there are."""
    from .data import pick_split

    return pick_split(Path(getattr(a, dataset_flag)), getattr(a, split_flag), _say)


def _size(s, flag="--input-size"):
    from .config import check_input_size

    try:
        w, h = (int(x) for x in s.lower().split("x"))
    except ValueError:
        raise UserError(f"{flag} must look like 640x480 (W x H, multiples of 32), got {s!r}") from None
    return check_input_size((w, h), flag)


# config key -> the train flag that sets it, so that a bad value given on the command line names the flag
TRAIN_FLAGS = {
    "model": "--model",
    "epochs": "--epochs",
    "batch_size": "--batch-size",
    "max_steps": "--max-steps",
    "num_workers": "--workers",
    "val_every": "--val-every",
    "threads": "--threads",
    "cache_images": "--cache-images",
    "input_size": "--input-size",
    "amp": "--no-amp",
    "tensorboard": "--tensorboard",
}


def _cmd_train(a):
    from .config import load_train_config
    from .train import train

    ov = {
        "model": a.model,
        "epochs": a.epochs,
        "batch_size": a.batch_size,
        "max_steps": a.max_steps,
        "num_workers": a.workers,
        "val_every": a.val_every,
        "threads": a.threads,
        "cache_images": a.cache_images,
    }
    if a.input_size:
        ov["input_size"] = list(_size(a.input_size))
    if a.tensorboard:
        ov["tensorboard"] = True
    if a.no_amp:
        ov["amp"] = False
    cfg = load_train_config(a.config, ov, TRAIN_FLAGS)
    check_path_length(Path(a.out), "--out", deepest=64)  # its run files: last.pt, a temporary name, ...
    val_split = _split(a, "val_dataset", "val_split") if a.val_dataset else a.val_split
    s = train(
        Path(a.dataset),
        Path(a.out),
        cfg,
        split=a.split,
        scenes=a.scenes,
        resume=a.resume,
        overwrite=a.overwrite,
        device=a.device,
        val_dataset=Path(a.val_dataset) if a.val_dataset else None,
        val_split=val_split or "test",
        val_scenes=a.val_scenes,
        args={k: v for k, v in vars(a).items() if k != "fn"},
    )
    print(json.dumps(s, indent=2))


def _predict_split(a, split: str, device) -> tuple[list, dict]:
    """The checkpoint ``a.weights``'s predictions on ``split`` of ``a.dataset`` (``a.scenes``, the thresholds
    ``a.conf`` and ``a.iou``) as :func:`trainer.infer.predict_split`'s rows, and the checkpoint."""
    from .infer import predict_split
    from .postprocess import Thresholds

    model, ck, size = _load(a)
    rows = predict_split(
        model,
        Path(a.dataset),
        split,
        size,
        Thresholds(a.conf, a.iou),
        scenes=a.scenes,
        obj_ids=_class_obj_ids(ck),
        device=device,
    )
    return rows, ck


def _load(a):
    from .checkpoint import checkpoint_input_size, load_checkpoint

    model, ck = load_checkpoint(Path(a.weights))
    size = (
        _size(a.input_size) if getattr(a, "input_size", None) else checkpoint_input_size(ck, Path(a.weights))
    )
    return model, ck, size


def _single_class(ck) -> bool:
    return ck.get("config", {}).get("classes", "per_object") == "single"


def _class_obj_ids(ck) -> list[int]:
    from .checkpoint import checkpoint_class_obj_ids

    return checkpoint_class_obj_ids(ck)


@contextlib.contextmanager
def _writing(p: Path):
    """Writes of one output file: an OSError (a read-only or full disk) is a UserError naming the file (a failed
    write() names none itself), and a file this write created is removed rather than left half-written."""
    from .checkpoint import os_error_text

    p = Path(p)
    existed = p.exists()
    try:
        yield
    except OSError as e:
        if not existed:
            with contextlib.suppress(OSError):
                p.unlink()
        raise UserError(f"{p}: cannot write ({os_error_text(e)})") from None


def _check_out_file(p: Path, flag="--out"):
    check_path_length(p, flag)
    if p.is_dir():
        raise UserError(f"{flag} {p}: is a folder; give a file name")
    if not p.parent.is_dir():
        raise UserError(f"{flag} {p}: folder {p.parent} does not exist")


def _fraction(a, *names):
    """--conf, --iou, --min-visib: finite numbers in [0, 1] (a NaN threshold silently kept nothing)."""
    for n in names:
        v = getattr(a, n)
        if not (math.isfinite(v) and 0 <= v <= 1):
            raise UserError(f"--{n.replace('_', '-')} must be a number in [0, 1], got {v}")


def _cmd_predict(a):
    from .train import resolve_device

    if bool(a.source) == bool(a.dataset):
        raise UserError(
            "predict needs exactly one of --dataset DIR (a BOP split) or --source IMAGE_OR_FOLDER"
        )
    _fraction(a, "conf", "iou")
    _set_threads(a.threads)
    out = Path(a.out)
    check_path_length(out, "--out", deepest=64)  # with --source: a folder of drawn images
    dev = resolve_device(a.device)
    if a.dataset:
        _predict_dataset(a, out, dev)
    else:
        _predict_source(a, out, dev)


def _predict_dataset(a, out: Path, dev) -> None:
    """predict --dataset: the split's predictions as a BOP CSV at ``out``."""
    from .evaluate import write_predictions_csv

    _check_out_file(out)
    rows, _ = _predict_split(a, _split(a), dev)
    with _writing(out):
        write_predictions_csv(out, rows)
    print(f"wrote {len(rows)} predictions to {out}")


def _predict_source(a, out: Path, dev) -> None:
    """predict --source: the images' detections drawn (NAME_pred.png) and listed (predictions.csv) in the
    folder ``out``."""
    from .infer import predict_records, read_K, source_records
    from .postprocess import Thresholds

    if not a.K:
        raise UserError("--source needs --K (a JSON/text file with cam_K or fx,fy,cx,cy, or 'fx,fy,cx,cy')")
    K = read_K(a.K)
    recs = source_records(a.source, K)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: with --source this is a folder for predictions.csv and drawn images")
    model, ck, size = _load(a)
    rows = predict_records(model, recs, size, _class_obj_ids(ck), Thresholds(a.conf, a.iou), device=dev)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out {out}: cannot create ({e.strerror})") from None
    _draw_detections(recs, rows, K, ck.get("models_info", {}), out)
    lines = ["image,obj_id,score,R,t"] + [
        f"{Path(d['path']).name},{d['obj_id']},{d['score']:.6f},"
        + " ".join(f"{x:.8f}" for x in d["R"].ravel())
        + ","
        + " ".join(f"{x:.4f}" for x in d["t"])
        for d in rows
    ]
    with _writing(out / "predictions.csv"):
        # an image name that is not UTF-8 (bytes of a Linux file name) is written as its bytes
        (out / "predictions.csv").write_text("\n".join(lines) + "\n", errors="surrogateescape")
    print(
        f"wrote {len(rows)} detections for {len(recs)} images to {out}/predictions.csv and {out}/*_pred.png"
    )


def _draw_detections(recs, rows, K, models_info: dict, out: Path) -> None:
    """Each image of ``recs`` with its detections of ``rows`` drawn, as ``out``/NAME_pred.png."""
    import imageio.v3 as iio

    from bop.rgb import read_rgb

    from .infer import draw_detections

    for r in recs:
        dets = [d for d in rows if d["im_id"] == r["im_id"]]
        img = draw_detections(read_rgb(r["path"], exif=r.get("exif", False)), K, dets, models_info)
        with _writing(out / f"{Path(r['path']).stem}_pred.png"):
            iio.imwrite(out / f"{Path(r['path']).stem}_pred.png", img)


def _cmd_evaluate(a):
    from .evaluate import (
        evaluate,
        format_table,
        read_predictions_csv,
        save_json,
        unmatched_message,
        write_predictions_csv,
    )
    from .train import resolve_device

    if bool(a.predictions) == bool(a.weights):
        raise UserError("evaluate needs exactly one of --predictions FILE.csv or --weights FILE.pt")
    _fraction(a, "conf", "iou", "min_visib")
    _set_threads(a.threads)
    if a.json:
        _check_out_file(Path(a.json), "--json")
    split = _split(a)
    if a.predictions:
        preds = read_predictions_csv(Path(a.predictions))
    else:
        preds, ck = _predict_split(a, split, resolve_device(a.device))
        if a.save_predictions:
            _check_out_file(Path(a.save_predictions), "--save-predictions")
            with _writing(Path(a.save_predictions)):
                write_predictions_csv(Path(a.save_predictions), preds)
    agnostic = a.class_agnostic
    if a.weights and _single_class(ck) and not agnostic:
        print(
            "evaluate: a single-class model (config classes: single): class-agnostic matching",
            file=sys.stderr,
        )
        agnostic = True
    res = evaluate(
        Path(a.dataset), split, preds, min_visib=a.min_visib, scenes=a.scenes, class_agnostic=agnostic
    )
    warn = unmatched_message(res)
    if warn and a.strict:
        raise UserError(f"{a.predictions or '--weights'}: {warn}; refused (--strict), nothing written")
    if warn:
        say(f"evaluate: warning: {warn}; they count as estimates of nothing", file=sys.stderr)
    print(format_table(res))
    if a.json:
        with _writing(Path(a.json)):
            save_json(Path(a.json), res)


def _cmd_export(a):
    from .infer import export_onnx

    model, ck, size = _load(a)
    _check_out_file(Path(a.out))
    names = ["strawberry"] if _single_class(ck) else [f"obj_{o:06d}" for o in ck["obj_ids"]]
    meta = {
        "class_names": names,
        "class_obj_ids": _class_obj_ids(ck),
        "obj_ids": ck["obj_ids"],
        "model": ck["size"],
    }
    with _writing(Path(a.out)):
        p = export_onnx(model, Path(a.out), size, metadata=meta)
    print(
        f"wrote {p} (inputs: image [N,3,{size[1]},{size[0]}] in 0..1, K [N,3,3]; metadata: input_size, "
        "K_convention, class_names)"
    )


def _cmd_benchmark(a):
    import tempfile

    from .infer import benchmark, export_onnx
    from .model import PoseNet
    from .train import resolve_device

    size = _size(a.input_size)
    if a.runs < 1:
        raise UserError(f"--runs must be >= 1, got {a.runs}")
    if a.threads is not None and (a.threads < 0 or a.threads > 1024):
        raise UserError(f"--threads must be >= 0 (and at most 1024), got {a.threads}")
    if a.json:
        _check_out_file(Path(a.json), "--json")
    dev = str(resolve_device(a.device))
    if a.weights:
        model, _, _ = _load(a)
    else:
        model = PoseNet(a.model, 1)
    with tempfile.TemporaryDirectory(prefix="strawberry-pose-bench-") as tmp:
        onnx = export_onnx(model, Path(tmp) / "model.onnx", size) if a.onnx else None
        res = benchmark(model, size, runs=a.runs, onnx_path=onnx, threads=a.threads, device=dev)
    if a.json:
        with _writing(Path(a.json)):
            Path(a.json).write_text(json.dumps(res, indent=2) + "\n")


def _set_threads(n):
    """torch's CPU threads for --threads N, or the choice of trainer.threads for 0 / None, said on stderr (a
    negative count is an error naming the flag)."""
    if n is not None and (n < 0 or n > 1024):
        raise UserError(f"--threads must be >= 0 (and at most 1024), got {n}")
    from .threads import set_threads

    set_threads(n or None, 0, _say)


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a flag's default unless it has none (None: "the config's", "all", ...) or the help names it."""

    def _get_help_string(self, action):
        h = action.help or ""
        if (
            action.default is None
            or action.default is argparse.SUPPRESS
            or "default:" in h
            or action.required
        ):
            return h
        return super()._get_help_string(action)


# The command line as tables: each option is (flag, add_argument's keywords), in the order --help lists them.
_MODELS = ("nano", "tiny", "s", "m")
_THREADS_HELP = (
    "torch CPU threads (default 0: one per physical core not kept busy by other work, at least 1; "
    "more threads than free cores wait on each other)"
)
_SCENES = ("--scenes", dict(type=int, nargs="*", metavar="ID", help="only these scene ids (default: all)"))
_DEVICE = ("--device", dict(default="auto", help="auto (CUDA, else MPS, else CPU), cpu, cuda, cuda:N or mps"))
_BOOL = dict(action="store_true")

TRAIN_OPTIONS = (
    ("--dataset", dict(required=True, help="BOP dataset folder (camera.json, models/, the split; with the config's "
                       "data.format webdataset: the models, the images streamed from data.shards)")),
    ("--out", dict(required=True, help="run folder: last.pt, best.pt (by validation; without it a copy of last.pt), "
                   "args.yaml, results.csv, loss curve; must be empty unless --resume or --overwrite")),
    ("--config", dict(help="trainer YAML (configs/trainer_nano.yaml, ...); default: built-in defaults")),
    ("--split", dict(default="train_pbr", help="split folder to train on")),
    _SCENES,
    ("--model", dict(choices=_MODELS, help="model size (overrides the config)")),
    ("--input-size", dict(help="network input WxH, multiples of 32 (overrides the config)")),
    ("--epochs", dict(type=int, help="epochs (overrides the config)")),
    ("--batch-size", dict(type=int, help="images per step (overrides the config)")),
    ("--max-steps", dict(type=int, help="stop after this many steps (overrides the config)")),
    ("--workers", dict(type=int, help="data loader worker processes (config num_workers)")),
    ("--threads", dict(type=int, default=None, help="torch CPU threads (config threads; 0: one per physical core "
                       "left after the loader workers and other work, at least 1)")),
    ("--cache-images", dict(action=argparse.BooleanOptionalAction, default=None, help="decode the training images "
                            "once into memory before the first epoch (config cache_images; W x H x 3 bytes an "
                            "image, refused above 70%% of the available memory)")),
    _DEVICE,
    ("--no-amp", dict(_BOOL, help="no mixed precision on CUDA (AMP is on by default there)")),
    ("--resume", dict(_BOOL, help="continue the run in --out from its last.pt (optimizer, EMA, schedule, epoch); a "
                      "last.pt without that training state (weights only) is refused")),
    ("--overwrite", dict(_BOOL, help="write a new run into a non-empty --out")),
    ("--val-dataset", dict(help="BOP dataset for validation during training (held-out scenes)")),
    ("--val-split", dict(help="split of --val-dataset (default: its only split)")),
    ("--val-scenes", dict(type=int, nargs="*", metavar="ID", help="only these validation scenes")),
    ("--val-every", dict(type=int, help="validate every N epochs, best.pt by ADD-S@0.1d (config val_every)")),
    ("--tensorboard", dict(_BOOL, help="also write TensorBoard scalars (needs the tensorboard package; skipped with "
                           "a note when it is not importable)")),
)  # fmt: skip


def _scoring_options(command: str) -> tuple:
    """The options predict and evaluate share, --dataset required by evaluate and --weights by predict."""
    return (
        ("--dataset", dict(required=command == "evaluate", help="BOP dataset folder")),
        ("--split", dict(help="split folder (default: the dataset's only split; else name one)")),
        _SCENES,
        ("--weights", dict(required=command == "predict", help="checkpoint (.pt) from train")),
        ("--input-size", dict(help="network input WxH (default: the checkpoint's)")),
        ("--conf", dict(type=float, default=0.25, help="score threshold")),
        ("--iou", dict(type=float, default=0.65, help="NMS IoU threshold (class-aware)")),
        _DEVICE,
        ("--threads", dict(type=int, default=0, help=_THREADS_HELP)),
    )


PREDICT_OPTIONS = _scoring_options("predict") + (
    ("--out", dict(required=True, help="CSV file (with --dataset) or a folder (with --source)")),
    ("--source", dict(help="an image or a folder of images (instead of --dataset); needs --K")),
    ("--K", dict(help="intrinsics for --source: JSON file (cam_K or fx/fy/cx/cy), text file of 9 numbers, or "
                 "'fx,fy,cx,cy'")),
)  # fmt: skip

EVALUATE_OPTIONS = _scoring_options("evaluate") + (
    ("--predictions", dict(help="BOP challenge CSV (scene_id,im_id,obj_id,score,R,t,time)")),
    ("--save-predictions", dict(help="with --weights: also write the CSV here")),
    ("--min-visib", dict(type=float, default=0.1, help="targets: visib_fract at least this (BOP19)")),
    ("--class-agnostic", dict(_BOOL, help="headline numbers from matching any estimate to any strawberry, whatever "
                              "its obj_id (both modes are in --json)")),
    ("--json", dict(help="write the metrics as JSON here")),
    ("--strict", dict(_BOOL, help="fail (exit 2) when a predictions row names an image or object the dataset does "
                      "not have")),
)  # fmt: skip

EXPORT_OPTIONS = (
    ("--weights", dict(required=True, help="checkpoint (.pt) from train")),
    ("--out", dict(required=True, help="ONNX file to write")),
    ("--input-size", dict(help="network input WxH (default: the checkpoint's)")),
)

BENCHMARK_OPTIONS = (
    ("--weights", dict(help="checkpoint (default: an untrained --model)")),
    ("--model", dict(default="s", choices=_MODELS, help="model size without --weights")),
    ("--input-size", dict(default="640x480", help="network input WxH")),
    ("--runs", dict(type=int, default=20, help="timed runs")),
    ("--threads", dict(type=int, default=0, help="torch/ORT threads (0: library default)")),
    _DEVICE,
    ("--onnx", dict(_BOOL, help="also time ONNX Runtime")),
    ("--json", dict(help="write the timings as JSON here")),
)

# (name, help, the function that runs it, its options)
COMMANDS = (
    ("train", "train on a BOP dataset", _cmd_train, TRAIN_OPTIONS),
    ("predict", "BOP CSV predictions for a split, or drawn detections for images", _cmd_predict, PREDICT_OPTIONS),
    ("evaluate", "ADD-S recall, rotation/translation errors (bop_toolkit matching)", _cmd_evaluate,
     EVALUATE_OPTIONS),
    ("export-onnx", "ONNX graph taking the image and the intrinsics K", _cmd_export, EXPORT_OPTIONS),
    ("benchmark", "forward and post-processing time per image", _cmd_benchmark, BENCHMARK_OPTIONS),
)  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    """The ``strawberry-pose`` parser: one subcommand per row of COMMANDS, its options from the row's table (no
    abbreviated flags; defaults shown in --help unless the help names them)."""
    fmt = _DefaultsFormatter
    ap = argparse.ArgumentParser(
        prog="strawberry-pose",
        description="6D strawberry pose: train and evaluate.",
        formatter_class=fmt,
        allow_abbrev=False,
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name, hlp, fn, options in COMMANDS:
        p = sub.add_parser(name, allow_abbrev=False, help=hlp, formatter_class=fmt)
        for flag, kw in options:
            p.add_argument(flag, **kw)
        p.set_defaults(fn=fn)
    return ap


def _one_line(text: str) -> str:
    """A message as one printable line: control characters (a newline in a file name) and undecodable bytes of a
    path (surrogates) are written as escapes, so nothing from a dataset starts a line of its own."""
    out = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in str(text))
    return out.encode("utf-8", "backslashreplace").decode("utf-8")


def _error(cmd: str, msg: str) -> int:
    print(_one_line(f"strawberry-pose {cmd}: error: {msg}"), file=sys.stderr)
    return 2


def main(argv=None) -> int:
    """Run one command. Every failure is one line naming the command, with exit 2: a UserError (bad input), and
    an OSError (a read-only or full disk, an unreadable file: the file and the reason), UnicodeError,
    RecursionError or MemoryError escaping a command (a traceback is a defect)."""
    from .checkpoint import os_error_text

    a = parse_cli(build_parser(), argv)  # no abbreviated flags; an unknown flag gets its subcommand's usage
    try:
        a.fn(a)
    except UserError as e:
        return _error(a.cmd, str(e))
    except KeyboardInterrupt:
        print(f"strawberry-pose {a.cmd}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        return _error(a.cmd, os_error_text(e))
    except UnicodeError as e:
        return _error(
            a.cmd,
            f"text or a file name that is not valid {getattr(e, 'encoding', 'text')} "
            f"({type(e).__name__}: {getattr(e, 'reason', e)})",
        )
    except RecursionError:
        return _error(a.cmd, "input nested too deeply to read (RecursionError)")
    except MemoryError:
        return _error(a.cmd, "out of memory (MemoryError); use smaller inputs, --batch-size or --input-size")
    except RuntimeError as e:
        if type(e).__name__ != "OutOfMemoryError":  # torch's CUDA/MPS out of memory: a message, not a defect
            raise
        return _error(
            a.cmd,
            f"out of device memory ({str(e).splitlines()[0][:120]}); use a smaller --batch-size "
            "or --input-size",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
