"""Metrics on signals with known answers."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.analysis import rms, run_metrics, steering_reversal_rate
from hybrid_drive.registry import make_controller
from hybrid_drive.sim import BUILTIN_SCENARIOS, simulate

FS = 20.0
T = np.arange(0, 120.0, 1 / FS)  # two minutes


@settings(max_examples=25, deadline=None)
@given(freq=st.floats(0.05, 0.4), amplitude=st.floats(5.0, 40.0))
def test_reversal_rate_of_a_slow_sine_is_twice_its_frequency(freq, amplitude):
    angle = amplitude * np.sin(2 * np.pi * freq * T)
    rate = steering_reversal_rate(angle, FS, 0.6, 3.0)
    # every half period is one reversal: 2 f per second, 120 f per minute (+-1 at the ends)
    assert rate == pytest.approx(120 * freq, abs=1.0)


def test_reversals_smaller_than_the_gap_are_not_counted():
    small = 1.0 * np.sin(2 * np.pi * 0.2 * T)  # 2 degrees peak to peak < 3 degree gap
    assert steering_reversal_rate(small, FS, 0.6, 3.0) == 0.0
    # ... but the 2 Hz / 0.1 degree setting counts them
    assert steering_reversal_rate(small, FS, 2.0, 0.1) == pytest.approx(24.0, abs=1.0)


def test_the_low_pass_removes_fast_reversals():
    fast = 5.0 * np.sin(2 * np.pi * 3.0 * T)  # 3 Hz, far above the 0.6 Hz cut-off
    # at most the one transient of the filter at the ends of two minutes
    assert steering_reversal_rate(fast, FS, 0.6, 3.0) <= 0.5


def test_rms_of_a_sine():
    assert rms(3.0 * np.sin(2 * np.pi * T)) == pytest.approx(3.0 / math.sqrt(2), rel=1e-3)
    assert math.isnan(rms(np.array([])))


def test_run_metrics_have_every_key_and_known_values():
    result = simulate(BUILTIN_SCENARIOS["paper-a"], make_controller("driver"), seed=0)
    m = run_metrics(result)
    for key in ("completed", "collisions", "lane_departures", "lane_changes",
                "rms_lateral_error_m", "max_abs_lateral_error_m", "steering_rate_rms_radps",
                "lateral_jerk_rms_mps3", "steering_reversal_rate_per_min",
                "max_lateral_accel_mps2", "sim_time_s", "wall_time_s"):
        assert key in m
    log = result.log
    assert m["lane_changes"] == 2
    assert m["rms_lateral_error_m"] == pytest.approx(np.sqrt(np.mean(log["d_o"] ** 2)))
    dt = 0.05
    assert m["lateral_jerk_rms_mps3"] == pytest.approx(rms(np.diff(log["lat_accel"]) / dt))
    # human-paced lane changes of a 3.5 m lane: a few seconds, below 1.5 m/s^2
    assert all(2.5 < d < 7.0 for d in m["lane_change_durations_s"])
    assert m["max_lateral_accel_mps2"] < 1.5


def test_ticks_without_a_target_leave_the_tracking_error_finite_and_are_counted():
    import dataclasses

    result = simulate(BUILTIN_SCENARIOS["lane-keep-straight"], make_controller("lqr"), seed=0)
    log = dict(result.log)
    err = log["lateral_error"].copy()
    err[::4] = np.nan  # a quarter of the ticks without a D_o (no lane perceived)
    log["lateral_error"] = err
    m = run_metrics(dataclasses.replace(result, log=log))
    known = err[np.isfinite(err)]
    assert m["rms_lateral_error_m"] == pytest.approx(rms(known))
    assert m["max_abs_lateral_error_m"] == pytest.approx(np.max(np.abs(known)))
    assert m["target_unknown_fraction"] == pytest.approx(np.mean(np.isnan(err)))
    assert run_metrics(result)["target_unknown_fraction"] == 0.0
