"""Label assignment (SimOTA) and the losses: detection as YOLOX, pose as in the paper.

Pose terms per positive anchor: ADD(-S) over model points (normalised by the diameter), L1 on rot6d
(symmetry-aware: the target is the ground truth rotated about the model's z axis to the nearest
equivalent of the prediction, so it does not fight ADD-S on a near-symmetric strawberry), OKS on the
projected centre and ARD (absolute relative difference) on the depth. Weights are configurable; 1 for the
pose terms as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from .geometry import align_about_z, matrix_to_rot6d


@dataclass
class LossWeights:
    obj: float = 1.0
    cls: float = 1.0
    iou: float = 5.0  # YOLOX's box weight
    add: float = 1.0
    rot: float = 1.0
    oks: float = 1.0
    ard: float = 1.0
    oks_k: float = 0.1  # OKS falloff, relative to sqrt(box area)
    symmetric_rot: bool = True  # near-symmetry about the model's z axis (strawberries)


def box_iou(a, b):
    """Pairwise IoU of (N, 4) and (M, 4) x1y1x2y2 boxes."""
    lt = torch.max(a[:, None, :2], b[None, :, :2])
    rb = torch.min(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    aa = (a[:, 2:] - a[:, :2]).clamp(min=0).prod(-1)
    ab = (b[:, 2:] - b[:, :2]).clamp(min=0).prod(-1)
    return inter / (aa[:, None] + ab[None, :] - inter + 1e-9)


@torch.no_grad()
def simota(pred_boxes, cls_logits, obj_logits, grid, stride, gt_boxes, gt_cls, radius: float = 2.5, topk: int = 10):
    """SimOTA (YOLOX): dynamic-k matching of anchors to ground truths. Returns (anchor_idx, gt_idx).

    Works with any number of objects per image: each ground truth gets its own dynamic k of anchors;
    an anchor claimed by several is given to the cheapest.
    """
    M = len(gt_boxes)
    A = len(pred_boxes)
    if M == 0:
        return torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long)
    ctr = (grid + 0.5) * stride[:, None]
    g_ctr = (gt_boxes[:, :2] + gt_boxes[:, 2:]) / 2
    in_box = ((ctr[None] > gt_boxes[:, None, :2]) & (ctr[None] < gt_boxes[:, None, 2:])).all(-1)
    r = radius * stride[None, :, None]
    in_ctr = ((ctr[None] > g_ctr[:, None] - r) & (ctr[None] < g_ctr[:, None] + r)).all(-1)
    cand = (in_box | in_ctr).any(0)
    if not cand.any():
        return torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long)
    ci = torch.nonzero(cand).squeeze(1)
    both = (in_box & in_ctr)[:, ci]
    ious = box_iou(gt_boxes, pred_boxes[ci])
    nc = cls_logits.shape[1]
    p = (torch.sigmoid(cls_logits[ci]) * torch.sigmoid(obj_logits[ci])[:, None]).sqrt()
    onehot = F.one_hot(gt_cls.long(), nc).float()
    cls_cost = F.binary_cross_entropy(p[None].expand(M, -1, -1).clamp(1e-6, 1 - 1e-6),
                                      onehot[:, None].expand(-1, len(ci), -1), reduction="none").sum(-1)
    cost = cls_cost + 3.0 * (-torch.log(ious + 1e-8)) + 1e5 * (~both)
    k = torch.clamp(ious.topk(min(topk, len(ci)), 1).values.sum(1).int(), min=1)
    match = torch.zeros_like(cost, dtype=torch.bool)
    for g in range(M):
        idx = cost[g].topk(min(int(k[g]), len(ci)), largest=False).indices
        match[g, idx] = True
    multi = match.sum(0) > 1
    if multi.any():
        best = cost[:, multi].argmin(0)
        match[:, multi] = False
        match[best, torch.nonzero(multi).squeeze(1)] = True
    gi, ai = torch.nonzero(match, as_tuple=True)
    del A
    return ci[ai], gi


def compute_loss(raw, grid, stride, K, targets, valid, points, diameters, symmetric, num_classes: int,
                 w: LossWeights):
    """raw (B, A, D) from PoseNet; targets (B, M, 20) from data.collate. Returns (total, parts dict)."""
    from .model import decode

    B = raw.shape[0]
    boxes, _, _, R_pred, t_pred, uv_pred = decode(raw, grid, stride, K, num_classes)
    obj_logits = raw[..., 4]
    cls_logits = raw[..., 5:5 + num_classes]
    obj_t = torch.zeros_like(obj_logits)
    pos = []
    for b in range(B):
        tg = targets[b][valid[b]]
        if len(tg) == 0:
            continue
        ai, gi = simota(boxes[b].detach(), cls_logits[b].detach(), obj_logits[b].detach(), grid, stride,
                        tg[:, 1:5], tg[:, 0])
        if len(ai) == 0:
            continue
        obj_t[b, ai] = 1.0
        pos.append((b, ai, tg[gi]))
    n_pos = max(sum(len(p[1]) for p in pos), 1)
    loss_obj = F.binary_cross_entropy_with_logits(obj_logits, obj_t, reduction="sum") / n_pos
    zero = raw.sum() * 0.0
    parts = {"obj": loss_obj, "cls": zero, "iou": zero, "add": zero, "rot": zero, "oks": zero, "ard": zero}
    if pos:
        bi = torch.cat([torch.full((len(a),), b, dtype=torch.long) for b, a, _ in pos])
        ai = torch.cat([a for _, a, _ in pos])
        tg = torch.cat([t for _, _, t in pos])
        pb = boxes[bi, ai]
        gb = tg[:, 1:5]
        iou = _paired_iou(pb, gb)
        parts["iou"] = (1 - iou**2).sum() / n_pos
        cls_t = F.one_hot(tg[:, 0].long(), num_classes).float() * iou.detach().clamp(0, 1)[:, None]
        parts["cls"] = F.binary_cross_entropy_with_logits(cls_logits[bi, ai], cls_t, reduction="sum") / n_pos
        oi = tg[:, 19].long().clamp(min=0)
        pose = pose_terms(R_pred[bi, ai], t_pred[bi, ai], uv_pred[bi, ai], tg[:, 5:14].reshape(-1, 3, 3),
                          tg[:, 14:17], tg[:, 17:19], gb, points[oi], diameters[oi], symmetric[oi], w)
        for k, v in pose.items():
            parts[k] = v.sum() / n_pos
    total = (w.obj * parts["obj"] + w.cls * parts["cls"] + w.iou * parts["iou"] + w.add * parts["add"]
             + w.rot * parts["rot"] + w.oks * parts["oks"] + w.ard * parts["ard"])
    return total, {k: float(v.detach()) for k, v in parts.items()} | {"n_pos": n_pos}


def pose_terms(Rp, tp, uvp, R_gt, t_gt, uv_gt, gt_box, P, diam, sym, w: LossWeights) -> dict:
    """Per-instance pose losses (not yet summed): ADD(-S)/diameter, rot6d L1, OKS, ARD."""
    x_gt = P @ R_gt.transpose(1, 2) + t_gt[:, None]
    x_pr = P @ Rp.transpose(1, 2) + tp[:, None]
    add = (x_pr - x_gt).norm(dim=-1).mean(-1)
    if sym.any():
        add = add.clone()
        add[sym] = torch.cdist(x_gt[sym], x_pr[sym]).min(-1).values.mean(-1)
    target_R = align_about_z(R_gt, Rp.detach()) if w.symmetric_rot else R_gt
    rot = (matrix_to_rot6d(Rp) - matrix_to_rot6d(target_R)).abs().mean(-1)
    area = ((gt_box[:, 2] - gt_box[:, 0]) * (gt_box[:, 3] - gt_box[:, 1])).clamp(min=1.0)
    d2 = ((uvp - uv_gt) ** 2).sum(-1)
    oks = 1 - torch.exp(-d2 / (2 * area * w.oks_k**2))
    ard = (tp[:, 2] - t_gt[:, 2]).abs() / t_gt[:, 2].clamp(min=1.0)
    return {"add": add / diam, "rot": rot, "oks": oks, "ard": ard}


def _paired_iou(a, b):
    lt = torch.max(a[:, :2], b[:, :2])
    rb = torch.min(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    return inter / ((a[:, 2:] - a[:, :2]).prod(-1) + (b[:, 2:] - b[:, :2]).prod(-1) - inter + 1e-9)
