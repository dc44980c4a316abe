"""Evaluation against BOP ground truth, matched as bop_toolkit's ``eval_bop19_pose`` does.

Predictions are BOP challenge CSV rows (``bop/results.py``). Matching (``bop/metrics.py``): per image and
per object id, estimates greedy by decreasing score, each to the unmatched ground truth of the same id
with the lowest error below the threshold; ground truths with visib_fract >= 0.1 are the targets (BOP19).
``class_agnostic`` pools all ids ("strawberry of any variant", an extra score named as such). Both modes
are always computed and written to the JSON (``modes``); the top level holds the requested one.

Reported: ADD-S recall at 0.1-0.5 d (the paper's metric; a threshold gives its own matching, as in
bop_toolkit), the recall of bop_toolkit's AD error (ADD, or ADD-S for objects declared symmetric), and the
mean errors (full rotation error as the paper defines it, the symmetry-aware rotation error: the minimum
over the symmetries the object declares, the axis error, translation and its depth part) over two sets side by
side: ``matched`` (ground truths matched at ADD-S < 0.5 d) and ``estimated`` (every target that got an
estimate: the same greedy matching without a threshold), overall and per object id.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bop import metrics as M
from bop.results import read_bop_results, write_bop_results
from common.errors import UserError

from .data import list_images, model_points, read_models_info

THRESHOLDS = (0.1, 0.2, 0.3, 0.4, 0.5)
MATCH_THR = 0.5
ERR_KEYS = (
    "rotation_error_deg",
    "rotation_error_sym_deg",
    "axis_error_deg",
    "translation_error_mm",
    "depth_error_mm",
    "adds_d",
)


def write_predictions_csv(path: Path, rows: list[dict]) -> None:
    """Write predictions as a BOP results CSV (:func:`bop.results.write_bop_results`): one row per dict with
    scene_id, im_id, obj_id, score, R, t (mm) and time (s)."""
    write_bop_results(path, rows)


def read_predictions_csv(path: Path) -> list[dict]:
    """Read a BOP results CSV into one dict per row (:func:`bop.results.read_bop_results`); raises UserError
    naming the file and line for a bad one."""
    return read_bop_results(path)


def _means(errs: list[dict]) -> dict:
    out = {"n": len(errs), "axis_flips": sum(e["axis_error_deg"] > 90.0 for e in errs)}  # axis pointing away
    for k in ERR_KEYS:
        v = [e[k] for e in errs]
        out[f"{k}_mean"] = float(np.mean(v)) if v else None
        out[f"{k}_median"] = float(np.median(v)) if v else None
    return out


@dataclass(frozen=True)
class _Objects:
    """The scored objects: model points ``pts`` and diameters ``diam`` by object index ``oi`` (obj_id ->
    index), the obj_ids declared symmetric and the models_info entries (for the symmetry-aware error)."""

    pts: np.ndarray
    diam: np.ndarray
    oi: dict
    sym_ids: set
    info: dict


def _per_threshold() -> dict:
    return {th: 0 for th in THRESHOLDS}


@dataclass
class _Tally:
    """What the scoring counts over the images: targets, estimates, matches per threshold (ADD-S and AD),
    per object and per ripeness stage, and the errors of the matched and the estimated targets."""

    n_gt: int = 0
    n_est: int = 0
    n_tp: int = 0
    hits: dict = field(default_factory=_per_threshold)
    hits_ad: dict = field(default_factory=_per_threshold)
    per_obj_n: dict = field(default_factory=lambda: defaultdict(int))
    per_obj_hits: dict = field(default_factory=lambda: defaultdict(_per_threshold))
    per_stage: dict = field(default_factory=lambda: defaultdict(lambda: {"n": 0, **_per_threshold()}))
    matched: list = field(default_factory=list)
    estimated: list = field(default_factory=list)


def _score(recs, by_img, objs: _Objects, class_agnostic: bool) -> dict:
    """The scores of the estimates ``by_img`` ((scene_id, im_id) -> rows) against the targets of ``recs``,
    matched per object (or class-agnostic): the results dict of one mode of :func:`evaluate`."""
    tally = _Tally()
    for r in recs:
        gts = r["instances"]
        valid = _count_targets(tally, gts)
        ests = by_img.get((r["scene_id"], r["im_id"]), [])
        if not gts or not ests:
            continue
        grp = M.groups(
            [g["obj_id"] for g in gts],
            [e["obj_id"] for e in ests],
            [e["score"] for e in ests],
            valid,
            class_agnostic,
        )
        for ei, gi in grp:
            tally.n_est += len(ei)
            if not len(ei):
                continue
            E = _errors(ests, gts, ei, gi, objs)
            scores = [ests[e]["score"] for e in ei]
            _count_matches(tally, gts, gi, scores, E, valid[gi])
            _collect_errors(tally, (ests, ei), (gts, gi), scores, E, valid[gi], objs.info)
            tally.n_tp += len(M.match_poses(scores, E["adds"], MATCH_THR, valid[gi]))
    return _results(tally)


def _count_targets(tally: _Tally, gts: list[dict]) -> np.ndarray:
    """Count an image's targets (overall, per object, per ripeness stage); returns which ground truths are
    targets."""
    valid = np.array([g["keep_eval"] for g in gts], bool)
    tally.n_gt += int(valid.sum())
    for g in gts:
        if g["keep_eval"]:
            tally.per_obj_n[g["obj_id"]] += 1
            if g["ripeness_stage"]:
                tally.per_stage[g["ripeness_stage"]]["n"] += 1
    return valid


def _errors(ests, gts, ei, gi, objs: _Objects) -> dict:
    """The (len(ei), len(gi)) ADD-S and AD errors in diameters of a group's estimates against its ground
    truths (inf where a ground truth is not a target)."""
    E = {k: np.full((len(ei), len(gi)), np.inf) for k in ("adds", "ad")}
    for a, e in enumerate(ei):
        for b, g in enumerate(gi):
            gt = gts[g]
            if not gt["keep_eval"]:
                continue
            k = objs.oi[gt["obj_id"]]
            est = ests[e]
            s = M.adi(est["R"], est["t"], gt["R"], gt["t"], objs.pts[k]) / objs.diam[k]
            E["adds"][a, b] = s
            E["ad"][a, b] = (
                s
                if gt["obj_id"] in objs.sym_ids
                else (M.add(est["R"], est["t"], gt["R"], gt["t"], objs.pts[k]) / objs.diam[k])
            )
    return E


def _count_matches(tally: _Tally, gts, gi, scores, E: dict, vmask) -> None:
    """Count a group's matches at each threshold: ADD-S overall, per object and per ripeness stage, and AD."""
    for th in THRESHOLDS:
        m = M.match_poses(scores, E["adds"], th, vmask)
        tally.hits[th] += len(m)
        for b in m.values():
            g = gts[gi[b]]
            tally.per_obj_hits[g["obj_id"]][th] += 1
            if g["ripeness_stage"]:
                tally.per_stage[g["ripeness_stage"]][th] += 1
        tally.hits_ad[th] += len(M.match_poses(scores, E["ad"], th, vmask))


