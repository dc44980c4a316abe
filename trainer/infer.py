"""Inference: predictions over a BOP split, ONNX export with intrinsics as an input, timing."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from .data import PoseDataset, list_images, to_input
from .model import decode
from .postprocess import Thresholds, postprocess


class Deployable(torch.nn.Module):
    """Image + K -> decoded anchors. K is an input, so one exported graph serves any camera."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, image, K):
        raw, grid, stride = self.net(image)
        boxes, scores, cls_id, R, t, _ = decode(
            raw,
            grid,
            stride,
            K,
            self.net.num_classes,
            getattr(self.net, "allocentric", False),
        )
        return boxes, scores, cls_id.float(), R.flatten(-2), t


def predict_records(
    model, recs: list[dict], size, obj_ids=None, thresholds: Thresholds | None = None, log=print, device="cpu"
) -> list[dict]:
    """Predictions (BOP CSV rows) for image records, with per-image wall time, kept by ``thresholds``
    (default: :class:`~trainer.postprocess.Thresholds`'s).

    The class head has one class per training object id: class k is reported as ``obj_ids[k]``.
    """
    ds = PoseDataset(recs, size)
    dep = Deployable(model).eval().to(device)
    obj_ids = list(obj_ids) if obj_ids else [1]
    rows = []
    t_all = 0.0
    for i in range(len(ds)):
        img, K, _, r = ds.load(i)
        x = to_input(torch.from_numpy(img).permute(2, 0, 1)[None].to(device))
        Kt = torch.from_numpy(K)[None].to(device)
        t0 = time.perf_counter()
        with torch.no_grad():
            boxes, scores, cls_id, R, t = (v.cpu().numpy() for v in dep(x, Kt))
        dets = postprocess(
            boxes[0], scores[0], cls_id[0].astype(int), R[0].reshape(-1, 3, 3), t[0], thresholds
        )
        dt = time.perf_counter() - t0
        t_all += dt
        for d in dets:
            rows.append(
                {
                    "scene_id": r["scene_id"],
                    "im_id": r["im_id"],
                    "obj_id": obj_ids[min(d["cls"], len(obj_ids) - 1)],
                    "score": d["score"],
                    "R": d["R"],
                    "t": d["t"],
                    "time": dt,
                    "box": d["box"],
                    "path": r["path"],
                    "K_image": r["K"],
                    "scale": 1.0,
                }
            )
    log(
        f"predict: {len(ds)} images, {len(rows)} detections, {t_all / max(len(ds), 1) * 1000:.1f} ms per image"
    )
    return rows


def predict_split(
    model,
    root: Path,
    split: str,
    size,
    thresholds: Thresholds | None = None,
    scenes=None,
    obj_ids=None,
    device="cpu",
) -> list[dict]:
    """Predictions (BOP CSV rows, :func:`predict_records`) for every image of a BOP split, or of its
    ``scenes``; the progress line printed. Raises UserError for missing images (naming them) or none."""
    from common.errors import UserError

    recs = list_images(root, split, scenes=scenes)
    if not recs:
        raise UserError(
            f"{Path(root) / split}: no images to predict" + (f" in scenes {scenes}" if scenes else "")
        )
    return predict_records(model, recs, size, obj_ids, thresholds, print, device)


IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def read_K(spec: str) -> np.ndarray:
    """Intrinsics from ``--K``: a JSON file (``cam_K`` 9 numbers, or fx, fy, cx, cy as in camera.json), a text
    file of 9 numbers, or 4 comma-separated numbers ``fx,fy,cx,cy`` / 9 row-major ones on the command line."""
    import json

    from common.errors import UserError

    p = Path(spec)
    vals = None
    if p.is_file():
        try:
            text = p.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise UserError(f"--K {p}: cannot read ({e})") from None
        try:
            d = json.loads(text)
        except (ValueError, RecursionError):  # not JSON (a text file of numbers), or nested too deeply
            d = None
        if isinstance(d, dict) and "cam_K" in d:
            vals = d["cam_K"]
        elif isinstance(d, dict) and all(k in d for k in ("fx", "fy", "cx", "cy")):
            vals = [d["fx"], d["fy"], d["cx"], d["cy"]]
        elif isinstance(d, list):
            vals = np.asarray(d, dtype=object).ravel().tolist()
        elif d is None:
            vals = text.replace(",", " ").split()
        what = f"--K {p}"
    else:
        if "," not in spec and not any(c.isdigit() for c in spec[:1]):
            raise UserError(f"--K {spec}: no such file, and not 'fx,fy,cx,cy' or 9 numbers")
        vals = spec.replace(",", " ").split()
        what = f"--K {spec!r}"
    try:
        v = np.array([float(x) for x in vals], float)
    except (TypeError, ValueError):
        raise UserError(f"{what}: intrinsics must be numbers") from None
    if v.size == 4:
        v = np.array([v[0], 0, v[2], 0, v[1], v[3], 0, 0, 1.0])
    if v.size != 9 or not np.isfinite(v).all():
        raise UserError(
            f"{what}: need 9 row-major numbers (cam_K) or fx, fy, cx, cy, all finite; got {v.size}"
        )
    K = v.reshape(3, 3)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
        raise UserError(f"{what}: fx and fy must be positive and the last row 0 0 1")
    return K


