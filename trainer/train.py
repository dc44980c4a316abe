"""Training: the run loop (``Trainer``, with YOLOX's hook methods) and ``train()``, the function the CLI calls.

SGD (or AdamW) with warm-up and cosine decay, EMA of the weights, a checkpoint after every epoch, optional
validation. The config schema is ``trainer.config``, the EMA ``trainer.ema``, checkpoints
``trainer.checkpoint``, the files and the progress a run writes ``trainer.runlog``.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from common.errors import UserError

from .augment import AugmentCfg
from .checkpoint import (
    RunState,
    class_obj_ids,
    finite_weights,
    os_error_text,
    resume_state,
    save_checkpoint,
)
from .config import TrainCfg, check_early_size, check_input_size
from .data import (
    EpochSampler,
    PoseDataset,
    available_memory,
    cache_estimate,
    collate,
    list_images,
    model_points,
    read_models_info,
    symmetry_axes,
    to_input,
)
from .ema import EMA
from .loss import LossBatch, ObjectTensors, compute_loss
from .model import PoseNet
from .runlog import LOSS_PARTS, Progress, RunFiles, plot_curve, write_yaml
from .threads import set_threads


class TrainingStopped(UserError):
    """A non-finite loss, gradient or weight stopped the run; the checkpoints on disk are the last good ones."""


def resolve_device(name: str = "auto") -> torch.device:
    """``auto``: CUDA if available, else Apple MPS, else CPU. An unavailable device is a UserError."""
    name = (name or "auto").lower()
    mps = getattr(torch.backends, "mps", None)
    has_mps = bool(mps and mps.is_available())
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "mps" if has_mps else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UserError(
            f"--device {name}: CUDA is not available on this machine (torch {torch.__version__}); "
            "use --device cpu or auto"
        )
    if name == "mps" and not has_mps:
        raise UserError("--device mps: Apple MPS is not available on this machine; use --device cpu or auto")
    if name not in ("cpu", "mps") and not name.startswith("cuda"):
        raise UserError(f"--device must be auto, cpu, cuda, cuda:N or mps, got {name!r}")
    return torch.device(name)


def prepare_out(out: Path, resume: bool, overwrite: bool) -> None:
    """Refuse a non-empty run folder unless resuming or told to overwrite (what is not ours is kept)."""
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: is a file, not a folder")
    if resume:
        if not (out / "last.pt").is_file():
            raise UserError(f"--resume: {out / 'last.pt'} does not exist (nothing to resume)")
        return
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise UserError(
            f"--out {out}: folder is not empty; pass --resume to continue the run in it or "
            "--overwrite to replace its run files"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out {out}: cannot create the folder ({e.strerror})") from None


def warmup_steps(warmup_epochs: float, steps_per_epoch: int, total: int) -> int:
    """Warm-up steps: ``warmup_epochs`` of the run, and at least 100 steps (ultralytics' rule) but at most a tenth
    of the run, so that a small dataset's epoch of a few steps does not end the warm-up at once; 0 epochs: none."""
    if warmup_epochs <= 0:
        return 0
    return max(int(warmup_epochs * steps_per_epoch), min(100, total // 10))


def lr_at(step, total, warm, base, min_ratio):
    """The learning rate at optimiser step ``step`` of ``total``: a linear warm-up to ``base`` over the first
    ``warm`` steps, then a cosine decay from ``base`` to ``base * min_ratio`` at the last step."""
    if step < warm:
        return base * (step + 1) / warm
    p = (step - warm) / max(total - warm, 1)
    return base * (min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * p)))


def _loader(ds, cfg: TrainCfg, epoch: int, device, keep: dict | None = None):
    """The batches of epoch ``epoch`` (ds.epoch, ds.size and ds.augment set for it). ``keep``: a dict that holds the
    run's DataLoader, built once so that its workers start once, not every epoch (about 1.6 s an epoch here with
    one worker, 0.025 s per step of a 62-step epoch); the EpochSampler hands them each epoch's state."""
    if keep is not None and "loader" in keep:
        return keep["loader"]
    if isinstance(ds, torch.utils.data.IterableDataset):  # a stream: made anew each epoch, its order its own
        return torch.utils.data.DataLoader(
            ds,
            batch_size=cfg.batch_size,
            collate_fn=collate,
            num_workers=cfg.num_workers,
            drop_last=len(ds) > cfg.batch_size,
            pin_memory=device.type == "cuda",
        )
    dl = torch.utils.data.DataLoader(
        ds,
        batch_size=cfg.batch_size,
        sampler=EpochSampler(ds, cfg.seed),
        collate_fn=collate,
        num_workers=cfg.num_workers,
        drop_last=len(ds) > cfg.batch_size,
        pin_memory=device.type == "cuda",
        persistent_workers=cfg.num_workers > 0,
    )
    if keep is not None:
        keep["loader"] = dl
    return dl


def models_info_of(dataset: Path, obj_ids) -> dict:
    """The models_info entries (numbers and symmetry lists) of the trained objects, kept in checkpoints so
    that predict can draw 3D boxes without the dataset."""
    _, info = read_models_info(dataset, obj_ids)
    return {
        str(o): {k: v for k, v in info[str(o)].items() if isinstance(v, (int, float, list))} for o in obj_ids
    }


def model_obj_ids(dataset: Path) -> list[int]:
    """The obj_ids of the dataset's models_info.json (``trainer.data.models_dir``), sorted; a file that is not
    an object keyed by obj_id is a UserError naming it."""
    from bop.io import is_id, read_json

    from .data import models_dir

    p = models_dir(dataset) / "models_info.json"
    info = read_json(p)
    if not isinstance(info, dict) or not info or not all(is_id(k) for k in info):
        raise UserError(f"{p}: must be an object keyed by obj_id (the objects a run from shards learns)")
    return sorted(int(k) for k in info)


@dataclass(frozen=True)
class RunOptions:
    """How a run reads its data and writes its folder, the keyword arguments of :func:`train`: the ``split``
    (and ``scenes``, None: all) of the training dataset, ``log`` for the progress lines, ``resume`` the run in
    the folder or ``overwrite`` it, the ``device`` (resolve_device's names), the validation dataset (None:
    none), split and scenes, and ``args``, the command line recorded in args.yaml."""

    split: str = "train_pbr"
    scenes: list[int] | None = None
    log: Callable[..., object] = print
    resume: bool = False
    overwrite: bool = False
    device: str = "auto"
    val_dataset: Path | None = None
    val_split: str = "test"
    val_scenes: list[int] | None = None
    args: dict | None = None


class Trainer:
    """One training run, in the shape of YOLOX's Trainer: ``train()`` calls ``before_train``, then per epoch
    ``before_epoch``, per step ``before_iter`` / ``train_one_iter`` / ``after_iter``, ``after_epoch``, and
    ``after_train``. Each hook is short and does one thing; a subclass (or a test) can override one.

    Every input is checked in ``before_train`` before the run folder is touched. A non-finite loss, gradient or
    weight stops the run (TrainingStopped) with the last good checkpoint kept.
    """

    def __init__(self, dataset: Path, out: Path, cfg: TrainCfg, options: RunOptions | None = None):
        o = options if options is not None else RunOptions()
        self.dataset, self.out, self.cfg, self.split, self.scenes = (
            Path(dataset),
            Path(out),
            cfg,
            o.split,
            o.scenes,
        )
        self.log, self.resume, self.overwrite, self.device_name = o.log, o.resume, o.overwrite, o.device
        self.val_dataset, self.val_split, self.val_scenes = o.val_dataset, o.val_split, o.val_scenes
        self.args = o.args or {}
        self.step, self.epoch, self.start_epoch, self.best, self.elapsed = 0, 0, 0, -1.0, 0.0
        self.last_saved: int | None = None  # the epoch of the last checkpoint written (or resumed from)
        self.t_saved = time.perf_counter()  # when it was written
        self.files: RunFiles | None = None
        self.progress: Progress | None = None
        self.loaders: dict = {}
        self.val_recs = None

    # --- the loop ------------------------------------------------------------------------------------------
    def train(self) -> dict:
        self.before_train()
        try:
            for epoch in range(self.start_epoch, self.cfg.epochs):
                self.epoch = epoch
                if self.step >= self.total:
                    break
                self.before_epoch()
                for batch in _loader(self.ds, self.cfg, self.epoch, self.dev, self.loaders):
                    self.before_iter()
                    self.train_one_iter(batch)
                    self.after_iter()
                    if self.step >= self.total:
                        break
                self.after_epoch()
        finally:
            self.loaders.clear()  # the persistent workers end with their loader
            if self.progress is not None:
                self.progress.close()
            if self.files is not None:
                self.files.close()
        return self.after_train()

    # --- hooks ---------------------------------------------------------------------------------------------
    def before_train(self) -> None:
        cfg, out = self.cfg, self.out
        check_input_size(cfg.input_size)
        check_early_size(cfg)
        if cfg.val_every and self.val_dataset is None:
            raise UserError("val_every is set but no validation dataset was given (--val-dataset)")
        self.dev = resolve_device(self.device_name)
        self.read_data()
        prepare_out(out, self.resume, self.overwrite)  # every input checked before the run folder is touched
        torch.manual_seed(cfg.seed)
        if self.dev.type == "cpu" or cfg.threads:
            set_threads(cfg.threads, cfg.num_workers, self.log)
        self.build_model()
        self.build_optimizer()
        spe = max(len(self.ds) // cfg.batch_size if len(self.ds) > cfg.batch_size else 1, 1)
        self.steps_per_epoch = spe
        self.total = min(cfg.epochs * spe, cfg.max_steps) if cfg.max_steps else cfg.epochs * spe
        self.warm = warmup_steps(cfg.warmup_epochs, spe, self.total)
        self.weights = cfg.weights()
        if self.resume:
            self.step, self.start_epoch, self.best, self.elapsed = resume_state(
                out / "last.pt", cfg, self.obj_ids, self.model, self.opt, self.ema, self.scaler_or_none
            )
            self.last_saved = self.start_epoch - 1
            self.log(f"resume: {out / 'last.pt'} at epoch {self.start_epoch}, step {self.step}")
        else:
            write_yaml(out / "args.yaml", self.run_args())
        self.files = RunFiles(
            out, self.step if self.resume else None, self.start_epoch, cfg.tensorboard, self.log
        )
        self.t0 = time.perf_counter() - self.elapsed
        self.progress = Progress(self.total, cfg.epochs, self.log)
        sym = [o for o, f in zip(self.obj_ids, self.sym, strict=True) if f]
        insts = (
            f"{sum(len(r['instances']) for r in self.recs)} instances"
            if self.recs is not None
            else "streamed"
        )
        self.log(
            f"train: {len(self.ds)} images, {insts}, "
            f"{self.nc} classes (obj_ids {self.obj_ids}, symmetric {sym}), model {cfg.model} "
            f"({sum(p.numel() for p in self.model.parameters()) / 1e6:.2f} M parameters), input "
            f"{list(cfg.input_size)}, {self.total} steps ({cfg.epochs} epochs of {spe}) on {self.dev}"
            f"{' with AMP' if self.use_amp else ''}"
        )

    def before_epoch(self) -> None:
        cfg, ds, epoch = self.cfg, self.ds, self.epoch
        ds.epoch = epoch
        ds.size = tuple(cfg.early_input_size) if epoch < cfg.early_epochs else tuple(cfg.input_size)
        if cfg.early_epochs and epoch in (0, cfg.early_epochs):
            self.log(
                f"epoch {epoch + 1}: input {list(ds.size)}"
                + (f" for the first {cfg.early_epochs} epochs" if epoch == 0 else "")
            )
        ds.augment = None if epoch >= cfg.epochs - cfg.no_aug_epochs else self.aug
        if self.aug is not None and cfg.no_aug_epochs and epoch == cfg.epochs - cfg.no_aug_epochs:
            self.log(f"epoch {epoch + 1}: augmentation off for the last {cfg.no_aug_epochs} epochs")
        self.model.train()
        self.ep_rows: list[dict] = []
        self.progress.start_epoch(epoch, min(self.steps_per_epoch, self.total - self.step), self.step)

    def before_iter(self) -> None:
        self.lr = lr_at(self.step, self.total, self.warm, self.lr0, self.cfg.min_lr_ratio)
        for g in self.opt.param_groups:
            g["lr"] = self.lr

    def train_one_iter(self, batch) -> None:
        """Forward, loss, backward, optimizer step and EMA update of one batch; stops on anything non-finite."""
        cfg, dev = self.cfg, self.dev
        imgs, Ks, tg, valid = (x.to(dev, non_blocking=True) for x in batch)
        imgs = to_input(imgs).contiguous(memory_format=self.layout)
        with torch.autocast(dev.type, enabled=self.use_amp):
            raw, grid, stride = self.model(imgs)
        if not bool(torch.isfinite(raw).all()):
            self.stop("the network's output is not finite")
        loss, parts = compute_loss(
            raw.float(), grid.float(), stride.float(), LossBatch(Ks, tg, valid), self.objects, self.nc,
            self.weights, cfg.allocentric,
        )  # fmt: skip
        if not torch.isfinite(loss):
            terms = " ".join(f"{k} {v:.3g}" for k, v in parts.items() if isinstance(v, float))
            self.stop(f"the loss is not finite ({terms})")
        self.opt.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        self.scaler.unscale_(self.opt)  # the total gradient norm is logged (how often does grad_clip bite?)
        params = self.model.parameters()
        if cfg.grad_clip:
            gnorm = float(torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip))
        else:
            gnorm = float(torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None]))
        if not self.use_amp and not math.isfinite(gnorm):  # (AMP's scaler skips such a step itself)
            self.stop(f"the gradient norm is {gnorm}")
        self.scaler.step(self.opt)
        self.scaler.update()
        if self.ema:
            self.ema.update(self.model)
        self.row = {
            "step": self.step, "epoch": self.epoch, "lr": self.lr, "loss": float(loss.detach()),
            **{k: parts[k] for k in (*LOSS_PARTS, "n_pos")}, "sec": time.perf_counter() - self.t0,
            "grad_norm": gnorm,
        }  # fmt: skip

    def after_iter(self) -> None:
        self.files.step(self.row)
        self.ep_rows.append(self.row)
        self.progress.step(self.row)
        self.step += 1

    def after_epoch(self) -> None:
        net = self.ema.model if self.ema else self.model
        rows = self.ep_rows
        rrow = {
            "epoch": self.epoch,
            "step": self.step,
            "lr": rows[-1]["lr"] if rows else None,
            **{k: float(np.mean([r[k] for r in rows])) if rows else None for k in ("loss", *LOSS_PARTS[3:])},
            "sec": time.perf_counter() - self.t0,
        }
        last = self.step >= self.total or self.epoch == self.cfg.epochs - 1
        validating = bool(self.cfg.val_every) and ((self.epoch + 1) % self.cfg.val_every == 0 or last)
        every = self.cfg.save_every_s
        save = last or self.last_saved is None or not every or time.perf_counter() - self.t_saved >= every
        if save or validating:  # (the steps check the output, the loss and the gradient themselves)
            for m, what in ((self.model, "weights"), (net, "EMA weights")):
                if not finite_weights(m):
                    self.stop(f"the {what} are not finite after the epoch")
        extra = self.validate(net, rrow) if validating else ""
        self.files.epoch(rrow)
        if save:
            self.save(out_name="last.pt", net=net, with_state=True)
            self.last_saved, self.t_saved = self.epoch, time.perf_counter()
        self.progress.end_epoch(rrow, last, extra)

    def after_train(self) -> dict:
        cfg, out = self.cfg, self.out
        if (
            not cfg.val_every
        ):  # no validation picks a best: best.pt is the last weights, so one name works always
            shutil.copyfile(out / "last.pt", out / "best.pt.tmp")
            (out / "best.pt.tmp").replace(out / "best.pt")
        losses = self.files.losses()  # the whole run, also when resumed
        summary = {
            "steps": self.step,
            "seconds": time.perf_counter() - self.t0,
            "images": len(self.ds),
            "parameters": sum(p.numel() for p in self.model.parameters()),
            "device": str(self.dev),
            "first_loss": float(np.mean(losses[:10])) if losses else None,
            "last_loss": float(np.mean(losses[-10:])) if losses else None,
            "best_val_adds_0.1": self.best if cfg.val_every else None,
            "best_pt": "best validation ADD-S@0.1d" if cfg.val_every else "a copy of last.pt (no validation)",
        }
        (out / "train_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        plot_curve(self.files.curve_p, out / "loss_curve.png", self.files.res_p)
        return summary

    # --- the parts the hooks use -----------------------------------------------------------------------------
    def read_data(self) -> None:
        cfg = self.cfg
        a = cfg.augment
        self.aug = (
            AugmentCfg(a.rotation_deg, a.translation, tuple(a.scale), tuple(a.hsv)) if a.enabled else None
        )
        if cfg.data.format == "webdataset":
            self.read_shards()
        else:
            self.read_folder()
        pts, diam, self.sym = model_points(self.dataset, self.obj_ids, cfg.points)
        axes = symmetry_axes(self.dataset, self.obj_ids)
        self.minfo = models_info_of(self.dataset, self.obj_ids)
        self.objects = ObjectTensors(*(torch.from_numpy(x).to(self.dev) for x in (pts, diam, self.sym, axes)))
        self.nc = 1 if cfg.classes == "single" else len(self.obj_ids)

    def read_folder(self) -> None:
        """The split's records, the objects they show and the dataset (its images cached when asked)."""
        cfg = self.cfg
        self.recs = list_images(self.dataset, self.split, scenes=self.scenes, min_visib=cfg.min_visib)
        if not self.recs:
            raise UserError(f"{self.dataset}/{self.split}: no images")
        if cfg.cache_images:
            need, avail = cache_estimate(self.recs), available_memory()
            if avail is not None and need > 0.7 * avail:
                raise UserError(
                    f"cache_images: the {len(self.recs)} images of {self.dataset}/{self.split} need about "
                    f"{need / 2**30:.1f} GiB in memory, {avail / 2**30:.1f} GiB is available; set "
                    "cache_images: false (or --no-cache-images), or train on fewer scenes"
                )
        self.obj_ids = sorted({i["obj_id"] for r in self.recs for i in r["instances"]})
        self.ds = PoseDataset(
            self.recs, cfg.input_size, self.obj_ids, self.aug, cfg.seed, single_class=cfg.classes == "single"
        )
        if cfg.cache_images:
            t0 = time.perf_counter()
            held = self.ds.cache_images()
            self.log(
                f"cache_images: {len(self.ds)} images, {held / 2**20:.0f} MB in memory "
                f"({time.perf_counter() - t0:.1f} s)"
            )

    def read_shards(self) -> None:
        """The shard set of ``data`` (its keys; the samples stream in each epoch) and, from --dataset, the objects:
        every obj_id of models_info.json."""
        from .shards import ShardSource, ShardStream, shard_source

        cfg = self.cfg
        src: ShardSource = shard_source(cfg.data.shards, cfg.data.key_to_shard)
        self.recs = None
        self.obj_ids = model_obj_ids(self.dataset)
        pose = dict(size=cfg.input_size, obj_ids=self.obj_ids, augment=self.aug, seed=cfg.seed)
        self.ds = ShardStream(
            src, {**pose, "single_class": cfg.classes == "single"}, cfg.min_visib, cfg.data.shuffle_buffer
        )
        self.log(f"data: {len(src.keys)} images in {len(src.urls)} shard(s), streamed ({src.urls[0]}, ...)")

    def build_model(self) -> None:
        cfg = self.cfg
        model = PoseNet(cfg.model, self.nc, cfg.allocentric, cfg.bn_eps, cfg.bn_momentum).to(self.dev)
        self.layout = torch.channels_last if cfg.channels_last else torch.contiguous_format
        self.model = model.to(memory_format=self.layout)
        self.ema = EMA(self.model, cfg.ema_decay) if cfg.ema else None
        self.use_amp = cfg.amp and self.dev.type == "cuda"
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.use_amp)
        self.scaler_or_none = self.scaler if self.use_amp else None

    def build_optimizer(self) -> None:
        """YOLOX's three groups: BatchNorm weights and biases without weight decay, conv weights with it."""
        cfg = self.cfg
        g_bn, g_w, g_b = [], [], []
        for m in self.model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                g_bn += list(m.parameters(recurse=False))
            else:
                for n, p in m.named_parameters(recurse=False):
                    (g_b if n == "bias" else g_w).append(p)
        self.lr0 = cfg.base_lr * cfg.batch_size / 64
        groups = [
            {"params": g_bn, "weight_decay": 0.0},
            {"params": g_w, "weight_decay": cfg.weight_decay},
            {"params": g_b, "weight_decay": 0.0},
        ]
        # the fused kernels: one pass over all parameters (nano on a 2-core CPU: AdamW 5.7 ms against 20 ms a
        # step, SGD 2.7 against 11 ms); other devices keep torch's default implementation
        fused = self.dev.type in ("cpu", "cuda") or None
        if cfg.optimizer == "adamw":
            self.opt = torch.optim.AdamW(groups, lr=self.lr0, betas=(cfg.momentum, 0.999), fused=fused)
        else:
            self.opt = torch.optim.SGD(groups, lr=self.lr0, momentum=cfg.momentum, nesterov=True, fused=fused)

    def run_args(self) -> dict:
        return {
            "dataset": str(self.dataset),
            "split": self.split,
            "scenes": self.scenes,
            "device": str(self.dev),
            "val_dataset": str(self.val_dataset) if self.val_dataset else None,
            "val_split": self.val_split,
            **self.args,
            "config": self.cfg.record(),
        }

    def validate(self, net, rrow: dict) -> str:
        """Score ``net`` on the validation split into ``rrow``; best.pt when ADD-S@0.1d improved."""
        from .evaluate import evaluate
        from .infer import predict_records

        cfg = self.cfg
        if self.val_recs is None:
            self.val_recs = list_images(self.val_dataset, self.val_split, scenes=self.val_scenes)
        ids = class_obj_ids(cfg.classes, self.obj_ids)
        preds = predict_records(net, self.val_recs, cfg.input_size, ids, log=lambda *_: None, device=self.dev)
        ev = evaluate(
            self.val_dataset,
            self.val_split,
            preds,
            scenes=self.val_scenes,
            class_agnostic=cfg.classes == "single",
        )
        em = ev["errors_matched"]
        rrow.update(
            {
                "val_adds_0.1": ev["adds_recall"][0],
                "val_adds_0.5": ev["adds_recall"][4],
                "val_rot_err_deg": em["rotation_error_deg_mean"],
                "val_axis_err_deg": em["axis_error_deg_mean"],
                "val_transl_err_mm": em["translation_error_mm_mean"],
            }
        )
        if ev["adds_recall"][0] > self.best:
            self.best = ev["adds_recall"][0]
            rrow["best"] = 1
            self.save("best.pt", net, with_state=False)
        self.model.train()
        rot = em["rotation_error_deg_mean"]
        return (
            f"; val ADD-S@0.1d {ev['adds_recall'][0]:.3f} @0.5d {ev['adds_recall'][4]:.3f} rot "
            f"{'n/a' if rot is None else f'{rot:.1f}'} deg" + (" (best)" if rrow.get("best") else "")
        )

    def save(self, out_name: str, net, with_state: bool) -> None:
        state = (
            dict(train_model=self.model, optimizer=self.opt, ema=self.ema, scaler=self.scaler_or_none)
            if with_state
            else {}
        )
        run = RunState(best=self.best, seconds=time.perf_counter() - self.t0, **state)
        save_checkpoint(
            self.out / out_name,
            net,
            self.cfg,
            self.obj_ids,
            self.epoch,
            self.step,
            models_info=self.minfo,
            run=run,
        )

    def stop(self, what: str) -> None:
        kept = (
            f"{self.out / 'last.pt'} is kept as it was after epoch {self.last_saved}, the last good checkpoint"
            if self.last_saved is not None
            else "no checkpoint was written"
        )
        raise TrainingStopped(
            f"{what} at step {self.step} (epoch {self.epoch}): training stopped, nothing non-finite was saved; "
            f"{kept}. Lower base_lr, set grad_clip, or check the dataset"
        )


