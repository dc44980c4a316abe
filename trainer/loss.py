"""Label assignment (SimOTA) and the losses: detection as YOLOX, pose as YOLOX-6D-Pose.

Pose terms per positive anchor, with the scales of the reference implementation
(TexasInstruments/edgeai-yolox, ``yolox/models/yolo_object_pose_head.py``), each a config key:

- ``add``: ADD over model points / diameter; ADD-S for objects declared symmetric in models_info (the
  same objects bop_toolkit and our evaluation treat as symmetric).
- ``rot``: L1 on rot6d, summed over the 6 components (``rot_reduction: sum``, the reference). The target
  is the ground truth, except for objects declared continuously symmetric (turned about the declared axis
  to the equivalent nearest the prediction), so the spin of a non-symmetric berry is supervised and a
  symmetric one's does not fight ADD-S (``symmetric_rot``). Objects with only discrete symmetries get
  ADD-S and the full rot6d target.
- ``axis``: L1 between the predicted and ground-truth model z axes (third column of R), weight
  ``axis``: keeps the berry's axis from flipping even where the rest of the target is relaxed.
- ``oks``: 1 - exp(-d^2 / (4 sigma^2 area)) on the projected centre, weight 5 (reference), sigma 0.05 (the
  reference's 0.026 gives no gradient beyond about a pixel on the 15 px boxes of a small input).
- ``centre``: L1 on the projected centre in stride units, weight 5 (not in the reference): a gradient that
  does not vanish where the OKS's does, a few pixels from the centre.
- ``ard``: depth error relative to depth, |dz| / z (``depth_norm: z``, the default); ``depth_norm: diameter``
  gives the reference's |dz| / diameter (``adds_loss_z``). ``depth_space: log`` measures the error in log depth,
  |ln tz^ - ln tz| * tz (equal to |dz| to first order, then divided as depth_norm says): the depth head
  outputs ln tz, read here before the decoder's bound, so the gradient on that output is tz / z (or
  tz / diameter) at any error and on either side of the bound, where the linear form's (0 beyond the bound)
  vanishes for an anchor whose predicted depth collapsed towards 0 (the default; ``depth_space: linear``, the
  reference, is |dz| itself).
With ``allocentric`` the rotation head predicts R_allo = ray(t)^T R (ray(t) turns the optical axis onto
the object's viewing ray); the decoder turns it back with the predicted centre and K, and the rot6d loss
compares allocentric rotations (target converted with the ground-truth ray).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from .geometry import align_about_axis, matrix_to_rot6d, ray_rotation


@dataclass
class LossWeights:
    """The ``loss:`` mapping of a trainer config: the weight of each loss term (the module's text says what
    each term is), the OKS sigma, and the forms of the rotation and depth terms. Raises ValueError for a
    weight that is not a finite number >= 0, an ``oks_sigma`` of 0, or a form that is not one of those
    allowed."""

    obj: float = 1.0
    cls: float = 1.0
    iou: float = 5.0  # YOLOX's box weight
    add: float = 1.0
    rot: float = 1.0
    axis: float = 1.0  # L1 on the model z axis (third column of R): no axis flips
    oks: float = 5.0  # the reference's reg_weight on the centre keypoint
    ard: float = 1.0
    # L1 on the projected centre in stride units (YOLOX's L1 habit applied to the centre): the same gradient at any
    # error, where the OKS's vanishes ~4 px out on a 15 px box (sigma 0.05) and centres stuck 3-10 px off. The
    # 20-image overfit (benchmarks/overfit20.py): ADD-S@0.1d 0.823 without it, 0.908 at weight 1, 0.985 at 5
    centre: float = 5.0
    # the reference has 0.026 (falloff 4 sigma^2 area: under a pixel for a 15 px box at 160x128, so the term gives
    # no gradient until the centre is already close); 0.05 is a 1/e radius of 10 % of the box side
    oks_sigma: float = 0.05
    rot_reduction: str = "sum"  # "sum" over the 6 rot6d components (reference) or "mean"
    # "z": |dz| / z (the gradient on the ln tz output is 1); "diameter": |dz| / diameter (the reference: a
    # gradient tz / d, 2-11 on these berries, which kept the 20-image overfit from fitting depth)
    depth_norm: str = "z"
    symmetric_rot: bool = True  # symmetry-aware target, only for objects declared symmetric
    # "log": |ln tz^ - ln tz| tz, |dz| to first order with a gradient that does not vanish on the head's ln tz
    # output (an anchor whose depth collapsed towards 0 recovers); "linear": |dz| (the reference)
    depth_space: str = "log"

    def __post_init__(self):
        import math

        for (
            name,
            f,
        ) in self.__dataclass_fields__.items():  # the weights and sigma: finite numbers, >= 0 (sigma > 0)
            v = getattr(self, name)
            if isinstance(f.default, float):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
                if name == "oks_sigma" and v == 0:
                    raise ValueError(f"oks_sigma must be > 0, got {v!r}")
                setattr(self, name, float(v))
        if not isinstance(self.symmetric_rot, bool):
            raise ValueError(f"symmetric_rot must be true or false, got {self.symmetric_rot!r}")
        if self.rot_reduction not in ("sum", "mean"):
            raise ValueError(f"rot_reduction must be 'sum' or 'mean', got {self.rot_reduction!r}")
        if self.depth_norm not in ("diameter", "z"):
            raise ValueError(f"depth_norm must be 'diameter' or 'z', got {self.depth_norm!r}")
        if self.depth_space not in ("linear", "log"):
            raise ValueError(f"depth_space must be 'linear' or 'log', got {self.depth_space!r}")


def box_iou(a, b):
    """Pairwise IoU of (N, 4) and (M, 4) x1y1x2y2 boxes."""
    lt = torch.max(a[:, None, :2], b[None, :, :2])
    rb = torch.min(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    aa = (a[:, 2:] - a[:, :2]).clamp(min=0).prod(-1)
    ab = (b[:, 2:] - b[:, :2]).clamp(min=0).prod(-1)
    return inter / (aa[:, None] + ab[None, :] - inter + 1e-9)


SIMOTA_RADIUS = 2.5  # the centre prior: anchors within 2.5 strides of a ground truth's centre are candidates
SIMOTA_TOPK = 10  # a ground truth's dynamic k: the sum of its 10 best IoUs (at least 1)
TERMS = ("obj", "cls", "iou", "add", "rot", "axis", "oks", "ard", "centre")  # the order of the weighted sum


@dataclass(frozen=True)
class ObjectTensors:
    """The trained objects as the losses see them, one row per object index (the targets' column 19), or per
    positive anchor after :meth:`take`: model surface points ``points`` (n, P, 3) mm, ``diameters`` (n,) mm,
    ``symmetric`` (n,) bool (ADD-S), and ``axes`` (n, 3), each continuous symmetry axis in the model frame,
    zero where there is none (None: z for every symmetric one)."""

    points: torch.Tensor
    diameters: torch.Tensor
    symmetric: torch.Tensor
    axes: torch.Tensor | None = None

    def take(self, index: torch.Tensor) -> ObjectTensors:
        """The rows ``index`` (an object index per instance) of every tensor."""
        return ObjectTensors(
            self.points[index],
            self.diameters[index],
            self.symmetric[index],
            self.axes[index] if self.axes is not None else None,
        )


@dataclass(frozen=True)
class LossBatch:
    """A collated batch's ground truth (``trainer.data.collate``): ``K`` (B, 3, 3) of the input images,
    ``targets`` (B, M, 20) and ``valid`` (B, M) bool marking the real rows."""

    K: torch.Tensor
    targets: torch.Tensor
    valid: torch.Tensor


@dataclass(frozen=True)
class PosePrediction:
    """The decoded pose of N positive anchors: ``R`` (N, 3, 3), ``t`` (N, 3) mm, projected centre ``uv``
    (N, 2) px; ``R_allo`` the head's allocentric rotation when the model predicts one; ``logz`` the predicted
    ln tz before the decoder's bound (None: ln of ``t``'s z), for ``depth_space: log``; ``stride`` (N,) each
    anchor's stride, the centre L1's unit (None: 8, the finest level)."""

    R: torch.Tensor
    t: torch.Tensor
    uv: torch.Tensor
    R_allo: torch.Tensor | None = None
    logz: torch.Tensor | None = None
    stride: torch.Tensor | None = None


@dataclass(frozen=True)
class PoseTruth:
    """The ground truths those anchors are assigned: ``R`` (N, 3, 3), ``t`` (N, 3) mm, projected centre ``uv``
    (N, 2) px and box ``box`` (N, 4) x1y1x2y2 px."""

    R: torch.Tensor
    t: torch.Tensor
    uv: torch.Tensor
    box: torch.Tensor


@dataclass(frozen=True)
class _Anchors:
    """A batch's raw network output (B, A, D) with its grid, strides and K, decoded per anchor (model.decode):
    boxes, R, t, uv and the head's own rotation (R_allo, or R)."""

    raw: torch.Tensor
    grid: torch.Tensor
    stride: torch.Tensor
    K: torch.Tensor
    num_classes: int
    boxes: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    uv: torch.Tensor
    R_head: torch.Tensor

    @property
    def obj_logits(self) -> torch.Tensor:
        return self.raw[..., 4]

    @property
    def cls_logits(self) -> torch.Tensor:
        return self.raw[..., 5 : 5 + self.num_classes]


