"""The closed loop: the paper's scenarios, determinism, collision and departure detection."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.registry import make_controller
from hybrid_drive.sim import BUILTIN_SCENARIOS, SimSettings, simulate
from hybrid_drive.types import Intention, SteeringCommand

PAPER = [f"paper-{c}" for c in "abcdef"]


@pytest.mark.parametrize("name", PAPER)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_driver_completes_the_paper_scenarios_safely(name, seed):
    result = simulate(BUILTIN_SCENARIOS[name], make_controller("driver"), seed=seed)
    assert result.completed
    assert result.collisions == 0 and result.lane_departures == 0
    directions = [lc.direction for lc in result.lane_changes]
    assert directions == [Intention.CHANGE_LEFT, Intention.CHANGE_RIGHT]
    assert all(not math.isnan(lc.complete_t) for lc in result.lane_changes)
    # at the end the car is back in lane 0: over the last 5 s within 0.15 m of its centre on
    # average and never 0.3 m off it (a human-like driver wanders: its motor noise)
    width = BUILTIN_SCENARIOS[name].road.lane_width_m
    last = result.log["d"][-100:] - width / 2
    assert abs(np.mean(last)) < 0.15 and np.max(np.abs(last)) < 0.3


@pytest.mark.parametrize("name, final_lane", [("nav-change-left", 1), ("nav-change-right", 0)])
def test_navigation_commands_change_lane(name, final_lane):
    result = simulate(BUILTIN_SCENARIOS[name], make_controller("driver"), seed=3)
    assert result.completed and len(result.lane_changes) == 1
    log = result.log
    assert log["lane_index"][-1] == final_lane
    # after the change the offset settles within 0.1 m of the new lane centre on average
    settled = log["t"] > result.lane_changes[0].complete_t + 8.0
    error = log["d"][settled] - (final_lane + 0.5) * 3.5
    assert abs(np.mean(error)) < 0.1 and np.max(np.abs(error)) < 0.25


@pytest.mark.parametrize("name", ["lane-keep-straight", "curved-highway",
                                  "iso3888-double-lane-change"])
def test_other_builtins_are_driven_safely(name):
    result = simulate(BUILTIN_SCENARIOS[name], make_controller("driver"), seed=0)
    assert result.completed and result.collisions == 0 and result.lane_departures == 0


def test_same_seed_same_run_and_other_seed_other_run():
    sc = BUILTIN_SCENARIOS["paper-b"]
    a = simulate(sc, make_controller("driver"), seed=7).log
    b = simulate(sc, make_controller("driver"), seed=7).log
    c = simulate(sc, make_controller("driver"), seed=8).log
    for key in a:
        nan_aware = a[key].dtype.kind == "f"  # est_* columns are NaN without an estimator
        assert np.array_equal(a[key], b[key], equal_nan=nan_aware), key
    assert not np.array_equal(a["steer"][:500], c["steer"][:500])


class _Fixed:
    """A controller that always commands the same angle."""

    name = "fixed"

    def __init__(self, steer):
        self.steer = steer

    def reset(self, seed=None):
        pass

    def step(self, obs):
        return SteeringCommand(self.steer, self.name, {"tick_time": obs.t})


def test_going_straight_into_an_obstacle_is_a_collision():
    result = simulate(BUILTIN_SCENARIOS["iso3888-double-lane-change"], _Fixed(0.0), seed=0)
    assert result.collisions == 1 and not result.completed
    assert result.log["collision"][-1] == 1
    # the stop is at the obstacle's rear: CG 25 m block centred 12.5 m into section 3
    ob = result.obstacles[0]
    gap = ob.s - ob.spec.length_m / 2 - result.log["s"][-1]
    assert 0.0 < gap < 2.5 + 0.6  # within a bumper (front of CG 2.3 m) plus one tick of travel


def test_steering_off_the_road_is_a_lane_departure():
    result = simulate(BUILTIN_SCENARIOS["lane-keep-straight"], _Fixed(-0.02), seed=0)
    assert result.lane_departures >= 1
    first = np.flatnonzero(result.log["off_road"])[0]
    # the first tick off the road: the outer wheels (half track 0.75 m) cross d = 0
    assert 0.0 < result.log["d"][first] < 0.76 + 0.1
    assert "diag_tick_time" in result.log


def test_dynamic_vehicle_model_runs_the_paper_scenario():
    from dataclasses import replace

    sc = replace(BUILTIN_SCENARIOS["paper-c"], vehicle_model="dynamic")
    result = simulate(sc, make_controller("driver"), seed=0)
    assert result.completed and result.collisions == 0 and result.lane_departures == 0


def test_bad_time_steps():
    with pytest.raises(ValueError, match="whole multiple"):
        SimSettings(physics_dt_s=0.01, control_dt_s=0.055)


def test_nominal_driver_is_the_same_driver_without_motor_noise_at_every_seed():
    """driver-nominal: the nominal parameters and no motor noise whatever the seed, so on exact
    perception two seeds drive the same; the seed's own driver does not."""
    from hybrid_drive.sim import DriverParams

    sc = BUILTIN_SCENARIOS["lane-keep-straight"]
    runs = {}
    for seed in (1, 2):
        controller = make_controller("driver-nominal")
        runs[seed] = simulate(sc, controller, seed=seed).log
        assert controller.params == DriverParams(noise_radps=0.0)
    assert np.array_equal(runs[1]["d"], runs[2]["d"])
    drawn = simulate(sc, make_controller("driver"), seed=1).log
    assert not np.array_equal(drawn["d"], runs[1]["d"])