def source_records(source: str, K: np.ndarray) -> list[dict]:
    """Image records for ``--source``: one per image file (by extension, sorted) of a folder, or the one file
    given, each with camera matrix ``K`` and no ground truth (marked ``exif``: a photo is read upright,
    turned by its EXIF orientation). Raises UserError when the path does not exist or the folder holds no image."""
    from common.errors import UserError

    p = Path(source)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_EXTS and f.is_file())
        if not files:
            raise UserError(f"--source {p}: no images ({', '.join(IMAGE_EXTS)}) in the folder")
    elif p.is_file():
        files = [p]
    else:
        raise UserError(f"--source {p}: no such image or folder")
    # photos: turned upright by their EXIF orientation (as a viewer shows them; K is that image's)
    return [
        {"scene_id": 0, "im_id": k, "path": str(f), "K": K, "instances": [], "exif": True}
        for k, f in enumerate(files)
    ]


def draw_detections(img: np.ndarray, K: np.ndarray, dets: list[dict], models_info: dict) -> np.ndarray:
    """The image with each detection's model axes (x red, y green, z blue), 3D box and score."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    dr = ImageDraw.Draw(im)

    def proj(X):
        x = X @ K.T
        return x[:, :2] / np.maximum(x[:, 2:3], 1e-6)

    for d in dets:
        info = models_info.get(str(d["obj_id"]), {})
        R, t = np.asarray(d["R"], float), np.asarray(d["t"], float)
        if t[2] <= 0:
            continue
        if "size_x" in info:
            mn = np.array([info["min_x"], info["min_y"], info["min_z"]], float)
            sz = np.array([info["size_x"], info["size_y"], info["size_z"]], float)
            c = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float) * sz + mn
            q = proj(c @ R.T + t)
            for a in range(8):
                for b in range(a + 1, 8):
                    if bin(a ^ b).count("1") == 1:
                        dr.line([tuple(q[a]), tuple(q[b])], fill=(255, 255, 0), width=1)
        L = 0.5 * float(info.get("diameter", 40.0))
        o = proj(t[None])[0]
        for k, col in enumerate(((255, 0, 0), (0, 255, 0), (0, 128, 255))):
            e = proj((R[:, k] * L + t)[None])[0]
            dr.line([tuple(o), tuple(e)], fill=col, width=2)
        dr.text((float(o[0]) + 3, float(o[1]) + 3), f"{d['obj_id']}:{d['score']:.2f}", fill=(255, 255, 255))
    return np.asarray(im)


def export_onnx(model, path: Path, size, opset: int = 17, metadata: dict | None = None) -> Path:
    """ONNX graph (image [N,3,H,W] in 0..1, K [N,3,3]) with metadata: input size, K convention, classes."""
    import json

    dep = Deployable(model).eval()
    W, H = size
    img = torch.rand(1, 3, H, W)
    K = torch.tensor([[[500.0, 0, W / 2], [0, 500.0, H / 2], [0, 0, 1]]])
    path = Path(path)
    import warnings

    with warnings.catch_warnings():
        # The TorchScript exporter, on purpose: the torch.export-based one needs onnxscript (not a dependency)
        # and has not been checked against ONNX Runtime parity here (tests/test_trainer.py). torch 2.13 warns
        # that it is the legacy path; the warning is silenced for this call only, not for the project.
        warnings.filterwarnings(
            "ignore",
            message="You are using the legacy TorchScript-based ONNX export",
            category=DeprecationWarning,
        )
        torch.onnx.export(
            dep,
            (img, K),
            str(path),
            input_names=["image", "K"],
            output_names=["boxes", "scores", "class_id", "R", "t"],
            opset_version=opset,
            dynamic_axes={
                "image": {0: "batch"},
                "K": {0: "batch"},
                "boxes": {0: "batch"},
                "scores": {0: "batch"},
                "class_id": {0: "batch"},
                "R": {0: "batch"},
                "t": {0: "batch"},
            },
            dynamo=False,
        )
    import onnx

    m = onnx.load(str(path))
    meta = {
        "input_size": json.dumps([W, H]),
        "input_format": "RGB, float 0..1, NCHW, letterboxed (top-left, pad 114)",
        "K_convention": (
            "3x3 intrinsics of the network input image (after letterbox), pixels, principal point "
            "measured from the image corner (bop_toolkit); depth output is focal-normalised"
        ),
        "outputs": "boxes x1y1x2y2 px, scores, class_id, R row-major model-to-camera, t mm (OpenCV camera)",
        "allocentric": json.dumps(bool(getattr(model, "allocentric", False))),
    }
    meta.update({k: (v if isinstance(v, str) else json.dumps(v)) for k, v in (metadata or {}).items()})
    for k, v in meta.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(m, str(path))
    return path


def benchmark(
    model,
    size,
    runs: int = 20,
    warmup: int = 3,
    onnx_path: Path | None = None,
    threads: int = 0,
    device: str = "cpu",
    log=print,
) -> dict:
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
    # (a small input has fewer anchors than that: 84 at 64x64, all of them then)
    s = scores[0].copy()
    rng = np.random.default_rng(0)
    n = min(100, len(s))
    top = rng.choice(len(s), n, replace=False)
    s[:] = 0.0
    s[top] = rng.uniform(0.3, 1.0, n)
    b = boxes[0].copy()
    b[top] = np.sort(rng.uniform(0, min(W, H), (n, 2)), 1)[:, [0, 0, 1, 1]] + [0, 0, 20, 20]
    res["postprocess_candidates"] = n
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
