"""What a run writes as it goes: the per-step loss curve and per-epoch results (CSV), TensorBoard scalars, the
progress a user watches (a tqdm bar within an epoch on a terminal, plain lines otherwise; one line per epoch
with the losses, lr, time and ETA), args.yaml and the loss-curve plot."""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

import numpy as np

CURVE_FIELDS = [
    "step", "epoch", "lr", "loss", "obj", "cls", "iou", "add", "rot", "axis", "oks", "ard", "centre", "n_pos",
    "sec", "grad_norm",
]  # fmt: skip
LOSS_PARTS = ("obj", "cls", "iou", "add", "rot", "axis", "oks", "ard", "centre")
RESULT_FIELDS = [
    "epoch", "step", "lr", "loss", "add", "rot", "axis", "oks", "ard", "centre", "sec", "val_adds_0.1",
    "val_adds_0.5", "val_rot_err_deg", "val_axis_err_deg", "val_transl_err_mm", "best",
]  # fmt: skip


def duration(s: float) -> str:
    """Seconds as 1h02m, 3m05s or 12s."""
    s = max(int(round(s)), 0)
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


class RunFiles:
    """loss_curve.csv (one row a step), results.csv (one row an epoch) and the optional TensorBoard writer of a
    run folder; a resumed run keeps the rows before its resume point and appends, a new one (``--overwrite``)
    starts both files anew."""

    def __init__(self, out: Path, resume_step: int | None, resume_epoch: int, tensorboard: bool, log):
        self.curve_p, self.res_p = out / "loss_curve.csv", out / "results.csv"
        if resume_step is not None:
            truncate_csv(self.curve_p, lambda r: int(r["step"]) < resume_step)
            truncate_csv(self.res_p, lambda r: int(r["epoch"]) < resume_epoch)
        mode = "a" if resume_step is not None else "w"
        self.fh = open(self.curve_p, mode, newline="")  # noqa: SIM115
        self.wr = csv.DictWriter(self.fh, fieldnames=CURVE_FIELDS)
        if self.fh.tell() == 0:
            self.wr.writeheader()
        self.rh = open(self.res_p, mode, newline="")  # noqa: SIM115
        self.rwr = csv.DictWriter(self.rh, fieldnames=RESULT_FIELDS)
        if self.rh.tell() == 0:
            self.rwr.writeheader()
        self.tb = tensorboard_writer(out, tensorboard, log)

    def step(self, row: dict) -> None:
        self.wr.writerow(row)
        if self.tb:
            for k in ("loss", "add", "rot", "axis", "oks", "centre", "ard", "iou", "obj", "lr"):
                self.tb.add_scalar(f"train/{k}", row[k], row["step"])

    def epoch(self, row: dict) -> None:
        self.fh.flush()
        self.rwr.writerow(row)
        self.rh.flush()
        if self.tb and row.get("val_adds_0.1") is not None:
            self.tb.add_scalar("val/adds_0.1", row["val_adds_0.1"], row["step"])

    def close(self) -> None:
        self.fh.close()
        self.rh.close()
        if self.tb:
            self.tb.close()

    def losses(self) -> list[float]:
        """The loss of every step of the run, resumed or not (the first steps are those before a resume)."""
        with open(self.curve_p, newline="") as f:
            return [float(r["loss"]) for r in csv.DictReader(f)]


