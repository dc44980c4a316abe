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
class SensorPreset:
    """A device's datasheet figures (lengths in metres)."""

    name: str
    color: Imager  # the camera the RGB (and the BOP cam_K) is rendered with
    depth: Imager  # the left imager of the stereo pair: the depth reference
    baseline_m: float
    min_z_m: float  # nearest depth the device reports (0 in the sensor depth below it)
    max_z_m: float  # farthest depth it reports
    subpixel_px: float  # RMS disparity error of the stereo matcher, in depth-imager pixels
    projector: bool  # an IR dot projector adds texture (active stereo); False: passive
    # x offset (metres, OpenCV axes) of the colour camera from the left imager: the left imager sits at
    # -color_offset_m and the right one at -color_offset_m + baseline_m in the colour camera's frame
    color_offset_m: float

    def imager_offsets_m(self) -> tuple[float, float]:
        """x of the left and right imagers in the colour camera's frame (metres)."""
        return -self.color_offset_m, -self.color_offset_m + self.baseline_m

    def depth_focal_px(self) -> float:
        """The depth imager's focal length (pixels) at its native resolution: the f of the stereo law."""
        return self.depth.focal_px(self.depth.width, self.depth.height)[0]


PRESETS: Mapping[str, SensorPreset] = MappingProxyType(
    {
        "realsense_d435": SensorPreset(
            name="realsense_d435",
            color=Imager(1920, 1080, 69.0, 42.0, "rolling"),
            depth=Imager(1280, 720, 87.0, 58.0, "global"),
            baseline_m=0.050,
            min_z_m=0.28,
            max_z_m=3.0,
            subpixel_px=0.08,
            projector=True,
            color_offset_m=0.015,
        ),
        "realsense_d405": SensorPreset(
            name="realsense_d405",
            color=Imager(1280, 720, 87.0, 58.0, "global"),  # colour from the depth imager itself
            depth=Imager(1280, 720, 87.0, 58.0, "global"),
            baseline_m=0.018,
            min_z_m=0.07,
            max_z_m=0.50,
            subpixel_px=0.08,
            projector=False,
            color_offset_m=0.0,
        ),
        "zed_mini": SensorPreset(
            name="zed_mini",
            color=Imager(1280, 720, 85.0, 54.0, "rolling"),  # the left camera is the colour one
            depth=Imager(1280, 720, 85.0, 54.0, "rolling"),
            baseline_m=0.063,
            min_z_m=0.10,
            max_z_m=15.0,
            subpixel_px=0.1,
            projector=False,
            color_offset_m=0.0,
        ),
        "oak_d_pro": SensorPreset(
            name="oak_d_pro",
            color=Imager(4056, 3040, 66.0, 54.0, "rolling"),
            depth=Imager(1280, 800, 80.0, 55.0, "global"),
            baseline_m=0.075,
            min_z_m=0.35,  # 800P with extended disparity
            max_z_m=12.0,
            subpixel_px=0.08,
            projector=True,
            color_offset_m=0.0375,  # the colour camera sits midway between the mono pair
        ),
    }
)

SENSOR_NAMES = ("ideal", *PRESETS)


def preset(name: str) -> SensorPreset | None:
    """The preset called ``name``; None for ``ideal`` (the pinhole camera with exact depth). Raises KeyError
    for an unknown name (the config schema admits only SENSOR_NAMES)."""
    return None if name == "ideal" else PRESETS[name]
