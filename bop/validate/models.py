"""The models checks: models_info.json and the PLYs (files, diameter and extents recomputed, symmetries)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.pool_signals import check_interrupted

from .. import io as bop_io
from ..io import BopFormatError, is_id, read_json
from .checks import Report, ValidateOptions, _num_list


class _Models:
    """Lazy cache of (vertices, faces) per object id."""

    def __init__(self, root: Path, sub: str):
        self.root, self.sub = root, sub
        self.cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def get(self, obj_id: int):
        if obj_id not in self.cache:
            m = bop_io.load_ply(bop_io.model_path(self.root, obj_id, self.sub))
            self.cache[obj_id] = (np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64))
        return self.cache[obj_id]


NEED = ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z")


@dataclass(frozen=True)
class ModelUnderCheck:
    """One model: ``where`` names its models_info.json entry, ``entry`` itself, its id, mesh and diameter."""

    where: str
    entry: dict
    obj_id: int
    v: np.ndarray
    f: np.ndarray
    diameter: float


def check_models(root: Path, rep: Report, opts: ValidateOptions, log=print) -> dict:
    """Check models_info.json and each model it lists into ``rep``: the entry's fields, the PLY, the diameter,
    extents and declared symmetries recomputed. Returns models_info.json's object ({} when unusable)."""
    info_path = root / opts.models_sub / "models_info.json"
    info = _read_info(info_path, rep)
    for key, entry in info.items():
        check_interrupted()  # a Ctrl-C that an import swallowed (trimesh, scipy) stops the run here
        where = f"{info_path} [{json.dumps(key)}]"
        m = _load_model(root, key, entry, where, rep, opts)
        if m is None:
            continue
        _check_extents(m, rep, opts)
        _check_continuous_symmetries(m, rep, opts)
        _check_discrete_symmetries(m, rep, opts)
    return info


def _read_info(info_path: Path, rep: Report) -> dict:
    """models_info.json's object, or {} when it is missing, unreadable or no object (reported)."""
    if not info_path.is_file():
        rep["models.files"].fail(f"{info_path}: missing")
        return {}
    try:
        info = read_json(info_path)
    except BopFormatError as e:
        rep["models.files"].fail(str(e))
        return {}
    if not isinstance(info, dict):
        rep["models.files"].fail(
            f"{info_path}: must be an object keyed by object id, got {type(info).__name__}"
        )
        return {}
    rep["models.files"].ok()
    return info


def _load_model(root: Path, key: str, entry, where: str, rep: Report, opts: ValidateOptions):
    """The ModelUnderCheck of one models_info.json entry, or None when its key, fields or PLY are unusable."""
    from ..model_info import diameter

    if not is_id(key):
        rep["models.files"].fail(f'{where}: key is not an object id (ASCII digits such as "1")')
        return None
    if not isinstance(entry, dict):
        rep["models.info"].fail(
            f"{where}: must be an object with diameter, min_x.. and size_x.., got {type(entry).__name__}"
        )
        return None
    bad = _bad_model_fields(entry, NEED)
    if bad:
        rep["models.info"].fail(f"{where}: {'; '.join(bad)}")
        return None
    ply = bop_io.model_path(root, int(key), opts.models_sub)
    try:
        m = bop_io.load_ply(ply)
    except BopFormatError as e:
        rep["models.files"].fail(str(e))
        return None
    rep["models.files"].ok()
    v, f = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
    d = diameter(v)
    if abs(entry["diameter"] - d) > max(opts.diameter_tol_frac * d, 0.01):
        rep["models.info"].fail(
            f"{where}.diameter: {entry['diameter']:.3f} but the largest vertex distance of {ply.name} is {d:.3f}"
        )
    else:
        rep["models.info"].ok()
    return ModelUnderCheck(where, entry, int(key), v, f, d)


def _check_extents(m: ModelUnderCheck, rep: Report, opts: ValidateOptions) -> None:
    """min_x.. and size_x.. against the PLY's vertices."""
    lo, size = m.v.min(0), m.v.max(0) - m.v.min(0)
    got = np.array([m.entry[k] for k in NEED[1:]])
    want = np.concatenate([lo, size])
    if np.abs(got - want).max() > max(1e-3 * m.diameter, 0.01):
        rep["models.info"].fail(
            f"{m.where}: min/size {np.round(got, 3).tolist()} but the PLY gives {np.round(want, 3).tolist()}"
        )
    else:
        rep["models.info"].ok()


