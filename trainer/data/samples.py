"""Samples: an image record (``trainer.data.records``) read, letterboxed to the network's input and augmented
(``trainer.augment``), with its K and targets; the torch-style dataset that gives them, and the memory its image
cache needs.

Each sample gives the letterboxed image, the intrinsics K of that image (letterbox and augmentation folded in)
and per instance a row of 20 numbers: class, box, R, t (mm), the projected 3D centre and the object index.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bop.rgb import read_rgb

from ..augment import (
    PAD_VALUE,
    AugmentCfg,
    augment_affine,
    augment_pose,
    box_after,
    color_jitter,
    project,
    sample_augmentation,
    warp,
)


def cache_estimate(records: list[dict]) -> int:
    """Bytes that ``PoseDataset.cache_images`` will hold: the first image's decoded size times the count (a
    generator's images share one resolution)."""
    if not records:
        return 0
    return read_rgb(records[0]["path"], exif=records[0].get("exif", False)).nbytes * len(records)


def available_memory() -> int | None:
    """Bytes the kernel reports as available (Linux's MemAvailable), or None where it cannot be read."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def letterbox(img: np.ndarray, K: np.ndarray, size: tuple[int, int]):
    """Resize keeping the aspect ratio into (W, H), padded right/bottom. Returns (image, K', scale)."""
    from PIL import Image

    W, H = size
    h, w = img.shape[:2]
    r = min(W / w, H / h)
    nw, nh = max(int(round(w * r)), 1), max(int(round(h * r)), 1)  # a 1 x 10000 image keeps a column
    out = np.full((H, W, 3), PAD_VALUE, np.uint8)
    im = (
        Image.fromarray(img[..., :3])
        if (nw, nh) == (w, h)
        else Image.fromarray(img[..., :3]).resize((nw, nh), Image.BILINEAR)
    )
    out[:nh, :nw] = np.asarray(im)
    K2 = K.copy()
    K2[0, 0] *= r
    K2[1, 1] *= r
    K2[0, 1] *= r
    K2[0, 2] = K[0, 2] * r  # bop_toolkit's convention: the principal point is measured from the corner
    K2[1, 2] = K[1, 2] * r
    return out, K2, r


class PoseDataset:
    """Torch-style dataset of letterboxed (and optionally augmented) samples."""

    def __init__(
        self,
        records: list[dict],
        size=(320, 256),
        obj_ids=None,
        augment: AugmentCfg | None = None,
        seed: int = 0,
        single_class: bool = False,
    ):
        self.records, self.size, self.augment, self.seed = records, tuple(size), augment, seed
        self.single_class = single_class  # class 0 for every target; the obj index (column 19) stays
        ids = (
            sorted({i["obj_id"] for r in records for i in r["instances"]})
            if obj_ids is None
            else list(obj_ids)
        )
        self.obj_index = {o: k for k, o in enumerate(ids)}
        self.epoch = 0
        self._cache: list[np.ndarray] | None = (
            None  # decoded images (cache_images), shared with forked workers
        )

    def cache_images(self) -> int:
        """Decode every image once into memory (YOLOX's ``--cache ram``): later epochs skip the file read and
        the decode. The worker processes of a DataLoader started by fork (Linux's default) share the arrays;
        a spawned worker (macOS, Windows) gets its own copy. Returns the bytes held."""
        self._cache = [read_rgb(r["path"], exif=r.get("exif", False)) for r in self.records]
        return sum(a.nbytes for a in self._cache)

    def __len__(self):
        return len(self.records)

    def load(
        self, i: int, rng: np.random.Generator | None = None, size=None, augment: AugmentCfg | None = None
    ):
        """Sample i letterboxed to ``size`` (default: the dataset's) and augmented with ``augment`` (default: the
        dataset's) when a generator is given."""
        r = self.records[i]
        img = self._cache[i] if self._cache is not None else read_rgb(r["path"], exif=r.get("exif", False))
        return self.load_record(r, img, rng, size, augment)

    def load_record(
        self, r: dict, img: np.ndarray, rng: np.random.Generator | None = None, size=None, augment=None
    ):
        """(image, K, targets (n, 20), r) of the record ``r`` whose decoded image is ``img``, letterboxed to
        ``size`` and augmented with ``augment`` (defaults: the dataset's) when a generator is given."""
        size = tuple(size) if size is not None else self.size
        augment = augment if augment is not None else self.augment
        img, K, s = letterbox(img, r["K"], size)
        M = np.array([[s, 0, 0.0], [0, s, 0.0]])  # letterbox map of continuous image coordinates
        insts = [dict(x) for x in r["instances"] if x["keep"]]
        a = None
        if augment is not None and rng is not None:
            a = sample_augmentation(rng, augment, size)
            A = augment_affine(K, a)
            img = warp(img, A)
            img = color_jitter(img, a["hsv"])
            M = np.concatenate([A[:, :2] @ M[:, :2], (A[:, :2] @ M[:, 2] + A[:, 2])[:, None]], 1)
        targets = []
        for x in insts:
            R, t = x["R"], x["t"]
            if a is not None:
                R, t = augment_pose(R, t, K, a)
            b = box_after(x["bbox"], M, size)
            if (b[2] - b[0]) < 2 or (b[3] - b[1]) < 2:
                continue
            uv = project(t, K)
            k = self.obj_index.get(x["obj_id"], -1)
            cls = 0 if self.single_class else max(k, 0)
            targets.append(np.concatenate([[cls], b, R.ravel(), t, uv, [k]]))
        tg = np.array(targets, np.float32).reshape(-1, 20)
        return img, K.astype(np.float32), tg, r

    def __getitem__(self, key):
        """``key``: an index, read with the dataset's epoch, size and augmentation; or (index, epoch, size, augment)
        from an EpochSampler, so that a worker process that lives for the whole run reads each epoch's state."""

        if isinstance(key, tuple):
            i, epoch, size, augment = key
        else:
            i, epoch, size, augment = key, self.epoch, self.size, self.augment
        rng = np.random.default_rng([self.seed, epoch, i]) if augment is not None else None
        img, K, tg, _ = self.load(i, rng, size, augment)
        return as_tensors(img, K, tg)


def as_tensors(img: np.ndarray, K: np.ndarray, tg: np.ndarray):
    """(image, K, targets) of a loaded sample as the tensors a batch is collated from: the image uint8 (C, H, W),
    a quarter of float32's bytes through the workers' shared memory and to the device; the training loop scales
    it to [0, 1] there (to_input)."""
    import torch

    return (
        torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))),
        torch.from_numpy(K),
        torch.from_numpy(tg),
    )