def _collect_errors(tally: _Tally, estimates, truths, scores, E: dict, vmask, info) -> None:
    """The pose errors of a group's pairs matched at ADD-S < MATCH_THR (``matched``) and without a threshold
    (``estimated``); ``estimates`` and ``truths`` are (rows, the group's indices into them)."""
    (ests, ei), (gts, gi) = estimates, truths
    for thr, sink in ((MATCH_THR, tally.matched), (np.inf, tally.estimated)):
        for a, b in M.match_poses(scores, E["adds"], thr, vmask).items():
            e, g = ests[ei[a]], gts[gi[b]]
            sink.append(
                {
                    "obj_id": g["obj_id"],
                    "adds_d": float(E["adds"][a, b]),
                    "rotation_error_deg": M.re(e["R"], g["R"]),
                    "rotation_error_sym_deg": M.re_sym(e["R"], g["R"], (info or {}).get(str(g["obj_id"]))),
                    "axis_error_deg": M.axis_error(e["R"], g["R"]),
                    "translation_error_mm": M.te(e["t"], g["t"]),
                    "depth_error_mm": abs(float(e["t"][2]) - float(g["t"][2])),
                }
            )


def _results(t: _Tally) -> dict:
    """The results dict of the counts: recalls, precision, mean errors, per object and per ripeness stage, and
    the older flat keys."""
    n_gt = t.n_gt
    matched, estimated = t.matched, t.estimated
    res = {
        "ground_truths": n_gt,
        "estimates_considered": t.n_est,
        "matched": t.n_tp,
        "adds_recall": [t.hits[th] / max(n_gt, 1) for th in THRESHOLDS],
        "adds_thresholds": list(THRESHOLDS),
        "ad_recall": [t.hits_ad[th] / max(n_gt, 1) for th in THRESHOLDS],
        "detection_precision": t.n_tp / max(t.n_est, 1),
        "detection_recall": t.n_tp / max(n_gt, 1),
        "errors_matched": _means(matched),
        "errors_estimated": _means(estimated),
        "per_object": {
            str(o): {
                "n": t.per_obj_n[o],
                "adds_recall": [t.per_obj_hits[o][th] / max(t.per_obj_n[o], 1) for th in THRESHOLDS],
                "errors_matched": _means([x for x in matched if x["obj_id"] == o]),
                "errors_estimated": _means([x for x in estimated if x["obj_id"] == o]),
            }
            for o in sorted(t.per_obj_n)
        },
        "per_ripeness": {
            s: {"n": v["n"], "adds_recall": [v[th] / max(v["n"], 1) for th in THRESHOLDS]}
            for s, v in sorted(t.per_stage.items())
        },
    }
    # the older flat keys, over matched instances
    em = res["errors_matched"]
    res["rotation_error_deg_mean"] = em["rotation_error_deg_mean"]
    res["rotation_error_sym_deg_mean"] = em["rotation_error_sym_deg_mean"]  # min over declared symmetries
    res["translation_error_mm_mean"] = em["translation_error_mm_mean"]
    return res