def train(dataset: Path, out: Path, cfg: TrainCfg, **kwargs) -> dict:
    """Train into the run folder ``out``: ``Trainer(dataset, out, cfg, RunOptions(**kwargs)).train()`` (see
    RunOptions for the keyword arguments). An OSError (a read-only or full disk, an unreadable file) is a UserError naming the
    file, or the run folder for a failed write that names none."""
    try:
        return Trainer(dataset, out, cfg, RunOptions(**kwargs)).train()
    except Exception as e:
        w = _worker_error(e)
        if w is not None:
            raise UserError(w) from None
        if not isinstance(e, OSError):
            raise
        if e.filename is None:
            raise UserError(
                f"--out {out}: {os_error_text(e)} while writing the run files; last.pt (if any) is the "
                "last complete checkpoint"
            ) from None
        raise UserError(os_error_text(e)) from None


def _worker_error(e: Exception) -> str | None:
    """The original message of an error raised in a DataLoader worker (torch re-raises it in the main process with
    the worker's traceback as its text), or None for any other error."""
    text = str(e)
    if "DataLoader worker process" not in text or "Traceback" not in text:
        return None
    last = text.strip().splitlines()[-1]
    return re.sub(r"^[\w.]+: ", "", last, count=1) + " (in a data loader worker)"
