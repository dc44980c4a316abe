"""The 20-image overfit bar of the trainer's defaults (issue 38): can the network fit its own training images?

2 scenes x 10 views of configs/train_320.yaml, the nano model at 160x128, 2,500 steps of batch 10 with base_lr
0.064 (0.01 at batch 10) and no augmentation; every other key at the trainer's default. Scored on the same 20
images, the bar is ADD-S@0.1d >= 0.9 and a full rotation error <= 15 deg mean over the matched berries.

    python benchmarks/overfit20.py --out /tmp/overfit20            # about 12-20 min on 2 CPU cores
    python benchmarks/overfit20.py --out /tmp/of_dry --steps 20    # a dry run of the whole chain

Prints the two figures and PASS or FAIL (exit 0 / 1). The data is generated once into --out/data (a second run
reuses it); --out/run is replaced. Threads and loader workers change the speed, not what a step computes.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BAR_ADDS, BAR_ROT = 0.9, 15.0
IMAGES, BATCH, LR = 20, 10, 0.064


def run(*args: str) -> None:
    print("+", " ".join(args), flush=True)
    subprocess.run([sys.executable, *args], cwd=ROOT, check=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/overfit20", help="work folder (data/, run/, overfit20.yaml)")
    ap.add_argument("--steps", type=int, default=2500, help="training steps of batch 10")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: the trainer's choice)")
    ap.add_argument("--workers", type=int, default=0, help="data loader workers (0: the main process)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    run("-m", "generator", "generate", "--config", "configs/train_320.yaml", "--out", str(out / "data"),
        "--scenes", "2", "--views", "10", "--quiet")  # fmt: skip
    t1 = time.perf_counter()
    cfg = out / "overfit20.yaml"
    epochs = -(-a.steps * BATCH // IMAGES)  # 2 steps an epoch
    cfg.write_text(
        "# the 20-image overfit: only the schedule, the batch and the learning rate set, augmentation off\n"
        f"model: nano\ninput_size: [160, 128]\nepochs: {epochs}\nbatch_size: {BATCH}\nbase_lr: {LR}\n"
        "augment: {enabled: false}\n"
    )
    shutil.rmtree(out / "run", ignore_errors=True)
    threads = [] if a.threads is None else ["--threads", str(a.threads)]
    run("-m", "trainer", "train", "--dataset", str(out / "data"), "--config", str(cfg), "--out",
        str(out / "run"), "--workers", str(a.workers), "--device", "cpu", *threads)  # fmt: skip
    t2 = time.perf_counter()
    ev = out / "run" / "eval_train_images.json"
    run("-m", "trainer", "evaluate", "--dataset", str(out / "data"), "--split", "train_pbr",
        "--weights", str(out / "run" / "last.pt"), "--device", "cpu", "--json", str(ev), *threads)  # fmt: skip
    res = json.loads(ev.read_text())
    adds = res["adds_recall"][0]
    rot = res["errors_matched"]["rotation_error_deg_mean"]
    ok = adds >= BAR_ADDS and rot is not None and rot <= BAR_ROT
    print(
        f"overfit20: {res['ground_truths']} targets on the 20 training images, {a.steps} steps; data "
        f"{t1 - t0:.0f} s, training {t2 - t1:.0f} s"
    )
    print(f"ADD-S@0.1d {adds:.4f} (bar >= {BAR_ADDS})")
    print(
        f"full rotation error {'n/a' if rot is None else f'{rot:.2f}'} deg mean over matched (bar <= {BAR_ROT})"
    )
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
