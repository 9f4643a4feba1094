"""UN R79's lane-change measures against closed forms, and the lane changes of the NMPC."""

import numpy as np
import pytest

from hybrid_drive.analysis.r79 import filtered_lateral_accel, lane_change_checks
from hybrid_drive.registry import make_controller
from hybrid_drive.sim import BUILTIN_SCENARIOS, SimSettings, simulate
from hybrid_drive.sim.vehicle import PlantSettings


def test_the_filter_passes_slow_signals_and_the_jerk_of_a_ramp_is_its_slope():
    fs = 100.0
    t = np.arange(0, 60, 1 / fs)
    slow = 0.8 * np.sin(2 * np.pi * 0.05 * t)
    _, a, _ = filtered_lateral_accel({"t": t, "lat_accel": slow})
    # 4th-order Butterworth at 0.5 Hz: |H(0.05 Hz)| = 1 / sqrt(1 + 0.1^8), so the amplitude stays
    assert np.max(np.abs(a[t > 20])) == pytest.approx(0.8, rel=0.01)
    fast = np.sin(2 * np.pi * 5.0 * t)  # |H(5 Hz)| = 1e-4
    _, b, _ = filtered_lateral_accel({"t": t, "lat_accel": fast})
    assert np.max(np.abs(b[t > 20])) < 1e-3
    ramp = 0.3 * t
    _, _, jerk = filtered_lateral_accel({"t": t, "lat_accel": ramp})
    assert np.median(jerk[t > 20]) == pytest.approx(0.3, rel=1e-3)


def test_data_below_100_hz_is_refused():
    t = np.arange(0, 10, 0.05)
    with pytest.raises(ValueError, match="100 Hz"):
        filtered_lateral_accel({"t": t, "lat_accel": np.zeros_like(t)})


@pytest.mark.parametrize("scenario", ["nav-change-left", "nav-change-right"])
@pytest.mark.parametrize("plant", ["nonlinear", "dynamic"])
def test_the_nmpc_passes_the_lane_change_test(scenario, plant):
    """R79 tests a car: on the tyre-model plants, which turn as the NMPC's model (the car's
    understeer) says. The pure kinematic bicycle turns harder, by 1 + K_us v^2 / L (1.33 at
    60 km/h), and its lane change there reaches about 1.2 m/s^2 (docs/plants.md)."""
    settings = SimSettings(plant=PlantSettings(model=plant))
    result = simulate(BUILTIN_SCENARIOS[scenario], make_controller("nmpc"), seed=0,
                      settings=settings)
    (check,) = lane_change_checks(result)
    assert check["passed"], check
    assert check["max_lateral_accel_mps2"] <= 1.0 and check["manoeuvre_s"] < 5.0
    # the manoeuvre (front wheel touches to rear wheel across) is a part of the procedure
    assert check["manoeuvre_start_t"] > check["start_t"]


def test_a_fast_controller_fails_the_acceleration_limit():
    result = simulate(BUILTIN_SCENARIOS["nav-change-left"], make_controller("deepdriving"),
                      seed=0)
    (check,) = lane_change_checks(result)
    assert not check["accel_ok"] and not check["passed"]
