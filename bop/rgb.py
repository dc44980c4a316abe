"""An image of any colour mode as 8-bit RGB, the one conversion every reader of a foreign image shares.

``predict --source``, the trainer's dataset and ``visualize`` read images through :func:`read_rgb`: every
colour mode Pillow knows is converted (CMYK, palette, grey, grey + alpha, RGBA; alpha dropped), a 16-bit
grey image is scaled to 8 bits, and an image that is none of these (32-bit float, values beyond 16 bits) is
refused with a one-line message naming the file. The size is checked from the header before decoding.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from common.errors import UserError

# the most pixels an image may have (8192 x 8192): checked from the header before the image is decoded, so a
# small file that decodes to gigabytes (a "decompression bomb") is refused by name
MAX_IMAGE_PIXELS = 8192 * 8192


def read_rgb(path, exif: bool = False, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """An image as (H, W, 3) uint8 RGB; a missing, empty, undecodable or over-large file is a UserError naming it.

    Every colour mode is converted to RGB by Pillow (CMYK, palette, grey, grey + alpha; alpha dropped), a 16-bit
    grey image scaled to 8 bits (its high byte, as Pillow reads a 16-bit RGB PNG). The size is checked from the
    header before decoding (``max_pixels``). ``exif``: turn the image upright by its EXIF orientation (photos
    given to ``predict --source``; a BOP image's K and masks are of its stored pixel grid, so not there).
    """
    p = Path(path)
    check_image_file(p, UserError, "cannot decode as an image (empty, 0-byte file)")
    return _decode(p, p, exif, max_pixels)


def check_image_file(p: Path, error: type[UserError], empty: str) -> None:
    """Raise ``error`` naming ``p`` when it is missing, a folder, or an empty file (then saying ``empty``):
    the checks every image reader makes before it opens a file."""
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise error(f"{p}: image file is missing") from None
    if p.is_dir():
        raise error(f"{p}: is a folder, an image file is expected")
    if size == 0:
        raise error(f"{p}: {empty}")


def decode_rgb(data: bytes, where: str, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """An image file's bytes (a tar member of a shard, named ``where``) as (H, W, 3) uint8 RGB, with the checks
    and conversions of :func:`read_rgb`; an empty or undecodable one is a UserError naming it."""
    import io

    if not data:
        raise UserError(f"{where}: cannot decode as an image (empty, 0-byte member)")
    return _decode(io.BytesIO(data), where, False, max_pixels)


def _decode(src, p, exif: bool, max_pixels: int) -> np.ndarray:
    """``src`` (a path or a file object; ``p`` names it) opened by Pillow, its size checked, converted to RGB."""
    from PIL import Image, ImageOps

    try:
        with warnings.catch_warnings():  # Pillow's own bomb warning (89 M pixels): the limit below decides
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(src)
        with im:
            w, h = im.size
            if w < 1 or h < 1 or w * h > max_pixels:
                raise UserError(
                    f"{p}: image of {w}x{h} pixels, refused before decoding (at most {max_pixels:,} pixels, "
                    f"{max_pixels / 1e6:g} Mpx)"
                )
            return _to_rgb(ImageOps.exif_transpose(im) if exif else im, p)
    except UserError:
        raise
    except Image.DecompressionBombError as e:  # above twice Pillow's limit: Image.open refuses it itself
        raise UserError(
            f"{p}: image refused before decoding ({_first_line(e)}; at most {max_pixels:,} pixels, "
            f"{max_pixels / 1e6:g} Mpx)"
        ) from None
    except OSError as e:
        if isinstance(e, FileNotFoundError | PermissionError | IsADirectoryError):
            raise UserError(f"{p}: cannot read ({e.strerror})") from None
        raise UserError(f"{p}: cannot decode as an image ({type(e).__name__}: {_first_line(e)})") from None
    except (
        Exception
    ) as e:  # Pillow raises several kinds (SyntaxError, ValueError, DecompressionBombError, ...)
        raise UserError(f"{p}: cannot decode as an image ({type(e).__name__}: {_first_line(e)})") from None


def _first_line(e: BaseException) -> str:
    return str(e).strip().splitlines()[0][:120] if str(e).strip() else ""


def _to_rgb(im, p: Path) -> np.ndarray:
    """The opened Pillow image ``im`` (of file ``p``) as (H, W, 3) uint8 RGB, or a UserError naming ``p``."""
    mode = im.mode
    if mode.startswith("I;16") or mode == "I":  # 16-bit (or 32-bit integer) grey
        a = np.asarray(im).astype(np.int64)
        if a.size and (a.min() < 0 or a.max() > 65535):
            raise UserError(f"{p}: {mode} image with values outside 0..65535; expected an 8- or 16-bit image")
        g = (a >> 8).astype(np.uint8) if mode != "I" or (a.size and a.max() > 255) else a.astype(np.uint8)
        return np.repeat(g[..., None], 3, 2)
    if mode == "F":
        raise UserError(f"{p}: 32-bit float image (mode F); expected an 8- or 16-bit image")
    if mode == "P" and "transparency" in im.info:
        im = im.convert("RGBA")
    try:
        rgb = im.convert("RGB") if im.mode != "RGB" else im
        a = np.asarray(rgb)
    except ValueError as e:
        raise UserError(f"{p}: colour mode {mode} cannot be converted to RGB ({_first_line(e)})") from None
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise UserError(f"{p}: expected an 8-bit grey, RGB or RGBA image, got shape {a.shape} {a.dtype}")
    return a
