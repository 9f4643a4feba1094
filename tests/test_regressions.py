"""Closed-loop runs that once ended in an incident, kept as regression cases.

Each case is one scenario, seed and fault that a change once turned into a collision or a
lane departure; its docstring says what happened and what fixed it. They are single seeds on
purpose: the multi-seed figures are in docs/arbiter-and-faults.md and docs/perception.md.
"""

import numpy as np
import pytest

from hybrid_drive.analysis.metrics import run_metrics
from hybrid_drive.arbiter import ArbiterSettings
from hybrid_drive.planners.settings import NMPCSettings


@pytest.mark.parametrize("scenario, seed, faults", [("paper-a", 13, "wrong"),
                                                     ("paper-c", 14, "wrong"),
                                                     ("paper-a", 13, "nmpc-fail")])
def test_fault_runs_that_used_to_end_in_an_incident(drive, scenario, seed, faults):
    """``wrong`` on paper-a 13 hit a stopped car after a phantom obstacle began a lane change
    into its lane; on paper-c 14 the car left the road after the lane filter restarted on the
    garbage mid-change (fixed by confirmed obstacles, no change begun on an unhealthy map, and
    a filter that relocks only on agreeing lines). ``nmpc-fail`` on paper-a 13: the stop
    behind a car ends in a lane change at walking pace with the emergency NMPC, whose heading
    (0.35 rad) drifted the car off the road once the speed came back (fixed by holding the
    speed outside the comfort envelope). No incident, and the run completes."""
    result = drive("arbiter", scenario, seed, faults)
    m = run_metrics(result)
    assert m["collisions"] == 0 and m["lane_departures"] == 0 and result.completed
    log = result.log
    assert log["faults_active"].any()
    outside = (np.abs(log["est_heading"]) > NMPCSettings().max_heading_rad) \
        & (log["active_controller"] != "minimal_risk")
    if faults == "nmpc-fail":
        assert outside.any()  # the case the speed hold is for
    floor = ArbiterSettings().recovery_speed_mps
    assert np.all(log["speed_cmd"][outside] <= np.maximum(log["speed"][outside], floor) + 1e-9)


def test_the_emergency_nmpc_clears_a_stopped_car_the_comfort_nmpc_cannot(drive):
    """paper-f seed 5: the policy's sign flips (at 13.4 s, the seed's draw) as the lane change
    around the first stopped car begins; the check hands over once the drift is unsafe, and
    with a 2 s horizon the comfort envelope alone (0.8 m/s^2) is too slow from there: it hit
    the car (with the pure kinematic model), and stops short of it (with the car's
    understeer in the model). The 3 s horizon of the default sees it in time: no incident,
    with or without the emergency authority, which is not needed then."""
    for emergency in (True, False):
        clean = drive("arbiter", "paper-f", 5, "policy-wrong-sign", arbiter__emergency=emergency)
        assert clean.completed and clean.collisions == 0 and clean.lane_departures == 0
    comfort = drive("arbiter", "paper-f", 5, "policy-wrong-sign", arbiter__emergency=False,
                    nmpc__step_s=0.1)
    assert not comfort.completed and comfort.collisions == 0 and comfort.lane_departures == 0
    assert ArbiterSettings().emergency  # on by default
    result = drive("arbiter", "paper-f", 5, "policy-wrong-sign", nmpc__step_s=0.1)
    m = run_metrics(result)
    assert m["collisions"] == 0 and m["lane_departures"] == 0 and result.completed
    log = result.log
    emergency = log["diag_emergency"] == 1
    assert emergency.any() and set(log["active_controller"][emergency]) == {"nmpc"}
    # the emergency envelope, not more (4 m/s^2; the car's path, a little above the plan's)
    assert np.max(np.abs(log["lat_accel"][emergency])) <= \
        ArbiterSettings().emergency_lateral_accel_mps2 + 0.5
    # without faults the comfort plans are never refused
    assert not np.any(drive("arbiter", "paper-f", 5, nmpc__step_s=0.1).log["diag_emergency"])
