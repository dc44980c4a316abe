"""Procedural strawberry geometry, bpy-free.

A strawberry is built from a plain parameter record (``StrawberryParams``) and is a pure function of it:
the same parameters give bit-identical vertices in any process. All lengths are millimetres; the model's
long axis is +Z (tip at -Z, calyx and stem at +Z).

Two frames: the *construction frame* has the body's axis on Z and its centre at the origin (parameters and
recorded edits live there); the *model frame*, BOP's, which every built mesh is returned in, is the
construction frame shifted so that the centre of the full-resolution model's 3D bounding box is the origin.
``model_origin(p)`` is that centre in construction coordinates, the same for every resolution of one
strawberry, so ``models/`` and ``models_eval/`` share a frame.

Parts (per-face ``part`` ids, also the Blender material slots):
  0 skin (body), 1 achenes (seeds), 2 leaves (sepals and stem share one material).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np

from common import fixedmath as fm

from .deform import proportional_edit

PART_SKIN, PART_ACHENE, PART_LEAF = 0, 1, 2

# Body shape families: profile exponents and modifiers (see ``_profile_radius``).
SHAPES = {
    #              tip exp, top exp, taper, neck, lobes, aspect range (length / diameter)
    "globose": dict(a=0.50, b=0.42, k=0.00, neck=0.00, lobe=0.00, flat=1.00, aspect=(1.00, 1.08)),
    "conic": dict(a=0.78, b=0.36, k=0.55, neck=0.00, lobe=0.00, flat=1.00, aspect=(1.12, 1.25)),
    "long_conic": dict(a=0.85, b=0.34, k=0.70, neck=0.00, lobe=0.00, flat=1.00, aspect=(1.30, 1.40)),
    "wedge": dict(a=0.95, b=0.28, k=1.00, neck=0.00, lobe=0.00, flat=0.84, aspect=(1.10, 1.22)),
    "necked": dict(a=0.72, b=0.40, k=0.45, neck=0.16, lobe=0.00, flat=1.00, aspect=(1.20, 1.35)),
    "heart": dict(a=0.70, b=0.33, k=0.85, neck=0.00, lobe=0.09, flat=0.92, aspect=(1.00, 1.12)),
}

# The six canonical variants: fixed name -> (shape, seed). Their geometry never changes between releases
# unless this table or the sampler changes, which the tests pin.
CANONICAL_VARIANTS = {
    "conic": ("conic", 101),
    "globose": ("globose", 202),
    "wedge": ("wedge", 303),
    "long_conic": ("long_conic", 404),
    "necked": ("necked", 505),
    "heart": ("heart", 606),
}


@dataclass(frozen=True)
class Resolution:
    """The mesh resolution of a strawberry: rings (tip to top) and segments (around the axis) of the body,
    the segments of each achene's ellipsoid, and the sepal and stem subdivisions. ``FULL_RES`` is the stored and rendered model's,
    ``EVAL_RES`` the lighter models_eval one's."""

    rings: int = 120  # body rings from tip to top
    segments: int = 144  # body segments around the axis
    seed_segments: int = 6
    sepal_along: int = 14
    sepal_across: int = 7
    stem_along: int = 24
    stem_around: int = 10


FULL_RES = Resolution()
EVAL_RES = Resolution(
    rings=40, segments=48, seed_segments=0, sepal_along=6, sepal_across=3, stem_along=8, stem_around=6
)


@dataclass(frozen=True)
class StrawberryParams:
    """Everything the geometry depends on. Sampled by ``sample_params``; editable by hand or the add-on."""

    shape: str = "conic"
    length_mm: float = 34.0
    diameter_mm: float = 28.0
    irregularity: float = 0.03  # relative amplitude of low-frequency bumps on the body
    achene_count: int = 300
    spirals: tuple[int, int] = (19, 20)  # parastichies each way
    pit_depth_mm: float = 0.30
    sepal_count: int = 10
    sepal_length_mm: float = 9.0
    sepal_width_mm: float = 3.2
    sepal_bend_mm: float = 2.5  # strength of the proportional edit on each sepal
    stem: bool = True
    stem_length_mm: float = 22.0
    stem_radius_mm: float = 1.2
    stem_curvature: float = 0.35
    seed: int = 0  # drives bumps, seeds' sizes and the stem's irregularities
    sepal_seed: int = -1  # drives the sepals' shapes and bends; -1: use ``seed``
    # proportional edits applied after building, in order: (cx, cy, cz, dx, dy, dz, radius, falloff), mm
    edits: tuple = ()

    def replace(self, **kw) -> StrawberryParams:
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["spirals"] = list(self.spirals)
        d["edits"] = [list(e) for e in self.edits]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> StrawberryParams:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown strawberry parameter(s) {sorted(unknown)}; allowed: {sorted(known)}")
        d = dict(d)
        if "spirals" in d:
            d["spirals"] = tuple(int(s) for s in d["spirals"])
        if "edits" in d:
            d["edits"] = tuple(tuple(e) for e in d["edits"])
        return cls(**d)

    def validate(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"shape must be one of {sorted(SHAPES)}, got {self.shape!r}")
        for name, lo, hi in (
            ("length_mm", 5, 120),
            ("diameter_mm", 5, 120),
            ("achene_count", 0, 2000),
            ("sepal_count", 0, 24),
            ("irregularity", 0, 0.2),
        ):
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")


