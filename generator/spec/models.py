"""The models of a run: the model table (obj_id -> variant, scale), the meshes built once per process (full
as in the PLYs, mm; low-poly for camera checks and visibility; collision proxies) and the camera intrinsics
from the config. Blender meshes of these models are ``generator.blender.meshes``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common import fixedmath as fm
from common.errors import UserError

from .config import Config


@dataclass(frozen=True)
class ModelEntry:
    """One strawberry model of a config (:func:`model_table`): its obj_id, variant index and name, scale, and
    the variant's parameters."""

    obj_id: int
    variant_index: int
    variant: str
    scale: float
    params: object  # models.strawberry.StrawberryParams


def load_assets(path: str | Path) -> list[tuple[int, str, object]]:
    """(obj_id, name, params) from a strawberry_variants.json (written by export-models or the add-on)."""
    from bop.io import loads_strict
    from common.errors import UserError
    from models.strawberry import StrawberryParams

    p = Path(path)
    if p.is_dir():
        raise UserError(f"strawberries.assets: {p} is a folder; give its models/strawberry_variants.json")
    if not p.is_file():
        raise UserError(
            f"strawberries.assets: file {p} does not exist (expected a strawberry_variants.json "
            "from `strawberry-synth export-models` or the add-on's BOP export)"
        )
    try:
        data: Any = loads_strict(p.read_bytes(), p)  # any JSON value: a wrong shape fails below, caught
        out: list[tuple[int, str, object]] = []
        for k in sorted(data, key=int):
            out.append(
                (
                    int(k),
                    str(data[k].get("name", f"obj_{int(k):06d}")),
                    StrawberryParams.from_dict(data[k]["params"]),
                )
            )
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise UserError(f"{p}: not a valid strawberry_variants.json ({e})") from None
    if not out:
        raise UserError(f"{p}: lists no strawberries")
    return out


def model_table(cfg: Config) -> list[ModelEntry]:
    """BOP object ids: one per (variant, scale step); obj_id = variant * steps + step + 1.

    With ``strawberries.assets`` the models are the listed ones (their own obj_ids), scaled likewise.
    """
    from models.strawberry import variant_params

    sc = cfg.strawberries
    scales = (
        np.linspace(sc.scale_jitter[0], sc.scale_jitter[1], sc.scale_steps)
        if sc.scale_steps > 1
        else [float(np.mean(sc.scale_jitter))]
    )
    if sc.assets:
        base = load_assets(sc.assets)
    else:
        base = [(v + 1, *variant_params(v, sc.variant_seed)) for v in range(sc.variants)]
    out = []
    for v, (_, name, params) in enumerate(base):
        for s, scale in enumerate(scales):
            out.append(ModelEntry(v * len(scales) + s + 1, v, name, round(float(scale), 6), params))
    return out


class ModelCache:
    """Meshes per obj_id: full (as in the PLYs, mm), low-poly (for camera checks) and collision proxies."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.table = {m.obj_id: m for m in model_table(cfg)}
        self._full: dict[int, Any] = {}
        self._eval: dict[int, Any] = {}
        self._proxy: dict[int, Any] = {}
        self._keypoints: dict[int, dict] = {}

    def _entry(self, obj_id):
        if obj_id not in self.table:
            raise UserError(f"obj_id {obj_id} is not in the model table ({sorted(self.table)})")
        return self.table[obj_id]

    def _build(self, obj_id, res):
        from models.export import stored_mesh

        e = self._entry(obj_id)
        return stored_mesh(e.params, e.scale, res)

    def full(self, obj_id):
        from models.strawberry import FULL_RES

        if obj_id not in self._full:
            self._full[obj_id] = self._build(obj_id, FULL_RES)
        return self._full[obj_id]

    def low(self, obj_id):
        from models.strawberry import EVAL_RES

        if obj_id not in self._eval:
            self.full(obj_id)  # the lighter mesh takes its frame from the full one: build that once, first
            self._eval[obj_id] = self._build(obj_id, EVAL_RES)
        return self._eval[obj_id]

    def proxy(self, obj_id):
        """The low-poly convex collision proxy (vertices mm, triangles) of the full mesh, built once."""
        from .proxies import convex_proxy

        if obj_id not in self._proxy:
            self._proxy[obj_id] = convex_proxy(self.full(obj_id).vertices)
        return self._proxy[obj_id]

    def keypoints(self, obj_id) -> dict:
        """{name: [x, y, z] mm} of the model's keypoints in its frame (models.keypoints), computed once."""
        from models.keypoints import model_keypoints

        if obj_id not in self._keypoints:
            self._keypoints[obj_id] = model_keypoints(self.full(obj_id))
        return self._keypoints[obj_id]

    def radius_m(self, obj_id) -> float:
        v = self.low(obj_id).vertices
        return float(fm.norm(v, axis=1).max()) * 1e-3


@dataclass
class Intrinsics:
    """The camera matrix ``K`` (pixels) and image size of a config; ``from_cfg`` makes it from the ``camera:``
    section."""

    K: np.ndarray
    width: int
    height: int

    @classmethod
    def from_cfg(cls, cfg: Config):
        fx, fy, cx, cy = cfg.camera.intrinsics()
        return cls(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), cfg.camera.width, cfg.camera.height)
