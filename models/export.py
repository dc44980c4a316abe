"""Export strawberries as BOP models: PLY (mm, triangles, normals, vertex colours) and models_info.json."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bop.model_info import models_info_entry, rotational_asymmetry
from materials import palette

from .dataset_extras import VARIANTS_FILE
from .strawberry import (
    EVAL_RES,
    FULL_RES,
    PART_ACHENE,
    PART_LEAF,
    PART_SKIN,
    StrawberryMesh,
    StrawberryParams,
    build_strawberry,
    variant_params,
)

SYMMETRY_TOLERANCE = (
    0.01  # what a declared symmetry may move the surface, a fraction of the diameter (validate's)
)
# "auto" declares a symmetry only with a clear margin under the tolerance: at most half of it. Another sample of
# the surface (bop_toolkit's check, say) measures a model a tenth of a percent apart, so a model declared at
# 0.99 % could fail a 1 % check; and a decision taken right at its boundary flips with the last bits.
SYMMETRY_MARGIN = 0.5
# a model whose asymmetry lies within this fraction of the declaring boundary is "too close to call": declared
# or not as the rule says, with a warning to choose with --symmetry always|never; no canonical model is there
SYMMETRY_BAND = 0.2


def vertex_colors(mesh: StrawberryMesh, ripeness: float = 0.95) -> np.ndarray:
    """sRGB uint8 RGBA per vertex approximating the shaders (skin ripeness ramp, achenes, leaves)."""
    v = mesh.vertices
    col = np.zeros((len(v), 3))
    zmin, zmax = mesh.body_z_range_mm()
    h = np.clip((v[:, 2] - zmin) / max(zmax - zmin, 1e-9), 0, 1)
    skin = palette.ramp(palette.linear_stops(palette.SKIN_STOPS_SRGB), palette.local_ripeness(ripeness, h))
    for part, c in (
        (PART_SKIN, skin),
        (PART_ACHENE, palette.ramp(palette.linear_stops(palette.ACHENE_STOPS_SRGB), ripeness)),
        (PART_LEAF, palette.srgb_to_linear(palette.LEAF_LIGHT_SRGB)),
    ):
        idx = np.unique(mesh.faces[mesh.part == part])
        col[idx] = c[idx] if np.ndim(c) == 2 else c
    rgb = np.round(palette.linear_to_srgb(col) * 255).astype(np.uint8)
    return np.concatenate([rgb, np.full((len(v), 1), 255, np.uint8)], 1)


def _as_stored(mesh: StrawberryMesh) -> StrawberryMesh:
    """Round vertices to float32, as the PLY stores them, so models_info describes the file exactly."""
    mesh.vertices = mesh.vertices.astype(np.float32).astype(np.float64)
    return mesh


@dataclass(frozen=True)
class SymmetryDecision:
    """Whether "auto" declares a model symmetric, and whether its asymmetry sits in the band about the
    declaring boundary where another measurement could decide the other way."""

    symmetric: bool
    in_band: bool
    boundary: float  # the declaring boundary, a fraction of the diameter


def symmetry_decision(asymmetry: float | None, tolerance: float = SYMMETRY_TOLERANCE) -> SymmetryDecision:
    """The "auto" rule: symmetric where the measured asymmetry is at most ``tolerance * (1 - SYMMETRY_MARGIN)``;
    ``in_band`` within ``SYMMETRY_BAND`` of that boundary. No measurement (no scipy): not symmetric."""
    boundary = tolerance * (1.0 - SYMMETRY_MARGIN)
    if asymmetry is None:
        return SymmetryDecision(False, False, boundary)
    in_band = abs(asymmetry - boundary) <= SYMMETRY_BAND * boundary
    return SymmetryDecision(asymmetry <= boundary, in_band, boundary)


def write_ply(path: Path, mesh: StrawberryMesh, ripeness: float = 0.95) -> None:
    """Write a strawberry mesh to ``path`` atomically as a BOP model PLY (:func:`bop.ply.ply_bytes`, mm), with
    per-vertex colours approximating its shaders at ``ripeness`` (0 unripe, 1 ripe)."""
    from bop.io import atomic_write_bytes
    from bop.ply import ply_bytes

    atomic_write_bytes(Path(path), ply_bytes(mesh.vertices, mesh.faces, vertex_colors(mesh, ripeness)))


def stored_mesh(p: StrawberryParams, scale: float = 1.0, res=FULL_RES) -> StrawberryMesh:
    """The mesh of ``p`` at ``scale`` in the model frame, vertices rounded to float32 as the PLY stores them."""
    m = build_strawberry(p, res)
    if scale != 1.0:
        m.vertices = m.vertices * scale
        m.achene_centers = m.achene_centers * scale
        m.sepal_tips = m.sepal_tips * scale
        m.origin_mm = m.origin_mm * scale
    return _as_stored(m)


def build_model(variant_index: int, seed: int = 0, scale: float = 1.0, res=FULL_RES):
    """(name, params, mesh) of one BOP model: variant ``variant_index`` scaled by ``scale``, as stored."""
    name, p = variant_params(variant_index, seed)
    return name, p, stored_mesh(p, scale, res)


def export_models(
    out_dir: Path,
    n_variants: int = 6,
    seed: int = 0,
    declare_symmetry: str = "auto",
    tolerance: float = SYMMETRY_TOLERANCE,
    log=print,
    scales=(1.0,),
) -> dict:
    """Write ``out_dir/models`` and ``out_dir/models_eval`` for variants 0..n-1; return models_info.

    With several ``scales`` each variant is written once per scale; obj_id = variant * len(scales) + k + 1.
    """
    if n_variants < 1:
        raise ValueError(f"--variants must be at least 1, got {n_variants}")
    entries = []
    for i in range(n_variants):
        for k, scale in enumerate(scales):
            name, p, full = build_model(i, seed, scale)
            _, _, low = build_model(i, seed, scale, EVAL_RES)
            entries.append(ModelEntry(i * len(scales) + k + 1, name, p, full, low, float(scale), i))
    return write_models(out_dir, entries, declare_symmetry, tolerance, log)


@dataclass
class ModelEntry:
    """One BOP model to export: its obj_id, variant name and parameters, the full mesh (models/) and the
    lighter one (models_eval/), the scale applied and the variant's index."""

    obj_id: int
    name: str
    params: StrawberryParams
    full: StrawberryMesh
    low: StrawberryMesh
    scale: float = 1.0
    variant_index: int = -1


