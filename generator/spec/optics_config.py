"""Config sections of the camera's lens, motion, sensor and trajectory (``camera.lens``, ``camera.motion``,
``camera.noise``, ``camera.exposure``, ``camera.approach``). Each is absent (off) by default, so an ``ideal``
camera stays the pinhole of before; a section present switches its effect on, with ranges sampled per view
(generator/spec/view_optics.py). Plain data: the sensor presets set these same keys."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


FloatRange = tuple[float, float]


def _range(lo_bound: float, hi_bound: float):
    """A [lo, hi] pair with lo <= hi inside the bounds (config.py's ranges, without importing it: no cycle)."""

    def check(v):
        lo, hi = v
        if lo > hi:
            raise ValueError(f"low {lo} is greater than high {hi}")
        if lo < lo_bound or hi > hi_bound:
            raise ValueError(f"values must be within [{lo_bound}, {hi_bound}]")
        return (lo, hi)

    return check


class LensCfg(_Strict):
    """Depth of field of a thin lens (Cycles' thin-lens camera): aperture diameter A = focal_length / N."""

    # the physical focal length; a RealSense D435's colour camera (OmniVision OV2740): 1.88 mm at f/2.0
    focal_length_mm: Annotated[float, Field(gt=0, le=1000)] = 1.88
    f_number: FloatRange = (2.0, 2.0)
    # target: focus on the berry the view is aimed at (nearest the image centre), times a factor from focus_jitter;
    # range: a focus distance drawn from focus_distance_m
    focus: Literal["target", "range"] = "target"
    focus_jitter: FloatRange = (1.0, 1.0)
    focus_distance_m: FloatRange = (0.2, 1.0)

    _n = field_validator("f_number")(_range(0.5, 64))
    _j = field_validator("focus_jitter")(_range(0.1, 10))
    _d = field_validator("focus_distance_m")(_range(0.01, 1000))

    @model_validator(mode="after")
    def _focus_beyond_the_lens(self):
        if self.focus_distance_m[0] <= self.focal_length_mm * 1e-3:
            raise ValueError(
                f"focus_distance_m {self.focus_distance_m[0]} m is not beyond the focal length "
                f"({self.focal_length_mm} mm)"
            )
        return self


class MotionCfg(_Strict):
    """Motion blur of the camera moving during the exposure, and a rolling shutter's row-by-row readout."""

    # the camera's speed (m/s) in a random direction of its image plane (the arm's motion across the view);
    # an approach sequence takes its speed from its trajectory instead
    speed_m_s: FloatRange = (0.0, 0.3)
    exposure_s: FloatRange = (0.002, 0.02)
    # the time to read the rows out, top to bottom (0: a global shutter); D435 colour: about 1/60 s
    rolling_shutter_s: Annotated[float, Field(ge=0, le=1)] = 0.0

    _s = field_validator("speed_m_s")(_range(0, 100))
    _e = field_validator("exposure_s")(_range(1e-6, 1))


class NoiseCfg(_Strict):
    """Sensor noise on linear values: shot noise (Poisson in electrons), read noise (Gaussian) and gain.
    Linear 1.0 fills ``full_well_e`` electrons at gain 1; at gain g it takes full_well_e / g electrons, so
    the variance of a linear value x is x g / full_well_e + (read_noise_e g / full_well_e)^2."""

    full_well_e: FloatRange = (4000.0, 10000.0)
    read_noise_e: FloatRange = (2.0, 6.0)
    gain: FloatRange = (1.0, 4.0)

    _f = field_validator("full_well_e")(_range(1, 1e7))
    _r = field_validator("read_noise_e")(_range(0, 1e4))
    _g = field_validator("gain")(_range(0.01, 1000))


class ExposureCfg(_Strict):
    """Exposure (in stops, linear x 2^ev) and white-balance variation (red and blue gains, green fixed)."""

    ev: FloatRange = (-0.5, 0.5)
    red_gain: FloatRange = (0.9, 1.1)
    blue_gain: FloatRange = (0.9, 1.1)

    _e = field_validator("ev")(_range(-10, 10))
    _g = field_validator("red_gain", "blue_gain")(_range(0.01, 100))


class ApproachCfg(_Strict):
    """``camera.trajectory: approach``: the views of a scene are one approach to a target berry, at ``fps``,
    from a view of the scene's sampler to ``end_distance_m`` from the berry (duration (views - 1) / fps)."""

    fps: Annotated[float, Field(gt=0, le=1000)] = 30.0
    end_distance_m: FloatRange = (0.12, 0.2)
    bend_m: FloatRange = (0.0, 0.04)  # the path's sideways bow at its middle
    end_roll_deg: FloatRange = (-5.0, 5.0)  # in-plane roll at the end (the start's is the sampler's)

    _d = field_validator("end_distance_m")(_range(0.01, 100))
    _b = field_validator("bend_m")(_range(0, 10))
    _r = field_validator("end_roll_deg")(_range(-180, 180))


def device_sections(focal_length_mm: float, f_number: float, rolling_shutter_s: float) -> dict:
    """The camera sections a sensor preset switches on (as config mappings): its colour lens (thin-lens depth
    of field at its f-number, focused on the target berry), motion blur with its shutter (rolling where it
    has one), sensor noise and exposure variation, each at the ranges of its section's defaults."""
    return {
        "lens": {"focal_length_mm": focal_length_mm, "f_number": (f_number, f_number)},
        "motion": {"rolling_shutter_s": rolling_shutter_s},
        "noise": {},
        "exposure": {},
    }
