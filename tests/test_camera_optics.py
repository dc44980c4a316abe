"""Lens, motion, sensor and approach settings as data (bpy-free): the config sections stay out of an ideal
camera's dump and hash, each view's optics are drawn inside their ranges and focus on the aimed-at berry, the
sensor noise has the model's mean and variance, and an approach sequence is smooth in position and orientation
and ends at the target berry."""

from __future__ import annotations

import numpy as np
import pytest
from oracles import noise_variance

from common.errors import UserError
from generator.spec.approach import Approach, min_jerk, sample_approach
from generator.spec.camera_sampling import View, blender_cam_to_w2c, look_at_blender
from generator.spec.config import load_config
from generator.spec.sensor_noise import apply_sensor
from generator.spec.view_optics import ViewOptics, sample_view_optics, target_berry

K = np.array([[572.4, 0, 320.0], [0, 572.4, 240.0], [0, 0, 1.0]])


def _view(loc, aim, roll_deg=0.0, visib=(1.0,)) -> View:
    M = look_at_blender(loc, aim, np.deg2rad(roll_deg))
    R, t = blender_cam_to_w2c(M)
    return View(R, t, M, list(visib), 1)


def test_ideal_camera_dumps_and_hashes_as_before_the_sections_existed():
    cfg = load_config()
    assert not {"lens", "motion", "noise", "exposure", "trajectory", "approach"} & set(
        cfg.model_dump()["camera"]
    )
    assert cfg.digest() == "6ec0b03585982750"  # the quickstart's digest at dcc41fa, before these sections
    for key, val in (("camera.lens", {}), ("camera.noise", {}), ("camera.trajectory", "approach")):
        assert load_config(overrides={key: val}).digest() != cfg.digest(), key


@pytest.mark.parametrize(
    ("key", "val", "words"),
    [
        ("camera.lens", {"f_number": [2.8, 1.4]}, "camera.lens.f_number: Value error, low 2.8 is greater"),
        ("camera.motion", {"exposure_s": [0, 0.01]}, "camera.motion.exposure_s"),
        ("camera.trajectory", "orbit", "camera.trajectory: must be one of"),
        ("camera.lens", {"aperture": 2}, "camera.lens.aperture: unknown key"),
        (
            "camera.lens",
            {"focal_length_mm": 50, "focus_distance_m": [0.04, 1]},
            "not beyond the focal length",
        ),
    ],
)
def test_bad_optics_settings_are_refused_by_key(key, val, words):
    with pytest.raises(UserError) as e:
        load_config(overrides={key: val})
    assert words in str(e.value)


def test_view_optics_are_drawn_inside_their_ranges_and_focus_on_the_target_depth():
    cfg = load_config(
        overrides={
            "camera.lens": {"focal_length_mm": 4.0, "f_number": [1.8, 2.8], "focus_jitter": [0.9, 1.1]},
            "camera.motion": {
                "speed_m_s": [0.1, 0.4],
                "exposure_s": [0.005, 0.01],
                "rolling_shutter_s": 0.02,
            },
            "camera.noise": {},
            "camera.exposure": {},
        }
    )
    view = _view([0.0, -0.4, 0.3], [0.0, 0.0, 0.0])
    rng = np.random.default_rng(3)
    for _ in range(50):
        o = sample_view_optics(rng, cfg.camera, view, 0.5)
        assert 1.8 <= o.f_number <= 2.8 and 0.45 <= o.focus_m <= 0.55 and o.focal_length_mm == 4.0
        assert 0.005 <= o.exposure_s <= 0.01 and o.shutter_s == pytest.approx(o.exposure_s + 0.02)
        assert 4000 <= o.full_well_e <= 10000 and 1 <= o.gain <= 4 and -0.5 <= o.ev <= 0.5
        opened, mid, closed = (np.array(m) for m in o.shutter_c2w)
        np.testing.assert_allclose(mid, view.cam2world_blender)  # the labels' pose is mid-exposure
        move = view.R_w2c @ (closed[:3, 3] - opened[:3, 3])  # in OpenCV camera axes
        assert np.linalg.norm(move) == pytest.approx(o.speed_m_s * o.shutter_s)
        assert abs(move[2]) < 1e-12  # across the image plane, not along the axis
        assert 0.1 <= o.speed_m_s <= 0.4
    ideal = sample_view_optics(rng, load_config().camera, view, 0.5)
    assert not ideal.blurs and ideal.f_number is None and ideal.shutter_c2w is None


def test_a_sequence_keeps_its_first_frames_exposure_and_refocuses_each_frame():
    from generator.spec.view_optics import SEQUENCE_HELD

    cfg = load_config(
        overrides={
            "camera.lens": {"f_number": [1.8, 2.8]},
            "camera.motion": {"exposure_s": [0.005, 0.02], "rolling_shutter_s": 0.01},
            "camera.noise": {},
            "camera.exposure": {},
        }
    )
    view = _view([0.0, -0.4, 0.3], [0.0, 0.0, 0.0])
    rng = np.random.default_rng(4)
    first = sample_view_optics(rng, cfg.camera, view, 0.5)
    free = sample_view_optics(np.random.default_rng(9), cfg.camera, view, 0.3)
    held = sample_view_optics(np.random.default_rng(9), cfg.camera, view, 0.3, held=first)
    for k in SEQUENCE_HELD:
        assert getattr(held, k) == getattr(first, k) != getattr(free, k), k
    assert held.focus_m == free.focus_m != first.focus_m and held.noise_seed == free.noise_seed
    opened, closed = (np.array(held.shutter_c2w[i]) for i in (0, 2))
    # the shutter poses span the held exposure, not the frame's own draw
    assert np.linalg.norm(closed[:3, 3] - opened[:3, 3]) == pytest.approx(
        held.speed_m_s * (first.exposure_s + 0.01)
    )