def write_models(
    out_dir: Path,
    entries: list[ModelEntry],
    declare_symmetry: str = "auto",
    tolerance: float = SYMMETRY_TOLERANCE,
    log=print,
) -> dict:
    """Write BOP models/ and models_eval/ (PLY, models_info.json) plus strawberry_variants.json.

    ``declare_symmetry``: "auto" declares the continuous symmetry about +Z where the measured asymmetry is
    at most half of ``tolerance`` (a fraction of the diameter; ``symmetry_decision``); "always" and "never"
    override the measurement.
    """
    from bop.io import atomic_write_bytes, write_json

    if declare_symmetry not in ("auto", "always", "never"):
        raise ValueError(f"declare_symmetry must be auto, always or never, got {declare_symmetry!r}")
    out_dir = Path(out_dir)
    from .keypoints import KEYPOINTS_FILE, keypoints_file, model_keypoints

    info, info_eval, variants, keypoints = {}, {}, {}, {}
    for e in entries:
        full, low, p = _as_stored(e.full), _as_stored(e.low), e.params
        write_ply(out_dir / "models" / f"obj_{e.obj_id:06d}.ply", full)
        write_ply(out_dir / "models_eval" / f"obj_{e.obj_id:06d}.ply", low)
        # the berry's axis: +Z through the construction frame's origin, i.e. -origin in the model frame
        axis_point = [float(x) for x in -np.asarray(full.origin_mm, dtype=np.float64)]
        axis_point[2] = 0.0
        try:
            asym = rotational_asymmetry(full.vertices, full.faces, offset=axis_point, seed=e.obj_id)
        except (
            ImportError
        ):  # Blender's bundled Python has no scipy: do not claim a symmetry we cannot measure
            asym = None
        decision = symmetry_decision(None if asym is None else asym["asymmetry"], tolerance)
        symmetric = decision.symmetric if declare_symmetry == "auto" else declare_symmetry == "always"
        if declare_symmetry == "auto" and decision.in_band:
            log(
                f"warning: obj {e.obj_id} ({e.name}): asymmetry {100 * asym['asymmetry']:.2f}% of d is within "
                f"{100 * SYMMETRY_BAND:.0f}% of the declaring boundary {100 * decision.boundary:.2f}%: another "
                "measurement could decide otherwise; choose with --symmetry always or never"
            )
        entry = models_info_entry(full.vertices)
        entry_eval = models_info_entry(low.vertices)
        if symmetric:
            sym = [{"axis": [0.0, 0.0, 1.0], "offset": axis_point}]
            entry["symmetries_continuous"] = sym
            entry_eval["symmetries_continuous"] = sym
        info[str(e.obj_id)] = entry
        keypoints[e.obj_id] = model_keypoints(full)
        info_eval[str(e.obj_id)] = entry_eval
        variants[str(e.obj_id)] = {
            "name": e.name,
            "variant_index": e.variant_index,
            "scale": e.scale,
            "params": p.to_dict(),
            "asymmetry": None if asym is None else asym["asymmetry"],
            "asymmetry_mm": None if asym is None else asym["asymmetry_mm"],
            "symmetric": symmetric,
            "vertices": len(full.vertices),
            "faces": len(full.faces),
            "achenes": len(full.achene_centers),
            "sepals": int(p.sepal_count),
        }
        a_txt = "n/a (no scipy)" if asym is None else f"{100 * asym['asymmetry']:.2f}% of d"
        log(
            f"obj {e.obj_id:2d} {e.name:14s} x{e.scale:.3f} L={p.length_mm * e.scale:5.1f} "
            f"D={p.diameter_mm * e.scale:5.1f} mm  diameter={entry['diameter']:6.2f} mm  faces={len(full.faces)}  "
            f"asymmetry={a_txt} -> {'symmetric' if symmetric else 'not symmetric'}"
        )
    write_json(out_dir / "models" / "models_info.json", info)
    write_json(out_dir / "models_eval" / "models_info.json", info_eval)
    # Extra, not part of BOP: how each model was made, so it can be rebuilt exactly.
    atomic_write_bytes(out_dir / "models" / VARIANTS_FILE, (json.dumps(variants, indent=2) + "\n").encode())
    # Extra, not part of BOP: the keypoints a picking robot locates, model frame (models/keypoints.py).
    write_json(out_dir / "models" / KEYPOINTS_FILE, keypoints_file(keypoints))
    return info
