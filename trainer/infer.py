"""Inference: predictions over a BOP split, ONNX export with intrinsics as an input, timing."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from .data import PoseDataset, list_images
from .model import decode
from .postprocess import postprocess


class Deployable(torch.nn.Module):
    """Image + K -> decoded anchors. K is an input, so one exported graph serves any camera."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, image, K):
        raw, grid, stride = self.net(image)
        boxes, scores, cls_id, R, t, _ = decode(raw, grid, stride, K, self.net.num_classes)
        return boxes, scores, cls_id.float(), R.flatten(-2), t


def run_torch(dep, img, K):
    with torch.no_grad():
        return [x.numpy() for x in dep(img, K)]


def predict_split(model, root: Path, split: str, size, conf=0.25, iou_thr=0.65, scenes=None, obj_id_of=None,
                  log=print) -> list[dict]:
    """Predictions (BOP CSV rows) for every image of a split, with per-image wall time."""
    recs = list_images(root, split, scenes=scenes)
    ds = PoseDataset(recs, size)
    dep = Deployable(model).eval()
    rows = []
    t_all = 0.0
    for i in range(len(ds)):
        img, K, _, r = ds.load(i)
        x = torch.from_numpy(img).permute(2, 0, 1)[None].float() / 255.0
        Kt = torch.from_numpy(K)[None]
        t0 = time.perf_counter()
        boxes, scores, cls_id, R, t = run_torch(dep, x, Kt)
        dets = postprocess(boxes[0], scores[0], cls_id[0].astype(int), R[0].reshape(-1, 3, 3), t[0], conf, iou_thr)
        dt = time.perf_counter() - t0
        t_all += dt
        for d in dets:
            # the network detects "strawberry"; BOP rows need an obj_id: the dataset's single id or the given one
            rows.append({"scene_id": r["scene_id"], "im_id": r["im_id"],
                         "obj_id": obj_id_of(d) if obj_id_of else 1, "score": d["score"], "R": d["R"], "t": d["t"],
                         "time": dt})
    log(f"predict: {len(ds)} images, {len(rows)} detections, {t_all / max(len(ds), 1) * 1000:.1f} ms per image")
    return rows


def export_onnx(model, path: Path, size, opset: int = 17) -> Path:
    dep = Deployable(model).eval()
    W, H = size
    img = torch.rand(1, 3, H, W)
    K = torch.tensor([[[500.0, 0, W / 2], [0, 500.0, H / 2], [0, 0, 1]]])
    path = Path(path)
    torch.onnx.export(dep, (img, K), str(path), input_names=["image", "K"],
                      output_names=["boxes", "scores", "class_id", "R", "t"], opset_version=opset,
                      dynamic_axes={"image": {0: "batch"}, "K": {0: "batch"}, "boxes": {0: "batch"},
                                    "scores": {0: "batch"}, "class_id": {0: "batch"}, "R": {0: "batch"},
                                    "t": {0: "batch"}}, dynamo=False)
    return path


def benchmark(model, size, runs: int = 20, warmup: int = 3, onnx_path: Path | None = None, threads: int = 0,
              device: str = "cpu", log=print) -> dict:
    """Forward and post-processing time per image (batch 1), eager torch and ONNX Runtime."""
    if threads:
        torch.set_num_threads(threads)
    W, H = size
    dep = Deployable(model).eval().to(device)
    img = torch.rand(1, 3, H, W, device=device)
    K = torch.tensor([[[572.4, 0, W / 2], [0, 573.6, H / 2], [0, 0, 1]]], device=device)
    res = {"input": [W, H], "device": device}

    def sync():
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    with torch.no_grad():
        for _ in range(warmup):
            dep(img, K)
        sync()
        ts = []
        for _ in range(runs):
            t0 = time.perf_counter()
            out = dep(img, K)
            sync()
            ts.append(time.perf_counter() - t0)
    res["torch_forward_ms"] = 1000 * float(np.median(ts))
    boxes, scores, cls_id, R, t = [x.cpu().numpy() for x in out]
    # post-processing on 100 candidates above the threshold (what the paper's NMS time measures)
    s = scores[0].copy()
    rng = np.random.default_rng(0)
    top = rng.choice(len(s), 100, replace=False)
    s[:] = 0.0
    s[top] = rng.uniform(0.3, 1.0, 100)
    b = boxes[0].copy()
    b[top] = np.sort(rng.uniform(0, min(W, H), (100, 2)), 1)[:, [0, 0, 1, 1]] + [0, 0, 20, 20]
    ts = []
    for _ in range(max(runs, 50)):
        t0 = time.perf_counter()
        postprocess(b, s, cls_id[0].astype(int), R[0].reshape(-1, 3, 3), t[0])
        ts.append(time.perf_counter() - t0)
    res["postprocess_ms_100_candidates"] = 1000 * float(np.median(ts))
    if onnx_path is not None:
        import onnxruntime as ort

        so = ort.SessionOptions()
        if threads:
            so.intra_op_num_threads = threads
        sess = ort.InferenceSession(str(onnx_path), so, providers=ort.get_available_providers())
        feed = {"image": img.cpu().numpy(), "K": K.cpu().numpy()}
        for _ in range(warmup):
            sess.run(None, feed)
        ts = []
        for _ in range(runs):
            t0 = time.perf_counter()
            sess.run(None, feed)
            ts.append(time.perf_counter() - t0)
        res["onnxruntime_forward_ms"] = 1000 * float(np.median(ts))
        res["onnxruntime_providers"] = sess.get_providers()
    log(" ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in res.items()))
    return res