def test_a_pipeline_handed_to_the_simulator_drives_as_the_one_it_builds():
    from hybrid_drive.pipeline import Pipeline

    scenario = BUILTIN_SCENARIOS["paper-a"]
    built = simulate(scenario, make_controller("lqr"), seed=3)
    handed = simulate(scenario, seed=3, pipeline=Pipeline(make_controller("lqr")))
    assert np.array_equal(built.log["steer_cmd"], handed.log["steer_cmd"])
    with pytest.raises(ValueError, match="inside the pipeline, not beside it"):
        simulate(scenario, make_controller("lqr"), pipeline=Pipeline(make_controller("lqr")))
    with pytest.raises(ValueError, match="needs a controller or a pipeline"):
        simulate(scenario)


@pytest.mark.parametrize("plant", [{"model": "nonlinear"},
                                   {"model": "nonlinear", "friction": 0.6,
                                    "steer_offset_rad": 0.0087}])
def test_the_lqr_drives_a_lane_change_scenario_clean_on_the_nonlinear_plant(plant):
    from hybrid_drive.sim.vehicle import PlantSettings

    settings = SimSettings(plant=PlantSettings(**plant))
    result = simulate(BUILTIN_SCENARIOS["paper-a"], make_controller("lqr"), seed=0,
                      settings=settings)
    assert result.completed and result.collisions == 0 and result.lane_departures == 0
    assert np.max(np.abs(result.log["lat_accel"])) < plant.get("friction", 1.0) * 9.81


@settings(max_examples=30, deadline=None)
@given(gain=st.floats(0.5, 1.2), speed=st.floats(8.0, 30.0), yaw_rate=st.floats(0.1, 0.3))
def test_driver_feels_the_cars_yaw_rate_gain(gain, speed, yaw_rate):
    """A car whose measured yaw rate is ``gain`` times the kinematic yaw rate of its wheel
    angle, v tan(delta) / L, in a steady turn along a curve: after 20 s (about seven memory
    constants) the driver's felt gain is ``gain`` (the prior's weight is a few per cent at
    these yaw rates)."""
    from hybrid_drive.sim.driver import DriverModel, DriverParams
    from hybrid_drive.types import CognitiveMap, ControlObservation, LaneState

    wheelbase, dt = 2.5, 0.05
    steer = math.atan(yaw_rate * wheelbase / speed)
    cmap = CognitiveMap(1.75, -1.75, math.nan, math.nan, -5.25, -1.75, 0.0, math.inf, 0.0,
                        60.0, 0.0, Intention.STAY, speed, gain * yaw_rate, steer, 0.0)
    driver = DriverModel(0.6, DriverParams(noise_radps=0.0), wheelbase_m=wheelbase)
    for k in range(400):
        driver.step(ControlObservation(k * dt, cmap, LaneState(0.0, 0.0, 3.5,
                                                               gain * yaw_rate / speed),
                                       speed, steer, dt))
    assert driver.yaw_gain == pytest.approx(gain, abs=0.05)


