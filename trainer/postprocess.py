"""Post-processing: score threshold, top-k and class-aware NMS (numpy; no torchvision needed).

The IoU threshold defaults to 0.65 (YOLOX's): strawberries touching each other have low box IoU, so a
low threshold would make neighbours suppress each other.
"""

from __future__ import annotations

import numpy as np


def nms(boxes: np.ndarray, scores: np.ndarray, iou_thr: float) -> np.ndarray:
    """Greedy NMS; returns kept indices in descending score order."""
    order = np.argsort(-scores, kind="stable")
    boxes = boxes[order]
    x1, y1, x2, y2 = boxes.T
    area = np.maximum(x2 - x1, 0) * np.maximum(y2 - y1, 0)
    alive = np.ones(len(order), bool)
    keep = []
    for i in range(len(order)):
        if not alive[i]:
            continue
        keep.append(order[i])
        xx1 = np.maximum(x1[i], x1[i + 1:])
        yy1 = np.maximum(y1[i], y1[i + 1:])
        xx2 = np.minimum(x2[i], x2[i + 1:])
        yy2 = np.minimum(y2[i], y2[i + 1:])
        inter = np.maximum(xx2 - xx1, 0) * np.maximum(yy2 - yy1, 0)
        iou = inter / (area[i] + area[i + 1:] - inter + 1e-9)
        alive[i + 1:] &= iou <= iou_thr
    return np.array(keep, dtype=np.int64)


def postprocess(boxes, scores, cls_id, R, t, conf: float = 0.25, iou_thr: float = 0.65, max_det: int = 100,
                pre_nms: int = 1000) -> list[dict]:
    """One image's decoded anchors (numpy) -> detections sorted by score."""
    sel = np.flatnonzero(scores >= conf)
    if len(sel) > pre_nms:
        sel = sel[np.argsort(-scores[sel])[:pre_nms]]
    if len(sel) == 0:
        return []
    b, s, c = boxes[sel], scores[sel], cls_id[sel]
    # class-aware: offset boxes per class so classes never suppress each other
    off = c[:, None].astype(np.float64) * 1e5
    keep = nms(b + off, s, iou_thr)[:max_det]
    idx = sel[keep]
    return [{"box": boxes[i], "score": float(scores[i]), "cls": int(cls_id[i]), "R": R[i], "t": t[i]} for i in idx]