class Progress:
    """What a user sees while training. On a terminal (stderr a TTY, tqdm importable) a bar over each epoch's
    steps with the running loss; otherwise no bar, and a plain step line at most every ``quiet_s`` seconds
    inside a long epoch. After every epoch one line: losses, lr, time and ETA, printed for the first and last
    epoch and whenever ``every_s`` seconds have passed since the last line (a run of 1,000 two-step epochs
    does not print 1,000 lines)."""

    def __init__(self, total: int, epochs: int, log, tty: bool | None = None, every_s=10.0, quiet_s=30.0):
        self.total, self.epochs, self.log = total, epochs, log
        if tty is None:
            tty = sys.stderr.isatty()
        self.tqdm = None
        if tty:
            try:
                from tqdm import tqdm

                self.tqdm = tqdm
            except ImportError:  # tqdm comes with the render extra; without it the plain lines
                pass
        self.every_s, self.quiet_s = every_s, quiet_s
        self.bar = None
        self.t_start = self.last_line = time.perf_counter()
        self.step0 = None
        self.shown = False  # an epoch line was printed

    def say(self, msg: str) -> None:
        (self.bar.write if self.bar is not None else self.log)(msg)
        self.last_line = time.perf_counter()

    def start_epoch(self, epoch: int, steps: int, step: int) -> None:
        if self.step0 is None:
            self.step0, self.t_start = step, time.perf_counter()
        if self.tqdm is not None:
            self.bar = self.tqdm(
                total=steps, desc=f"epoch {epoch + 1}/{self.epochs}", leave=False, unit="step"
            )

    def step(self, row: dict) -> None:
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(loss=f"{row['loss']:.3f}", lr=f"{row['lr']:.3g}", refresh=False)
        elif time.perf_counter() - self.last_line >= self.quiet_s:
            self.say(f"step {row['step'] + 1}/{self.total} epoch {row['epoch'] + 1} loss {row['loss']:.3f}")

    def eta(self, step: int) -> float:
        done = step - (self.step0 or 0)
        return (time.perf_counter() - self.t_start) / max(done, 1) * max(self.total - step, 0)

    def end_epoch(self, row: dict, last: bool, extra: str = "") -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        first = not self.shown  # the first epoch of the run (or of the resumed part)
        if not (first or last or extra or time.perf_counter() - self.last_line >= self.every_s):
            return
        parts = " ".join(
            f"{k} {row[k]:.3f}"
            for k in ("add", "rot", "axis", "oks", "centre", "ard")
            if row.get(k) is not None
        )
        loss = "n/a" if row.get("loss") is None else f"{row['loss']:.3f}"
        lr = "n/a" if row.get("lr") is None else f"{row['lr']:.4g}"
        self.shown = True
        self.say(
            f"epoch {row['epoch'] + 1}/{self.epochs} step {row['step']}/{self.total}: loss {loss} ({parts}) "
            f"lr {lr}, {duration(row['sec'])}, ETA {duration(self.eta(row['step']))}{extra}"
        )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def write_yaml(path: Path, data: dict) -> None:
    import yaml

    def plain(o):
        if isinstance(o, dict):
            return {str(k): plain(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [plain(v) for v in o]
        if isinstance(o, Path):
            return str(o)
        return o

    path.write_text(yaml.safe_dump(plain(data), sort_keys=False))


def tensorboard_writer(out: Path, enabled: bool, log):
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except Exception:  # the tensorboard package is optional
        log("tensorboard: the tensorboard package is not importable; scalars go to results.csv only")
        return None
    return SummaryWriter(str(out / "tensorboard"))


def truncate_csv(path: Path, keep) -> None:
    if not path.is_file():
        return
    with open(path, newline="") as f:
        rd = csv.DictReader(f)
        fields = rd.fieldnames or []
        rows = [r for r in rd if keep(r)]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def plot_curve(csv_path: Path, png: Path, results_csv: Path | None = None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    val = []
    if results_csv is not None and Path(results_csv).is_file():
        with open(results_csv, newline="") as f:
            val = [r for r in csv.DictReader(f) if r.get("val_adds_0.1")]
    steps = np.array([int(r["step"]) for r in rows])
    fig, ax = plt.subplots(1, 3 if val else 2, figsize=(16 if val else 11, 3.6))

    def smooth(v, k=25):
        v = np.asarray(v, float)
        if len(v) < k:
            return v
        return np.convolve(v, np.ones(k) / k, mode="valid")

    tot = [float(r["loss"]) for r in rows]
    ax[0].plot(steps[: len(smooth(tot))], smooth(tot), color="#c0392b")
    ax[0].set_title("total loss (moving average)")
    ax[0].set_xlabel("step")
    for k in ("add", "rot", "axis", "oks", "centre", "ard", "iou", "obj"):
        if k not in rows[0]:  # a curve written before the term existed
            continue
        v = smooth([float(r[k]) for r in rows])
        ax[1].plot(steps[: len(v)], np.maximum(v, 1e-6), label=k)
    ax[1].set_yscale("log")
    ax[1].legend(ncol=4, fontsize=8)
    ax[1].set_title("loss terms")
    ax[1].set_xlabel("step")
    if val:
        vs = [int(r["step"]) for r in val]
        ax[2].plot(vs, [float(r["val_adds_0.1"]) for r in val], "o-", label="ADD-S@0.1d")
        ax[2].plot(vs, [float(r["val_adds_0.5"]) for r in val], "o-", label="ADD-S@0.5d")
        ax[2].set_ylim(0, 1)
        ax[2].set_title("validation")
        ax[2].set_xlabel("step")
        ax[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