@settings(max_examples=20, deadline=None)
@given(gain=st.floats(0.5, 1.2), misalignment=st.floats(-0.01, 0.01))
def test_driver_feels_the_gain_of_a_misaligned_steering_from_its_centre(gain, misalignment):
    """The wheels stand ``misalignment`` off the steering's reading: on a straight road the
    car goes straight with the steering at -misalignment. The driver takes that as the centre,
    and in the turn that follows feels the car's gain; without the centre the angle held
    straight read as a car that does not turn (the felt gain at its lower bound)."""
    from hybrid_drive.sim.driver import DriverModel, DriverParams
    from hybrid_drive.types import CognitiveMap, ControlObservation, LaneState

    wheelbase, dt, speed = 2.5, 0.05, 15.0
    driver = DriverModel(0.6, DriverParams(noise_radps=0.0), wheelbase_m=wheelbase)
    k = 0
    for steer, kappa, ticks in ((-misalignment, 0.0, 200), (0.04, 0.01, 400)):
        yaw_rate = gain * speed * math.tan(steer + misalignment) / wheelbase
        cmap = CognitiveMap(1.75, -1.75, math.nan, math.nan, -5.25, -1.75, 0.0, math.inf, 0.0,
                            60.0, 0.0, Intention.STAY, speed, yaw_rate, steer, 0.0)
        for _ in range(ticks):
            driver.step(ControlObservation(k * dt, cmap, LaneState(0.0, 0.0, 3.5, kappa),
                                           speed, steer, dt))
            k += 1
    assert driver.steer_centre == pytest.approx(-misalignment, abs=1e-3)
    assert driver.yaw_gain == pytest.approx(gain, abs=0.05)


def test_driver_holds_the_wheel_at_the_centre_of_a_misaligned_steering():
    """The wet Fiala car with the wheels 0.5 degree off, paper-a at 40 km/h, let go at the start
    with the steering straight (``plant.start_trimmed=false``): it turns at 0.03 rad/s. The
    driver finds the centre within a second or two and holds the wheel there; the car drifts at
    most 0.35 m in the first 4 s (0.5-0.56 m when the driver waited for its term on the near
    angle to build the offset)."""
    from hybrid_drive.config import RunConfig
    from hybrid_drive.registry import ControllerContext

    config = RunConfig().with_values({"plant.model": "nonlinear", "plant.friction": 0.6,
                                      "plant.steer_offset_rad": 0.0087,
                                      "plant.start_trimmed": False})
    for seed in range(3):
        driver = make_controller("driver", ControllerContext(config=config))
        log = simulate(BUILTIN_SCENARIOS["paper-a"], driver, seed=seed,
                       settings=config.sim).log
        assert log["steer"][0] == 0.0
        assert np.abs(log["lateral_error"][log["t"] < 4.0]).max() < 0.35
        assert driver.steer_centre == pytest.approx(-0.0087, abs=1e-3)


def test_a_misaligned_car_trimmed_at_the_start_is_driven_straight_from_the_first_tick():
    """The same car as driven before the start (``plant.start_trimmed``, the default): the
    wheel starts at the centre, -0.0087 rad, the driver takes that angle as the centre from its
    first tick and the car stays within a few centimetres of its lane's centre for 4 s on exact
    labels, as the aligned car does."""
    from hybrid_drive.config import RunConfig
    from hybrid_drive.registry import ControllerContext

    config = RunConfig().with_values({"plant.model": "nonlinear", "plant.friction": 0.6,
                                      "plant.steer_offset_rad": 0.0087})
    for seed in range(3):
        driver = make_controller("driver", ControllerContext(config=config))
        log = simulate(BUILTIN_SCENARIOS["paper-a"], driver, seed=seed,
                       settings=config.sim).log
        assert log["steer"][0] == pytest.approx(-0.0087, abs=1e-12)
        assert np.abs(log["lateral_error"][log["t"] < 4.0]).max() < 0.1
        assert driver.steer_centre == pytest.approx(-0.0087, abs=1e-3)


def test_driver_changes_lanes_more_gently_on_a_car_it_felt_to_be_slow():
    """nav-change-left at 60 km/h on the wet Fiala car with the wheels 0.5 degree off, let go
    at the start (its first seconds' turn shows the driver the car's gain): the drivers of
    seeds 0 and 1 prefer 4.2-4.3 s changes, which overshot the left lane's centre by 1.0-1.2 m
    and left the road. Having felt the car answer the wheel at about 0.8 of the kinematic car's
    yaw rate, they stretch the change to preferred / gain and stay on the road; on the
    kinematic car the change keeps its preferred duration."""
    from hybrid_drive.config import RunConfig
    from hybrid_drive.registry import ControllerContext
    from hybrid_drive.sim.driver import MAX_LANE_CHANGE_S

    config = RunConfig().with_values({"plant.model": "nonlinear", "plant.friction": 0.6,
                                      "plant.steer_offset_rad": 0.0087,
                                      "plant.start_trimmed": False})
    scenario = BUILTIN_SCENARIOS["nav-change-left"]
    for seed in (0, 1):
        driver = make_controller("driver", ControllerContext(config=config))
        result = simulate(scenario, driver, seed=seed, settings=config.sim)
        assert result.lane_departures == 0 and result.completed
        preferred = driver.params.lane_change_s
        assert preferred < 4.5
        assert preferred * 1.1 < driver.planned_lane_change_s <= MAX_LANE_CHANGE_S
        kinematic = make_controller("driver")
        simulate(scenario, kinematic, seed=seed)
        assert kinematic.planned_lane_change_s == pytest.approx(preferred, rel=1e-6)