def _none():
    return torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long)


@torch.no_grad()
def simota(pred_boxes, cls_logits, obj_logits, grid, stride, gt_boxes, gt_cls):
    """SimOTA (YOLOX): dynamic-k matching of anchors to ground truths. Returns (anchor_idx, gt_idx).

    Works with any number of objects per image: each ground truth gets its own dynamic k of anchors;
    an anchor claimed by several is given to the cheapest.
    """
    if len(gt_boxes) == 0:
        return _none()
    in_box, in_ctr = _centre_priors(grid, stride, gt_boxes)
    cand = (in_box | in_ctr).any(0)
    if not cand.any():
        return _none()
    ci = torch.nonzero(cand).squeeze(1)
    ious = box_iou(gt_boxes, pred_boxes[ci])
    cost = _matching_cost(cls_logits[ci], obj_logits[ci], gt_cls, ious, (in_box & in_ctr)[:, ci])
    gi, ai = torch.nonzero(_dynamic_k_match(cost, ious), as_tuple=True)
    return ci[ai], gi


def _centre_priors(grid, stride, gt_boxes):
    """(M, A) bool twice: the anchor's centre lies in the ground truth's box; it lies within SIMOTA_RADIUS
    strides of the box's centre."""
    ctr = (grid + 0.5) * stride[:, None]
    g_ctr = (gt_boxes[:, :2] + gt_boxes[:, 2:]) / 2
    in_box = ((ctr[None] > gt_boxes[:, None, :2]) & (ctr[None] < gt_boxes[:, None, 2:])).all(-1)
    r = SIMOTA_RADIUS * stride[None, :, None]
    in_ctr = ((ctr[None] > g_ctr[:, None] - r) & (ctr[None] < g_ctr[:, None] + r)).all(-1)
    return in_box, in_ctr


