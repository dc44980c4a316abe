"""Training: SGD with warm-up and cosine decay, EMA of the weights, checkpoints and a loss curve."""

from __future__ import annotations

import copy
import csv
import json
import math
import time
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from bop.errors import UserError

from .data import AugmentCfg, PoseDataset, collate, list_images, model_points
from .loss import LossWeights, compute_loss
from .model import PoseNet


class _S(BaseModel):
    model_config = ConfigDict(extra="forbid")


class AugCfg(_S):
    enabled: bool = True
    rotation_deg: Annotated[float, Field(ge=0, le=180)] = 10.0
    translation: Annotated[float, Field(ge=0, le=0.5)] = 0.10
    scale: tuple[float, float] = (0.9, 1.1)
    hsv: tuple[float, float, float] = (0.015, 0.5, 0.35)


class TrainCfg(_S):
    model: Literal["nano", "tiny", "s", "m"] = "nano"
    input_size: tuple[int, int] = (320, 256)  # W, H; multiples of 32
    epochs: Annotated[int, Field(ge=1)] = 30
    batch_size: Annotated[int, Field(ge=1)] = 16
    base_lr: Annotated[float, Field(gt=0)] = 0.01  # per 64 images, scaled with the batch (YOLOX)
    momentum: float = 0.9
    weight_decay: float = 5e-4
    warmup_epochs: Annotated[float, Field(ge=0)] = 1.0
    min_lr_ratio: float = 0.05
    ema: bool = True
    ema_decay: float = 0.9998
    min_visib: Annotated[float, Field(ge=0, le=1)] = 0.1
    num_workers: Annotated[int, Field(ge=0)] = 2
    threads: Annotated[int, Field(ge=0)] = 0
    seed: int = 0
    max_steps: Annotated[int, Field(ge=0)] = 0  # 0: no cap (smoke tests set a few)
    augment: AugCfg = AugCfg()
    loss: dict = {}
    points: Annotated[int, Field(ge=16)] = 256

    def weights(self) -> LossWeights:
        try:
            return LossWeights(**self.loss)
        except TypeError as e:
            raise UserError(f"loss: {e}; allowed: {list(LossWeights.__dataclass_fields__)}") from None


def load_train_config(path: str | Path | None, overrides: dict | None = None) -> TrainCfg:
    from generator.config import read_yaml_mapping

    data = read_yaml_mapping(Path(path)) if path else {}
    data.update({k: v for k, v in (overrides or {}).items() if v is not None})
    try:
        cfg = TrainCfg.model_validate(data)
    except ValidationError as e:
        msg = "; ".join(f"{'.'.join(map(str, x['loc']))}: {x['msg']}" for x in e.errors())
        raise UserError(f"{path or 'trainer config'}: {msg}") from None
    if cfg.input_size[0] % 32 or cfg.input_size[1] % 32:
        raise UserError(f"{path}: input_size must be multiples of 32, got {list(cfg.input_size)}")
    return cfg


class EMA:
    def __init__(self, model, decay):
        self.model = copy.deepcopy(model).eval()
        self.decay, self.updates = decay, 0
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model):
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / 2000.0))
        msd = model.state_dict()
        for k, v in self.model.state_dict().items():
            if v.dtype.is_floating_point:
                v.mul_(d).add_(msd[k].detach(), alpha=1 - d)
            else:
                v.copy_(msd[k])


def lr_at(step, total, warm, base, min_ratio):
    if step < warm:
        return base * (step + 1) / warm
    p = (step - warm) / max(total - warm, 1)
    return base * (min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * p)))