def test_driver_that_adapts_to_an_understeering_car_keeps_it_on_the_road_in_curves():
    """curved-highway (R 250 m and R 400 m at 80 km/h) on the dynamic plant with linear tyres,
    whose yaw rate is 0.63 of the kinematic car's at that speed: with the nominal gains the
    drivers of five seeds swing across the lanes and off the road in most drives; the drivers
    who feel the car's yaw-rate gain and steer by it leave the road in at most one drive (one
    overshoots a correction from the lane line). On the kinematic car the felt gain stays 1."""
    from hybrid_drive.config import RunConfig
    from hybrid_drive.sim.driver import DriverModel
    from hybrid_drive.vehicle_params import VehicleParams

    vehicle = VehicleParams()
    scenario = BUILTIN_SCENARIOS["curved-highway"]
    dynamic = RunConfig().with_values({"plant.model": "dynamic"}).sim
    departures = {}
    for wheelbase in (vehicle.wheelbase_m, None):
        departures[wheelbase] = sum(
            simulate(scenario, DriverModel(vehicle.max_steer_rad, wheelbase_m=wheelbase),
                     seed=seed, settings=dynamic).lane_departures for seed in range(5))
    assert departures[vehicle.wheelbase_m] <= 1 and departures[None] >= 5
    kinematic = make_controller("driver")
    simulate(scenario, kinematic, seed=0)
    assert kinematic.yaw_gain == pytest.approx(1.0, abs=0.02)


@settings(max_examples=30, deadline=None)
@given(kappa=st.floats(-0.02, 0.02), ramp=st.floats(-1e-4, 1e-4), x=st.floats(0.0, 120.0))
def test_road_offset_ahead_integrates_the_curvature_twice(kappa, ramp, x):
    """y(x) = integral of (x - s) kappa(s) ds: 0.5 kappa x^2 for a constant curvature (with or
    without a preview), kappa x^2 / 2 + ramp x^3 / 6 for one growing linearly, up to the
    preview's reach, and the last curvature held beyond it."""
    from hybrid_drive.sim.driver import road_offset_ahead
    from hybrid_drive.types import CURVATURE_PREVIEW_M, CURVATURE_PREVIEW_STEP_M

    step = CURVATURE_PREVIEW_STEP_M
    count = int(CURVATURE_PREVIEW_M / step)
    assert road_offset_ahead(x, kappa) == pytest.approx(0.5 * kappa * x * x, abs=1e-9)
    assert road_offset_ahead(x, kappa, (kappa,) * count) == pytest.approx(0.5 * kappa * x * x,
                                                                         abs=1e-9)
    ahead = tuple(kappa + ramp * step * k for k in range(1, count + 1))
    reach = min(x, CURVATURE_PREVIEW_M)
    exact = 0.5 * kappa * x * x + ramp * reach ** 3 / 6.0
    exact += 0.5 * ramp * reach ** 2 * (x - reach) + 0.5 * ramp * reach * (x - reach) ** 2
    assert road_offset_ahead(x, kappa, ahead) == pytest.approx(exact, abs=1e-9)


