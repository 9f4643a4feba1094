"""Truth and noisy perception through the paper's geometry, in the closed loop."""

import numpy as np
import pytest

from hybrid_drive.camera import CameraRig
from hybrid_drive.registry import make_controller
from hybrid_drive.geometry import Percept
from hybrid_drive.sim import BUILTIN_SCENARIOS, simulate
from hybrid_drive.registry import make_perception
from hybrid_drive.sim.perception import NoiseModel, NoisyPerception, TruthPerception
from hybrid_drive.sim.road import Road, RoadSpec
from hybrid_drive.sim.scene import Scene
from hybrid_drive.pipeline import _Freshness


def test_truth_perception_gives_the_true_offset_and_heading_in_the_loop():
    result = simulate(BUILTIN_SCENARIOS["paper-a"], make_controller("driver"), seed=1,
                      perception=TruthPerception())
    log = result.log
    assert result.completed and result.collisions == 0
    assert np.allclose(log["offset_perceived"], log["offset_true"], atol=1e-6)
    assert np.allclose(log["heading_perceived"], log["heading_error"], atol=1e-9)
    assert result.lane_changes and all(np.isfinite(c.complete_t) for c in result.lane_changes)


def test_noisy_perception_is_seeded_and_noisy_but_unbiased():
    scenario = BUILTIN_SCENARIOS["lane-keep-straight"]
    runs = [simulate(scenario, make_controller("driver"), seed=s, perception=NoisyPerception())
            for s in (3, 3, 4)]
    a, b, c = (r.log["offset_perceived"] for r in runs)
    assert np.array_equal(a, b, equal_nan=True)
    assert not np.array_equal(a, c, equal_nan=True)
    err = runs[0].log["offset_perceived"] - runs[0].log["offset_true"]
    err = err[np.isfinite(err)]
    # 3 px at the image edges is about 0.045 m; outliers add a tail
    assert 0.01 < np.sqrt(np.mean(err ** 2)) < 0.2
    assert abs(np.median(err)) < 0.01
    assert runs[0].log["cameras_held"].sum() > 0  # dropouts happened and were held


@pytest.mark.parametrize("name", ["paper-c", "nav-change-left", "curved-highway"])
def test_driver_completes_with_noisy_perception(name):
    result = simulate(BUILTIN_SCENARIOS[name], make_controller("driver"), seed=0,
                      perception=make_perception("noisy"))
    assert result.completed and result.collisions == 0 and result.lane_departures == 0


def test_noise_model_statistics():
    road = Road(RoadSpec())
    rig = CameraRig()
    exact = TruthPerception(rig).perceive(Scene.at(road, 50.0, 1.75))
    model = NoiseModel(outlier_probability=0.0, dropout_probability=0.0)
    rng = np.random.default_rng(0)
    samples = np.stack([model.apply(exact, rig, rng).x for _ in range(2000)])
    err = samples[:, 1, :4] - exact.x[1, :4]
    assert err.std() == pytest.approx(model.line_sigma_px, rel=0.05)
    drop = NoiseModel(dropout_probability=0.5)
    dropped = [np.isnan(drop.apply(exact, rig, rng).x[1]).all() for _ in range(2000)]
    assert np.mean(dropped) == pytest.approx(0.5, abs=0.05)


def test_hold_keeps_a_dropped_camera_for_a_while_only_and_ages_it():
    hold = _Freshness(ticks=2, dt=0.05, max_age_s=0.1)
    x = np.arange(15, dtype=float).reshape(3, 5)
    lane, obstacle = np.ones(3, bool), np.zeros(3, bool)
    assert hold(Percept(x, lane, obstacle))[2] == 0.0
    gone = x.copy()
    gone[1] = np.nan
    for expected_held, expected_age in ((1, 0.05), (1, 0.10), (0, 0.15)):
        percept, held, age = hold(Percept(gone, lane, obstacle))
        assert held == expected_held
        assert age == pytest.approx(expected_age)
    assert np.isnan(percept.x[1]).all()


def test_a_frozen_frame_or_a_late_reading_is_no_reading():
    fresh = _Freshness(ticks=10, dt=0.05, max_age_s=0.1)
    x = np.arange(15, dtype=float).reshape(3, 5)
    lane, obstacle = np.ones(3, bool), np.zeros(3, bool)
    images = np.random.default_rng(0).integers(0, 255, (3, 240, 320, 3), dtype=np.uint8)
    fresh.images(images)
    assert np.array_equal(fresh.fresh(Percept(x, lane, obstacle)).x, x)
    images[1, 0, 0, 0] ^= 1  # one bit of the middle camera changes, the others are frozen
    fresh.images(images)
    used = fresh.fresh(Percept(x, lane, obstacle)).x
    assert np.isnan(used[[0, 2]]).all() and np.array_equal(used[1], x[1])
    late = fresh.fresh(Percept(x, lane, obstacle, age_s=0.3))
    assert np.isnan(late.x).all()
    assert fresh.fresh(Percept(x, lane, obstacle, age_s=0.05)).x is x


@pytest.mark.parametrize("kwargs, match", [
    ({"line_sigma_px": -1.0}, "line_sigma_px"),
    ({"dropout_probability": 1.5}, "dropout_probability"),
    ({"outlier_px": 0.0}, "outlier_px"),
])
def test_noise_model_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        NoiseModel(**kwargs)


def test_unknown_perception_mode():
    with pytest.raises(ValueError, match="unknown perception mode 'lidar'"):
        make_perception("lidar")
