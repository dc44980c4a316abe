"""Reading the objects of a BOP dataset for training and evaluation: models_info.json checked (diameters,
symmetries), surface points sampled from the models' PLY files, the symmetry flags and axes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bop import io as bop_io
from bop.io import read_json

from .records import COORD_MAX


def models_dir(root: Path, sub: str = "models_eval") -> Path:
    """The dataset's ``models_eval/`` when it has a models_info.json, else ``models/``."""
    root = Path(root)
    return root / sub if (root / sub / "models_info.json").is_file() else root / "models"


def _finite_numbers(x, n: int) -> bool:
    return (
        isinstance(x, list)
        and len(x) == n
        and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and abs(v) <= COORD_MAX
            for v in x
        )
    )


def read_models_info(root: Path, obj_ids, sub: str = "models_eval") -> tuple[Path, dict]:
    """models_info.json (of ``models_dir``) with an entry for each of ``obj_ids``: a diameter > 0 (mm) and, where
    declared, symmetries that are lists (continuous: axis and offset of 3 finite numbers, the axis not zero;
    discrete: 4x4 matrices of 16). Anything else is a UserError naming the file and the key."""
    from common.errors import UserError

    p = models_dir(root, sub) / "models_info.json"
    info = read_json(p)
    if not isinstance(info, dict):
        raise UserError(f"{p}: must be an object keyed by obj_id, got {type(info).__name__}")
    for o in obj_ids:
        e = info.get(str(o))
        if not isinstance(e, dict):
            raise UserError(
                f"{p}: no entry (an object) for obj_id {o}, an object of the dataset's ground truth"
            )
        d = e.get("diameter")
        if not (
            isinstance(d, (int, float)) and not isinstance(d, bool) and np.isfinite(d) and 0 < d <= COORD_MAX
        ):
            raise UserError(f"{p} [{o}].diameter: must be a finite number > 0 (mm), got {str(d)[:40]}")
        sc, sd = e.get("symmetries_continuous", []), e.get("symmetries_discrete", [])
        if not (
            isinstance(sc, list)
            and all(
                isinstance(x, dict)
                and _finite_numbers(x.get("axis"), 3)
                and np.abs(x["axis"]).max() > 0
                and _finite_numbers(x.get("offset", [0, 0, 0]), 3)
                for x in sc
            )
        ):
            raise UserError(
                f"{p} [{o}].symmetries_continuous: must be a list of {{axis: [3 numbers, not all 0], "
                "offset: [3 numbers]}"
            )
        if not (isinstance(sd, list) and all(_finite_numbers(x, 16) for x in sd)):
            raise UserError(
                f"{p} [{o}].symmetries_discrete: must be a list of 4x4 matrices (16 numbers each)"
            )
    return p, info


def model_points(root: Path, obj_ids: list[int], n: int = 256, sub: str = "models_eval", seed: int = 0):
    """(n_obj, n, 3) surface samples (mm), diameters and symmetry flags from models_info.

    An object is symmetric when models_info declares continuous or discrete symmetries
    (``bop.metrics.is_symmetric``, what bop_toolkit and the evaluation use).
    """
    from bop.metrics import is_symmetric
    from bop.model_info import surface_samples
    from common.errors import UserError

    d = models_dir(root, sub)
    _, info = read_models_info(root, obj_ids, sub)
    pts, diam, sym = [], [], []
    for o in obj_ids:
        ply = d / f"obj_{o:06d}.ply"
        m = bop_io.load_ply(ply)
        try:
            with np.errstate(all="ignore"):
                q = surface_samples(np.asarray(m.vertices), np.asarray(m.faces), n, seed + o)
        except (ValueError, IndexError):  # NaN or zero face areas as sampling weights, faces naming no vertex
            q = np.full((1, 3), np.nan)
        if not np.isfinite(q).all() or np.abs(q).max() > COORD_MAX:
            raise UserError(
                f"{ply}: vertices that are not finite (or beyond {COORD_MAX:g} mm), or a surface of "
                "zero area; cannot sample model points"
            )
        pts.append(q)
        e = info[str(o)]
        diam.append(float(e["diameter"]))
        sym.append(is_symmetric(e))
    return np.array(pts, np.float32), np.array(diam, np.float32), np.array(sym, bool)


def symmetry_axes(root: Path, obj_ids: list[int], sub: str = "models_eval") -> np.ndarray:
    """(n_obj, 3): each object's first continuous symmetry axis (model frame), zeros where it has none."""
    _, info = read_models_info(root, obj_ids, sub)
    out = np.zeros((len(obj_ids), 3), np.float32)
    for k, o in enumerate(obj_ids):
        sc = info[str(o)].get("symmetries_continuous") or []
        if sc:
            out[k] = np.asarray(sc[0]["axis"], np.float32)
    return out
