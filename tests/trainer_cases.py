"""Hand-made trainer inputs shared by the trainer tests."""

from __future__ import annotations

from pathlib import Path

import torch


def one_anchor_case():
    """One image, one ground truth and a model of three points, for ``compute_loss`` on a one-anchor ``raw``
    (grid (0, 0), stride 1) whose box is the ground truth's (so SimOTA makes that anchor the positive).

    Returns (K, targets (1, 1, 20), points (1, 3, 3)): identity rotation, t = (0, 0, 400) mm, the projected
    centre at (0.5, 0.5), object index 0 (column 19)."""
    K = torch.tensor([[[300.0, 0, 0.5], [0, 300.0, 0.5], [0, 0, 1]]])
    tg = torch.zeros(1, 1, 20)
    tg[0, 0, 1:5] = torch.tensor([0.0, 0.0, 1.0, 1.0])
    tg[0, 0, 5:14] = torch.eye(3).reshape(9)
    tg[0, 0, 14:17] = torch.tensor([0.0, 0.0, 400.0])
    tg[0, 0, 17:19] = torch.tensor([0.5, 0.5])
    P = torch.tensor([[[10.0, 0, 0], [-10.0, 0, 0], [0, 0, 5.0]]])
    return K, tg, P


def dataset_and_checkpoint(root: Path, input_size: tuple[int, int]) -> dict:
    """bop_fixture's BOP dataset in ``root``/ds and a valid untrained nano checkpoint for it (two objects,
    ``input_size`` (W, H), seed 0) in ``root``/good.pt: {"root", "ds", "good"}, for the refusal cases."""
    from bop_fixture import make_dataset

    from trainer.checkpoint import save_checkpoint
    from trainer.config import TrainCfg
    from trainer.model import PoseNet

    ds = make_dataset(root / "ds")
    torch.manual_seed(0)
    cfg = TrainCfg(model="nano", input_size=input_size)
    good = root / "good.pt"
    save_checkpoint(
        good, PoseNet("nano", 2, bn_eps=cfg.bn_eps, bn_momentum=cfg.bn_momentum), cfg, [1, 2], 0, 0
    )
    return {"root": root, "ds": ds, "good": good}
