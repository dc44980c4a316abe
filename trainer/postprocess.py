"""Post-processing: score threshold, top-k and class-aware NMS (numpy; no torchvision needed).

The IoU threshold defaults to 0.65 (YOLOX's): strawberries touching each other have low box IoU, so a
low threshold would make neighbours suppress each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def nms(boxes: np.ndarray, scores: np.ndarray, iou_thr: float) -> np.ndarray:
    """Greedy NMS; returns kept indices in descending score order.

    The pairwise IoU matrix is computed once (candidates are few after the score threshold), so the
    greedy pass is one boolean row operation per kept box.
    """
    order = np.argsort(-scores, kind="stable")
    x1, y1, x2, y2 = boxes[order].T
    area = np.maximum(x2 - x1, 0) * np.maximum(y2 - y1, 0)
    w = np.minimum(x2[:, None], x2[None]) - np.maximum(x1[:, None], x1[None])  # 2-D broadcasts: ~10x faster
    h = np.minimum(y2[:, None], y2[None]) - np.maximum(y1[:, None], y1[None])  # than (n, n, 2) ones
    np.maximum(w, 0, out=w)
    np.maximum(h, 0, out=h)
    inter = w * h
    over = inter > iou_thr * (area[:, None] + area[None, :] - inter + 1e-9)
    n = len(order)
    alive = np.ones(n, bool)
    keep = []
    for i in range(n):
        if alive[i]:
            keep.append(i)
            alive &= ~over[i]
    return order[np.array(keep, dtype=np.int64)]


@dataclass(frozen=True)
class Thresholds:
    """What post-processing keeps: anchors scoring at least ``conf``, the ``pre_nms`` best of them into a
    class-aware NMS at box IoU ``iou``, then at most ``max_det`` detections."""

    conf: float = 0.25
    iou: float = 0.65
    max_det: int = 100
    pre_nms: int = 1000


def postprocess(boxes, scores, cls_id, R, t, thresholds: Thresholds | None = None) -> list[dict]:
    """One image's decoded anchors (numpy) -> detections sorted by score: dicts of box, score, cls, R and t."""
    th = thresholds if thresholds is not None else Thresholds()
    sel = np.flatnonzero(scores >= th.conf)
    if len(sel) > th.pre_nms:
        sel = sel[np.argsort(-scores[sel])[: th.pre_nms]]
    if len(sel) == 0:
        return []
    b, s, c = boxes[sel], scores[sel], cls_id[sel]
    # class-aware: offset boxes per class so classes never suppress each other
    off = c[:, None].astype(np.float64) * 1e5
    keep = nms(b + off, s, th.iou)[: th.max_det]
    idx = sel[keep]
    return [
        {"box": boxes[i], "score": float(scores[i]), "cls": int(cls_id[i]), "R": R[i], "t": t[i]} for i in idx
    ]