def _matching_cost(cls_logits, obj_logits, gt_cls, ious, both):
    """(M, C) cost of giving candidate anchor c to ground truth m: the class BCE of the joint score, 3 times
    -ln IoU, and 1e5 where the anchor is not in both the box and the centre prior."""
    M, C = ious.shape
    p = (torch.sigmoid(cls_logits) * torch.sigmoid(obj_logits)[:, None]).sqrt()
    onehot = F.one_hot(gt_cls.long(), cls_logits.shape[1]).float()
    cls_cost = F.binary_cross_entropy(
        p[None].expand(M, -1, -1).clamp(1e-6, 1 - 1e-6),
        onehot[:, None].expand(-1, C, -1),
        reduction="none",
    ).sum(-1)
    return cls_cost + 3.0 * (-torch.log(ious + 1e-8)) + 1e5 * (~both)


def _dynamic_k_match(cost, ious):
    """(M, C) bool: each ground truth's k cheapest candidates (k from its best IoUs); a candidate claimed by
    several ground truths goes to the cheapest."""
    n = cost.shape[1]
    k = torch.clamp(ious.topk(min(SIMOTA_TOPK, n), 1).values.sum(1).int(), min=1)
    match = torch.zeros_like(cost, dtype=torch.bool)
    for g in range(len(cost)):
        idx = cost[g].topk(min(int(k[g]), n), largest=False).indices
        match[g, idx] = True
    multi = match.sum(0) > 1
    if multi.any():
        best = cost[:, multi].argmin(0)
        match[:, multi] = False
        match[best, torch.nonzero(multi).squeeze(1)] = True
    return match


