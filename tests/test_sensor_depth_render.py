"""camera.depth_noise: analytic and stereo in real renders: depth_sensor/ beside an unchanged exact depth/, errors within
the stereo law, nothing under the minimum range, and the datasets pass `strawberry-bop validate`."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest
from cli_runner import ROOT, generate, run_main
from oracles import stereo_rms_mm

from generator.spec.sensors import PRESETS

pytestmark = pytest.mark.slow  # renders with Cycles

TINY = ROOT / "tests" / "data" / "tiny.yaml"  # camera 0.14-0.2 m from the berries, fx/fy set explicitly


PINHOLE = ("camera.lens=null", "camera.motion=null", "camera.noise=null", "camera.exposure=null")


def _generate(out, *sets):
    return generate(TINY, out, *[x for s in sets for x in ("--set", s)]) / "train_pbr" / "000000"


@pytest.fixture(scope="module")
def runs(tmp_path_factory, tiny_ds):
    base = tmp_path_factory.mktemp("sensor")
    return {
        "ideal": tiny_ds / "train_pbr" / "000000",  # tiny.yaml as a user runs it, shared with other files
        "realsense_d405": _generate(
            base / "d405", "camera.sensor=realsense_d405", "camera.depth_noise=analytic", *PINHOLE
        ),
        "realsense_d435": _generate(
            base / "d435", "camera.sensor=realsense_d435", "camera.depth_noise=analytic", *PINHOLE
        ),
        "d405_stereo": _generate(
            base / "d405s", "camera.sensor=realsense_d405", "camera.depth_noise=stereo", *PINHOLE
        ),
    }


def test_exact_depth_and_rgb_stay_as_the_ideal_camera_writes_them(runs):
    assert not (runs["ideal"] / "depth_sensor").exists()
    for name in ("realsense_d405", "realsense_d435", "d405_stereo"):
        for sub in ("depth", "rgb", "mask_visib"):
            a = sorted((runs["ideal"] / sub).iterdir())
            b = sorted((runs[name] / sub).iterdir())
            assert [p.name for p in a] == [p.name for p in b]
            assert all(x.read_bytes() == y.read_bytes() for x, y in zip(a, b, strict=True)), (name, sub)
        assert (runs[name] / "scene_gt_info.json").read_bytes() == (
            runs["ideal"] / "scene_gt_info.json"
        ).read_bytes()


def pairs(sd):
    for p in sorted((sd / "depth_sensor").glob("*.png")):
        yield iio.imread(sd / "depth" / p.name) * 0.1, iio.imread(p) * 0.1


def test_d405_sensor_depth_is_within_the_stereo_law_of_the_exact_depth(runs):
    dev = PRESETS["realsense_d405"]
    n = 0
    for exact, sensor in pairs(runs["realsense_d405"]):
        assert sensor.shape == exact.shape
        both = (exact > 0) & (sensor > 0)
        assert both.sum() > 0.3 * (exact > 0).sum()  # the berries at 14-20 cm are inside its 7-50 cm
        err = np.abs(sensor - exact)[both]
        law = stereo_rms_mm(dev, exact[both])
        assert np.quantile(err / law, 0.99) < 5.0  # a Gaussian beyond 5 sigma in 1 % of pixels: wrong
        assert not sensor[(exact > dev.max_z_m * 1000) | (exact == 0)].any()
        n += 1
    assert n == 2


def test_d435_reports_nothing_nearer_than_its_minimum_range(runs):
    dev = PRESETS["realsense_d435"]
    for exact, sensor in pairs(runs["realsense_d435"]):
        near = exact < dev.min_z_m * 1000
        assert near.mean() > 0.5  # the tiny views are closer than the D435's 28 cm
        assert not sensor[near].any()  # (that it fills inside its range: test_sensor_depth.py)


def test_stereo_mode_writes_a_sensor_depth_per_view(runs):
    got = list(pairs(runs["d405_stereo"]))
    assert len(got) == 2
    for exact, sensor in got:
        assert sensor.shape == exact.shape and (sensor > 0).any()
        assert not sensor[exact > PRESETS["realsense_d405"].max_z_m * 1000].any()


@pytest.mark.parametrize("name", ["realsense_d405", "realsense_d435", "d405_stereo"])
def test_datasets_with_sensor_depth_pass_validate(runs, name):
    r = run_main("bop", ["validate", runs[name].parent.parent])
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "PASSED" in r.stdout + r.stderr
