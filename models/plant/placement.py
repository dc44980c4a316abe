"""Berries hung on a built plant: stem top on the pedicel end, swung clear of the leaves and of each other,
or lying on the floor; and the clearances of a placement."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common import fixedmath as fm

from .clearance import LeafIndex, bodies_clear, body_world, penetration
from .mesh import PlantMesh
from .rotations import align, axis_angle


@dataclass
class PlacedBerry:
    """A berry placed on a plant by :func:`place_berries`: the slot and berry mesh used, its pose in the plant
    frame (R model to plant, t in mm)."""

    slot: int  # index into plant.slots
    berry: int  # index into the berry_meshes given to place_berries
    R: np.ndarray  # (3, 3) model -> world (plant frame)
    t: np.ndarray  # (3,) mm


def berry_stem_top(mesh) -> tuple[np.ndarray, np.ndarray]:
    """(stem top point, unit direction base -> top of the stem) of a StrawberryMesh, model frame, mm.

    ``build_strawberry`` appends the stem last; its last two vertices are the stem's base and top cap centres.
    """
    if not mesh.params.stem:
        raise ValueError("a berry hung on a plant needs its stem (StrawberryParams.stem=True)")
    top, base = mesh.vertices[-1], mesh.vertices[-2]
    d = top - base
    return top.copy(), d / fm.norm(d)


# swing candidates (degrees away from the hanging direction, azimuth) tried in order when a berry hits a leaf
_SWINGS = [(0, 0)] + [(sw, az) for sw in (12, 24, 36) for az in range(0, 360, 60)]


def place_berries(plant: PlantMesh, berry_meshes, rng: np.random.Generator, max_penetration_mm: float = 1.0):
    """Hang ``berry_meshes[i]`` on ``plant.slots[i]`` (as many as both allow): stem top on the pedicel end.

    The berry's stem (base -> top) is aligned against the pedicel's end direction, so the berry hangs on
    along the pedicel, tip down, with a random spin about that axis. If the body would penetrate a leaf by
    more than ``max_penetration_mm`` (or an already hung berry), the berry is swung about the pedicel end through a fixed list of
    candidates; if none clears, the slot is skipped. Deterministic given ``rng``'s state.
    Returns a list of ``PlacedBerry``. Pass ``EVAL_RES`` meshes for speed: a strawberry's resolutions share
    one model frame and stem top, so the poses hold for its full-resolution mesh too.
    """
    idx = LeafIndex(plant)
    out, bodies = [], []
    for i, (slot, mesh) in enumerate(zip(plant.slots, berry_meshes, strict=False)):
        top, up = berry_stem_top(mesh)
        spin = float(rng.uniform(0, 2 * np.pi))
        d = slot.direction / fm.norm(slot.direction)
        R0 = fm.matmul(align(up, -d), axis_angle(up, spin))
        perp = np.cross(d, [1.0, 0, 0])
        if fm.norm(perp) < 1e-6:
            perp = np.cross(d, [0, 1.0, 0])
        perp /= fm.norm(perp)
        # a berry on the floor lies on it (``lie_on_floor``; 1.5 mm up: on the leaves lying there), turned
        # about the vertical to clear the leaves
        swings = _SWINGS if not slot.rests else [(0, az) for az in (0, 30, -30, 60, -60)]
        for sw, az in swings:
            if slot.rests:
                R = lie_on_floor(
                    mesh.vertices,
                    fm.matmul(axis_angle([0, 0, 1.0], np.deg2rad(az)), R0),
                    top,
                    slot.point_mm,
                    plant.params.floor_mm,
                    gap_mm=1.5,
                )
                if R is None:
                    continue
            else:
                axis = fm.matmul(axis_angle(d, np.deg2rad(az)), perp)
                R = fm.matmul(axis_angle(axis, np.deg2rad(sw)), R0)
            t = slot.point_mm - fm.matmul(R, top)
            body = body_world(mesh, R, t)
            if not bodies_clear(body, bodies, max_penetration_mm):
                continue
            pen = penetration(body, idx.points, clearance=False)
            if pen >= -max_penetration_mm:
                out.append(PlacedBerry(i, i, R, t))
                bodies.append(body)
                break
    return out


def lie_on_floor(vertices, R, top, pivot, floor_mm: float, max_deg: float = 120.0, gap_mm: float = 0.5):
    """Swing a berry (model vertices mm, rotation R, stem top ``top`` held at ``pivot``) about its stem top,
    outwards and up, just far enough that every vertex is ``gap_mm`` above the floor: the smallest such swing
    (to ~0.1 deg), so it lies touching the surface. Returns the rotation, or None if none up to ``max_deg``."""
    rel = fm.matmul(vertices - top, R.T)
    c = rel.mean(0)
    u = np.array([c[0], c[1], 0.0])
    u = u / fm.norm(u) if fm.norm(u) > 1e-9 else np.array([1.0, 0.0, 0.0])
    axis = np.cross(u, [0.0, 0.0, 1.0])  # positive angles lift the body (u turns towards +z)

    def clear(deg):
        return (
            float((fm.matmul(rel, axis_angle(axis, np.deg2rad(deg)).T))[:, 2].min()) + pivot[2]
            >= floor_mm + gap_mm
        )

    if clear(0.0):
        return R
    deg = smallest_swing(clear, max_deg)
    return None if deg is None else fm.matmul(axis_angle(axis, np.deg2rad(deg)), R)


def smallest_swing(clear, max_deg: float = 120.0, step_deg: float = 5.0) -> float | None:
    """The smallest angle in (0, ``max_deg``] at which ``clear(deg)`` holds, to ~0.1 deg: steps of
    ``step_deg``, then six bisections of the step where it first holds. None when no step clears."""
    prev = 0.0
    for deg in np.arange(step_deg, max_deg + 1e-9, step_deg):
        if clear(deg):
            a, b = prev, float(deg)
            for _ in range(6):
                m = 0.5 * (a + b)
                a, b = (a, m) if clear(m) else (m, b)
            return b
        prev = float(deg)
    return None


def berry_body(mesh, R: np.ndarray, t_mm: np.ndarray):
    """A strawberry's closed body (skin) at pose (R, t mm), as a trimesh: for clearance checks."""
    return body_world(mesh, np.asarray(R, dtype=np.float64), np.asarray(t_mm, dtype=np.float64))


def berries_clear(body, others, tol_mm: float = 1.0) -> bool:
    """``body`` (from ``berry_body``) lies no deeper than ``tol_mm`` in any of ``others``, nor they in it."""
    return bodies_clear(body, others, tol_mm)


def leaf_clearance(plant: PlantMesh, mesh, R: np.ndarray, t_mm: np.ndarray, clearance: bool = True) -> float:
    """Signed clearance (mm) between a strawberry at pose (R, t mm, plant frame) and the plant's leaves:
    negative values are penetration depths; capped at 10 mm (``clearance=False``: 10 mm whenever no leaf
    enters the berry, without measuring how far the leaves are)."""
    return penetration(berry_body(mesh, R, t_mm), LeafIndex(plant).points, clearance=clearance)
