"""Fault specs and what each perception fault does to a reading."""

import math

import numpy as np
import pytest

from hybrid_drive.camera import CameraRig
from hybrid_drive.faults import (KINDS, START_WINDOW_S, FaultPlan, FaultSpecError,
                                 parse_faults)
from hybrid_drive.geometry import Percept
from hybrid_drive.sim.vehicle import VehicleParams

RIG = CameraRig()


def _percept(value=100.0):
    return Percept(np.full((3, 5), value), np.ones(3, bool), np.zeros(3, bool))


def test_specs_parse_with_their_keys_and_defaults():
    a, b = parse_faults("dropout:views=left+right,start=3,duration=1.5; latency:delay=0.2")
    assert (a.kind, a.views, a.start_s, a.duration_s) == ("dropout", (0, 2), 3.0, 1.5)
    assert b.kind == "latency" and b.delay_s == 0.2 and math.isnan(b.start_s)
    assert b.views == (0, 1, 2) and b.duration_s == 2.0
    assert {f.kind for k in KINDS for f in parse_faults(k)} == set(KINDS)


@pytest.mark.parametrize("spec, match", [
    ("", "at least one"), ("smoke", "unknown fault 'smoke'"),
    ("dropout:views=back", "views"), ("dropout:start=-1", "start"),
    ("dropout:colour=red", "colour"), ("latency:delay=abc", "delay must be a number"),
    ("actuator-lag:factor=0.5", "factor"), ("map-curvature:kappa=0.2", "kappa"),
])
def test_bad_specs_name_the_problem(spec, match):
    with pytest.raises(FaultSpecError, match=match):
        parse_faults(spec)


def test_an_unset_start_is_drawn_with_the_seed():
    plan = FaultPlan.parse("dropout")
    starts = set()
    for seed in (1, 1, 2):
        plan.reset(seed)
        start = plan.resolved[0].start_s
        assert START_WINDOW_S[0] <= start <= START_WINDOW_S[1]
        starts.add(start)
    assert len(starts) == 2  # the same seed draws the same start


def test_perception_faults_act_only_in_their_window_and_views():
    plan = FaultPlan.parse("dropout:views=middle,start=1,duration=1")
    plan.reset(0)
    assert plan.percept(0.5, _percept(), RIG).x[1, 0] == 100.0
    x = plan.percept(1.5, _percept(), RIG).x
    assert np.isnan(x[1]).all() and (x[[0, 2]] == 100.0).all()
    assert plan.percept(2.0, _percept(), RIG).x[1, 0] == 100.0


def test_frozen_latency_and_wrong():
    plan = FaultPlan.parse("frozen:start=1,duration=1")
    plan.reset(0)
    plan.percept(1.0, _percept(1.0), RIG)
    late = plan.percept(1.5, _percept(2.0), RIG)
    assert (late.x == 1.0).all() and late.age_s == pytest.approx(0.5)
    plan = FaultPlan.parse("latency:start=0,duration=10,delay=0.2")
    plan.reset(0)
    for k in range(10):
        got = plan.percept(0.05 * k, _percept(float(k)), RIG)
    assert got.x[0, 0] == 5.0 and got.age_s == pytest.approx(0.2)  # tick 9 sees tick 5
    plan = FaultPlan.parse("wrong:start=0,duration=10")
    plan.reset(0)
    width, height = RIG.image_size
    for _ in range(20):
        x = plan.percept(1.0, _percept(), RIG).x
        assert np.all((x[:, :4] >= 0) & (x[:, :4] <= width - 1))
        assert np.all((x[:, 4] >= RIG.middle.intrinsics.cy) & (x[:, 4] <= height - 1))


def test_policy_and_vehicle_faults():
    plan = FaultPlan.parse("policy-wrong-sign:start=0,duration=1;actuator-lag:factor=3")
    plan.reset(0)
    assert plan.policy_command(0.5, 0.1, 0.6) == -0.1
    assert plan.policy_command(1.5, 0.1, 0.6) == 0.1
    vp = VehicleParams()
    assert plan.vehicle_params(vp).steer_time_constant_s == pytest.approx(
        3 * vp.steer_time_constant_s)
    plan = FaultPlan.parse("policy-oscillating:start=0,duration=2,hz=1,amplitude=0.1")
    plan.reset(0)
    assert [plan.policy_command(t, 0.0, 0.6) for t in (0.1, 0.6, 1.1)] == [0.1, -0.1, 0.1]
    plan = FaultPlan.parse("nmpc-fail:start=5,duration=1")
    plan.reset(0)
    assert plan.mpc_fails(5.5) and not plan.mpc_fails(6.5)


def test_a_wrong_map_curvature_acts_in_its_window_on_the_car_and_the_preview():
    plan = FaultPlan.parse("map-curvature:start=1,duration=1,kappa=-0.002")
    plan.reset(0)
    assert plan.map_curvature(0.5, 0.001, (0.001, 0.0)) == (0.001, (0.001, 0.0))
    kappa, ahead = plan.map_curvature(1.5, 0.001, (0.001, 0.0))
    assert kappa == pytest.approx(-0.001) and ahead == pytest.approx((-0.001, -0.002))


def test_a_map_that_claims_a_curve_on_a_straight_road_turns_the_car_towards_it():
    """On exact camera labels only the controllers read the map's curvature: the driver
    model's far point then bends into a 250 m curve the road does not have, and the car
    drifts towards the curve's inside (left, kappa > 0) while the fault lasts, and back
    after it; the true curvature in the log stays the road's."""
    from hybrid_drive.analysis.metrics import run_metrics
    from hybrid_drive.config import RunConfig
    from hybrid_drive.registry import ControllerContext, make_controller
    from hybrid_drive.sim import BUILTIN_SCENARIOS, simulate
    from hybrid_drive.sim.perception import TruthPerception

    def run(spec):
        scenario = BUILTIN_SCENARIOS["lane-keep-straight"]
        controller = make_controller("driver", ControllerContext(config=RunConfig()))
        return simulate(scenario, controller, seed=0, perception=TruthPerception(),
                        faults=FaultPlan.parse(spec) if spec else None)

    clean = run(None).log
    result = run("map-curvature:start=5,duration=10,kappa=0.004")
    faulty = result.log
    during = (faulty["t"] > 8.0) & (faulty["t"] < 15.0)
    late = faulty["t"] > 35.0
    drift = faulty["d"] - clean["d"][:len(faulty["d"])]
    assert np.median(drift[during]) > 0.2
    assert np.abs(drift[late]).max() < 0.1
    assert np.all(faulty["curvature_true"] == clean["curvature_true"][:len(faulty["t"])])
    assert run_metrics(result)["lane_departures"] == 0
