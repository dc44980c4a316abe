"""A plant's trusses: peduncles arching out (and down) from the crown, each branching into pedicels that hang
and end at the berry slots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common import fixedmath as fm

from .floor import stalk_on_floor
from .leaves import Crown
from .mesh import PART_PEDICEL, BerrySlot, MeshBuilder
from .params import REST_HEIGHT_MM, PlantParams
from .tubes import bezier, tube


@dataclass(frozen=True)
class _Peduncle:
    """A built peduncle: its truss index, where it ends (mm), and its outward and sideways directions."""

    truss: int
    end: np.ndarray
    radial: np.ndarray
    side: np.ndarray


def add_trusses(b: MeshBuilder, p: PlantParams, rng: np.random.Generator, crown: Crown) -> list[BerrySlot]:
    """Append ``p.truss_count`` trusses of ``p.berries_per_truss`` pedicels each to ``b``; returns the berry
    slots at the pedicels' ends, truss by truss."""
    slots: list[BerrySlot] = []
    t_phase = rng.uniform(0, 2 * np.pi)
    if p.edge_mm < 1000.0:  # a support's edge: the trusses lean out over it (+x), as growers lay them
        t_phase = 0.0
    for t in range(int(p.truss_count)):
        peduncle = _add_peduncle(b, p, rng, crown, (t, _truss_azimuth(p, rng, t_phase, t)))
        n_b = int(p.berries_per_truss)
        for k in range(n_b):
            slots.append(_add_pedicel(b, p, rng, peduncle, (k - (n_b - 1) / 2.0) * 1.1))
    return slots


def _truss_azimuth(p: PlantParams, rng: np.random.Generator, t_phase: float, t: int) -> float:
    """Truss ``t``'s azimuth (rad): evenly around the crown, or fanned out to one side (``truss_fan_deg``)."""
    if p.truss_fan_deg >= 360.0:
        return t_phase + 2 * np.pi * (t + rng.uniform(-0.15, 0.15)) / max(int(p.truss_count), 1)
    # fanned out to one side (as growers lay trusses over a gutter's edge), centred on t_phase
    n_t = max(int(p.truss_count), 1)
    return t_phase + np.deg2rad(p.truss_fan_deg) * (t - (n_t - 1) / 2 + rng.uniform(-0.15, 0.15)) / n_t


def _add_peduncle(
    b: MeshBuilder, p: PlantParams, rng: np.random.Generator, crown: Crown, truss: tuple[int, float]
) -> _Peduncle:
    """Append the peduncle of truss ``truss`` (index, azimuth in rad) rising from the crown and arching out
    (down with ``truss_droop``), kept above the floor; returns where it ends."""
    t, az = truss
    radial = np.array([np.cos(az), np.sin(az), 0.0])
    side = np.array([-radial[1], radial[0], 0.0])
    L = p.peduncle_length_mm * rng.uniform(0.85, 1.15)
    p0 = radial * 0.6 * crown.radius_mm + np.array([0, 0, crown.top_z_mm * 0.6])
    rise = np.deg2rad(rng.uniform(30, 50))
    end = p0 + L * (0.8 * radial + np.array([0, 0, 0.5 - 1.3 * p.truss_droop]))
    p1 = p0 + 0.45 * L * (np.cos(rise) * radial + np.array([0, 0, np.sin(rise)]))
    p2 = end + 0.3 * L * (-0.6 * radial + np.array([0, 0, 0.55]))
    centre = bezier(p0, p1, p2, end, np.linspace(0, 1, 24))
    centre = stalk_on_floor(centre, p.stalk_radius_mm * 1.15, p)
    tv, tf = tube(centre, p.stalk_radius_mm * 1.15, 8)
    b.add(tv, tf, PART_PEDICEL)
    return _Peduncle(t, centre[-1], radial, side)


def _add_pedicel(
    b: MeshBuilder, p: PlantParams, rng: np.random.Generator, peduncle: _Peduncle, spread0: float
) -> BerrySlot:
    """Append a pedicel branching from a peduncle's end, ``spread0`` rad (jittered) off its outward direction,
    hanging mostly down; where it would reach the floor it ends ``REST_HEIGHT_MM`` above it. Returns its slot."""
    end, radial, side = peduncle.end, peduncle.radial, peduncle.side
    spread = spread0 + rng.normal(0, 0.1)
    out = np.cos(spread) * radial + np.sin(spread) * side
    Lp = p.pedicel_length_mm * rng.uniform(0.85, 1.15)
    # hanging end: mostly down, a little outward
    tilt = np.deg2rad(rng.uniform(5, 22))
    d_end = -np.cos(tilt) * np.array([0, 0, 1.0]) + np.sin(tilt) * out
    q3 = end + Lp * (0.55 * out + np.array([0, 0, -0.55]))
    q1 = end + 0.4 * Lp * (0.7 * out + np.array([0, 0, 0.35]))
    q2 = q3 - 0.35 * Lp * d_end
    centre = bezier(end, q1, q2, q3, np.linspace(0, 1, 16))
    lifted = stalk_on_floor(centre, p.stalk_radius_mm, p, REST_HEIGHT_MM)
    rests = lifted[-1, 2] > centre[-1, 2] + 0.5
    centre = lifted
    tv, tf = tube(centre, p.stalk_radius_mm, 8)
    fr = b.add(tv, tf, PART_PEDICEL)
    tang = centre[-1] - centre[-2]
    if rests:  # the pedicel ends on the surface: its berry lies outwards on it, not along the stalk
        tang = out * np.cos(np.deg2rad(20.0)) - np.array([0, 0, np.sin(np.deg2rad(20.0))])
    return BerrySlot(centre[-1].copy(), tang / fm.norm(tang), peduncle.truss, fr, centre.copy(), bool(rests))
