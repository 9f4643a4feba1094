"""The Kalman lane-state filter: steady-state gain against python-control, consistency,
robustness (gating, dropouts, lane crossings, bad input) and the targets in the loop."""

import math

import control
import numpy as np
import pytest

from hybrid_drive.camera import CameraRig
from hybrid_drive.registry import make_controller
from hybrid_drive.estimators import LaneFilterSettings, LaneKalmanFilter
from hybrid_drive.geometry import Percept
from hybrid_drive.registry import make_perception
from hybrid_drive.sim import BUILTIN_SCENARIOS, SimSettings, simulate
from hybrid_drive.sim.labels import exact_labels
from hybrid_drive.sim.road import Road, RoadSpec
from hybrid_drive.sim.scene import Scene

VP = SimSettings().vehicle
RIG = CameraRig()
ROAD = Road(RoadSpec(lanes=3, lane_width_m=3.5))


def _filter(**settings):
    return LaneKalmanFilter.of(RIG, VP, LaneFilterSettings(**settings))


def _percept(d=5.0, heading=0.0):
    return exact_labels(Scene.at(ROAD, 100.0, d, heading), RIG)


def test_steady_state_gain_matches_dlqe():
    kf = _filter(q_width_m=1e-3, q_curvature_per_m=1e-4)
    percept = _percept(5.25, 0.0)
    speed, dt = 11.0, 0.05
    for _ in range(4000):
        est = kf.step(percept, speed, 0.0, 0.0, dt)
    assert est.accepted == 6
    F, _ = kf.transition(speed, dt)
    H, R = kf.measurement_model(percept)
    assert H.shape == (12, 5) and R.shape == (12, 12)
    L, P, _ = control.dlqe(F, np.eye(5), H, kf.kf.Q, R)
    # dlqe's gain is the predictor form A K of the filter's update gain K
    assert np.allclose(F @ kf.kf.K, L, atol=1e-6, rtol=0)
    assert np.allclose(kf.kf.P_prior, P, atol=1e-9, rtol=1e-5)


def test_analytic_line_noise_matches_finite_differences():
    from hybrid_drive.estimators.lane_kf import _line_jacobian, _numerical_line_jacobian
    from hybrid_drive.geometry import boundary_line

    for camera in RIG.cameras:
        for top, bottom in ((300.0, 40.0), (20.0, 280.0), (500.0, -100.0)):
            d, h, points = boundary_line(camera, top, bottom)
            assert np.allclose(_line_jacobian(camera, h, points),
                               _numerical_line_jacobian(camera, top, bottom, d, h), atol=5e-5)


def _runs(name, seeds, **settings):
    out = []
    for seed in seeds:
        result = simulate(BUILTIN_SCENARIOS[name], make_controller("driver"), seed=seed,
                          perception=make_perception("noisy"), estimator=_filter(**settings))
        out.append(result)
    return out


def _normalised_errors(log):
    w = log["lane_width_true"]
    err = np.stack([(log["est_offset"] - log["offset_true"] + w / 2) % w - w / 2,
                    log["est_heading"] - log["heading_error"], log["est_lane_width"] - w,
                    log["est_curvature"] - log["curvature_true"]], axis=1)
    std = np.stack([log["est_offset_std"], log["est_heading_std"], log["est_lane_width_std"],
                    log["est_curvature_std"]], axis=1)
    return (err / std) ** 2


@pytest.mark.parametrize("name", ["curved-highway", "paper-c"])
def test_consistency_on_long_noisy_runs(name):
    """NIS inside its two-sided 95 % bounds on >= 90 % of the ticks (measured 0.96-0.97);
    NEES (Monte Carlo mean over 6 runs, per state) never overconfident: at most 1.5
    (docs/lane-filter.md has the measured values and why a constant Q is conservative on
    straight roads)."""
    from hybrid_drive.analysis.metrics import estimation_metrics

    results = _runs(name, range(6))
    for r in results:
        assert estimation_metrics(r.log)["nis_in_bounds_fraction"] >= 0.9
    z2 = np.concatenate([_normalised_errors(r.log)[20:] for r in results])
    per_state = np.nanmean(z2, axis=0)
    assert (per_state <= 1.5).all(), per_state
    if name == "curved-highway":  # every state exercised: close to 1 each
        assert (per_state >= 0.5).all(), per_state