def _check_continuous_symmetries(m: ModelUnderCheck, rep: Report, opts: ValidateOptions) -> None:
    """Each declared continuous symmetry: its form, and how far a turn about it moves the surface."""
    from ..model_info import rotational_asymmetry

    for s in m.entry.get("symmetries_continuous") or []:
        if not (
            isinstance(s, dict)
            and _num_list(s.get("axis"), 3)
            and _num_list(s.get("offset"), 3)
            and np.linalg.norm(s["axis"]) > 1e-9
        ):
            rep["models.symmetry"].fail(
                f"{m.where}.symmetries_continuous: {s!r} is not {{'axis': [x,y,z], 'offset': [x,y,z]}}"
            )
            continue
        a = rotational_asymmetry(
            m.v,
            m.f,
            axis=s["axis"],
            offset=s["offset"],
            n_angles=6,
            n_ref=60_000,
            n_query=2_000,
            seed=m.obj_id,
        )
        if a["asymmetry"] > opts.symmetry_tol_frac:
            rep["models.symmetry"].fail(
                f"{m.where}: continuous symmetry about {s['axis']} moves the surface "
                f"by {100 * a['asymmetry']:.2f}% of the diameter (tolerance "
                f"{100 * opts.symmetry_tol_frac:.1f}%)"
            )
        else:
            rep["models.symmetry"].ok()


def _check_discrete_symmetries(m: ModelUnderCheck, rep: Report, opts: ValidateOptions) -> None:
    """Each declared discrete symmetry: a 4x4 rigid transform, and how far it moves the surface."""
    for s in m.entry.get("symmetries_discrete") or []:
        if not _num_list(s, 16):
            rep["models.symmetry"].fail(f"{m.where}.symmetries_discrete: {s!r} is not 16 numbers")
            continue
        T = np.asarray(s, np.float64).reshape(4, 4)
        R, t = T[:3, :3], T[:3, 3]
        if abs(np.linalg.det(R) - 1) > 1e-3 or np.abs(R.T @ R - np.eye(3)).max() > 1e-3:
            rep["models.symmetry"].fail(f"{m.where}.symmetries_discrete: rotation part is not a rotation")
            continue
        err = _transform_error(m.v, m.f, R, t, m.obj_id) / max(m.diameter, 1e-9)
        if err > opts.symmetry_tol_frac:
            rep["models.symmetry"].fail(
                f"{m.where}: discrete symmetry moves the surface by {100 * err:.2f}% of the diameter"
            )
        else:
            rep["models.symmetry"].ok()


def _bad_model_fields(entry: dict, need) -> list[str]:
    """What is wrong with a models_info entry's numbers: each field named with what is allowed."""
    bad = []
    for k in need:
        x = entry.get(k)
        if not (isinstance(x, (int, float)) and not isinstance(x, bool)):
            bad.append(f"{k}: missing or not a number ({x!r:.40})")
        elif not np.isfinite(x):
            bad.append(f"{k}: must be finite, got {x!r}")
        elif k == "diameter" and x <= 0:
            bad.append(f"diameter: must be positive (mm), got {x!r}")
        elif k.startswith("size_") and x < 0:
            bad.append(f"{k}: must not be negative, got {x!r}")
    for k in ("symmetries_continuous", "symmetries_discrete"):
        if entry.get(k) is not None and not isinstance(entry[k], list):
            bad.append(f"{k}: must be a list, got {type(entry[k]).__name__}")
    return bad


def _transform_error(v, f, R, t, seed):
    from scipy.spatial import cKDTree

    from ..model_info import surface_samples

    ref = cKDTree(surface_samples(v, f, 60_000, seed))
    q = surface_samples(v, f, 2_000, seed + 1)
    floor = ref.query(q)[0].mean()
    return max(0.0, ref.query(q @ R.T + t)[0].mean() - floor)