def test_the_target_berry_is_the_visible_one_nearest_the_image_centre():
    view = _view([0.0, -0.4, 0.0], [0.0, 0.0, 0.0], visib=(1.0, 1.0, 0.1, 1.0))
    berries = np.array([[0.05, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, -0.6, 0.0]])
    # berry 2 sits on the axis but is hidden; berry 3 is behind the camera
    assert target_berry(view, berries, K, 0.3) == 1
    assert target_berry(view, berries, K, 1.1) is None


def _optics(**kw) -> ViewOptics:
    return ViewOptics(**{"full_well_e": 5000.0, "read_noise_e": 4.0, "gain": 4.0, "noise_seed": 1, **kw})


@pytest.mark.parametrize("level", [0.005, 0.05, 0.3, 0.7])  # 0.005: 6 electrons, the exact Poisson draw
def test_sensor_noise_has_the_shot_and_read_noise_models_mean_and_variance(level):
    o = _optics()
    out = apply_sensor(np.full((300, 300, 3), level), o)
    want = noise_variance(level, 5000.0, 4.0, 4.0)
    assert out.mean() == pytest.approx(level, rel=0.01)
    assert out.var() == pytest.approx(want, rel=0.03)
    # negative control: a model without the gain (gain 1: four times the electrons) is far off
    assert not out.var() == pytest.approx(noise_variance(level, 5000.0, 4.0, 1.0), rel=0.5)


def test_exposure_and_white_balance_scale_the_channels_and_draws_follow_the_seed():
    lin = np.full((50, 50, 3), 0.2)
    o = ViewOptics(ev=1.0, wb_gains=(1.2, 1.0, 0.8))
    np.testing.assert_allclose(apply_sensor(lin, o)[0, 0], [0.48, 0.4, 0.32])
    a, b = apply_sensor(lin, _optics()), apply_sensor(lin, _optics())
    assert np.array_equal(a, b) and not np.array_equal(a, apply_sensor(lin, _optics(noise_seed=2)))
    assert np.array_equal(apply_sensor(lin, ViewOptics()), lin)  # nothing on: the render as it was


def test_minimum_jerk_starts_and_ends_at_rest():
    h = 1e-4
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and min_jerk(0.5) == pytest.approx(0.5)
    for t in (0.0, 1.0):
        assert abs(min_jerk(t + h) - min_jerk(t - h)) / (2 * h) < 1e-3
    assert (min_jerk(0.5 + h) - min_jerk(0.5 - h)) / (2 * h) == pytest.approx(1.875, rel=1e-6)


def _steps(poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-step translation (m) and rotation angle (rad) between consecutive camera-to-world poses."""
    dp = np.array([np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in zip(poses, poses[1:], strict=False)])
    da = []
    for a, b in zip(poses, poses[1:], strict=False):
        c = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
        da.append(np.arccos(np.clip(c, -1, 1)))
    return dp, np.array(da)


def _smooth(steps: np.ndarray) -> bool:
    """Step sizes that change little from one step to the next (no jumps, no reversals)."""
    return bool(np.abs(np.diff(steps)).max() <= 0.2 * steps.max())


def test_an_approach_is_smooth_in_position_and_orientation_and_ends_at_the_berry():
    cfg = load_config(overrides={"camera.trajectory": "approach", "camera.approach": {"fps": 30.0}})
    target = np.array([0.02, 0.01, 0.03])
    anchor = _view([0.3, -0.25, 0.35], [0.0, 0.0, 0.0], roll_deg=20.0)
    ap = sample_approach(np.random.default_rng(5), cfg.camera, anchor, target, 25)
    poses = [ap.pose_at(i / 30.0) for i in range(25)]
    np.testing.assert_allclose(poses[0], anchor.cam2world_blender, atol=1e-9)  # it starts at the anchor
    end = poses[-1]
    assert 0.12 <= np.linalg.norm(end[:3, 3] - target) <= 0.2
    R, t = blender_cam_to_w2c(end)
    q = R @ target + t
    assert np.hypot(q[0], q[1]) / q[2] < 1e-9  # the berry on the optical axis at the end
    dp, da = _steps(poses)
    assert _smooth(dp) and _smooth(da) and da.max() > 0
    assert dp[0] < 0.05 * dp.max() and dp[-1] < 0.05 * dp.max()  # from rest to rest
    # negative control: two views swapped make a jump back and forth
    swapped = poses[:10] + [poses[11], poses[10]] + poses[12:]
    assert not _smooth(_steps(swapped)[0])


def test_an_approach_rests_outside_its_duration():
    ap = Approach(
        np.zeros(3),
        np.array([0.0, 0.3, 0.0]),
        np.zeros(3),
        np.array([0, 1.0, 0]),
        np.array([0, 1.0, 0]),
        0,
        0,
        1.0,
    )
    np.testing.assert_allclose(ap.pose_at(-0.1), ap.pose_at(0.0))
    np.testing.assert_allclose(ap.pose_at(1.2), ap.pose_at(1.0))