@pytest.mark.parametrize("plant", ["dynamic", "nonlinear"])
def test_the_slip_state_keeps_the_filter_consistent_on_tyre_plants(plant):
    """The tyres' side slip is not the kinematic bicycle's; without the slip correction b
    the offset and heading errors are many standard deviations (NEES 8-33 per state
    measured), with it consistent as on the kinematic plant."""
    from hybrid_drive.analysis.metrics import estimation_metrics
    from hybrid_drive.sim.vehicle import PlantSettings

    sim = SimSettings(plant=PlantSettings(model=plant))
    nees = {}
    for q in (0.0, LaneFilterSettings().q_slip_rad):
        results = [simulate(BUILTIN_SCENARIOS["curved-highway"], make_controller("nmpc"),
                            seed=seed, settings=sim, perception=make_perception("noisy"),
                            estimator=_filter(q_slip_rad=q)) for seed in range(3)]
        z2 = np.concatenate([_normalised_errors(r.log)[20:] for r in results])
        nees[q] = np.nanmean(z2, axis=0)
        if q:
            for r in results:
                assert estimation_metrics(r.log)["nis_in_bounds_fraction"] >= 0.9
                assert estimation_metrics(r.log)["estimate_rms_offset_m"] < 0.03
                assert r.lane_departures == 0
    assert (nees[LaneFilterSettings().q_slip_rad][:2] <= 1.5).all(), nees
    assert (nees[0.0][:2] > 3.0).all(), nees


def test_the_tyre_side_slip_model_is_the_linear_tyres_steady_state():
    kf = LaneKalmanFilter(RIG, VP.wheelbase_m, VP.cg_to_rear_m,
                          LaneFilterSettings(side_slip="tyre"), VP.sideslip_gradient)
    v, r = 20.0, 0.1
    assert kf.side_slip(v, r, 0.3) == pytest.approx(
        VP.cg_to_rear_m * r / v - VP.sideslip_gradient * v * r)
    # below 1 m/s the kinematic one, from the steering angle
    assert kf.side_slip(0.5, r, 0.1) == pytest.approx(
        math.atan(VP.cg_to_rear_m * math.tan(0.1) / VP.wheelbase_m))
    with pytest.raises(ValueError, match="sideslip_gradient"):
        LaneKalmanFilter(RIG, VP.wheelbase_m, VP.cg_to_rear_m, None, -0.01)


def test_a_lane_change_does_not_jump_the_estimate():
    result = _runs("nav-change-left", [0])[0]
    log = result.log
    shifts = np.flatnonzero(log["kf_lane_shift"])
    assert shifts.size == 1 and log["kf_lane_shift"][shifts[0]] == 1  # one crossing, leftwards
    w = log["lane_width_true"]
    err = (log["est_offset"] - log["offset_true"] + w / 2) % w - w / 2
    near = slice(shifts[0] - 20, shifts[0] + 20)
    assert np.max(np.abs(np.diff(err[near]))) < 0.05
    assert np.max(np.abs(err[near])) < 0.05
    # the raw offset jumps by a lane width there; the estimate's position is continuous
    position = log["est_offset"] + np.cumsum(log["kf_lane_shift"]) * log["est_lane_width"]
    assert np.max(np.abs(np.diff(position[near]))) < 0.1


def test_curvature_state_is_needed_on_curves():
    with_curvature = _runs("curved-highway", [0])[0]
    without = _runs("curved-highway", [0], curvature=False)[0]
    from hybrid_drive.analysis.metrics import estimation_metrics

    a = estimation_metrics(with_curvature.log)["estimate_rms_offset_m"]
    b = estimation_metrics(without.log)["estimate_rms_offset_m"]
    assert a < 0.02 and b > 5 * a


def test_an_outlier_is_gated_and_counted():
    kf = _filter()
    good = _percept()
    for _ in range(40):
        kf.step(good, 11.0, 0.0, 0.0, 0.05)
    before = kf.kf.x.copy()
    bad = good.x.copy()
    bad[1, 1] += 80.0  # the middle camera's left line, bottom point
    est = kf.step(Percept(bad, good.lane, good.obstacle), 11.0, 0.0, 0.0, 0.05)
    assert est.rejected == 1 and est.accepted == 5
    assert abs(est.offset - before[0]) < 0.01


def test_dropouts_predict_with_growing_covariance_then_go_stale():
    kf = _filter()
    good = _percept()
    for _ in range(40):
        est = kf.step(good, 11.0, 0.0, 0.0, 0.05)
    assert est.healthy
    nothing = Percept(np.full((3, 5), np.nan), good.lane, good.obstacle)
    traces = []
    for _ in range(12):
        est = kf.step(nothing, 11.0, 0.0, 0.0, 0.05)
        traces.append(np.trace(est.covariance))
        assert est.accepted == 0 and est.missing == 6
    assert all(b > a for a, b in zip(traces, traces[1:]))
    assert not est.healthy  # 0.6 s without an accepted line