def compute_loss(
    raw,
    grid,
    stride,
    batch: LossBatch,
    objects: ObjectTensors,
    num_classes: int,
    w: LossWeights,
    allocentric: bool = False,
):
    """The training loss of one batch: SimOTA assigns anchors to the ground truths of ``batch``, then the
    objectness loss over every anchor and the class, box and pose terms over the positives, each divided by
    the number of positives and weighted by ``w``. ``raw`` (B, A, D) from PoseNet with its ``grid`` and
    ``stride``; ``objects`` indexed by the targets' object index (column 19). Returns (total, parts): the
    weighted sum (a tensor) and each unweighted term as a float, plus ``n_pos``."""
    from .model import decode

    boxes, _, _, R_pred, t_pred, uv_pred, R_head = decode(
        raw, grid, stride, batch.K, num_classes, allocentric, with_head=True
    )
    an = _Anchors(raw, grid, stride, batch.K, num_classes, boxes, R_pred, t_pred, uv_pred, R_head)
    obj_t, pos = _assign(an, batch)
    n_pos = max(sum(len(p[1]) for p in pos), 1)
    loss_obj = F.binary_cross_entropy_with_logits(an.obj_logits, obj_t, reduction="sum") / n_pos
    parts = {"obj": loss_obj} | dict.fromkeys(TERMS[1:], raw.sum() * 0.0)
    if pos:
        parts |= _positive_terms(an, pos, n_pos, objects, w, allocentric)
    return _weighted_total(parts, w), {k: float(v.detach()) for k, v in parts.items()} | {"n_pos": n_pos}


def _weighted_total(parts: dict, w: LossWeights):
    """The training loss: each term times its weight, summed in TERMS's order."""
    return (
        w.obj * parts["obj"]
        + w.cls * parts["cls"]
        + w.iou * parts["iou"]
        + w.add * parts["add"]
        + w.rot * parts["rot"]
        + w.axis * parts["axis"]
        + w.oks * parts["oks"]
        + w.ard * parts["ard"]
        + w.centre * parts["centre"]
    )


def _assign(an: _Anchors, batch: LossBatch):
    """SimOTA per image. Returns the objectness targets (B, A) (1 at the positives) and per image with
    positives (image index, anchor indices, their ground-truth rows)."""
    obj_t = torch.zeros_like(an.obj_logits)
    pos = []
    for b in range(an.raw.shape[0]):
        tg = batch.targets[b][batch.valid[b]]
        if len(tg) == 0:
            continue
        ai, gi = simota(
            an.boxes[b].detach(),
            an.cls_logits[b].detach(),
            an.obj_logits[b].detach(),
            an.grid,
            an.stride,
            tg[:, 1:5],
            tg[:, 0],
        )
        if len(ai) == 0:
            continue
        obj_t[b, ai] = 1.0
        pos.append((b, ai, tg[gi]))
    return obj_t, pos


def _positive_terms(an: _Anchors, pos, n_pos: int, objects: ObjectTensors, w: LossWeights, allocentric: bool):
    """The class, IoU and pose terms over the positive anchors ``pos`` (from _assign), each summed and divided
    by ``n_pos``."""
    from .model import log_depth_offset

    nc = an.num_classes
    bi = torch.cat([torch.full((len(a),), b, dtype=torch.long, device=a.device) for b, a, _ in pos])
    ai = torch.cat([a for _, a, _ in pos])
    tg = torch.cat([t for _, _, t in pos])
    gb = tg[:, 1:5]
    iou = _paired_iou(an.boxes[bi, ai], gb)
    parts = {"iou": (1 - iou**2).sum() / n_pos}
    cls_t = F.one_hot(tg[:, 0].long(), nc).float() * iou.detach().clamp(0, 1)[:, None]
    parts["cls"] = F.binary_cross_entropy_with_logits(an.cls_logits[bi, ai], cls_t, reduction="sum") / n_pos
    # ln tz from the depth head's output read unbounded (the decoder clamps it)
    logz = an.raw[bi, ai, 13 + nc] + log_depth_offset(an.raw, an.stride, an.K)[bi, ai]
    pred = PosePrediction(
        an.R[bi, ai],
        an.t[bi, ai],
        an.uv[bi, ai],
        an.R_head[bi, ai] if allocentric else None,
        logz,
        an.stride[ai],
    )
    truth = PoseTruth(tg[:, 5:14].reshape(-1, 3, 3), tg[:, 14:17], tg[:, 17:19], gb)
    pose = pose_terms(pred, truth, objects.take(tg[:, 19].long().clamp(min=0)), w)
    return parts | {k: v.sum() / n_pos for k, v in pose.items()}