def unmatched_rows(recs: list[dict], predictions: list[dict], scenes=None, class_agnostic=False) -> dict:
    """The prediction rows that name no image of ``recs`` (the images scored) or an obj_id that none of their
    ground truths has (any obj_id matches when ``class_agnostic``); rows of scenes left out by ``scenes`` are
    not counted. Returns {"n": how many, "examples": the first five as "scene S image I obj O (why)"}."""
    images = {(r["scene_id"], r["im_id"]) for r in recs}
    objects = {g["obj_id"] for r in recs for g in r["instances"]}
    n, examples = 0, []
    for p in predictions:
        if scenes is not None and p["scene_id"] not in scenes:
            continue
        key = (p["scene_id"], p["im_id"])
        why = (
            "no such image"
            if key not in images
            else None
            if class_agnostic or p["obj_id"] in objects
            else "no such object"
        )
        if why:
            n += 1
            if len(examples) < 5:
                examples.append(f"scene {key[0]} image {key[1]} obj {p['obj_id']} ({why})")
    return {"n": n, "examples": examples}


def unmatched_message(res: dict) -> str | None:
    """One line on the rows of ``res["unmatched_rows"]`` (from :func:`evaluate`), or None when there are none."""
    u = res["unmatched_rows"]
    if not u["n"]:
        return None
    more = f" and {u['n'] - len(u['examples'])} more" if u["n"] > len(u["examples"]) else ""
    return (
        f"{u['n']} of {res['predictions']} prediction rows match no image or object of the dataset "
        f"({'; '.join(u['examples'])}{more})"
    )


def evaluate(
    root: Path,
    split: str,
    predictions: list[dict],
    min_visib: float = M.BOP19_VISIB_MIN,
    scenes=None,
    class_agnostic: bool = False,
) -> dict:
    """Score predictions against the ground truths of a split as bop_toolkit's eval_bop19_pose matches them:
    ADD-S and AD recall at 0.1-0.5 of the diameter, detection precision and recall and the pose errors,
    overall, per object and per ripeness, for the matching asked for (per-object, or class-agnostic with
    ``class_agnostic``; both under ``modes``). Returns the results dict. Raises UserError for obj_id 0
    predictions (a single-class model) without ``class_agnostic``, and what the dataset readers raise for a
    bad dataset."""
    if not class_agnostic and any(int(p["obj_id"]) == 0 for p in predictions):
        raise UserError(
            'predictions with obj_id 0 ("any strawberry": a single-class model) can only be '
            "scored class-agnostic: add --class-agnostic"
        )
    recs = list_images(root, split, scenes=scenes, min_visib=min_visib, need_images=False)
    for r in recs:
        for g in r["instances"]:
            g["keep_eval"] = g["visib_fract"] >= min_visib
    obj_ids = sorted({i["obj_id"] for r in recs for i in r["instances"]})
    pts, diam, _ = model_points(root, obj_ids, n=512)
    _, info = read_models_info(root, obj_ids)
    sym_ids = M.symmetric_obj_ids({str(o): info[str(o)] for o in obj_ids})  # the objects scored here
    oi = {o: k for k, o in enumerate(obj_ids)}
    by_img = defaultdict(list)
    for p in predictions:
        by_img[(p["scene_id"], p["im_id"])].append(p)
    times = [ps[0]["time"] for ps in by_img.values() if ps[0].get("time", -1) >= 0]
    objs = _Objects(pts, diam, oi, sym_ids, info)
    modes = {m: _score(recs, by_img, objs, m == "class_agnostic") for m in ("per_object", "class_agnostic")}
    mode = "class_agnostic" if class_agnostic else "per_object"
    return {
        "images": len(recs),
        "predictions": len(predictions),
        "unmatched_rows": unmatched_rows(recs, predictions, scenes, class_agnostic),
        "matching": mode,
        **modes[mode],
        "symmetric_obj_ids": sorted(sym_ids),
        "min_visib": min_visib,
        "match_threshold_d": MATCH_THR,
        "time_per_image_s": float(np.mean(times)) if times else None,
        "modes": modes,
    }


