"""Per-pixel class maps with a legend (a dataset's part labels), for ``visualize`` and ``stats``.

A BOP dataset may carry, beside BOP's files, ``{scene}/part_label/{im_id:06d}.png`` (single-channel uint8, the
image's size: one class id per pixel) and the legend ``part_label.json`` at its root: ``{"0": "background",
"1": name, ...}``, ids 0-255 as decimal strings, names printable. Both are read as hostile input: a malformed
legend, a map of another size or a pixel whose id the legend lacks is a BopFormatError naming the file and field.
Nothing here knows what the classes are: this project's generator writes them with ``output.parts``.
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np

from . import io as bop_io

CLASS_MAP_DIR = "part_label"
LEGEND_FILE = "part_label.json"
MAX_NAME = 64
ALPHA = 0.55  # the class colour's share in the overlay


def has_class_maps(root: Path, split: str) -> bool:
    """Whether any scene of ``split`` has a ``part_label/`` folder."""
    return any((sd / CLASS_MAP_DIR).is_dir() for sd in bop_io.scene_dirs(root, split))


def read_legend(root: Path, split: str) -> dict[int, str] | None:
    """{class id: name} of ``part_label.json``, or None when no scene of ``split`` has ``part_label/``. Raises a
    BopFormatError naming the file and field for a missing or malformed legend."""
    root = Path(root)
    if not has_class_maps(root, split):
        return None
    p = root / LEGEND_FILE
    if not p.is_file():
        raise bop_io.BopFormatError(f"{p}: file is missing; {split} has {CLASS_MAP_DIR}/ folders to explain")
    d = bop_io.read_json(p)
    if not isinstance(d, dict) or not d:
        raise bop_io.BopFormatError(
            f'{p}: must be an object of class ids to names, e.g. {{"0": "background"}}'
        )
    legend = {}
    for k, name in d.items():
        if not (isinstance(k, str) and k.isdigit() and k.isascii() and str(int(k)) == k and int(k) <= 255):
            raise bop_io.BopFormatError(
                f"{p}: key {k!r} must be a class id 0-255 written as a decimal number"
            )
        if not (isinstance(name, str) and 0 < len(name) <= MAX_NAME and name.isprintable()):
            raise bop_io.BopFormatError(
                f"{p} [{k}]: the class name must be printable text of 1 to {MAX_NAME} characters"
            )
        legend[int(k)] = name
    return legend


def read_class_map(
    sd: Path, im: int, size: tuple[int, int] | None, legend: dict[int, str]
) -> np.ndarray | None:
    """The (H, W) uint8 class map of image ``im`` of scene ``sd``, or None when the scene has none for it.
    ``size`` is the image's (width, height), None: not checked. Raises a BopFormatError naming the file for a map of another size
    or kind, or with a class id that ``legend`` lacks."""
    p = Path(sd) / CLASS_MAP_DIR / f"{im:06d}.png"
    if not p.is_file():
        return None
    m = bop_io.read_image(p, size=size, what="its image")
    if m.ndim != 2 or m.dtype != np.uint8:
        raise bop_io.BopFormatError(
            f"{p}: must be a single-channel 8-bit PNG (got {m.dtype}, shape {m.shape})"
        )
    unknown = sorted(set(np.unique(m).tolist()) - set(legend))
    if unknown:
        raise bop_io.BopFormatError(f"{p}: class ids {unknown[:8]} are not in {LEGEND_FILE}")
    return m


def class_colours(n: int = 256) -> np.ndarray:
    """(n, 3) uint8: a distinct colour per class id (golden-ratio hues), black for 0."""
    out = np.zeros((n, 3), np.uint8)
    for i in range(1, n):
        r, g, b = colorsys.hsv_to_rgb((i * 0.618034) % 1.0, 0.85, 1.0)
        out[i] = (round(r * 255), round(g * 255), round(b * 255))
    return out


def shown_name(name: str) -> str:
    """``name`` as drawn: non-ASCII characters escaped (the default font draws ASCII), at most 40 characters."""
    return name.encode("ascii", "backslashreplace").decode("ascii")[:40]


def draw_class_overlay(rgb: np.ndarray, cls: np.ndarray, legend: dict[int, str]):
    """A PIL image: ``rgb`` (H, W, 3 uint8) with each pixel of a class other than 0 tinted by its colour, and a
    legend panel on the right listing the classes present with their pixel counts."""
    from PIL import Image, ImageDraw

    colours = class_colours()
    tint = colours[cls].astype(np.float64)
    a = np.where(cls[..., None] > 0, ALPHA, 0.0)
    img = np.round(rgb[..., :3].astype(np.float64) * (1 - a) + tint * a).astype(np.uint8)
    counts = count_classes(cls)
    present = [i for i in sorted(legend) if counts[i]]
    h, w = cls.shape
    row = 12
    panel_w = 150
    out = Image.new("RGB", (w + panel_w, max(h, row * (len(present) + 1) + 4)), (30, 30, 30))
    out.paste(Image.fromarray(img), (0, 0))
    d = ImageDraw.Draw(out)
    for j, i in enumerate(present):
        y = 4 + j * row
        d.rectangle([w + 4, y, w + 13, y + 9], fill=tuple(int(c) for c in colours[i]))
        d.text((w + 18, y - 1), f"{i} {shown_name(legend[i])} {counts[i]}", fill=(230, 230, 230))
    return out


def count_classes(cls: np.ndarray) -> np.ndarray:
    """(256,) int64: the pixels of each class id in the uint8 map ``cls``."""
    return np.bincount(cls.ravel(), minlength=256).astype(np.int64)


def class_overlay_tile(sd: Path, k: str, legend: dict[int, str]):
    """The class overlay (:func:`draw_class_overlay`) of image ``k`` of scene ``sd``, or None when the scene has
    no class map for it (or no RGB image). Raises what :func:`read_class_map` raises."""
    from .rgb import read_rgb

    p = bop_io.find_image(sd, "rgb", int(k)) or bop_io.find_image(sd, "gray", int(k))
    if p is None:
        return None
    rgb = read_rgb(p, max_pixels=bop_io.MAX_PIXELS)
    cls = read_class_map(sd, int(k), (rgb.shape[1], rgb.shape[0]), legend)
    return None if cls is None else draw_class_overlay(rgb, cls, legend)


class ClassPixels:
    """Pixel counts per class over a split's class maps (``stats``)."""

    def __init__(self, legend: dict[int, str]):
        self.legend = legend
        self.counts = np.zeros(256, np.int64)
        self.maps = 0

    def add(self, sd: Path, k: str) -> None:
        """Count the class map of image ``k`` of scene ``sd``, if it has one (checked against the size of the
        image's header)."""
        p = bop_io.find_image(sd, "rgb", int(k)) or bop_io.find_image(sd, "gray", int(k))
        size = bop_io.image_size(p) if p is not None else None
        cls = read_class_map(sd, int(k), size, self.legend)
        if cls is not None:
            self.counts += count_classes(cls)
            self.maps += 1

    def rows(self) -> dict[str, int]:
        """{class name: pixels} for every class of the legend, in id order."""
        return {self.legend[i]: int(self.counts[i]) for i in sorted(self.legend)}


def summary_line(rows: dict[str, int]) -> str:
    """One line of ``summary.txt`` from :meth:`ClassPixels.rows`: each class's share of the pixels (names
    escaped for the log)."""
    from common.sinks import log_text

    total = max(sum(rows.values()), 1)
    return "part pixels: " + ", ".join(f"{log_text(n)} {c / total:.1%}" for n, c in rows.items())