def train(dataset: Path, out: Path, cfg: TrainCfg, split: str = "train_pbr", scenes=None, log=print) -> dict:
    torch.manual_seed(cfg.seed)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    recs = list_images(dataset, split, scenes=scenes, min_visib=cfg.min_visib)
    if not recs:
        raise UserError(f"{dataset}/{split}: no images")
    obj_ids = sorted({i["obj_id"] for r in recs for i in r["instances"]})
    aug = AugmentCfg(cfg.augment.rotation_deg, cfg.augment.translation, tuple(cfg.augment.scale),
                     tuple(cfg.augment.hsv)) if cfg.augment.enabled else None
    ds = PoseDataset(recs, cfg.input_size, obj_ids, aug, cfg.seed)
    pts, diam, sym = model_points(dataset, obj_ids, cfg.points)
    pts_t, diam_t, sym_t = torch.from_numpy(pts), torch.from_numpy(diam), torch.from_numpy(sym)
    model = PoseNet(cfg.model, 1)
    g_bn, g_w, g_b = [], [], []
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            g_bn += list(m.parameters(recurse=False))
        else:
            for n, p in m.named_parameters(recurse=False):
                (g_b if n == "bias" else g_w).append(p)
    lr = cfg.base_lr * cfg.batch_size / 64
    opt = torch.optim.SGD([{"params": g_bn}, {"params": g_w, "weight_decay": cfg.weight_decay}, {"params": g_b}],
                          lr=lr, momentum=cfg.momentum, nesterov=True)
    ema = EMA(model, cfg.ema_decay) if cfg.ema else None
    gen = torch.Generator().manual_seed(cfg.seed)
    loader = torch.utils.data.DataLoader(ds, batch_size=cfg.batch_size, shuffle=True, collate_fn=collate,
                                         num_workers=cfg.num_workers, drop_last=len(ds) > cfg.batch_size,
                                         generator=gen, persistent_workers=False)
    steps_per_epoch = max(len(loader), 1)
    total = cfg.epochs * steps_per_epoch
    if cfg.max_steps:
        total = min(total, cfg.max_steps)
    warm = int(cfg.warmup_epochs * steps_per_epoch)
    w = cfg.weights()
    curve_p = out / "loss_curve.csv"
    fields = ["step", "epoch", "lr", "loss", "obj", "cls", "iou", "add", "rot", "oks", "ard", "n_pos", "sec"]
    fh = open(curve_p, "w", newline="")  # noqa: SIM115
    wr = csv.DictWriter(fh, fieldnames=fields)
    wr.writeheader()
    step, t0 = 0, time.perf_counter()
    log(f"train: {len(ds)} images, {sum(len(r['instances']) for r in recs)} instances, model {cfg.model} "
        f"({sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters), input {cfg.input_size}, "
        f"{total} steps")
    history = []
    try:
        for epoch in range(cfg.epochs):
            ds.epoch = epoch
            model.train()
            for imgs, Ks, tg, valid in loader:
                cur = lr_at(step, total, warm, lr, cfg.min_lr_ratio)
                for g in opt.param_groups:
                    g["lr"] = cur
                raw, grid, stride = model(imgs)
                loss, parts = compute_loss(raw, grid, stride, Ks, tg, valid, pts_t, diam_t, sym_t, 1, w)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
                opt.step()
                if ema:
                    ema.update(model)
                row = {"step": step, "epoch": epoch, "lr": cur, "loss": float(loss.detach()),
                       **{k: parts[k] for k in fields[4:12]}, "sec": time.perf_counter() - t0}
                wr.writerow(row)
                history.append(row)
                if step % 20 == 0:
                    fh.flush()
                    log(f"step {step}/{total} epoch {epoch} lr {cur:.4g} loss {row['loss']:.3f} "
                        f"(add {parts['add']:.3f} rot {parts['rot']:.3f} oks {parts['oks']:.3f} ard {parts['ard']:.3f}"
                        f" iou {parts['iou']:.3f} obj {parts['obj']:.3f}) {row['sec']:.0f} s")
                step += 1
                if step >= total:
                    break
            save_checkpoint(out / "last.pt", ema.model if ema else model, cfg, obj_ids, epoch, step)
            if step >= total:
                break
    finally:
        fh.close()
    summary = {"steps": step, "seconds": time.perf_counter() - t0, "images": len(ds),
               "parameters": sum(p.numel() for p in model.parameters()),
               "first_loss": float(np.mean([h["loss"] for h in history[:10]])) if history else None,
               "last_loss": float(np.mean([h["loss"] for h in history[-10:]])) if history else None}
    (out / "train_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot_curve(curve_p, out / "loss_curve.png")
    return summary


def save_checkpoint(path: Path, model, cfg: TrainCfg, obj_ids, epoch, step):
    tmp = Path(str(path) + ".tmp")
    torch.save({"model": model.state_dict(), "size": cfg.model, "num_classes": 1, "config": cfg.model_dump(),
                "obj_ids": obj_ids, "epoch": epoch, "step": step}, tmp)
    tmp.replace(path)


def load_checkpoint(path: Path):
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{p}: weights file does not exist")
    ck = torch.load(p, map_location="cpu", weights_only=False)
    model = PoseNet(ck["size"], ck["num_classes"])
    model.load_state_dict(ck["model"])
    return model.eval(), ck


def plot_curve(csv_path: Path, png: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(open(csv_path)))
    if not rows:
        return
    steps = np.array([int(r["step"]) for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6))

    def smooth(v, k=25):
        v = np.asarray(v, float)
        if len(v) < k:
            return v
        return np.convolve(v, np.ones(k) / k, mode="valid")

    tot = [float(r["loss"]) for r in rows]
    ax[0].plot(steps[: len(smooth(tot))], smooth(tot), color="#c0392b")
    ax[0].set_title("total loss (moving average)")
    ax[0].set_xlabel("step")
    for k in ("add", "rot", "oks", "ard", "iou", "obj"):
        ax[1].plot(steps[: len(smooth([float(r[k]) for r in rows]))], smooth([float(r[k]) for r in rows]), label=k)
    ax[1].set_yscale("log")
    ax[1].legend(ncol=3, fontsize=8)
    ax[1].set_title("loss terms")
    ax[1].set_xlabel("step")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
