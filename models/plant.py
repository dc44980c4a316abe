"""Procedural strawberry plant geometry, bpy-free (numpy only at import time).

A plant is a pure function of ``PlantParams``: a crown at the origin (+Z up, ground at z = 0), petioles
(curved tubes) each carrying a trifoliate leaf (three ovate, serrated leaflets, each a thin closed solid
with a midrib fold and a gentle curl), and peduncles that branch into pedicels ending at *berry slots*:
the pedicel's end point and its end direction (mm, pointing along the pedicel, roughly downwards), where a
berry from ``models.strawberry`` hangs by its stem top.

Parts (per-face ``part`` ids): 0 crown, 1 petiole, 2 leaf, 3 peduncle/pedicel.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from common import fixedmath as fm

from .deform import proportional_edit
from .strawberry import closed_sheet, grid_faces, orient_outward

PART_CROWN, PART_PETIOLE, PART_LEAF, PART_PEDICEL = 0, 1, 2, 3


def _range(name: str, lo: float, hi: float):
    return name, lo, hi


# (field, lower bound, upper bound) for every numeric field; ranges (lo, hi) fields are checked per end.
_SCALARS = (
    _range("leaf_count", 1, 40),
    _range("petiole_length_mm", 20.0, 400.0),
    _range("petiole_radius_mm", 0.3, 5.0),
    _range("leaflet_length_mm", 10.0, 150.0),
    _range("leaflet_aspect", 0.3, 1.2),
    _range("teeth", 3, 25),
    _range("tooth_depth", 0.05, 0.3),
    _range("fold_deg", 0.0, 60.0),
    _range("curl", 0.0, 0.6),
    _range("leaf_thickness_mm", 0.05, 2.0),
    _range("truss_count", 0, 8),
    _range("berries_per_truss", 1, 6),
    _range("peduncle_length_mm", 20.0, 300.0),
    _range("pedicel_length_mm", 5.0, 120.0),
    _range("stalk_radius_mm", 0.3, 4.0),
    _range("crown_radius_mm", 2.0, 40.0),
    _range("leaf_lift_deg", -30.0, 80.0),
    _range("truss_droop", 0.0, 1.5),
    _range("truss_fan_deg", 0.0, 360.0),
    _range("petiole_spread_deg", 0.0, 40.0),
    _range("petiole_droop", 0.0, 1.5),
    _range("floor_mm", -1000.0, 1000.0),
    _range("edge_mm", -1000.0, 1000.0),
)


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant's geometry depends on. Sampled by ``sample_plant_params``."""

    leaf_count: int = 6
    petiole_length_mm: float = 150.0
    petiole_radius_mm: float = 1.4
    leaflet_length_mm: float = 55.0
    leaflet_aspect: float = 0.68  # width / length of the central leaflet
    teeth: int = 12  # teeth on each side of a leaflet's margin
    tooth_depth: float = 0.08  # tooth depth relative to the local half-width
    fold_deg: float = 18.0  # midrib fold: each half rises by this angle (V shape)
    curl: float = 0.18  # downward curl of the tip, relative to the leaflet length
    leaf_thickness_mm: float = 0.3
    truss_count: int = 2
    berries_per_truss: int = 2
    peduncle_length_mm: float = 90.0
    pedicel_length_mm: float = 30.0
    stalk_radius_mm: float = 1.1
    crown_radius_mm: float = 9.0
    leaf_lift_deg: float = 25.0  # leaf blade's pitch above horizontal at the petiole tip
    truss_droop: float = 0.0  # 0: peduncles rise from the crown; 1: they arch over and hang ~0.8 length down
    truss_fan_deg: float = 360.0  # trusses spread evenly around the crown (360) or fan out to one side
    petiole_spread_deg: float = (
        0.0  # added to each petiole's lean from vertical (25-50 deg): a wider, lower rosette
    )
    # how far petioles bend under their blades: each leaf sags by 45 deg x petiole_droop x (petiole length /
    # 150 mm)^1.5 x (leaflet length / 55 mm)^2, so long petioles with big blades droop most (0: upright)
    petiole_droop: float = 0.0
    # the surface the plant stands on (z, mm; -1000: none) and its edge along +x (mm from the crown): leaves
    # and stalks that would go below the surface on the near side of the edge lie on it instead, trusses
    # there end ``REST_HEIGHT_MM`` above it (where a berry lying on the surface has its calyx); past the edge
    # (the aisle side) they hang free, and trusses fan out towards +x
    floor_mm: float = -1000.0
    edge_mm: float = 1000.0
    seed: int = 0  # drives per-organ variation (azimuths, lengths, bends)

    def replace(self, **kw) -> PlantParams:
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PlantParams:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown plant parameter(s) {sorted(unknown)}; allowed: {sorted(known)}")
        return cls(**d)

    def validate(self) -> None:
        for name, lo, hi in _SCALARS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(f"plant parameter {name} must be a number in [{lo}, {hi}], got {v!r}")
            if not np.isfinite(v) or not lo <= v <= hi:
                raise ValueError(f"plant parameter {name} must be in [{lo}, {hi}], got {v}")
        for name in ("leaf_count", "teeth", "truss_count", "berries_per_truss", "seed"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ValueError(f"plant parameter {name} must be an integer, got {getattr(self, name)!r}")


# Ranges of ``sample_plant_params`` (a day-neutral cultivar in a table-top gutter, literature-sized).
DEFAULT_RANGES = {
    "leaf_count": (4, 9),
    "petiole_length_mm": (100.0, 190.0),
    "leaflet_length_mm": (40.0, 65.0),
    "leaflet_aspect": (0.6, 0.78),
    "teeth": (9, 15),
    "tooth_depth": (0.06, 0.12),
    "fold_deg": (10.0, 28.0),
    "curl": (0.08, 0.25),
    "truss_count": (1, 3),
    "berries_per_truss": (1, 3),
    "peduncle_length_mm": (70.0, 120.0),
    "pedicel_length_mm": (20.0, 40.0),
    "leaf_lift_deg": (10.0, 40.0),
}


# Ranges drawn only when given (so the default draws, and the plants they make, stay as they were).
OPTIONAL_RANGES = {
    "truss_droop": (0.0, 0.0),
    "truss_fan_deg": (360.0, 360.0),
    "petiole_spread_deg": (0.0, 0.0),
    "petiole_droop": (0.0, 0.0),
}

REST_HEIGHT_MM = 13.0  # a lying berry's calyx above the surface it lies on (about half its diameter)
RANGE_KEYS = tuple(sorted(set(DEFAULT_RANGES) | set(OPTIONAL_RANGES)))


def sample_plant_params(
    rng: np.random.Generator, ranges: dict | None = None, seed: int | None = None
) -> PlantParams:
    """Draw a plant; ``ranges`` overrides entries of ``DEFAULT_RANGES`` or adds ``OPTIONAL_RANGES`` ones
    (integers: inclusive ranges)."""
    r = dict(DEFAULT_RANGES)
    for k, v in (ranges or {}).items():
        if k not in RANGE_KEYS:
            raise ValueError(f"unknown plant range {k!r}; allowed: {list(RANGE_KEYS)}")
        if len(v) != 2 or not v[0] <= v[1]:
            raise ValueError(f"plant range {k} must be [lo, hi] with lo <= hi, got {v!r}")
        r[k] = tuple(v)
    ints = {"leaf_count", "teeth", "truss_count", "berries_per_truss"}
    kw = {}
    for k in sorted(r):
        lo, hi = r[k]
        kw[k] = int(rng.integers(int(lo), int(hi) + 1)) if k in ints else round(float(rng.uniform(lo, hi)), 3)
    kw["seed"] = int(rng.integers(0, 2**31 - 1)) if seed is None else int(seed)
    p = PlantParams(**kw)
    p.validate()
    return p


@dataclass
class BerrySlot:
    """Where a berry hangs on a plant: the pedicel's end (mm, plant frame) and its outward direction, the
    truss, the pedicel's faces and centreline, and whether the berry rests on the plant's floor."""

    point_mm: np.ndarray  # pedicel end (3,)
    direction: np.ndarray  # unit tangent of the pedicel at its end, pointing out of the pedicel
    truss: int = 0
    face_range: tuple[int, int] = (0, 0)  # the pedicel tube's faces [start, stop) in PlantMesh.faces
    centreline: np.ndarray | None = None  # (n, 3) the pedicel's centreline, from the peduncle to this end
    rests: bool = False  # the pedicel ends on the plant's floor: its berry lies on the surface

    def point_from_end(self, d_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """The centreline point ``d_mm`` (arc length) back from the pedicel's end, and the unit tangent
        there (pointing towards the end): where a harvester cuts the pedicel, and along which axis."""
        c = self.centreline
        seg = fm.norm(np.diff(c, axis=0), axis=1)
        back = np.concatenate([[0.0], np.cumsum(seg[::-1])])  # arc length from the end, per reversed point
        k = int(np.searchsorted(back, d_mm))
        k = min(max(k, 1), len(c) - 1)
        a, b = c[::-1][k - 1], c[::-1][k]  # a nearer the end
        f = (d_mm - back[k - 1]) / max(back[k] - back[k - 1], 1e-12)
        f = float(np.clip(f, 0.0, 1.0))
        tang = a - b
        return a + f * (b - a), tang / fm.norm(tang)


@dataclass
class Leaflet:
    """One leaflet of a built plant: its faces ``[start, stop)`` in :class:`PlantMesh`, the vertex grid of its
    upper sheet and its number of marginal teeth."""

    face_range: tuple[int, int]  # [start, stop) into PlantMesh.faces
    grid: np.ndarray  # (rows, cols) vertex indices of the upper sheet; column 0 and -1 are the margins
    teeth: int = 0


@dataclass
class PlantMesh:
    """A built strawberry plant without its berries: vertices (mm), triangles with a part id per face (crown,
    petiole, leaf, pedicel), its parameters, the berry slots, the leaflets and the leaf count."""

    vertices: np.ndarray
    faces: np.ndarray
    part: np.ndarray
    params: PlantParams
    slots: list = field(default_factory=list)
    leaflets: list = field(default_factory=list)
    leaf_count: int = 0


# ----------------------------------------------------------------------------------------------------------
# Tubes


def _bezier(p0, p1, p2, p3, s):
    s = s[:, None]
    return (
        fm.power(1 - s, 3) * p0 + 3 * ((1 - s) ** 2) * s * p1 + 3 * (1 - s) * s**2 * p2 + fm.power(s, 3) * p3
    )


def tube(centre: np.ndarray, radius, n_around: int = 8):
    """A closed tube (capped) around a centreline (n, 3); radius scalar or (n,). Returns verts, faces."""
    n = len(centre)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    tangent = np.gradient(centre, axis=0)
    tangent /= fm.norm(tangent, axis=1, keepdims=True)
    ang = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    ref = np.array([1.0, 0.0, 0.0]) if abs(tangent[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    rings = []
    for i in range(n):
        t = tangent[i]
        u = ref - t * fm.matmul(ref, t)
        u /= fm.norm(u)
        v = np.cross(t, u)
        ref = u  # rotation-minimising frame, carried along
        rings.append(centre[i] + radius[i] * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v))
    verts = np.concatenate(rings + [centre[:1], centre[-1:]])
    faces = [grid_faces(n, n_around, 0, wrap=True)]
    j = np.arange(n_around)
    b, e = len(verts) - 2, len(verts) - 1
    faces.append(np.stack([np.full(n_around, b), (j + 1) % n_around, j], 1))
    last = (n - 1) * n_around
    faces.append(np.stack([last + j, last + (j + 1) % n_around, np.full(n_around, e)], 1))
    faces = np.concatenate(faces)
    return verts, orient_outward(verts, faces)


# ----------------------------------------------------------------------------------------------------------
# Leaflets


TOOTH_SPAN = (0.28, 0.93)  # the serrated part of the margin, as a fraction of the leaflet's length


def leaflet_halfwidth(s: np.ndarray, width: float, teeth: int, tooth_depth: float) -> np.ndarray:
    """Half-width of an ovate leaflet along s in [0, 1] (base to tip), with ``teeth`` teeth on the margin.

    The blade is cuneate at the base, widest a little above the middle, rounded to an acute tip; the teeth
    bulge out from each notch and fall back into the next over the outer ~65 % of the margin (``TOOTH_SPAN``).
    """
    s = np.asarray(s, dtype=np.float64)
    base = fm.power(s, 0.8) * fm.power(1.0 - s, 0.45)
    smax = 0.8 / 1.25
    base = base / (fm.power(smax, 0.8) * fm.power(1 - smax, 0.45))
    hw = 0.5 * width * base
    s0, s1 = TOOTH_SPAN
    u = np.clip((s - s0) / (s1 - s0), 0.0, 1.0) * teeth  # tooth coordinate
    frac = u - np.floor(u)
    # each tooth bulges out quickly from its notch and falls back into the next (crenate-serrate); the tooth
    # height is a fraction of the blade's half-width, so teeth stay visible towards the narrowing tip
    saw = np.where((s > s0) & (s < s1), np.sqrt(frac), 0.0)
    amp = tooth_depth * 0.5 * width * np.sqrt(np.clip(base, 0.0, None))
    hw = hw * (1.0 - tooth_depth) + 2.0 * amp * saw
    return np.maximum(hw, 0.05)


def _leaflet_sheet(length, width, p: PlantParams, rng):
    """Upper and lower sheets (rows, cols, 3) of one leaflet in its local frame (x along, y across, z up)."""
    teeth = int(p.teeth)
    rows = 8 * teeth + 24
    cols = 11
    # rows: uniform in s, plus the exact tooth tips and notches so each tooth is resolved
    s = np.linspace(0.0, 1.0, rows)
    s0, s1 = TOOTH_SPAN
    tips = s0 + (s1 - s0) * (np.arange(1, teeth + 1) - 1e-3) / teeth
    notch = s0 + (s1 - s0) * (np.arange(1, teeth + 1)) / teeth
    s = np.unique(np.concatenate([s, tips, notch + 1e-3]))
    s = s[(s >= 0) & (s <= 1)]
    hw = leaflet_halfwidth(s, width, teeth, p.tooth_depth)
    w = np.linspace(-1.0, 1.0, cols)
    x = (s * length)[:, None] * np.ones_like(w)[None]
    y = hw[:, None] * w[None]
    fold = fm.tan(np.deg2rad(p.fold_deg))
    # midrib fold (V, edges up), secondary-vein ripples near the margin, tip curling down
    z = fold * np.abs(y) - p.curl * length * s[:, None] ** 2
    z = z + 0.012 * length * np.sin(np.pi * s * (teeth + 1))[:, None] * np.abs(w[None]) ** 2
    top = np.stack(np.broadcast_arrays(x, y, z), -1)
    # one proportional edit for individuality, as on the sepals
    flat = top.reshape(-1, 3)
    c = top[int(rng.integers(len(s) // 3, len(s))), int(rng.integers(0, cols))]
    d = rng.normal(size=3) * np.array([0.2, 0.2, 1.0])
    d = d / (fm.norm(d) + 1e-12) * 0.05 * length
    flat = proportional_edit(flat, c, d, radius=0.5 * length)
    top = flat.reshape(len(s), cols, 3)
    nrm = np.cross(np.gradient(top, axis=0), np.gradient(top, axis=1))
    nrm /= fm.norm(nrm, axis=2, keepdims=True) + 1e-12
    nrm *= np.sign(nrm[..., 2:3].mean() + 1e-12)
    bottom = top - p.leaf_thickness_mm * nrm
    return top, bottom


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _floor_lift(points: np.ndarray, p: PlantParams, lift: float | np.ndarray = 0.0) -> np.ndarray:
    """How far each point must rise to lie ``lift`` mm above the plant's floor (0 past the edge, or none)."""
    if p.floor_mm <= -1000.0:
        return np.zeros(len(points))
    on = points[:, 0] < p.edge_mm
    return np.where(on, np.maximum(p.floor_mm + lift - points[:, 2], 0.0), 0.0)


def _rest_on_floor(top: np.ndarray, bottom: np.ndarray, p: PlantParams):
    """Leaflet sheets (rows, cols, 3): the part below the floor lies on it (both sheets move up together)."""
    shape = top.shape
    low = np.where(
        (top[..., 2] < bottom[..., 2])[..., None], top, bottom
    )  # a hanging blade may be upside down
    dz = np.maximum(_floor_lift(low.reshape(-1, 3), p, 0.5), _floor_lift(top.reshape(-1, 3), p, 0.5))
    dz = dz.reshape(shape[:2])
    top, bottom = top.copy(), bottom.copy()
    top[..., 2] += dz
    bottom[..., 2] += dz
    return top, bottom


def _stalk_on_floor(centre: np.ndarray, radius: float, p: PlantParams, end_rest: float = 0.0) -> np.ndarray:
    """A stalk's centreline kept ``radius`` (rising to ``end_rest`` at its end) above the floor."""
    lift = radius + 0.3 + (end_rest - radius) * np.clip(np.linspace(-1.0, 1.0, len(centre)), 0.0, 1.0) ** 2
    out = centre.copy()
    out[:, 2] += _floor_lift(centre, p, lift if end_rest else radius + 0.3)
    return out


def leaf_sag_deg(p: PlantParams, petiole_mm: float, leaflet_mm: float) -> float:
    """How far a leaf bends down under its blade (degrees): grows with the petiole's length and the load."""
    return float(
        np.clip(
            45.0 * p.petiole_droop * fm.power(petiole_mm / 150.0, 1.5) * (leaflet_mm / 55.0) ** 2, 0.0, 100.0
        )
    )


# ----------------------------------------------------------------------------------------------------------


class _Builder:
    def __init__(self):
        self.V, self.F, self.P = [], [], []
        self.n = 0
        self.nf = 0

    def add(self, v, f, part):
        self.V.append(v)
        self.F.append(f + self.n)
        self.P.append(np.full(len(f), part, np.uint8))
        start = self.nf
        self.n += len(v)
        self.nf += len(f)
        return start, self.nf


def build_plant(p: PlantParams) -> PlantMesh:
    """Build a plant's mesh from its parameters (pure function of ``p``); mm, crown base at the origin."""
    p.validate()
    rng = np.random.default_rng(np.random.SeedSequence([int(p.seed), 11]))
    b = _Builder()
    leaflets: list[Leaflet] = []
    slots: list[BerrySlot] = []

    # crown: a squat, slightly bumpy ellipsoid at the base
    from .strawberry import _ellipsoid

    ev, ef = _ellipsoid(16)
    cr = p.crown_radius_mm
    ev = ev[:, [1, 2, 0]] * np.array([cr, cr, 0.9 * cr]) + np.array([0, 0, 0.9 * cr])
    b.add(ev, orient_outward(ev, ef), PART_CROWN)
    top_z = 1.6 * cr

    # leaves: golden-angle azimuths so the rosette is even
    phase = rng.uniform(0, 2 * np.pi)
    golden = np.pi * (3 - np.sqrt(5))
    for k in range(int(p.leaf_count)):
        az = phase + k * golden + rng.normal(0, 0.1)
        radial = np.array([np.cos(az), np.sin(az), 0.0])
        L = p.petiole_length_mm * rng.uniform(0.8, 1.15)
        lean = np.deg2rad(rng.uniform(25, 50) + p.petiole_spread_deg)  # from vertical
        sag = np.deg2rad(leaf_sag_deg(p, L, p.leaflet_length_mm))  # 0 without petiole_droop
        p0 = radial * 0.5 * cr + np.array([0, 0, top_z * 0.8])
        chord = lean + 0.5 * sag  # a drooping petiole rises, arches over and comes down: its chord leans out
        tip = p0 + L * (1.0 - 0.12 * sag / np.pi) * (np.sin(chord) * radial + np.array([0, 0, np.cos(chord)]))
        # arching: the petiole leans out more at the top (and bends over under its blade)
        end = min(lean * 1.6 + 1.2 * sag, np.deg2rad(165.0))
        p1 = p0 + 0.35 * L * np.array([0, 0, 1.0]) + 0.05 * L * radial
        p2 = tip - 0.3 * L * (np.sin(end) * radial + np.array([0, 0, np.cos(end)]))
        centre = _bezier(p0, p1, p2, tip, np.linspace(0, 1, 28))
        rad = p.petiole_radius_mm * (1.0 + 0.3 * (1 - np.linspace(0, 1, 28)))
        centre = _stalk_on_floor(centre, float(rad.max()), p)
        tip = centre[-1]
        tv, tf = tube(centre, rad, 8)
        b.add(tv, tf, PART_PETIOLE)
        # trifoliate blade frame at the tip: forward = radial, pitched up by leaf_lift (down by the sag)
        pitch = np.deg2rad(p.leaf_lift_deg + rng.normal(0, 6)) - 0.9 * sag
        R_leaf = fm.matmul(_rot_z(az), _rot_y(-pitch))
        for j, yaw in enumerate((0.0, 1.0, -1.0)):
            scale = 1.0 if j == 0 else rng.uniform(0.85, 0.95)
            length = p.leaflet_length_mm * scale * rng.uniform(0.92, 1.08)
            width = length * p.leaflet_aspect * (1.0 if j == 0 else rng.uniform(0.92, 1.02))
            ang = yaw * np.deg2rad(rng.uniform(62, 75))
            top, bottom = _leaflet_sheet(length, width, p, rng)
            # laterals sit a little lower, and tilt outward around their own axis
            roll = -yaw * np.deg2rad(rng.uniform(5, 15))
            c, s_ = np.cos(roll), np.sin(roll)
            R_roll = np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]])
            R = fm.matmul(fm.matmul(R_leaf, _rot_z(ang)), R_roll)
            offset = tip + fm.matmul(
                fm.matmul(R_leaf, _rot_z(ang)), np.array([4.0 if j == 0 else 3.0, 0.0, 0.0])
            )
            offset = offset + np.array([0.0, 0.0, 0.0 if j == 0 else -1.2])
            top_w = fm.matmul(top, R.T) + offset
            bot_w = fm.matmul(bottom, R.T) + offset
            top_w, bot_w = _rest_on_floor(top_w, bot_w, p)
            v, f = closed_sheet(top_w, bot_w)
            f = orient_outward(v, f)
            rows, cols = top.shape[:2]
            first = b.n
            fr = b.add(v, f, PART_LEAF)
            leaflets.append(Leaflet(fr, first + np.arange(rows * cols).reshape(rows, cols), int(p.teeth)))
            # a short petiolule joining the leaflet's base to the petiole tip
            base = top_w[0, cols // 2]
            pv, pf = tube(np.linspace(tip, base - (base - tip) * 0.0, 4), 0.7 * p.petiole_radius_mm, 6)
            b.add(pv, pf, PART_PETIOLE)

    # trusses: peduncles arch out and down from the crown, pedicels branch at their end and hang
    t_phase = rng.uniform(0, 2 * np.pi)
    if p.edge_mm < 1000.0:  # a support's edge: the trusses lean out over it (+x), as growers lay them
        t_phase = 0.0
    for t in range(int(p.truss_count)):
        if p.truss_fan_deg >= 360.0:
            az = t_phase + 2 * np.pi * (t + rng.uniform(-0.15, 0.15)) / max(int(p.truss_count), 1)
        else:  # fanned out to one side (as growers lay trusses over a gutter's edge), centred on t_phase
            n_t = max(int(p.truss_count), 1)
            az = t_phase + np.deg2rad(p.truss_fan_deg) * (t - (n_t - 1) / 2 + rng.uniform(-0.15, 0.15)) / n_t
        radial = np.array([np.cos(az), np.sin(az), 0.0])
        side = np.array([-radial[1], radial[0], 0.0])
        L = p.peduncle_length_mm * rng.uniform(0.85, 1.15)
        p0 = radial * 0.6 * cr + np.array([0, 0, top_z * 0.6])
        rise = np.deg2rad(rng.uniform(30, 50))
        end = p0 + L * (0.8 * radial + np.array([0, 0, 0.5 - 1.3 * p.truss_droop]))
        p1 = p0 + 0.45 * L * (np.cos(rise) * radial + np.array([0, 0, np.sin(rise)]))
        p2 = end + 0.3 * L * (-0.6 * radial + np.array([0, 0, 0.55]))
        centre = _bezier(p0, p1, p2, end, np.linspace(0, 1, 24))
        centre = _stalk_on_floor(centre, p.stalk_radius_mm * 1.15, p)
        end = centre[-1]
        tv, tf = tube(centre, p.stalk_radius_mm * 1.15, 8)
        b.add(tv, tf, PART_PEDICEL)
        n_b = int(p.berries_per_truss)
        for k in range(n_b):
            spread = (k - (n_b - 1) / 2.0) * 1.1 + rng.normal(0, 0.1)
            out = np.cos(spread) * radial + np.sin(spread) * side
            Lp = p.pedicel_length_mm * rng.uniform(0.85, 1.15)
            # hanging end: mostly down, a little outward
            tilt = np.deg2rad(rng.uniform(5, 22))
            d_end = -np.cos(tilt) * np.array([0, 0, 1.0]) + np.sin(tilt) * out
            q3 = end + Lp * (0.55 * out + np.array([0, 0, -0.55]))
            q1 = end + 0.4 * Lp * (0.7 * out + np.array([0, 0, 0.35]))
            q2 = q3 - 0.35 * Lp * d_end
            centre = _bezier(end, q1, q2, q3, np.linspace(0, 1, 16))
            lifted = _stalk_on_floor(centre, p.stalk_radius_mm, p, REST_HEIGHT_MM)
            rests = lifted[-1, 2] > centre[-1, 2] + 0.5
            centre = lifted
            tv, tf = tube(centre, p.stalk_radius_mm, 8)
            fr = b.add(tv, tf, PART_PEDICEL)
            tang = centre[-1] - centre[-2]
            if rests:  # the pedicel ends on the surface: its berry lies outwards on it, not along the stalk
                tang = out * np.cos(np.deg2rad(20.0)) - np.array([0, 0, np.sin(np.deg2rad(20.0))])
            slots.append(
                BerrySlot(centre[-1].copy(), tang / fm.norm(tang), t, fr, centre.copy(), bool(rests))
            )

    return PlantMesh(
        vertices=np.concatenate(b.V).astype(np.float64),
        faces=np.concatenate(b.F).astype(np.int64),
        part=np.concatenate(b.P),
        params=p,
        slots=slots,
        leaflets=leaflets,
        leaf_count=int(p.leaf_count),
    )


# ----------------------------------------------------------------------------------------------------------
# Berries on the plant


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


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a to unit vector b."""
    v = np.cross(a, b)
    c = float(fm.matmul(a, b))
    if c < -1 + 1e-9:
        axis = np.cross(a, [1.0, 0, 0])
        if fm.norm(axis) < 1e-6:
            axis = np.cross(a, [0, 1.0, 0])
        axis /= fm.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + fm.matmul(vx, vx) / (1 + c)


def _axis_angle(axis, ang):
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / fm.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(ang) * k + fm.matmul((1 - np.cos(ang)) * k, k)


class _LeafIndex:
    """The plant's leaf vertices, for penetration checks (computed once per plant)."""

    def __init__(self, plant: PlantMesh):
        pts = getattr(plant, "_leaf_points", None)
        if pts is None:
            # every third leaf vertex: the blades' rows lie ~0.5 mm apart, so a blade that enters a berry
            # still leaves several of these inside it, at a third of the cost of the checks
            pts = plant.vertices[np.unique(plant.faces[plant.part == PART_LEAF])][::3]
            plant._leaf_points = pts
        self.points = pts


def _body_world(mesh, R, t):
    import trimesh

    from .strawberry import PART_SKIN

    f = mesh.faces[mesh.part == PART_SKIN]
    used = np.unique(f)
    remap = np.full(len(mesh.vertices), -1)
    remap[used] = np.arange(len(used))
    return trimesh.Trimesh(fm.matmul(mesh.vertices[used], R.T) + t, remap[f], process=False)


def _inside(body, points: np.ndarray) -> np.ndarray:
    """``body.contains(points)``, ray-testing only the points inside the body's convex hull (which holds the
    body, so the points outside it are outside the body): the same answer at a fraction of the rays."""
    from scipy.spatial import cKDTree

    hull = body.convex_hull
    n = np.asarray(hull.face_normals)
    off = fm.dot_rows(n, np.asarray(hull.triangles[:, 0]))
    in_hull = np.flatnonzero(np.all(fm.matmul(points, n.T) <= off + 1e-6, axis=1))
    out = np.zeros(len(points), dtype=bool)
    if len(in_hull):
        # points more than 1 mm outside the surface along the nearest vertex's normal are outside (a berry's
        # body is near-convex at that scale): only the rest pay for the exact winding number
        v, vn = np.asarray(body.vertices), np.asarray(body.vertex_normals)
        _, j = cKDTree(v).query(points[in_hull])
        sd = fm.dot_rows(points[in_hull] - v[j], vn[j])
        maybe = in_hull[sd < 1.0]
        if len(maybe):
            out[maybe] = _winding_number(np.asarray(body.triangles), points[maybe]) > 0.5
    return out


def _winding_number(tri: np.ndarray, points: np.ndarray, chunk: int = 2_000_000) -> np.ndarray:
    """Generalised winding number of a closed triangle mesh (n, 3, 3) about each point: ~1 inside, ~0 outside.

    The sum of the triangles' signed solid angles (Van Oosterom and Strackee's formula) over 4 pi; exact for a
    closed, consistently oriented mesh and vectorised, where casting a ray per point is slow.
    """
    w = np.zeros(len(points))
    step = max(1, chunk // max(len(tri), 1))
    for s in range(0, len(points), step):
        a, b, c = (tri[None, :, k, :] - points[s : s + step, None, :] for k in range(3))
        la, lb, lc = (fm.norm(x, axis=2) for x in (a, b, c))
        det = fm.dot_rows(a, np.cross(b, c))
        den = la * lb * lc + fm.dot_rows(a, b) * lc + fm.dot_rows(b, c) * la + fm.dot_rows(c, a) * lb
        w[s : s + step] = fm.arctan2(det, den).sum(1) / (2 * np.pi)
    return np.abs(w)


def _penetration(body, leaf_points, margin=10.0, clearance: bool = True) -> float:
    """Signed clearance (mm) between a berry body and the leaves: negative = penetration depth.

    Penetration: the deepest leaf vertex inside the (closed) body, measured to the body's surface. (A body
    vertex inside a leaflet lies at most half the leaf's thickness, <= 1 mm, from its surface; a blade cutting
    through a berry leaves some of its vertices inside the body, the rows being < 1 mm apart.) Clearance: the nearest leaf vertex to the body surface,
    capped at ``margin`` when no leaf vertex lies within ``margin`` of the body's bounding box. With
    ``clearance=False`` a body that no leaf vertex enters gives ``margin`` without measuring how far away the
    leaves are (closest-point queries are most of the cost of hanging berries; the placement only needs the
    penetration).
    """
    import trimesh

    pad = (
        margin if clearance else 0.5
    )  # penetration alone: only points inside the body's box can be inside it
    lo, hi = body.bounds[0] - pad, body.bounds[1] + pad
    near = leaf_points[np.all((leaf_points >= lo) & (leaf_points <= hi), axis=1)]
    if len(near) == 0:
        return float(margin)
    inside = _inside(body, near)
    if inside.any():
        _, dist, _ = trimesh.proximity.closest_point(body, near[inside])
        return min(-float(dist.max()), float(margin))
    if not clearance:
        return float(margin)
    _, dist, _ = trimesh.proximity.closest_point(body, near)
    return min(float(dist.min()), float(margin))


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
    idx = _LeafIndex(plant)
    out, bodies = [], []
    for i, (slot, mesh) in enumerate(zip(plant.slots, berry_meshes, strict=False)):
        top, up = berry_stem_top(mesh)
        spin = float(rng.uniform(0, 2 * np.pi))
        d = slot.direction / fm.norm(slot.direction)
        R0 = fm.matmul(_align(up, -d), _axis_angle(up, spin))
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
                    fm.matmul(_axis_angle([0, 0, 1.0], np.deg2rad(az)), R0),
                    top,
                    slot.point_mm,
                    plant.params.floor_mm,
                    gap_mm=1.5,
                )
                if R is None:
                    continue
            else:
                axis = fm.matmul(_axis_angle(d, np.deg2rad(az)), perp)
                R = fm.matmul(_axis_angle(axis, np.deg2rad(sw)), R0)
            t = slot.point_mm - fm.matmul(R, top)
            body = _body_world(mesh, R, t)
            if not _berries_clear(body, bodies, max_penetration_mm):
                continue
            pen = _penetration(body, idx.points, clearance=False)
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
            float((fm.matmul(rel, _axis_angle(axis, np.deg2rad(deg)).T))[:, 2].min()) + pivot[2]
            >= floor_mm + gap_mm
        )

    if clear(0.0):
        return R
    deg = smallest_swing(clear, max_deg)
    return None if deg is None else fm.matmul(_axis_angle(axis, np.deg2rad(deg)), R)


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


def _berries_clear(body, others, tol: float) -> bool:
    """No vertex of ``body`` lies deeper than ``tol`` inside another berry's body, nor the other way round.

    Depth from the nearest vertex of the other body along its vertex normal (berry bodies are near-convex).
    """
    for o in others:
        lo, hi = np.maximum(body.bounds[0], o.bounds[0]), np.minimum(body.bounds[1], o.bounds[1])
        if np.any(lo > hi):
            continue
        for a, b in ((body, o), (o, body)):
            v = a.vertices[np.all((a.vertices >= lo) & (a.vertices <= hi), axis=1)]
            if not len(v):
                continue
            bv, bn = np.asarray(b.vertices), np.asarray(b.vertex_normals)
            d2 = (v * v).sum(1)[:, None] + (bv * bv).sum(1)[None] - fm.matmul(2.0 * v, bv.T)
            j = d2.argmin(1)
            depth = -fm.dot_rows(v - bv[j], bn[j])
            if depth.max() > tol:
                return False
    return True


def berry_body(mesh, R: np.ndarray, t_mm: np.ndarray):
    """A strawberry's closed body (skin) at pose (R, t mm), as a trimesh: for clearance checks."""
    return _body_world(mesh, np.asarray(R, dtype=np.float64), np.asarray(t_mm, dtype=np.float64))


def berries_clear(body, others, tol_mm: float = 1.0) -> bool:
    """``body`` (from ``berry_body``) lies no deeper than ``tol_mm`` in any of ``others``, nor they in it."""
    return _berries_clear(body, others, tol_mm)


def leaf_clearance(plant: PlantMesh, mesh, R: np.ndarray, t_mm: np.ndarray, clearance: bool = True) -> float:
    """Signed clearance (mm) between a strawberry at pose (R, t mm, plant frame) and the plant's leaves:
    negative values are penetration depths; capped at 10 mm (``clearance=False``: 10 mm whenever no leaf
    enters the berry, without measuring how far the leaves are)."""
    return _penetration(berry_body(mesh, R, t_mm), _LeafIndex(plant).points, clearance=clearance)


# ----------------------------------------------------------------------------------------------------------
# Flowers (distractors on the trusses)

FLOWER_PETAL, FLOWER_CENTRE = 0, 1


def build_flower(rng: np.random.Generator, diameter_mm: float = 25.0):
    """A strawberry flower: five white, cupped, obovate petals around a yellow receptacle, facing +Z, its
    base (where the pedicel joins) at the origin. Returns (vertices mm, faces, part: 0 petal, 1 centre)."""
    from .strawberry import _ellipsoid

    V, F, P = [], [], []
    n = 0
    cr = 0.16 * diameter_mm
    ev, ef = _ellipsoid(12)
    ev = ev[:, [1, 2, 0]] * np.array([cr, cr, 0.7 * cr]) + np.array([0, 0, 0.6 * cr])
    V.append(ev)
    F.append(orient_outward(ev, ef))
    P.append(np.full(len(ef), FLOWER_CENTRE))
    n += len(ev)
    L = 0.5 * diameter_mm
    phase = rng.uniform(0, 2 * np.pi)
    for k in range(5):
        az = phase + 2 * np.pi * k / 5 + rng.normal(0, 0.06)
        s = np.linspace(0.0, 1.0, 8)
        w = np.linspace(-1.0, 1.0, 7)
        hw = 0.42 * L * np.sqrt(np.clip(s, 0, 1)) * (1.15 - 0.5 * s)  # obovate: widest near the tip
        x = (0.15 * L + s * L * 0.85)[:, None] * np.ones_like(w)[None]
        y = hw[:, None] * w[None]
        z = 0.25 * cr + 0.18 * L * s[:, None] ** 2 + 0.08 * L * w[None] ** 2  # cupped
        top = np.stack(np.broadcast_arrays(x, y, z), -1)
        bottom = top - np.array([0, 0, 0.25])
        R = _rot_z(az)
        v, f = closed_sheet(fm.matmul(top, R.T), fm.matmul(bottom, R.T))
        f = orient_outward(v, f)
        V.append(v)
        F.append(f + n)
        P.append(np.full(len(f), FLOWER_PETAL))
        n += len(v)
    return np.concatenate(V), np.concatenate(F), np.concatenate(P)
