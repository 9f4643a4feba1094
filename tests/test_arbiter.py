"""The Simplex arbiter: its safety check against closed-form paths, its modes, switching,
hand-over, minimal-risk manoeuvre, and the failures it prevents."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hybrid_drive.analysis.metrics import arbiter_metrics, run_metrics
from hybrid_drive.arbiter import ArbiterSettings, path_violation
from hybrid_drive.config import RunConfig
from hybrid_drive.registry import ControllerContext, make_controller
from hybrid_drive.estimators import LaneKalmanFilter
from hybrid_drive.faults import FaultPlan
from hybrid_drive.sim import BUILTIN_SCENARIOS, VehicleParams, simulate
from hybrid_drive.sim.perception import TruthPerception
from hybrid_drive.types import CognitiveMap

VP = VehicleParams()
DT = 0.05
W = 3.5


def _map(offset=0.0, d_o=None, o_c=math.inf, o_l=math.inf, left=True):
    """Two lanes, the car in the right one at ``offset`` from its centre (left positive)."""
    c = -offset
    nan = math.nan
    return CognitiveMap(c + W / 2, c - W / 2, c + 1.5 * W if left else nan,
                        c + W / 2 if left else nan, nan, nan, 0.0, o_c, o_l, math.inf, 0.0,
                        d_o=c if d_o is None else d_o)


def _straight(y, n=30, speed=11.0, delta=0.0):
    t = np.arange(n) * 0.1
    return (np.full(n, y, float), np.zeros(n), np.full(n, delta), np.full(n + 1, delta),
            speed * t, np.full(n + 1, 0.1))


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.5, 1.5))
def test_a_straight_path_is_inside_the_lane_exactly_when_the_footprint_is(offset):
    cmap = _map(offset, left=False)
    y, psi, delta, u, travel, steps = _straight(0.0)
    reason = path_violation(y, psi, delta, u, travel, steps, cmap, 11.0, VP, ArbiterSettings())
    inside = abs(offset) + VP.width_m / 2 <= W / 2
    assert (reason == "") == inside
    assert reason in ("", "corridor")


def test_the_check_names_each_violation():
    s = ArbiterSettings()
    cmap = _map()
    y, psi, delta, u, travel, steps = _straight(0.0)
    assert path_violation(y, psi, delta, u, travel, steps, cmap, 11.0, VP, s) == ""
    # into the left lane while the target is the ego lane: out of the corridor
    drift = np.linspace(0.0, 2.0, y.size)
    assert path_violation(drift, psi, delta, u, travel, steps, cmap, 11.0, VP, s) == "corridor"
    # the same drift towards a left-lane target is a lane change: inside the corridor
    change = _map(d_o=W)
    assert path_violation(drift, psi, delta, u, travel, steps, change, 11.0, VP, s) == ""
    # ... unless a stopped car stands in the left lane within the path's reach
    blocked = _map(d_o=W, o_l=15.0)
    assert path_violation(drift, psi, delta, u, travel, steps, blocked, 11.0, VP,
                          s) == "obstacle"
    far = _map(d_o=W, o_l=200.0)
    assert path_violation(drift, psi, delta, u, travel, steps, far, 11.0, VP, s) == ""
    over = _straight(0.0, delta=VP.max_steer_rad + 0.01)
    assert path_violation(*over, cmap, 1.0, VP, s) == "steer_limit"
    jump = u.copy()
    jump[5] += VP.max_steer_rate_radps * 0.1 + 0.01
    assert path_violation(y, psi, delta, jump, travel, steps, cmap, 11.0, VP, s) == "rate_limit"
    # v^2 tan(delta) / L above the limit at 11 m/s: delta = 0.15 rad gives 7.3 m/s^2
    hard = _straight(0.0, delta=0.15)
    assert path_violation(*hard, cmap, 11.0, VP, s) == "lateral_accel"


def test_a_straddled_lane_is_in_the_corridor_only_while_the_car_approaches_its_target():
    """Past the line of a lane change the car straddles the lane it left, its target on the
    other side; a car that drifts over a line looks the same at an instant. The straddled lane
    counts only while the car is getting closer to its target."""
    s = ArbiterSettings()
    # the car's centre 1.3 m left of its lane's centre (the target): its footprint is over
    # the line into the left lane, which is straddled
    cmap = _map(offset=1.3)
    y, psi, delta, u, travel, steps = _straight(0.0)
    assert path_violation(y, psi, delta, u, travel, steps, cmap, 11.0, VP, s) == ""
    assert path_violation(y, psi, delta, u, travel, steps, cmap, 11.0, VP, s,
                          approaching=False) == "corridor"


@pytest.mark.parametrize("kwargs, match", [
    ({"mode": "blend"}, "mode"), ({"commit_s": -1.0}, "commit_s"),
    ({"return_ticks": 0}, "return_ticks"), ({"handover_rate_radps": 0.0}, "handover_rate"),
    ({"max_lateral_accel_mps2": math.nan}, "max_lateral_accel"),
    ({"emergency_ticks": 0}, "emergency_ticks"), ({"recovery_speed_mps": -1.0}, "recovery_speed"),
])
def test_settings_are_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ArbiterSettings(**kwargs)


def _run(controller, scenario="paper-a", seed=0, faults=None, arbiter_settings=None):
    plan = FaultPlan.parse(faults) if faults else None
    config = RunConfig(arbiter=arbiter_settings or ArbiterSettings())
    c = make_controller(controller, ControllerContext(config=config, faults=plan))
    perception = TruthPerception()
    kf = LaneKalmanFilter(perception.rig, VP.wheelbase_m, VP.cg_to_rear_m)
    return simulate(BUILTIN_SCENARIOS[scenario], c, seed=seed, perception=perception,
                    estimator=kf, faults=plan)


def test_without_faults_the_arbiter_stays_on_the_learned_policy_and_logs_both_commands():
    result = _run("arbiter")
    m = run_metrics(result)
    assert result.completed and m["collisions"] == 0 and m["lane_departures"] == 0
    assert m["time_on_learned_fraction"] >= 0.95
    assert m["minimal_risk_activations"] == 0
    log = result.log
    assert np.isfinite(log["diag_learned_steer"]).all() and np.isfinite(log["diag_mpc_steer"]).all()
    on = log["active_controller"] == "lstm"
    # what is sent while on the learned policy is the learned command (within the rate limit)
    sent, learned = log["steer_cmd"][on], log["diag_learned_steer"][on]
    assert np.median(np.abs(sent - learned)) < 1e-9
    # the start is on the NMPC; the learned policy gets the car on the return_ticks-th safe tick
    n = ArbiterSettings().return_ticks
    assert list(log["active_controller"][:n]) == ["nmpc"] * (n - 1) + ["lstm"]


def test_modes():
    learned = _run("arbiter-learned-only", "nav-change-left").log
    mpc = _run("arbiter-mpc-only", "nav-change-left").log
    assert set(learned["active_controller"]) == {"lstm"}
    assert "lstm" not in set(mpc["active_controller"])
    assert set(mpc["diag_reason"]) <= {"mode"}


def test_the_arbiter_prevents_the_failures_of_a_saturated_policy():
    spec = "policy-saturated:start=10,duration=2"
    alone = run_metrics(_run("arbiter-learned-only", faults=spec))
    guarded = _run("arbiter", faults=spec)
    m = run_metrics(guarded)
    assert alone["lane_departures"] + alone["collisions"] > 0  # the failure is real
    assert m["lane_departures"] == 0 and m["collisions"] == 0 and guarded.completed
    log = guarded.log
    during = (log["t"] >= 10.0) & (log["t"] < 12.0)
    # the saturated command (0.61 rad) is caught on its first tick or the next and never
    # reaches the car; the NMPC drives most of the window (the hand-backs after return_ticks
    # safe ticks move at the hand-over rate and are refused again at once)
    first = np.flatnonzero(during)[:2]
    assert np.any(log["active_controller"][first] != "lstm")
    assert np.max(np.abs(log["steer_cmd"][during])) < 0.1
    assert np.mean(log["active_controller"][during] != "lstm") > 0.8
    steps = np.abs(np.diff(log["steer_cmd"]))
    assert np.all(steps <= VP.max_steer_rate_radps * DT + 1e-9)
    # hand-back to the learned policy at the slower hand-over rate: no steering jerk
    back = np.flatnonzero((log["active_controller"][1:] == "lstm")
                          & (log["active_controller"][:-1] != "lstm")) + 1
    assert back.size
    for i in back:
        assert abs(log["steer_cmd"][i] - log["steer_cmd"][i - 1]) <= \
            ArbiterSettings().handover_rate_radps * DT + 1e-9


def test_an_nmpc_failure_during_a_learned_fault_brakes_to_a_stop_in_lane():
    spec = "nmpc-fail:start=15,duration=3"
    result = _run("arbiter", faults=spec)
    m = run_metrics(result)
    log = result.log
    risky = log["active_controller"] == "minimal_risk"
    assert m["minimal_risk_activations"] >= 1 and risky.any()
    assert np.all(log["speed_cmd"][risky] == 0.0)
    first = np.flatnonzero(risky)[0]
    assert log["speed"][first + 20] < log["speed"][first] - 5.0  # braking, about 7 m/s^2 max
    assert m["lane_departures"] == 0 and m["collisions"] == 0


def test_arbiter_metrics_of_a_log():
    log = {"active_controller": np.array(["nmpc", "lstm", "lstm", "minimal_risk", "nmpc",
                                          "lstm"], dtype=object),
           "diag_reason": np.array(["hysteresis", "safe", "safe", "blind", "corridor", "safe"],
                                   dtype=object)}
    m = arbiter_metrics(log)
    assert m == {"arbiter_switches": 4, "time_on_learned_fraction": 0.5,
                 "fallback_reasons": {"blind": 1, "corridor": 1, "hysteresis": 1},
                 "minimal_risk_activations": 1}


def test_a_fallback_that_reports_success_while_the_error_grows_is_caught():
    """nmpc-drift: the NMPC's command reaches the car 0.03 rad off while every solve
    succeeds. Unwatched, the car drifts off the road at 80 km/h; the fallback monitor sees
    the plans' predictions part from the measured offset and stops the car in its lane."""
    spec = "nmpc-drift:start=5,duration=60,bias=0.03"
    unwatched = _run("arbiter-mpc-only", "curved-highway", faults=spec,
                     arbiter_settings=ArbiterSettings(mode="mpc-only", monitor_ticks=10 ** 6))
    assert run_metrics(unwatched)["lane_departures"] > 0  # the failure is real
    result = _run("arbiter-mpc-only", "curved-highway", faults=spec,
                  arbiter_settings=ArbiterSettings(mode="mpc-only"))
    m = run_metrics(result)
    assert m["lane_departures"] == 0 and m["collisions"] == 0
    log = result.log
    caught = np.flatnonzero(log["diag_reason"] == "mpc_diverging")
    assert caught.size and 5.0 < log["t"][caught[0]] < 6.5
    before = (log["t"] >= 5.0) & (log["t"] < log["t"][caught[0]])
    assert np.all(log["diag_mpc_status"][before] == 0)  # the solver reported success
    # from then on the minimal-risk manoeuvre for the rest of the run: stopped in the lane
    assert set(log["active_controller"][caught[0]:]) == {"minimal_risk"}
    assert log["speed"][-1] < 0.5 and not result.completed


def test_the_fallback_monitor_compares_like_with_like():
    from hybrid_drive.fallback_monitor import FallbackMonitor

    def drive(measured, d_o_jump_at=None, ticks=60, dt=0.05):
        monitor = FallbackMonitor(1.0, 0.5, 5, 0.05)
        states = np.zeros((21, 3))
        for k in range(ticks):
            d_o = 3.5 if d_o_jump_at is not None and k >= d_o_jump_at else 0.0
            monitor.update(k * dt, measured(k), d_o, (np.zeros(20), states), 0.1, True)
            if monitor.failing:
                return k
        return None

    assert drive(lambda k: 0.0) is None  # predictions met
    assert drive(lambda k: 0.03 * k) is not None  # a growing error the plans did not predict
    # a new target every tick (a lane change each tick) drops what was pending: never compared
    monitor = FallbackMonitor(1.0, 0.5, 5, 0.05)
    for k in range(60):
        monitor.update(k * 0.05, 3.0, 3.5 * (k % 2), (np.zeros(20), np.zeros((21, 3))), 0.1,
                       True)
    assert not monitor.failing