def pose_terms(pred: PosePrediction, truth: PoseTruth, obj: ObjectTensors, w: LossWeights) -> dict:
    """Per-instance pose losses (not yet summed), each (N,): ``add`` ADD(-S)/diameter, ``rot`` rot6d L1,
    ``axis`` axis L1, ``oks``, ``ard`` depth and ``centre`` L1, of ``pred`` against ``truth`` for the objects
    ``obj`` (one row per instance; ADD-S where ``obj.symmetric``)."""
    x_gt = obj.points @ truth.R.transpose(1, 2) + truth.t[:, None]
    x_pr = obj.points @ pred.R.transpose(1, 2) + pred.t[:, None]
    add = (x_pr - x_gt).norm(dim=-1).mean(-1)
    sym = obj.symmetric
    if sym.any():
        add = add.clone()
        add[sym] = torch.cdist(x_gt[sym], x_pr[sym]).min(-1).values.mean(-1)
    return {
        "add": add / obj.diameters,
        "rot": _rot_term(pred, truth, obj, w),
        "axis": (pred.R[..., 2] - truth.R[..., 2]).abs().sum(-1),
        "oks": _oks_term(pred, truth, w),
        "ard": _depth_term(pred, truth, obj.diameters, w),
        "centre": _centre_term(pred, truth),
    }


def _rot_term(pred: PosePrediction, truth: PoseTruth, obj: ObjectTensors, w: LossWeights):
    """rot6d L1 against the ground truth, turned about the symmetry axis to the equivalent nearest the
    prediction for continuously symmetric objects (``symmetric_rot``); allocentric when ``pred.R_allo``."""
    R_gt = truth.R
    target_R = R_gt
    ax = obj.axes if obj.axes is not None else R_gt.new_tensor([0.0, 0.0, 1.0]).expand(len(R_gt), 3)
    cont = obj.symmetric & (ax.norm(dim=-1) > 0)
    if w.symmetric_rot and cont.any():
        target_R = R_gt.clone()
        target_R[cont] = align_about_axis(R_gt[cont], pred.R[cont].detach(), ax[cont])
    if pred.R_allo is not None:
        ray = ray_rotation(torch.nn.functional.normalize(truth.t, dim=-1))
        d6 = matrix_to_rot6d(pred.R_allo) - matrix_to_rot6d(ray.transpose(1, 2) @ target_R)
    else:
        d6 = matrix_to_rot6d(pred.R) - matrix_to_rot6d(target_R)
    return d6.abs().sum(-1) if w.rot_reduction == "sum" else d6.abs().mean(-1)


def _oks_term(pred: PosePrediction, truth: PoseTruth, w: LossWeights):
    """1 - exp(-d^2 / (4 sigma^2 area)) of the projected centre, the area the ground-truth box's."""
    gt_box = truth.box
    area = ((gt_box[:, 2] - gt_box[:, 0]) * (gt_box[:, 3] - gt_box[:, 1])).clamp(min=1.0)
    d2 = ((pred.uv - truth.uv) ** 2).sum(-1)
    return 1 - torch.exp(-d2 / (area * 4 * w.oks_sigma**2))


def _depth_term(pred: PosePrediction, truth: PoseTruth, diam, w: LossWeights):
    """The depth error (``depth_space``: log or linear) divided by the depth or the diameter (``depth_norm``)."""
    tp, t_gt = pred.t, truth.t
    if w.depth_space == "log":
        zg = t_gt[:, 2].clamp(min=1.0)
        lz = pred.logz if pred.logz is not None else torch.log(tp[:, 2].clamp(min=1e-30))
        dz = (lz - torch.log(zg)).abs() * zg
    else:
        dz = (tp[:, 2] - t_gt[:, 2]).abs()
    return dz / diam if w.depth_norm == "diameter" else dz / t_gt[:, 2].clamp(min=1.0)


def _centre_term(pred: PosePrediction, truth: PoseTruth):
    """|du| + |dv| of the projected centre over the anchor's stride."""
    st = pred.stride if pred.stride is not None else pred.uv.new_full((len(pred.uv),), 8.0)
    return (pred.uv - truth.uv).abs().sum(-1) / st


def _paired_iou(a, b):
    lt = torch.max(a[:, :2], b[:, :2])
    rb = torch.min(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    return inter / ((a[:, 2:] - a[:, :2]).prod(-1) + (b[:, 2:] - b[:, :2]).prod(-1) - inter + 1e-9)
