"""Trainer timing: forward and post-processing (decode + NMS on 100 candidates) per image at batch 1.

    python benchmarks/trainer_bench.py --sizes nano tiny s --input 640x480 --onnx [--device cuda]

Prints one line per model size: eager torch forward (ms), ONNX Runtime forward (ms, with --onnx) and
post-processing of 100 candidate boxes (ms). On a GPU machine pass --device cuda (the paper's RTX 3090:
22.30 ms forward + 2.21 ms NMS for YOLOX-S).
"""

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", nargs="+", default=["nano", "tiny", "s"])
    ap.add_argument("--input", default="640x480")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--onnx", action="store_true")
    a = ap.parse_args()
    import torch

    from trainer.infer import benchmark, export_onnx
    from trainer.model import PoseNet

    w, h = (int(x) for x in a.input.split("x"))
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {a.device}, input {w}x{h}, batch 1"
    )
    print(f"{'size':6s} {'params M':>8s} {'torch fwd ms':>12s} {'ORT fwd ms':>10s} {'post 100 ms':>11s}")
    for s in a.sizes:
        torch.manual_seed(0)
        m = PoseNet(s).eval()
        onnx = export_onnx(m, Path(tempfile.mkdtemp()) / f"{s}.onnx", (w, h)) if a.onnx else None
        r = benchmark(
            m, (w, h), runs=a.runs, onnx_path=onnx, threads=a.threads, device=a.device, log=lambda *_: None
        )
        ort = f"{r['onnxruntime_forward_ms']:10.2f}" if onnx else f"{'-':>10s}"
        print(
            f"{s:6s} {sum(p.numel() for p in m.parameters()) / 1e6:8.2f} {r['torch_forward_ms']:12.2f} {ort} "
            f"{r['postprocess_ms_100_candidates']:11.3f}"
        )


if __name__ == "__main__":
    main()
