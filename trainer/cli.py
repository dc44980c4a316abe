"""`strawberry-pose`: train, evaluate, predict, export-onnx, benchmark."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bop.errors import UserError


def _size(s):
    try:
        w, h = (int(x) for x in s.lower().split("x"))
    except ValueError:
        raise UserError(f"size must look like 640x480, got {s!r}") from None
    return w, h


def _cmd_train(a):
    from .train import load_train_config, train

    ov = {"model": a.model, "epochs": a.epochs, "batch_size": a.batch_size, "max_steps": a.max_steps,
          "num_workers": a.workers}
    cfg = load_train_config(a.config, ov)
    s = train(Path(a.dataset), Path(a.out), cfg, split=a.split, scenes=a.scenes)
    print(json.dumps(s, indent=2))


def _load(a):
    from .train import load_checkpoint

    model, ck = load_checkpoint(Path(a.weights))
    size = _size(a.input_size) if getattr(a, "input_size", None) else tuple(ck["config"]["input_size"])
    return model, ck, size


def _cmd_predict(a):
    from .evaluate import write_predictions_csv
    from .infer import predict_split

    model, _, size = _load(a)
    rows = predict_split(model, Path(a.dataset), a.split, size, a.conf, a.iou, scenes=a.scenes)
    write_predictions_csv(Path(a.out), rows)
    print(f"wrote {len(rows)} predictions to {a.out}")


def _cmd_evaluate(a):
    from .evaluate import evaluate, format_table, read_predictions_csv, save_json, write_predictions_csv
    from .infer import predict_split

    if bool(a.predictions) == bool(a.weights):
        raise UserError("evaluate needs exactly one of --predictions FILE.csv or --weights FILE.pt")
    if a.predictions:
        preds = read_predictions_csv(Path(a.predictions))
    else:
        model, _, size = _load(a)
        preds = predict_split(model, Path(a.dataset), a.split, size, a.conf, a.iou, scenes=a.scenes)
        if a.save_predictions:
            write_predictions_csv(Path(a.save_predictions), preds)
    res = evaluate(Path(a.dataset), a.split, preds, min_visib=a.min_visib, scenes=a.scenes)
    print(format_table(res))
    if a.json:
        save_json(Path(a.json), res)


def _cmd_export(a):
    from .infer import export_onnx

    model, _, size = _load(a)
    p = export_onnx(model, Path(a.out), size)
    print(f"wrote {p} (inputs: image [N,3,{size[1]},{size[0]}] in 0..1, K [N,3,3])")


def _cmd_benchmark(a):
    from .infer import benchmark, export_onnx
    from .model import PoseNet

    size = _size(a.input_size)
    if a.weights:
        model, _, _ = _load(a)
    else:
        model = PoseNet(a.model, 1)
    onnx = None
    if a.onnx:
        import tempfile

        onnx = export_onnx(model, Path(tempfile.mkdtemp()) / "model.onnx", size)
    res = benchmark(model, size, runs=a.runs, onnx_path=onnx, threads=a.threads, device=a.device)
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2) + "\n")


def build_parser():
    ap = argparse.ArgumentParser(prog="strawberry-pose", description="6D strawberry pose: train and evaluate.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("train", help="train on a BOP dataset")
    p.add_argument("--dataset", required=True)
    p.add_argument("--out", required=True, help="folder for checkpoints and the loss curve")
    p.add_argument("--config", help="trainer YAML (configs/trainer_nano.yaml, ...)")
    p.add_argument("--split", default="train_pbr")
    p.add_argument("--scenes", type=int, nargs="*")
    p.add_argument("--model", choices=("nano", "tiny", "s", "m"))
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--max-steps", type=int)
    p.add_argument("--workers", type=int)
    p.set_defaults(fn=_cmd_train)
    for name, fn, hlp in (("predict", _cmd_predict, "BOP CSV predictions for a split"),
                          ("evaluate", _cmd_evaluate, "ADD-S recall, rotation/translation errors")):
        p = sub.add_parser(name, help=hlp)
        p.add_argument("--dataset", required=True)
        p.add_argument("--split", default="test" if name == "evaluate" else "train_pbr")
        p.add_argument("--scenes", type=int, nargs="*")
        p.add_argument("--weights", required=name == "predict")
        p.add_argument("--input-size")
        p.add_argument("--conf", type=float, default=0.25)
        p.add_argument("--iou", type=float, default=0.65, help="NMS IoU threshold")
        if name == "predict":
            p.add_argument("--out", required=True, help="CSV file")
        else:
            p.add_argument("--predictions", help="BOP CSV file")
            p.add_argument("--save-predictions", help="with --weights: also write the CSV here")
            p.add_argument("--min-visib", type=float, default=0.1)
            p.add_argument("--json", help="write the metrics as JSON here")
        p.set_defaults(fn=fn)
    p = sub.add_parser("export-onnx", help="ONNX graph taking the image and the intrinsics K")
    p.add_argument("--weights", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--input-size")
    p.set_defaults(fn=_cmd_export)
    p = sub.add_parser("benchmark", help="forward and post-processing time per image")
    p.add_argument("--weights")
    p.add_argument("--model", default="s", choices=("nano", "tiny", "s", "m"))
    p.add_argument("--input-size", default="640x480")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--onnx", action="store_true", help="also time ONNX Runtime")
    p.add_argument("--json")
    p.set_defaults(fn=_cmd_benchmark)
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    try:
        a.fn(a)
    except UserError as e:
        print(f"strawberry-pose {a.cmd}: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