@dataclass
class StrawberryMesh:
    """A built strawberry (:func:`build_strawberry`): vertices (mm), counter-clockwise triangles, a part id
    per face (skin, achene, leaf), UVs, the parameters it was built from, the achene centres, sepal tips and
    stem centreline, and where the model frame's origin lies in the construction frame.
    ``body_z_range_mm`` gives the skin's z extent (mm)."""

    vertices: np.ndarray  # (N, 3) float64, mm
    faces: np.ndarray  # (M, 3) int64, counter-clockwise seen from outside
    part: np.ndarray  # (M,) uint8 part id per face
    uv: np.ndarray  # (N, 2) float64
    params: StrawberryParams
    achene_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sepal_tips: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # the stem's centreline from where it leaves the calyx to its cut end (n, 3), mm; empty without a stem
    stem_centreline: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # where the model frame's origin (3D bbox centre) lies in the construction frame, mm
    origin_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # the last ``stem_faces`` faces are the stem stub (part "leaf" like the sepals; the part labels tell them apart)
    stem_faces: int = 0

    def body_z_range_mm(self) -> tuple[float, float]:
        z = self.vertices[np.unique(self.faces[self.part == PART_SKIN]), 2]
        return float(z.min()), float(z.max())


# ----------------------------------------------------------------------------------------------------------
# Sampling


def sample_params(
    rng: np.random.Generator, shape: str | None = None, seed: int | None = None
) -> StrawberryParams:
    """Draw a random but plausible strawberry (sizes from the literature on cultivated strawberries)."""
    if shape is None:
        shape = str(rng.choice(sorted(SHAPES)))
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {sorted(SHAPES)}, got {shape!r}")
    lo, hi = SHAPES[shape]["aspect"]
    length = float(rng.uniform(27.0, 43.0))
    aspect = float(rng.uniform(lo, hi))
    m = int(rng.integers(18, 21))
    n = m + int(rng.integers(0, 3))
    return StrawberryParams(
        shape=shape,
        length_mm=round(length, 3),
        diameter_mm=round(length / aspect, 3),
        irregularity=round(float(rng.uniform(0.015, 0.045)), 4),
        achene_count=int(rng.integers(220, 380)),
        spirals=(m, n),
        pit_depth_mm=round(float(rng.uniform(0.22, 0.38)), 3),
        sepal_count=int(rng.integers(9, 13)),
        sepal_length_mm=round(float(rng.uniform(0.30, 0.42) * length), 3),
        # broad, lanceolate sepals: about half as wide as long at their widest (a calyx of overlapping
        # sepals, not a ring of grass blades)
        sepal_width_mm=round(float(rng.uniform(0.42, 0.58) * 0.36 * length), 3),
        sepal_bend_mm=round(float(rng.uniform(1.5, 3.5)), 3),
        stem=True,
        # the stub of pedicel a picked berry keeps (or, on a plant, its first centimetre), bent, not a rod
        stem_length_mm=round(float(rng.uniform(6.0, 12.0)), 3),
        stem_radius_mm=round(float(rng.uniform(0.9, 1.3)), 3),
        stem_curvature=round(float(rng.uniform(0.3, 0.8)), 3),
        seed=int(rng.integers(0, 2**31 - 1)) if seed is None else int(seed),
    )


def canonical_params(name: str) -> StrawberryParams:
    """The parameters of the canonical variant ``name`` (a key of ``CANONICAL_VARIANTS``: ``conic``,
    ``globose``, ``wedge``, ...), drawn with its fixed seed, so the same on every call. Raises ValueError for
    an unknown name."""
    if name not in CANONICAL_VARIANTS:
        raise ValueError(f"unknown variant {name!r}; canonical variants: {list(CANONICAL_VARIANTS)}")
    shape, seed = CANONICAL_VARIANTS[name]
    return sample_params(np.random.default_rng(seed), shape=shape, seed=seed)