def test_non_finite_input_is_rejected_not_propagated():
    kf = _filter()
    good = _percept()
    for _ in range(10):
        kf.step(good, 11.0, 0.0, 0.0, 0.05)
    x = good.x.copy()
    x[0, 0] = np.inf
    x[2, 2] = np.nan  # one end of a line missing: malformed
    est = kf.step(Percept(x, good.lane, good.obstacle), 11.0, 0.0, 0.0, 0.05)
    assert est.rejected == 2 and est.accepted == 4 and np.isfinite(kf.kf.x).all()
    with pytest.raises(ValueError, match="speed is not finite"):
        kf.step(good, math.nan, 0.0, 0.0, 0.05)
    with pytest.raises(ValueError, match="time step"):
        kf.step(good, 11.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"\(3, 5\) labels"):
        kf.step(Percept(np.zeros((2, 5)), good.lane, good.obstacle), 11.0, 0.0, 0.0, 0.05)
    assert np.isfinite(kf.kf.x).all()


def test_each_view_is_consistent_only_when_every_line_it_delivered_passed():
    kf = _filter()
    good = _percept()
    for _ in range(40):
        est = kf.step(good, 11.0, 0.0, 0.0, 0.05)
    assert est.views_consistent == (True, True, True)
    bad = good.x.copy()
    bad[2, 3] += 80.0  # the right camera's right line, top point
    est = kf.step(Percept(bad, good.lane, good.obstacle), 11.0, 0.0, 0.0, 0.05)
    assert est.views_consistent == (True, True, False)
    dark = good.x.copy()
    dark[0, :4] = np.nan  # the left camera delivers no line
    est = kf.step(Percept(dark, good.lane, good.obstacle), 11.0, 0.0, 0.0, 0.05)
    assert est.views_consistent == (False, True, True)


def test_garbage_cannot_restart_the_filter_and_true_lines_relock_it():
    """2 s of every output uniform over the image (the ``wrong`` fault): no restart onto the
    garbage, the estimate dead-reckons (the car drives straight along the lane), then the true
    lines restart it after ``relock_ticks`` ticks that agree."""
    kf = _filter()
    good = _percept(d=5.0)
    for _ in range(40):
        kf.step(good, 11.0, 0.0, 0.0, 0.05)
    truth = kf.kf.x[0]
    rng = np.random.default_rng(3)
    for _ in range(40):
        x = good.x.copy()
        x[:, :4] = rng.uniform(0.0, 320.0, (3, 4))
        est = kf.step(Percept(x, good.lane, good.obstacle), 11.0, 0.0, 0.0, 0.05)
        assert abs(est.offset - truth) < 0.05  # predicted, never re-initialised on garbage
    assert kf.restarts == 0 and not est.healthy
    # the estimate had not drifted: the true lines pass the gate again at once
    est = kf.step(good, 11.0, 0.0, 0.0, 0.05)
    assert est.accepted == 6
    # an estimate that did drift (moved 1 m by hand) is restarted after 3 agreeing ticks
    kf = _filter()
    for _ in range(40):
        kf.step(good, 11.0, 0.0, 0.0, 0.05)
    kf.kf.x[0] += 1.0
    kf.kf.P = np.diag([1e-4, 1e-6, 1e-4, 1e-10, 1e-8])
    restarts = []
    for _ in range(30):
        kf.step(good, 11.0, 0.0, 0.0, 0.05)
        restarts.append(kf.restarts)
    assert restarts[-1] == 1 and abs(kf.kf.x[0] - truth) < 0.05
    # locked out once 30 % of the window's lines are rejected (7 ticks), then 3 that agree
    assert restarts.index(1) == 6 + kf.settings.relock_ticks


@pytest.mark.parametrize("kwargs, match", [
    ({"pixel_sigma_px": -1.0}, "pixel_sigma_px"),
    ({"q_heading_rad": 0.0}, "q_heading_rad"),
    ({"max_rejected_fraction": 1.5}, "max_rejected_fraction"),
    ({"window_ticks": 0}, "window_ticks"),
    ({"relock_ticks": True}, "relock_ticks"),
    ({"relock_offset_m": 0.0}, "relock_offset_m"),
    ({"q_slip_rad": -1e-3}, "q_slip_rad"),
    ({"side_slip": "magic"}, "side_slip"),
])
def test_settings_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LaneFilterSettings(**kwargs)


@pytest.mark.parametrize("letter", "abcdef")
def test_targets_on_the_paper_scenarios(letter):
    from hybrid_drive.analysis.metrics import estimation_metrics

    result = _runs(f"paper-{letter}", [1])[0]
    m = estimation_metrics(result.log)
    assert result.completed and result.collisions == 0
    assert m["estimate_rms_offset_m"] <= 0.5 * m["raw_rms_offset_m"]
    assert m["estimate_rms_heading_rad"] <= 0.5 * m["raw_rms_heading_rad"]
    assert m["estimate_max_jump_m"] <= 0.2
    assert m["estimate_healthy_fraction"] > 0.95
