"""Evaluation against BOP ground truth: ADD-S recall, rotation and translation errors, detection P/R.

Predictions use the BOP challenge CSV format: ``scene_id,im_id,obj_id,score,R,t,time`` with R as nine
space-separated numbers (row-major) and t as three (mm). Matching is one-to-one per image (Hungarian on
ADD-S distance over the ground truths, whatever their number), so many strawberries per image are fine;
a prediction counts as a detection when its ADD-S is within ``match_thr`` diameters.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from .data import list_images, model_points
from .geometry import rotation_error_deg, rotation_error_sym_deg

THRESHOLDS = (0.1, 0.2, 0.3, 0.4, 0.5)
CSV_HEADER = ["scene_id", "im_id", "obj_id", "score", "R", "t", "time"]


def write_predictions_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_HEADER)
        for r in rows:
            w.writerow([r["scene_id"], r["im_id"], r["obj_id"], f"{r['score']:.6f}",
                        " ".join(f"{x:.8f}" for x in np.asarray(r["R"]).ravel()),
                        " ".join(f"{x:.4f}" for x in np.asarray(r["t"]).ravel()), f"{r.get('time', -1):.6f}"])


def read_predictions_csv(path: Path) -> list[dict]:
    from bop.errors import UserError

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: predictions file does not exist")
    rows = []
    with open(path) as f:
        reader = csv.DictReader(f)
        missing = [c for c in CSV_HEADER[:6] if c not in (reader.fieldnames or [])]
        if missing:
            raise UserError(f"{path}: missing columns {missing}; BOP CSV needs {','.join(CSV_HEADER)}")
        for i, r in enumerate(reader, start=2):
            try:
                R = np.array([float(x) for x in r["R"].split()]).reshape(3, 3)
                t = np.array([float(x) for x in r["t"].split()]).reshape(3)
                rows.append({"scene_id": int(r["scene_id"]), "im_id": int(r["im_id"]), "obj_id": int(r["obj_id"]),
                             "score": float(r["score"]), "R": R, "t": t, "time": float(r.get("time") or -1)})
            except ValueError as e:
                raise UserError(f"{path}: line {i}: {e}") from None
    return rows


def _adds(P, R1, t1, R2, t2):
    """ADD-S: mean distance from each transformed ground-truth point to the closest predicted one."""
    a = P @ R1.T + t1
    b = P @ R2.T + t2
    return float(cKDTree(b).query(a)[0].mean())


def evaluate(root: Path, split: str, predictions: list[dict], min_visib: float = 0.1, match_thr: float = 0.5,
             scenes=None) -> dict:
    recs = list_images(root, split, scenes=scenes, min_visib=min_visib)
    obj_ids = sorted({i["obj_id"] for r in recs for i in r["instances"]})
    pts, diam, _ = model_points(root, obj_ids, n=512)
    oi = {o: k for k, o in enumerate(obj_ids)}
    by_img = defaultdict(list)
    for p in predictions:
        by_img[(p["scene_id"], p["im_id"])].append(p)
    n_gt = n_pred = n_tp = 0
    hits = {th: 0 for th in THRESHOLDS}
    rot_e, rot_es, tra_e = [], [], []
    per_stage = defaultdict(lambda: {"n": 0, **{f"{th}": 0 for th in THRESHOLDS}})
    times = []
    for r in recs:
        gts = [g for g in r["instances"] if g["keep"]]
        preds = by_img.get((r["scene_id"], r["im_id"]), [])
        n_gt += len(gts)
        n_pred += len(preds)
        times += [p["time"] for p in preds[:1] if p["time"] >= 0]
        for g in gts:
            if g["ripeness_stage"]:
                per_stage[g["ripeness_stage"]]["n"] += 1
        if not gts or not preds:
            continue
        C = np.zeros((len(gts), len(preds)))
        for i, g in enumerate(gts):
            k = oi[g["obj_id"]]
            for j, p in enumerate(preds):
                C[i, j] = _adds(pts[k], g["R"], g["t"], p["R"], p["t"]) / diam[k]
        gi, pj = linear_sum_assignment(C)
        for i, j in zip(gi, pj, strict=True):
            e = C[i, j]
            if e > match_thr:
                continue
            n_tp += 1
            g, p = gts[i], preds[j]
            for th in THRESHOLDS:
                if e <= th:
                    hits[th] += 1
                    if g["ripeness_stage"]:
                        per_stage[g["ripeness_stage"]][f"{th}"] += 1
            rot_e.append(rotation_error_deg(g["R"], p["R"]))
            rot_es.append(rotation_error_sym_deg(g["R"], p["R"]))
            tra_e.append(float(np.linalg.norm(g["t"] - p["t"])))
    res = {
        "images": len(recs), "ground_truths": n_gt, "predictions": n_pred, "matched": n_tp,
        "adds_recall": [hits[th] / max(n_gt, 1) for th in THRESHOLDS], "adds_thresholds": list(THRESHOLDS),
        "rotation_error_deg_mean": float(np.mean(rot_e)) if rot_e else None,
        "rotation_error_sym_deg_mean": float(np.mean(rot_es)) if rot_es else None,
        "translation_error_mm_mean": float(np.mean(tra_e)) if tra_e else None,
        "detection_precision": n_tp / max(n_pred, 1), "detection_recall": n_tp / max(n_gt, 1),
        "per_ripeness": {s: {"n": v["n"], "adds_recall": [v[f"{th}"] / max(v["n"], 1) for th in THRESHOLDS]}
                         for s, v in sorted(per_stage.items())},
        "time_per_image_s": float(np.mean(times)) if times else None,
    }
    return res


def format_table(res: dict) -> str:
    def f(x, nd=2):
        return "n/a" if x is None else f"{x:.{nd}f}"

    lines = ["| ADD-S@0.1d | @0.2d | @0.3d | @0.4d | @0.5d | rot. err. (deg) | rot. err. sym. (deg) | transl. err. (mm) "
             "| det. P | det. R |", "|" + "---|" * 10]
    a = res["adds_recall"]
    lines.append(f"| {a[0]:.4f} | {a[1]:.4f} | {a[2]:.4f} | {a[3]:.4f} | {a[4]:.4f} | {f(res['rotation_error_deg_mean'])} "
                 f"| {f(res['rotation_error_sym_deg_mean'])} | {f(res['translation_error_mm_mean'])} "
                 f"| {res['detection_precision']:.3f} | {res['detection_recall']:.3f} |")
    if res["per_ripeness"]:
        lines.append("")
        lines.append("| ripeness | n | ADD-S@0.1d | @0.3d | @0.5d |")
        lines.append("|---|---|---|---|---|")
        for s, v in res["per_ripeness"].items():
            r = v["adds_recall"]
            lines.append(f"| {s} | {v['n']} | {r[0]:.4f} | {r[2]:.4f} | {r[4]:.4f} |")
    lines.append(f"\n{res['images']} images, {res['ground_truths']} ground truths, {res['predictions']} predictions, "
                 f"{res['matched']} matched")
    return "\n".join(lines)


def save_json(path: Path, res: dict) -> None:
    Path(path).write_text(json.dumps(res, indent=2) + "\n")
