"""The one way a dataset's own extras reach the BOP tools (report, stats, visualize, COCO, YOLO).

Which files a dataset carries beyond BOP's is what a project registers: a :class:`DatasetExtras` under the
entry point group ``bop.dataset_extras`` (:mod:`bop.extras_registry`; this project's is
``models.dataset_extras``), read with :func:`registered`. A BOP dataset may carry, beside BOP's files (each
read only when present, each checked as hostile input):

- ``models/models_keypoints.json``: ``{"names": [...], "skeleton": [[i, j], ...] (1-based, COCO),
  "flip_idx": [...], "models": {obj_id: {name: [x, y, z] mm}}}`` (this project's generator writes it);
- per instance, in the extras that :func:`bop.io.read_scene` returns (``extra[im_id][gt_idx]``):
  ``"keypoints": [[u, v, visibility], ...]`` in the order of the names (COCO's visibility: 0 not in the
  image, 1 hidden, 2 seen), and the fields a class scheme reads (a :class:`ClassScheme`'s ``field``);
- ``mask_seen/`` beside ``mask_visib/`` (same names): the pixels where the object itself is the first surface.
  BOP's ``mask_visib`` keeps pixels where something lies within delta (15 mm) in front of the object: a leaf on
  a berry is "visible" there. Where a scene has no ``mask_seen/`` the exports fall back to ``mask_visib/`` and
  say so.

The exports read these through this module only: a new extra is added here, not in each format's module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.sinks import log_text

from . import io as bop_io
from .extras_registry import GENERIC, GROUP, ClassScheme, DatasetExtras, from_entry_points, registered

__all__ = [
    "GENERIC",
    "GROUP",
    "ClassScheme",
    "DatasetExtras",
    "KeypointSpec",
    "from_entry_points",
    "instance_class",
    "instance_keypoints",
    "mask_kind",
    "read_keypoint_spec",
    "registered",
]

KEYPOINTS_FILE = "models_keypoints.json"
MAX_KEYPOINTS = 64
SEEN, VISIB = "mask_seen", "mask_visib"


@dataclass(frozen=True)
class KeypointSpec:
    """The keypoints of a dataset: names, COCO skeleton (1-based pairs) and Ultralytics' flip_idx."""

    names: tuple[str, ...]
    skeleton: tuple[tuple[int, int], ...]
    flip_idx: tuple[int, ...]


def _bad(p: Path, field: str, want: str) -> bop_io.BopFormatError:
    return bop_io.BopFormatError(f"{p}: {field} must be {want}")


def read_keypoint_spec(root: Path) -> KeypointSpec | None:
    """The dataset's ``models/models_keypoints.json`` as a KeypointSpec, or None when it has none. Raises a
    BopFormatError naming the file and field on a malformed one."""
    p = Path(root) / "models" / KEYPOINTS_FILE
    if not p.is_file():
        return None
    d = bop_io.read_json(p)
    if not isinstance(d, dict):
        raise _bad(p, "the file", "an object with names, skeleton and flip_idx")
    names = d.get("names")
    if not (
        isinstance(names, list)
        and 0 < len(names) <= MAX_KEYPOINTS
        and all(isinstance(n, str) and 0 < len(n) <= 64 and n.isprintable() for n in names)
        and len(set(names)) == len(names)
    ):
        raise _bad(p, "names", f"a list of 1 to {MAX_KEYPOINTS} distinct printable names")
    k = len(names)
    sk = d.get("skeleton", [])
    if not (
        isinstance(sk, list)
        and all(
            isinstance(e, list) and len(e) == 2 and all(type(i) is int and 1 <= i <= k for i in e) for e in sk
        )
    ):
        raise _bad(p, "skeleton", f"a list of [i, j] pairs of keypoint numbers 1..{k}")
    flip = d.get("flip_idx", list(range(k)))
    if not (isinstance(flip, list) and sorted(flip) == list(range(k)) and all(type(i) is int for i in flip)):
        raise _bad(p, "flip_idx", f"a permutation of 0..{k - 1}")
    return KeypointSpec(tuple(names), tuple((a, b) for a, b in sk), tuple(flip))


def instance_keypoints(extra: dict, spec: KeypointSpec, where: str) -> np.ndarray:
    """The (K, 3) array [u, v, visibility] of one instance's extras (``where`` names the file and entry for
    the message). Raises a BopFormatError when the entry is missing or not K finite triples with v in 0..2."""
    kp = extra.get("keypoints") if isinstance(extra, dict) else None
    k = len(spec.names)
    ok = (
        isinstance(kp, list)
        and len(kp) == k
        and all(
            isinstance(e, list)
            and len(e) == 3
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in e)
            and e[2] in (0, 1, 2)
            for e in kp
        )
    )
    if not ok:
        raise bop_io.BopFormatError(
            f"{where}: keypoints must be {k} triples [u, v, visibility] (finite numbers, visibility 0, 1 "
            "or 2), one per name in models/models_keypoints.json"
        )
    return np.asarray(kp, dtype=np.float64)


def instance_class(scheme: ClassScheme, extra: dict, where: str) -> int:
    """The 0-based class of one instance under ``scheme``. Raises a BopFormatError naming ``where`` and the
    field when the extras lack it or hold a value the scheme does not know."""
    if scheme.field is None:
        return 0
    v = extra.get(scheme.field) if isinstance(extra, dict) else None
    if v not in scheme.names:
        raise bop_io.BopFormatError(
            f"{where}: {scheme.field} must be one of {', '.join(scheme.names)}, got {log_text(repr(v))[:80]}"
        )
    return scheme.names.index(v)


def mask_kind(sd: Path, warn) -> str:
    """``mask_seen`` where the scene folder has it, else ``mask_visib`` (after ``warn(message)``)."""
    if (Path(sd) / SEEN).is_dir():
        return SEEN
    warn(
        f"warning: {log_text(sd)} has no {SEEN}/: masks from BOP's {VISIB}/, which counts pixels where "
        "something lies within delta (15 mm) in front of the object as the object's"
    )
    return VISIB