def format_table(res: dict) -> str:
    """The results of :func:`evaluate` as Markdown text: the recall and detection table, the pose errors
    (matched and estimated, overall and per object), the per-ripeness recalls, and a line of counts."""

    def f(x, nd=2):
        return "n/a" if x is None else f"{x:.{nd}f}"

    a = res["adds_recall"]
    other = "class_agnostic" if res["matching"] == "per_object" else "per_object"
    oa = res["modes"][other]["adds_recall"]
    lines = [
        f"matching: {res['matching']} (bop_toolkit eval_bop19_pose style; targets visib_fract >= "
        f"{res['min_visib']}); {other}: ADD-S@0.1d {oa[0]:.4f}, @0.5d {oa[4]:.4f}",
        "",
        "| ADD-S@0.1d | @0.2d | @0.3d | @0.4d | @0.5d | AD@0.1d | det. P | det. R |",
        "|" + "---|" * 8,
        f"| {a[0]:.4f} | {a[1]:.4f} | {a[2]:.4f} | {a[3]:.4f} | {a[4]:.4f} | {res['ad_recall'][0]:.4f} "
        f"| {res['detection_precision']:.3f} | {res['detection_recall']:.3f} |",
        "",
        "| errors over | n | rot. err. mean (deg) | median | sym.-aware rot. err. mean (deg) | median "
        "| axis err. mean (deg) | median | axis flips (> 90 deg) | transl. err. mean (mm) | median "
        "| depth err. mean (mm) | median |",
        "|" + "---|" * 13,
    ]

    def erow(name, e):
        return (
            f"| {name} | {e['n']} | {f(e['rotation_error_deg_mean'])} | {f(e['rotation_error_deg_median'])} "
            f"| {f(e['rotation_error_sym_deg_mean'])} | {f(e['rotation_error_sym_deg_median'])} "
            f"| {f(e['axis_error_deg_mean'])} | {f(e['axis_error_deg_median'])} | {e['axis_flips']} "
            f"| {f(e['translation_error_mm_mean'])} | {f(e['translation_error_mm_median'])} "
            f"| {f(e['depth_error_mm_mean'])} | {f(e['depth_error_mm_median'])} |"
        )

    rows = [("matched (ADD-S < 0.5 d), all", res["errors_matched"])]
    rows.append(("every target with an estimate, all", res["errors_estimated"]))
    for o, v in res["per_object"].items():
        rows += [(f"matched, obj {o}", v["errors_matched"]), (f"estimated, obj {o}", v["errors_estimated"])]
    shown = [erow(name, e) for name, e in rows if e["n"]]  # a row over no instances has only n/a in it
    lines += shown or ["| (no target has an estimate) | 0 |" + " |" * 11]
    if res["per_ripeness"]:
        lines += ["", "| ripeness | n | ADD-S@0.1d | @0.3d | @0.5d |", "|---|---|---|---|---|"]
        for s, v in res["per_ripeness"].items():
            r = v["adds_recall"]
            lines.append(f"| {s} | {v['n']} | {r[0]:.4f} | {r[2]:.4f} | {r[4]:.4f} |")
    lines.append(
        f"\n{res['images']} images, {res['ground_truths']} targets, {res['predictions']} predictions, "
        f"{res['matched']} matched"
    )
    return "\n".join(lines)


def save_json(path: Path, res: dict) -> None:
    """Write the results of :func:`evaluate` to ``path`` as indented JSON."""
    Path(path).write_text(json.dumps(res, indent=2) + "\n")
