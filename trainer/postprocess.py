"""Post-processing: score threshold, top-k and class-aware NMS (numpy; no torchvision needed).

The IoU threshold defaults to 0.65 (YOLOX's): strawberries touching each other have low box IoU, so a
low threshold would make neighbours suppress each other.

``fuse``: each kept detection's pose becomes the score-weighted mean over the candidates it suppressed
(same class, box IoU above the NMS threshold) and itself: the translation as the weighted mean, the
rotation as the weighted chordal mean (projected back onto SO(3) with an SVD) over the candidates within
``fuse_max_deg`` of the kept rotation, so a flipped neighbour does not drag it. Box and score stay the
kept anchor's. Neighbouring anchors of one object estimate its pose with partly independent errors.
"""

from __future__ import annotations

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


def _iou_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of each box of a (k, 4) with each of b (n, 4), x1 y1 x2 y2."""
    w = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    h = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = w * h
    area = lambda x: np.clip(x[:, 2] - x[:, 0], 0, None) * np.clip(x[:, 3] - x[:, 1], 0, None)  # noqa: E731
    return inter / (area(a)[:, None] + area(b)[None, :] - inter + 1e-9)


def fuse_pose(R_keep: np.ndarray, Rs: np.ndarray, ts: np.ndarray, w: np.ndarray, max_deg: float = 45.0):
    """Score-weighted pose of a cluster: mean translation; chordal mean of the rotations within max_deg of
    R_keep (R_keep itself always counts), projected onto SO(3)."""
    w = np.asarray(w, np.float64)
    t = (w[:, None] * ts).sum(0) / w.sum()
    cos = (np.einsum("ij,nij->n", R_keep, Rs) - 1.0) / 2.0  # cos of the angle of R_keep^T R_n
    near = cos >= np.cos(np.deg2rad(max_deg)) - 1e-9
    M = (w[near, None, None] * Rs[near]).sum(0) if near.any() else R_keep
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt, t


def postprocess(boxes, scores, cls_id, R, t, conf: float = 0.25, iou_thr: float = 0.65, max_det: int = 100,
                pre_nms: int = 1000, fuse: bool = False, fuse_max_deg: float = 45.0) -> list[dict]:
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
    dets = [{"box": boxes[i], "score": float(scores[i]), "cls": int(cls_id[i]), "R": R[i], "t": t[i]} for i in idx]
    if fuse and dets:
        iou = _iou_rows(boxes[idx], b)
        for d, k, row in zip(dets, keep, iou, strict=True):
            m = (row > iou_thr) & (c == c[k])
            m[k] = True
            d["R"], d["t"] = fuse_pose(R[sel[k]], R[sel[m]], t[sel[m]], s[m], fuse_max_deg)
    return dets