def variant_params(index: int, base_seed: int = 0) -> tuple[str, StrawberryParams]:
    """Variant ``index``: the six canonical ones first, then seeded random ones."""
    names = list(CANONICAL_VARIANTS)
    if index < len(names):
        return names[index], canonical_params(names[index])
    seq = np.random.SeedSequence([base_seed, index])
    rng = np.random.default_rng(seq)
    p = sample_params(rng)
    return f"{p.shape}_{index:03d}", p


# ----------------------------------------------------------------------------------------------------------
# Body surface


class BodySurface:
    """The body as a smooth parametric surface ``(t, theta) -> xyz``, t in [0, 1] from tip to top."""

    def __init__(self, p: StrawberryParams):
        self.p = p
        s = SHAPES[p.shape]
        self.s = s
        rng = np.random.default_rng(np.random.SeedSequence([p.seed, 1]))
        # Low-frequency bumps: a few Fourier terms in theta with amplitudes varying along t.
        self.bump_k = np.array([1, 2, 3, 4, 5])
        self.bump_amp = (
            rng.normal(size=(5, 3)) * p.irregularity / np.array([1.4, 1.0, 1.2, 1.6, 2.0])[:, None]
        )
        self.bump_phase = rng.uniform(0, 2 * np.pi, size=(5, 3))
        self.tilt = rng.normal(size=2) * 0.04  # slight bend of the axis
        tt = np.linspace(0.0, 1.0, 2001)
        raw = self._raw_profile(tt)
        self._norm = float(raw.max())
        self.dimple = 0.06 * p.length_mm

    def _raw_profile(self, t):
        s = self.s
        t = np.clip(t, 0.0, 1.0)
        r = fm.power(t, s["a"]) * fm.power(1.0 - t, s["b"]) * (1.0 + s["k"] * (t - 0.5))
        if s["neck"] > 0:
            r = r * (1.0 - s["neck"] * fm.exp(-(((t - 0.88) / 0.07) ** 2)))
        return r

    def radius(self, t, theta=None):
        """Radius (mm) of the smooth profile, with bumps and cross-section shape when theta is given."""
        r = self._raw_profile(t) / self._norm * (self.p.diameter_mm / 2.0)
        if theta is None:
            return r
        t = np.asarray(t, dtype=np.float64)
        theta = np.asarray(theta, dtype=np.float64)
        bump = np.zeros(np.broadcast(t, theta).shape)
        for i, k in enumerate(self.bump_k):
            # along-t envelope from three harmonics keeps the bumps smooth
            env = (
                self.bump_amp[i, 0]
                + self.bump_amp[i, 1] * np.cos(np.pi * t + self.bump_phase[i, 1])
                + self.bump_amp[i, 2] * np.cos(2 * np.pi * t + self.bump_phase[i, 2])
            )
            bump = bump + env * np.cos(k * theta + self.bump_phase[i, 0])
        flat, lobe = self.s["flat"], self.s["lobe"]
        cross = 1.0 / np.sqrt((np.cos(theta)) ** 2 + (np.sin(theta) / flat) ** 2) if flat != 1.0 else 1.0
        if lobe > 0:  # heart: a shallow groove on one side, weighted toward the shoulders
            cross = cross * (1.0 - lobe * fm.exp(-((_wrap_angle(theta) / 0.5) ** 2)) * t)
        return r * cross * (1.0 + bump)

    def z(self, t):
        t = np.asarray(t, dtype=np.float64)
        L = self.p.length_mm
        return (t - 0.5) * L

    def point(self, t, theta):
        t = np.asarray(t, dtype=np.float64)
        theta = np.asarray(theta, dtype=np.float64)
        r = self.radius(t, theta)
        z = self.z(t) - self.dimple * np.clip((t - 0.93) / 0.07, 0, 1) ** 2
        off = (t - 0.5) ** 2 * self.p.length_mm
        x = r * np.cos(theta) + self.tilt[0] * off
        y = r * np.sin(theta) + self.tilt[1] * off
        return np.stack(np.broadcast_arrays(x, y, z), axis=-1)

    def normal(self, t, theta, eps=1e-4):
        t = np.clip(np.asarray(t, dtype=np.float64), eps, 1 - eps)
        dt = self.point(t + eps, theta) - self.point(t - eps, theta)
        dth = self.point(t, theta + eps) - self.point(t, theta - eps)
        n = np.cross(dth, dt)
        return n / (fm.norm(n, axis=-1, keepdims=True) + 1e-12)


def _wrap_angle(theta: np.ndarray) -> np.ndarray:
    """theta wrapped to [-pi, pi] with basic arithmetic (the same bits on every CPU, unlike numpy's angle)."""
    return theta - (2 * np.pi) * np.rint(theta / (2 * np.pi))


