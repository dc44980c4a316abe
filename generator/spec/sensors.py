"""RGB-D sensor presets (``camera.sensor``): the datasheet figures of the cameras harvesting robots carry.

Plain data, no bpy. Each preset gives the colour camera the RGB is rendered with (its fields of view at its
native resolution, hence cam_K at any configured resolution) and the stereo depth module the sensor depth
is simulated for (baseline, fields of view, range, subpixel accuracy, projector). The sources of every
figure are in docs/sensors.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from math import radians, tan
from types import MappingProxyType


@dataclass(frozen=True)
class Imager:
    """One camera of the device: native resolution and the fields of view (degrees) at it."""

    width: int
    height: int
    hfov_deg: float
    vfov_deg: float
    shutter: str  # "global" or "rolling"

    def focal_px(self, width: int, height: int) -> tuple[float, float]:
        """(fx, fy) in pixels at ``width`` x ``height``: the native image cropped to that aspect ratio about
        its centre, then scaled (what these devices do for their lower-resolution modes)."""
        fx_n = self.width / 2.0 / tan(radians(self.hfov_deg) / 2.0)
        fy_n = self.height / 2.0 / tan(radians(self.vfov_deg) / 2.0)
        s = max(width / self.width, height / self.height)
        return fx_n * s, fy_n * s


@dataclass(frozen=True)
class DeviceOptics:
    """The colour camera's lens and shutter: the defaults of camera.lens and camera.motion under a preset."""

    focal_length_mm: float  # physical focal length of the colour lens
    f_number: float
    rolling_shutter_s: float  # time to read the rows out top to bottom (0: a global shutter)


@dataclass(frozen=True)
class SensorPreset:
    """A device's datasheet figures (lengths in metres)."""

    name: str
    color: Imager  # the camera the RGB (and the BOP cam_K) is rendered with
    depth: Imager  # the left imager of the stereo pair: the depth reference
    baseline_m: float
    min_z_m: float  # nearest depth the device reports (0 in the sensor depth below it)
    max_z_m: float  # farthest depth it reports
    subpixel_px: float  # RMS disparity error of the stereo matcher, in depth-imager pixels
    disparity_step_px: float  # the step the device reports disparity in (its fractional bits)
    projector: bool  # an IR dot projector adds texture (active stereo); False: passive
    # x offset (metres, OpenCV axes) of the colour camera from the left imager: the left imager sits at
    # -color_offset_m and the right one at -color_offset_m + baseline_m in the colour camera's frame
    color_offset_m: float
    optics: DeviceOptics

    def imager_offsets_m(self) -> tuple[float, float]:
        """x of the left and right imagers in the colour camera's frame (metres)."""
        return -self.color_offset_m, -self.color_offset_m + self.baseline_m

    def depth_focal_px(self) -> float:
        """The depth imager's focal length (pixels) at its native resolution: the f of the stereo law."""
        return self.depth.focal_px(self.depth.width, self.depth.height)[0]


# One row per device, in SensorPreset's field order:
# name, colour camera, left depth imager, baseline, min-Z, max-Z, subpixel RMS, disparity step, projector, colour x,
# colour lens (focal length mm, f-number, rolling-shutter readout s)
_ROWS = (
    # D4xx ASIC: 5 fractional bits of disparity (1/32 px)
    ("realsense_d435", Imager(1920, 1080, 69.0, 42.0, "rolling"), Imager(1280, 720, 87.0, 58.0, "global"),
     0.050, 0.28, 3.0, 0.08, 1 / 32, True, 0.015, DeviceOptics(1.88, 2.0, 1 / 60)),
    # colour from the depth imager itself
    ("realsense_d405", Imager(1280, 720, 87.0, 58.0, "global"), Imager(1280, 720, 87.0, 58.0, "global"),
     0.018, 0.07, 0.50, 0.08, 1 / 32, False, 0.0, DeviceOptics(1.88, 2.0, 0.0)),
    # the left camera is the colour one
    ("zed_mini", Imager(1280, 720, 85.0, 54.0, "rolling"), Imager(1280, 720, 85.0, 54.0, "rolling"),
     0.063, 0.10, 15.0, 0.1, 1 / 16, False, 0.0, DeviceOptics(2.8, 2.0, 1 / 60)),
    # 800P with extended disparity (0.35 m); subpixel mode's default 3 fractional bits (1/8 px); the colour
    # camera sits midway between the mono pair
    ("oak_d_pro", Imager(4056, 3040, 66.0, 54.0, "rolling"), Imager(1280, 800, 80.0, 55.0, "global"),
     0.075, 0.35, 12.0, 0.08, 1 / 8, True, 0.0375, DeviceOptics(4.81, 2.0, 1 / 60)),
)  # fmt: skip

PRESETS: Mapping[str, SensorPreset] = MappingProxyType({row[0]: SensorPreset(*row) for row in _ROWS})

SENSOR_NAMES = ("ideal", *PRESETS)


def preset(name: str) -> SensorPreset | None:
    """The preset called ``name``; None for ``ideal`` (the pinhole camera with exact depth). Raises KeyError
    for an unknown name (the config schema admits only SENSOR_NAMES)."""
    return None if name == "ideal" else PRESETS[name]