def test_driver_turns_in_before_a_curve_the_map_shows_ahead():
    """On a straight towards an R 250 m left curve 60 m ahead (80 km/h): within 2 s, before
    the car reaches the curve, the driver who sees it in the map's preview steers left (its
    far point moves onto the curve); without the preview its far point stays on the straight
    and it holds the wheel straight."""
    from hybrid_drive.sim.driver import DriverModel, DriverParams
    from hybrid_drive.types import (CURVATURE_PREVIEW_M, CURVATURE_PREVIEW_STEP_M, CognitiveMap,
                                    ControlObservation, LaneState)

    speed, dt = 80.0 / 3.6, 0.05
    cmap = CognitiveMap(1.75, -1.75, math.nan, math.nan, -5.25, -1.75, 0.0, math.inf, 0.0,
                        60.0, 0.0, Intention.STAY, speed, 0.0, 0.0, 0.0)
    distances = CURVATURE_PREVIEW_STEP_M * np.arange(
        1, int(CURVATURE_PREVIEW_M / CURVATURE_PREVIEW_STEP_M) + 1)
    steer = {}
    for preview in (True, False):
        driver = DriverModel(0.6, DriverParams(noise_radps=0.0))
        for k in range(40):  # 2 s, 44 m: the car stays on the straight
            curve = 60.0 - speed * k * dt
            ahead = tuple(float(c) for c in np.where(distances > curve, 1.0 / 250.0, 0.0))
            cmd = driver.step(ControlObservation(k * dt, cmap, LaneState(0.0, 0.0, 3.5, 0.0),
                                                 speed, 0.0, dt,
                                                 curvature_ahead=ahead if preview else ()))
        steer[preview] = cmd.steer
    assert steer[True] > 1e-3 and abs(steer[False]) < 1e-9


def test_driver_with_the_maps_preview_keeps_an_understeering_car_in_lane_on_curve_entry():
    """curved-highway, seed 2, on both tyre plants: the driver drifted 1.7-1.9 m off its
    lane's centre on the entry of the R 250 m curve, into the next lane (and off the road,
    before it stretched its glide back on a car it felt to be slow), when it read the road
    ahead with the curvature at the car alone; with the map's preview it turns in earlier and
    stays on the road, at most 1.6 m off its lane's centre."""
    import dataclasses

    from hybrid_drive.config import RunConfig
    from hybrid_drive.registry import ControllerContext

    class WithoutPreview:
        def __init__(self, controller):
            self.controller, self.name = controller, controller.name

        def reset(self, seed=None):
            self.controller.reset(seed)

        def step(self, obs):
            return self.controller.step(dataclasses.replace(obs, curvature_ahead=()))

    for plant in ("dynamic", "nonlinear"):
        config = RunConfig().with_values({"plant.model": plant})
        runs = {}
        for preview in (True, False):
            driver = make_controller("driver", ControllerContext(config=config))
            runs[preview] = simulate(BUILTIN_SCENARIOS["curved-highway"],
                                     driver if preview else WithoutPreview(driver), seed=2,
                                     settings=config.sim)
        assert runs[True].lane_departures == 0
        error = {k: np.abs(r.log["lateral_error"][r.log["t"] < 15.0]).max()
                 for k, r in runs.items()}
        assert error[True] < 1.6 and error[False] > 1.7


@pytest.mark.parametrize("plant", ["dynamic", "nonlinear"])
def test_driver_does_not_rebound_into_the_block_after_iso3888s_urgent_change(plant):
    """ISO 3888 on the tyre plants: after the urgent change back around the block at about
    5 m/s, the driver's gains (grown as v_ref / v) made the car rebound into the block it had
    just passed in seeds 1 and 2; below MIN_GAIN_SPEED_MPS they stop growing."""
    from hybrid_drive.config import RunConfig

    settings = RunConfig().with_values({"plant.model": plant}).sim
    for seed in (1, 2):
        result = simulate(BUILTIN_SCENARIOS["iso3888-double-lane-change"],
                          make_controller("driver"), seed=seed, settings=settings)
        assert result.collisions == 0 and result.lane_departures == 0 and result.completed


def test_a_car_that_brakes_behind_iso3888s_second_block_still_completes_the_course():
    """ISO 3888's change back may start only once the first block is no longer beside the car,
    25 m before the second one: the NMPC on the noisy dynamic plant, seed 2, brakes almost to a
    stop behind that block, then changes and drives on. The run's slack for braking behind a
    blocked lane lets it complete; the course at the desired speed alone takes 42.3 s."""
    from hybrid_drive.config import RunConfig
    from hybrid_drive.runs import RunRequest, run_by_name

    scenario = BUILTIN_SCENARIOS["iso3888-double-lane-change"]
    drive_s = (scenario.end_s - scenario.start_s_m) / scenario.desired_speed_mps
    assert scenario.duration_s == pytest.approx(drive_s + 30.0)
    config = RunConfig().with_values({"plant.model": "dynamic"})
    result = run_by_name(RunRequest(scenario.name, "nmpc", 2, "noisy", "kf", "", config)).result
    assert result.collisions == 0 and result.lane_departures == 0 and result.completed
    assert np.min(result.log["speed"]) < 2.0 and result.log["t"][-1] > drive_s + 2.0
    assert len(result.lane_changes) == 2