def _t_grid(n: int) -> np.ndarray:
    u = np.linspace(0.0, 1.0, n + 1)
    return (1.0 - np.cos(np.pi * u)) / 2.0  # denser near the poles


def grid_faces(n_rows: int, n_cols: int, offset: int, wrap: bool) -> np.ndarray:
    """Triangles of a (rows x cols) vertex grid, rows along one direction; optional wrap of columns."""
    cols = n_cols if wrap else n_cols - 1
    i, j = np.meshgrid(np.arange(n_rows - 1), np.arange(cols), indexing="ij")
    i, j = i.ravel(), j.ravel()
    j1 = (j + 1) % n_cols
    a = offset + i * n_cols + j
    b = offset + i * n_cols + j1
    c = offset + (i + 1) * n_cols + j1
    d = offset + (i + 1) * n_cols + j
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _body(surf: BodySurface, res: Resolution):
    t = _t_grid(res.rings)[1:-1]
    theta = np.linspace(0, 2 * np.pi, res.segments, endpoint=False)
    T, TH = np.meshgrid(t, theta, indexing="ij")
    ring = surf.point(T, TH).reshape(-1, 3)
    tip = surf.point(0.0, 0.0)[None]
    top = surf.point(1.0, 0.0)[None]
    top[0, :2] = 0.5 * (surf.point(0.999, 0.0)[:2] + surf.point(0.999, np.pi)[:2])
    verts = np.concatenate([tip, ring, top])
    nr, ns = len(t), res.segments
    faces = [grid_faces(nr, ns, 1, wrap=True)]
    j = np.arange(ns)
    faces.append(np.stack([np.zeros(ns, int), 1 + (j + 1) % ns, 1 + j], 1))  # tip fan
    last = 1 + (nr - 1) * ns
    top_i = len(verts) - 1
    faces.append(np.stack([last + j, last + (j + 1) % ns, np.full(ns, top_i)], 1))  # top fan
    faces = np.concatenate(faces)
    uv = np.concatenate([[[0.5, 0.0]], np.stack([TH.ravel() / (2 * np.pi), T.ravel()], 1), [[0.5, 1.0]]])
    tparam = np.concatenate([[0.0], T.ravel(), [1.0]])
    thparam = np.concatenate([[0.0], TH.ravel(), [0.0]])
    return verts, faces, uv, tparam, thparam


# ----------------------------------------------------------------------------------------------------------
# Achenes


def achene_lattice(surf: BodySurface, count: int, spirals: tuple[int, int]):
    """(t, theta) of achenes on a phyllotactic lattice with ``spirals`` parastichies each way.

    The lattice lives in (theta, s) with s the normalised arc length along a meridian: the vectors
    e1 = (a, h) and e2 = (a, -h m / n) with a = 2 pi / (m + n) satisfy n e1 + m e2 = (2 pi, 0), so
    walking around the berry closes the lattice and there are m spirals one way and n the other.
    Rows are spaced so that about ``count`` achenes fall between the tip and the shoulders.
    """
    if count <= 0:
        return np.zeros(0), np.zeros(0)
    m, n = spirals
    tt = np.linspace(0, 1, 4001)
    pts = surf.point(tt, np.zeros_like(tt))
    seg = fm.norm(np.diff(pts[:, [0, 2]], axis=0), axis=1)
    s_of_t = np.concatenate([[0.0], np.cumsum(seg)])
    s_of_t /= s_of_t[-1]
    s_lo = float(np.interp(0.07, tt, s_of_t))
    t_hi = 0.93 - (0.12 if surf.s["neck"] > 0 else 0.0)
    s_hi = float(np.interp(t_hi, tt, s_of_t))
    # Points per unit s: lattice cell area is 2 pi h / n (see docstring) -> count = n (s_hi - s_lo) / h
    a = 2 * np.pi / (m + n)
    h = n * (s_hi - s_lo) / count
    e1 = np.array([a, h])
    e2 = np.array([a, -h * n / m])
    span = int(np.ceil((s_hi - s_lo) / h)) + m + n + 2
    i, j = np.meshgrid(np.arange(-span, span + 1), np.arange(-span, span + 1), indexing="ij")
    P = i.ravel()[:, None] * e1 + j.ravel()[:, None] * e2
    th = np.mod(P[:, 0], 2 * np.pi)
    s = P[:, 1] + s_lo
    keep = (s >= s_lo) & (s <= s_hi)
    th, s = th[keep], s[keep]
    # dedupe points that coincide after wrapping
    key = np.round(th * 1e6).astype(np.int64) * 10**9 + np.round(s * 1e8).astype(np.int64)
    _, first = np.unique(key, return_index=True)
    th, s = th[np.sort(first)], s[np.sort(first)]
    order = np.lexsort((th, s))
    th, s = th[order], s[order]
    t = np.interp(s, s_of_t, tt)
    return t, th


