"""A plant's leaves: each a petiole (a curved tube from the crown) carrying a trifoliate blade of three
leaflets, each leaflet joined to the petiole's tip by a short petiolule."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common import fixedmath as fm

from ..strawberry import closed_sheet, orient_outward
from .floor import rest_on_floor, stalk_on_floor
from .leaflets import leaflet_sheets
from .mesh import PART_LEAF, PART_PETIOLE, Leaflet, MeshBuilder
from .params import PlantParams
from .rotations import rot_y, rot_z
from .tubes import bezier, tube


@dataclass(frozen=True)
class Crown:
    """Where the organs leave the crown: its radius and the height of its top (mm)."""

    radius_mm: float
    top_z_mm: float


@dataclass(frozen=True)
class _Petiole:
    """A built petiole's tip (mm, plant frame), its azimuth (rad) and how far its leaf sags (rad)."""

    tip: np.ndarray
    azimuth: float
    sag: float


def leaf_sag_deg(p: PlantParams, petiole_mm: float, leaflet_mm: float) -> float:
    """How far a leaf bends down under its blade (degrees): grows with the petiole's length and the load."""
    return float(
        np.clip(
            45.0 * p.petiole_droop * fm.power(petiole_mm / 150.0, 1.5) * (leaflet_mm / 55.0) ** 2, 0.0, 100.0
        )
    )


def add_leaves(b: MeshBuilder, p: PlantParams, rng: np.random.Generator, crown: Crown) -> list[Leaflet]:
    """Append ``p.leaf_count`` leaves around the crown (golden-angle azimuths, so the rosette is even) to ``b``;
    returns their leaflets, in order."""
    leaflets: list[Leaflet] = []
    phase = rng.uniform(0, 2 * np.pi)
    golden = np.pi * (3 - np.sqrt(5))
    for k in range(int(p.leaf_count)):
        az = phase + k * golden + rng.normal(0, 0.1)
        petiole = _add_petiole(b, p, rng, az, crown)
        leaflets += _add_blade(b, p, rng, petiole)
    return leaflets


def _add_petiole(
    b: MeshBuilder, p: PlantParams, rng: np.random.Generator, az: float, crown: Crown
) -> _Petiole:
    """Append one petiole leaning out from the crown at azimuth ``az``, arching over (and down under its blade
    with ``petiole_droop``), kept above the floor; returns its tip."""
    radial = np.array([np.cos(az), np.sin(az), 0.0])
    L = p.petiole_length_mm * rng.uniform(0.8, 1.15)
    lean = np.deg2rad(rng.uniform(25, 50) + p.petiole_spread_deg)  # from vertical
    sag = np.deg2rad(leaf_sag_deg(p, L, p.leaflet_length_mm))  # 0 without petiole_droop
    p0 = radial * 0.5 * crown.radius_mm + np.array([0, 0, crown.top_z_mm * 0.8])
    chord = lean + 0.5 * sag  # a drooping petiole rises, arches over and comes down: its chord leans out
    tip = p0 + L * (1.0 - 0.12 * sag / np.pi) * (np.sin(chord) * radial + np.array([0, 0, np.cos(chord)]))
    # arching: the petiole leans out more at the top (and bends over under its blade)
    end = min(lean * 1.6 + 1.2 * sag, np.deg2rad(165.0))
    p1 = p0 + 0.35 * L * np.array([0, 0, 1.0]) + 0.05 * L * radial
    p2 = tip - 0.3 * L * (np.sin(end) * radial + np.array([0, 0, np.cos(end)]))
    centre = bezier(p0, p1, p2, tip, np.linspace(0, 1, 28))
    rad = p.petiole_radius_mm * (1.0 + 0.3 * (1 - np.linspace(0, 1, 28)))
    centre = stalk_on_floor(centre, float(rad.max()), p)
    tv, tf = tube(centre, rad, 8)
    b.add(tv, tf, PART_PETIOLE)
    return _Petiole(centre[-1], az, sag)


def _add_blade(b: MeshBuilder, p: PlantParams, rng: np.random.Generator, petiole: _Petiole) -> list[Leaflet]:
    """Append the trifoliate blade at a petiole's tip: forward along its azimuth, pitched up by
    ``leaf_lift_deg`` (down by the sag); the central leaflet, then the two laterals. Returns the leaflets."""
    pitch = np.deg2rad(p.leaf_lift_deg + rng.normal(0, 6)) - 0.9 * petiole.sag
    R_leaf = fm.matmul(rot_z(petiole.azimuth), rot_y(-pitch))
    return [_add_leaflet(b, p, rng, (R_leaf, petiole.tip), j) for j in range(3)]


def _add_leaflet(
    b: MeshBuilder, p: PlantParams, rng: np.random.Generator, frame: tuple[np.ndarray, np.ndarray], j: int
) -> Leaflet:
    """Append leaflet ``j`` (0 central, 1 and 2 the laterals, yawed either side) of the blade whose frame
    (rotation, petiole tip) is ``frame``, lying on the floor where it would go below, and its petiolule."""
    R_leaf, tip = frame
    yaw = (0.0, 1.0, -1.0)[j]
    scale = 1.0 if j == 0 else rng.uniform(0.85, 0.95)
    length = p.leaflet_length_mm * scale * rng.uniform(0.92, 1.08)
    width = length * p.leaflet_aspect * (1.0 if j == 0 else rng.uniform(0.92, 1.02))
    ang = yaw * np.deg2rad(rng.uniform(62, 75))
    top, bottom = leaflet_sheets(length, width, p, rng)
    # laterals sit a little lower, and tilt outward around their own axis
    roll = -yaw * np.deg2rad(rng.uniform(5, 15))
    c, s_ = np.cos(roll), np.sin(roll)
    R_roll = np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]])
    R = fm.matmul(fm.matmul(R_leaf, rot_z(ang)), R_roll)
    offset = tip + fm.matmul(fm.matmul(R_leaf, rot_z(ang)), np.array([4.0 if j == 0 else 3.0, 0.0, 0.0]))
    offset = offset + np.array([0.0, 0.0, 0.0 if j == 0 else -1.2])
    top_w = fm.matmul(top, R.T) + offset
    bot_w = fm.matmul(bottom, R.T) + offset
    top_w, bot_w = rest_on_floor(top_w, bot_w, p)
    v, f = closed_sheet(top_w, bot_w)
    f = orient_outward(v, f)
    rows, cols = top.shape[:2]
    first = b.n
    fr = b.add(v, f, PART_LEAF)
    # a short petiolule joining the leaflet's base to the petiole tip
    base = top_w[0, cols // 2]
    pv, pf = tube(np.linspace(tip, base - (base - tip) * 0.0, 4), 0.7 * p.petiole_radius_mm, 6)
    b.add(pv, pf, PART_PETIOLE)
    return Leaflet(fr, first + np.arange(rows * cols).reshape(rows, cols), int(p.teeth))
