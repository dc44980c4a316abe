"""Batching: the order of each epoch's samples (sent with the epoch's data state to long-lived loader
workers), collating samples into a batch, and a batch's images as the network's input."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .samples import PoseDataset


class EpochSampler:
    """A shuffled order per epoch, each index sent with the epoch's data state (epoch, input size, augmentation or
    None) read from the main process's dataset when the epoch starts: the loader's workers then live for the whole
    run (``persistent_workers``) instead of starting again every epoch. The order of epoch e is torch.randperm from
    a generator seeded with seed * 100003 + e (what a RandomSampler with that generator draws), so a resumed run
    sees the same batches as an uninterrupted one."""

    def __init__(self, ds: PoseDataset, seed: int = 0):
        self.ds, self.seed = ds, seed

    def __len__(self):
        return len(self.ds)

    def __iter__(self):
        import torch

        d = self.ds
        gen = torch.Generator().manual_seed(self.seed * 100003 + d.epoch)
        state = (d.epoch, tuple(d.size), d.augment)
        for i in torch.randperm(len(d), generator=gen).tolist():
            yield (i, *state)


def to_input(imgs):
    """A batch of images as the network's input: uint8 (B, 3, H, W) from the data loader scaled to float [0, 1]
    (on whatever device the tensor is already on); a float batch is returned as it is."""
    import torch

    return imgs.float().div_(255.0) if imgs.dtype == torch.uint8 else imgs


def collate(batch):
    """Batch the samples of a :class:`PoseDataset` (image, K, targets (n, 20) tensors): stacks the images and
    Ks, pads the targets with zeros to the longest in the batch (at least one row) and returns (images, Ks,
    targets (B, n, 20), valid (B, n) bool marking the real rows)."""
    import torch

    imgs = torch.stack([b[0] for b in batch])
    Ks = torch.stack([b[1] for b in batch])
    n = max((len(b[2]) for b in batch), default=0)
    tg = torch.zeros(len(batch), max(n, 1), 20)
    valid = torch.zeros(len(batch), max(n, 1), dtype=torch.bool)
    for i, b in enumerate(batch):
        tg[i, : len(b[2])] = b[2]
        valid[i, : len(b[2])] = True
    return imgs, Ks, tg, valid