def _ellipsoid(n_seg: int):
    n_ring = max(3, n_seg // 2 + 1)
    phi = np.linspace(0, np.pi, n_ring + 1)[1:-1]
    th = np.linspace(0, 2 * np.pi, n_seg, endpoint=False)
    P, TH = np.meshgrid(phi, th, indexing="ij")
    ring = np.stack([np.cos(P), np.sin(P) * np.cos(TH), np.sin(P) * np.sin(TH)], -1).reshape(-1, 3)
    verts = np.concatenate([[[1.0, 0, 0]], ring, [[-1.0, 0, 0]]])
    nr = len(phi)
    faces = [grid_faces(nr, n_seg, 1, wrap=True)]
    j = np.arange(n_seg)
    faces.append(np.stack([np.zeros(n_seg, int), 1 + j, 1 + (j + 1) % n_seg], 1))
    last = 1 + (nr - 1) * n_seg
    faces.append(np.stack([last + j, np.full(n_seg, len(verts) - 1), last + (j + 1) % n_seg], 1))
    faces = np.concatenate(faces)
    # make outward-facing: check the first face's normal against its centroid
    v = verts[faces[:, 1]] - verts[faces[:, 0]]
    w = verts[faces[:, 2]] - verts[faces[:, 0]]
    if fm.dot_rows(np.cross(v, w), verts[faces].mean(1)).mean() < 0:
        faces = faces[:, [0, 2, 1]]
    return verts, faces


# ----------------------------------------------------------------------------------------------------------
# Sepals and stem


def closed_sheet(top: np.ndarray, bottom: np.ndarray):
    """Close two (rows, cols) vertex grids into one solid: top, bottom (flipped) and the rim."""
    r, c = top.shape[:2]
    verts = np.concatenate([top.reshape(-1, 3), bottom.reshape(-1, 3)])
    f_top = grid_faces(r, c, 0, wrap=False)
    f_bot = grid_faces(r, c, r * c, wrap=False)[:, [0, 2, 1]]
    # boundary loop of the grid, in order
    loop = (
        [(0, j) for j in range(c)]
        + [(i, c - 1) for i in range(1, r)]
        + [(r - 1, j) for j in range(c - 2, -1, -1)]
        + [(i, 0) for i in range(r - 2, 0, -1)]
    )
    idx = np.array([i * c + j for i, j in loop])
    k = len(idx)
    a, b = idx, np.roll(idx, -1)
    rim = np.concatenate([np.stack([a, b + r * c, b], 1), np.stack([a, a + r * c, b + r * c], 1)])
    faces = np.concatenate([f_top, f_bot, rim])
    assert k > 0
    return verts, faces


def _push_out(points: np.ndarray, surf: BodySurface, margin: float) -> np.ndarray:
    """Move points that lie inside the (smooth) body radially outward to ``margin`` above it."""
    tt = np.linspace(0, 1, 801)
    zz = surf.z(tt)
    rr = surf.radius(tt) * 1.06 + margin  # 1.06 covers the bumps
    z = points[:, 2]
    r_body = np.interp(z, zz, rr, left=0.0, right=0.0)
    rxy = fm.norm(points[:, :2], axis=1)
    inside = rxy < r_body
    out = points.copy()
    scale = np.where(inside & (rxy > 1e-9), r_body / np.maximum(rxy, 1e-9), 1.0)
    out[:, :2] *= scale[:, None]
    return out


def _sepals(surf: BodySurface, p: StrawberryParams, res: Resolution, rng: np.random.Generator):
    if p.sepal_count <= 0:
        return [], np.zeros((0, 3))
    z_top = surf.z(1.0) - surf.dimple
    base_r = 0.16 * p.diameter_mm
    parts, tips = [], []
    phase = rng.uniform(0, 2 * np.pi)
    nl, nw = res.sepal_along, res.sepal_across
    l = np.linspace(0.0, 1.0, nl)
    w = np.linspace(-1.0, 1.0, nw)
    for k in range(p.sepal_count):
        phi = phase + 2 * np.pi * k / p.sepal_count + rng.normal(0, 0.12)
        length = p.sepal_length_mm * rng.uniform(0.8, 1.15)
        width = p.sepal_width_mm * rng.uniform(0.8, 1.15)
        droop = rng.uniform(0.35, 0.95)  # how far the sepal follows the shoulder down
        lift = rng.uniform(-0.05, 0.35)  # raised tip
        radial = np.array([np.cos(phi), np.sin(phi), 0.0])
        base = radial * base_r + np.array([0, 0, z_top + 0.6])
        # centreline: starts outward, curves down over the shoulder, tip may lift up
        ang = (
            np.deg2rad(8.0)
            - droop * np.deg2rad(55.0) * fm.power(l, 1.2)
            + lift * fm.power(l, 3) * np.deg2rad(60.0)
        )
        step = length / (nl - 1)
        centre = [base]
        for i in range(1, nl):
            a_i = ang[i]
            centre.append(centre[-1] + step * (np.cos(a_i) * radial + np.array([0, 0, np.sin(a_i)])))
        centre = np.array(centre)
        side = np.array([-np.sin(phi), np.cos(phi), 0.0])
        # lanceolate blade: a broad base, widest at about a quarter, tapering to an acuminate tip
        lc = np.clip(l, 0, 1)
        blade_sin = np.maximum(np.sin(np.pi * fm.power(lc, 0.6)), 0.0)  # sin(pi) is 1.2e-16, not 0
        half = 0.5 * width * fm.power(blade_sin, 0.8) * (1.0 - 0.25 * lc) + 0.22 * width * (1 - lc) ** 2
        half = np.maximum(half, 0.03)
        blade = centre[:, None, :] + (half[:, None] * w[None, :])[..., None] * side[None, None, :]
        # cup the blade slightly (edges up)
        tangent = np.gradient(centre, axis=0)
        tangent /= fm.norm(tangent, axis=1, keepdims=True)
        normal = np.cross(tangent, side[None, :])
        normal *= np.sign(normal[:, 2:3] + 1e-9)
        blade = blade + (0.12 * width * w[None, :] ** 2)[..., None] * normal[:, None, :]
        flat = blade.reshape(-1, 3)
        # the proportional-editing edit: pull a point near the outer half in a random direction
        li = rng.integers(nl // 2, nl)
        center = centre[li]
        d = rng.normal(size=3)
        d /= fm.norm(d)
        flat = proportional_edit(
            flat, center, d * p.sepal_bend_mm * rng.uniform(0.6, 1.2), radius=length * rng.uniform(0.45, 0.8)
        )
        flat = _push_out(flat, surf, margin=0.35)
        top = flat.reshape(nl, nw, 3)
        thick = 0.28
        nrm = np.cross(np.gradient(top, axis=0), np.gradient(top, axis=1))
        nrm /= fm.norm(nrm, axis=2, keepdims=True) + 1e-12
        nrm *= np.sign((nrm[..., 2:3].mean()) + 1e-9)
        bottom = top - thick * nrm
        verts, faces = closed_sheet(top, bottom)
        uv = np.concatenate([np.stack(np.meshgrid(l, (w + 1) / 2, indexing="ij"), -1).reshape(-1, 2)] * 2)
        parts.append((verts, faces, uv * np.array([0.5, 0.5])))
        tips.append(top[-1, nw // 2])
    return parts, np.array(tips)


def _stem(surf: BodySurface, p: StrawberryParams, res: Resolution, rng: np.random.Generator):
    z0 = surf.z(1.0) - surf.dimple - 0.5
    tilt = rng.normal(size=2) * 0.25
    bend = rng.normal(size=2)
    bend = bend / (fm.norm(bend) + 1e-9) * p.stem_curvature
    L = p.stem_length_mm
    s = np.linspace(0, 1, res.stem_along)
    # centreline: a tilted line with a quadratic bend and a little wobble
    wob = rng.normal(size=(2, 3)) * 0.02
    x = L * (tilt[0] * s + bend[0] * s**2 + wob[0, 0] * np.sin(3 * np.pi * s + wob[0, 1] * 50))
    y = L * (tilt[1] * s + bend[1] * s**2 + wob[1, 0] * np.sin(3 * np.pi * s + wob[1, 1] * 50))
    z = z0 + L * s
    centre = np.stack([x, y, z], 1)
    tangent = np.gradient(centre, axis=0)
    tangent /= fm.norm(tangent, axis=1, keepdims=True)
    radius = p.stem_radius_mm * (1.0 + 0.9 * fm.exp(-s * L / 1.6))
    radius = radius * (1.0 + 0.06 * np.sin(7 * np.pi * s + rng.uniform(0, 6)) + rng.normal(0, 0.02, s.shape))
    n_a = res.stem_around
    ang = np.linspace(0, 2 * np.pi, n_a, endpoint=False)
    ref = np.array([1.0, 0, 0])
    rings = []
    uvs = []
    for i in range(len(s)):
        t = tangent[i]
        u = ref - t * fm.matmul(ref, t)
        u /= fm.norm(u)
        v = np.cross(t, u)
        ref = u  # carries the frame along (a discrete rotation-minimising frame)
        ring = centre[i] + radius[i] * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)
        rings.append(ring)
        uvs.append(np.stack([0.5 + 0.5 * ang / (2 * np.pi), np.full(n_a, 0.5 + 0.5 * s[i])], 1))
    verts = np.concatenate(rings + [centre[:1], centre[-1:]])
    uv = np.concatenate(uvs + [[[0.75, 0.5]], [[0.75, 1.0]]])
    faces = [grid_faces(len(s), n_a, 0, wrap=True)]
    j = np.arange(n_a)
    b, t_ = len(verts) - 2, len(verts) - 1
    faces.append(np.stack([np.full(n_a, b), (j + 1) % n_a, j], 1))
    last = (len(s) - 1) * n_a
    faces.append(np.stack([last + j, last + (j + 1) % n_a, np.full(n_a, t_)], 1))
    faces = np.concatenate(faces)
    return verts, orient_outward(verts, faces), uv, centre


def orient_outward(verts, faces):
    """Flip a closed component's faces if its signed volume is negative."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    vol = fm.dot_rows(a, np.cross(b, c)).sum() / 6.0
    return faces if vol >= 0 else faces[:, [0, 2, 1]]


# ----------------------------------------------------------------------------------------------------------


def build_strawberry(p: StrawberryParams, res: Resolution = FULL_RES) -> StrawberryMesh:
    """Build the mesh of a strawberry from its parameters (pure function of ``p`` and ``res``).

    The mesh is in the model frame: origin at the centre of the full-resolution model's 3D bounding box.
    """
    m = _build_construction(p, res)
    origin = _bbox_centre(m.vertices) if res == FULL_RES else model_origin(p)
    m.vertices = m.vertices - origin
    m.achene_centers = m.achene_centers - origin
    m.sepal_tips = m.sepal_tips - origin
    m.stem_centreline = m.stem_centreline - origin
    m.origin_mm = origin
    return m


def _bbox_centre(v: np.ndarray) -> np.ndarray:
    return 0.5 * (v.min(0) + v.max(0))


@functools.lru_cache(maxsize=256)
def _model_origin(p: StrawberryParams) -> tuple:
    return tuple(float(x) for x in _bbox_centre(_build_construction(p, FULL_RES).vertices))


def model_origin(p: StrawberryParams) -> np.ndarray:
    """The model frame's origin (centre of the full-resolution 3D bounding box) in construction coordinates."""
    return np.array(_model_origin(p))


def _build_construction(p: StrawberryParams, res: Resolution) -> StrawberryMesh:
    p.validate()
    surf = BodySurface(p)
    sepal_rng = np.random.default_rng(
        np.random.SeedSequence([p.seed if p.sepal_seed < 0 else p.sepal_seed, 2])
    )
    stem_rng = np.random.default_rng(np.random.SeedSequence([p.seed, 4]))

    verts, faces, uv, tpar, thpar = _body(surf, res)
    faces = orient_outward(verts, faces)

    t_a, th_a = achene_lattice(surf, p.achene_count, p.spirals)
    if len(t_a):  # real achenes sit off the ideal lattice: jitter each by up to ~1/5 of the spacing
        jit_rng = np.random.default_rng(np.random.SeedSequence([p.seed, 5]))
        m_n = 0.5 * sum(p.spirals)
        th_a = th_a + jit_rng.uniform(-0.2, 0.2, len(th_a)) * 2 * np.pi / m_n
        t_a = np.clip(t_a + jit_rng.uniform(-0.2, 0.2, len(t_a)) * 1.6 / m_n, 0.02, 0.97)
    centers = surf.point(t_a, th_a) if len(t_a) else np.zeros((0, 3))
    normals = surf.normal(t_a, th_a) if len(t_a) else np.zeros((0, 3))
    if len(centers) and p.pit_depth_mm > 0:
        # shallow pits: move body vertices inward with a Gaussian around each achene
        spacing = np.sqrt(np.pi * p.diameter_mm * p.length_mm / max(len(centers), 1))
        pit_r = 0.32 * spacing
        d = nearest_distance(verts, centers)
        depth = p.pit_depth_mm * fm.exp(-((d / pit_r) ** 2))
        depth *= np.clip(tpar / 0.06, 0, 1) * np.clip((1.0 - tpar) / 0.06, 0, 1)
        vn = surf.normal(np.clip(tpar, 1e-3, 1 - 1e-3), thpar)
        verts = verts - depth[:, None] * vn

    V, F, P, UV = [verts], [faces], [np.full(len(faces), PART_SKIN, np.uint8)], [uv * np.array([1.0, 1.0])]
    n = len(verts)

    if len(centers) and res.seed_segments > 0:
        ev, ef = _ellipsoid(res.seed_segments)
        spacing = np.sqrt(np.pi * p.diameter_mm * p.length_mm / len(centers))
        # local spacing: the lattice has about (m + n) / 2 achenes around any ring
        local = 2 * np.pi * surf.radius(t_a) / (0.5 * sum(p.spirals))
        size = np.clip(0.30 * np.minimum(local, spacing), 0.22, 0.7)
        seed_rng = np.random.default_rng(np.random.SeedSequence([p.seed, 3]))
        tang = surf.point(np.clip(t_a + 1e-3, 0, 1), th_a) - surf.point(np.clip(t_a - 1e-3, 0, 1), th_a)
        tang /= fm.norm(tang, axis=1, keepdims=True) + 1e-12
        side = np.cross(normals, tang)
        scale = size * seed_rng.uniform(0.7, 1.3, len(centers))  # achenes differ in size on one fruit
        # seed sits in its pit: its centre a little below the original surface
        c = centers - normals * (p.pit_depth_mm * 0.55)
        local = ev * np.array([1.0, 0.62, 0.55])  # long axis along the meridian
        all_v = c[:, None, :] + scale[:, None, None] * (
            local[None, :, 0:1] * tang[:, None, :]
            + local[None, :, 1:2] * side[:, None, :]
            + local[None, :, 2:3] * normals[:, None, :]
        )
        # keep outward orientation (frame may be left-handed)
        hand = fm.dot_rows(np.cross(tang, side), normals)
        k = len(centers)
        offs = n + np.arange(k)[:, None, None] * len(ev)
        fl = np.where(hand[:, None, None] > 0, ef[None], ef[None][..., [0, 2, 1]]) + offs
        V.append(all_v.reshape(-1, 3))
        F.append(fl.reshape(-1, 3))
        P.append(np.full(k * len(ef), PART_ACHENE, np.uint8))
        UV.append(np.tile(np.array([[0.5, 0.5]]), (k * len(ev), 1)))
        n += k * len(ev)

    sep_parts, tips = _sepals(surf, p, res, sepal_rng)
    for sv, sf, suv in sep_parts:
        V.append(sv)
        F.append(orient_outward(sv, sf) + n)
        P.append(np.full(len(sf), PART_LEAF, np.uint8))
        UV.append(suv)
        n += len(sv)

    stem_centre, stem_faces = np.zeros((0, 3)), 0
    if p.stem:
        sv, sf, suv, stem_centre = _stem(surf, p, res, stem_rng)
        V.append(sv)
        F.append(sf + n)
        P.append(np.full(len(sf), PART_LEAF, np.uint8))
        UV.append(suv)
        n += len(sv)
        stem_faces = len(sf)

    vertices = np.concatenate(V).astype(np.float64)
    for e in p.edits:
        if len(e) != 8:
            raise ValueError(f"an edit is (cx, cy, cz, dx, dy, dz, radius, falloff), got {e!r}")
        vertices = proportional_edit(vertices, e[0:3], e[3:6], float(e[6]), str(e[7]))
    return StrawberryMesh(
        vertices=vertices,
        faces=np.concatenate(F).astype(np.int64),
        part=np.concatenate(P),
        uv=np.concatenate(UV).astype(np.float64),
        params=p,
        achene_centers=centers,
        sepal_tips=tips,
        stem_centreline=stem_centre,
        stem_faces=stem_faces,
    )


def nearest_distance(points: np.ndarray, targets: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Distance from each point to its nearest target (brute force in chunks; numpy only, exact)."""
    t = np.asarray(targets, dtype=np.float64)
    t2 = (t * t).sum(1)
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        p = np.asarray(points[i : i + chunk], dtype=np.float64)
        d2 = (p * p).sum(1)[:, None] + t2[None, :] - fm.matmul(2.0 * p, t.T)
        out[i : i + chunk] = np.sqrt(np.maximum(d2.min(1), 0.0))
    return out


def vary_shape(
    vertices: np.ndarray,
    rng: np.random.Generator,
    strength: float,
    radius: float,
    center=None,
    falloff: str = "smooth",
):
    """Public shape-variation tool on any vertex array (the body included): one proportional edit."""
    from .deform import random_edit

    return random_edit(vertices, rng, strength, radius, center=center, falloff=falloff)
