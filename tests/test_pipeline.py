"""The car-side entry point: images in, commands out, the same object the simulator drives."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from hybrid_drive import Pipeline
from hybrid_drive.camera import CameraRig
from hybrid_drive.models.perception_cnn import load_perception
from hybrid_drive.registry import make_controller
from hybrid_drive.vehicle_params import VehicleParams
from hybrid_drive.estimators import LaneKalmanFilter
from hybrid_drive.geometry import P_O, Percept
from hybrid_drive.sim import BUILTIN_SCENARIOS, Road
from hybrid_drive.sim.road import RoadSpec
from hybrid_drive.sim.labels import exact_labels
from hybrid_drive.sim.render import Renderer
from hybrid_drive.sim.scene import Scene, SceneVehicle
from hybrid_drive.sim.scenery import make_scenery
from hybrid_drive.tracking import ObstacleTracker
from hybrid_drive.types import Intention

README = Path(__file__).parent.parent / "README.md"


@pytest.fixture(scope="module")
def frames():
    road = Road(BUILTIN_SCENARIOS["lane-keep-straight"].road)
    x, y = road.to_cartesian(50.0, road.lane_centre_d(0))
    scene = Scene(road, float(x), float(y), float(road.heading_at(50.0)), 50.0,
                  road.lane_centre_d(0), 0.0, -1, ())
    renderer = Renderer(Pipeline(make_controller("nmpc")).rig,
                        make_scenery(road, "highway", "clear", np.random.default_rng(0)))
    rng = np.random.default_rng(1)
    return scene, [renderer.render(scene, rng) for _ in range(3)]


def test_images_and_their_percept_give_the_same_commands(frames):
    _, images = frames
    a = Pipeline(make_controller("nmpc"), perception_model=load_perception())
    b = Pipeline(make_controller("nmpc"), perception_model=a.perception_model)
    reading = dict(speed=16.7, yaw_rate=0.0, steer=0.0)
    for k, frame in enumerate(images):
        out_a = a.step(0.05 * k, images=frame, **reading)
        out_b = b.step(0.05 * k, percept=a.perception_model.perceive_images(frame), **reading)
        assert out_a.steer == out_b.steer and out_a.speed == out_b.speed
        assert out_a.source == "nmpc" and out_a.healthy


def test_a_frozen_camera_is_seen_and_ages(frames):
    _, images = frames
    pipe = Pipeline(make_controller("nmpc"), perception_model=load_perception())
    ages = [pipe.step(0.05 * k, images=images[0], speed=16.7, yaw_rate=0.0,
                      steer=0.0).perception_age_s for k in range(8)]
    # the same bytes again and again: no fresh reading after the first tick
    assert ages[0] == 0.0 and ages[-1] == pytest.approx(7 * 0.05)
    out = pipe.step(0.4, images=images[1], speed=16.7, yaw_rate=0.0, steer=0.0)
    assert out.perception_age_s == 0.0


def test_labels_drive_it_too_and_bad_calls_are_refused(frames):
    scene, _ = frames
    pipe = Pipeline(make_controller("lqr"))
    out = pipe.step(0.0, percept=exact_labels(scene, pipe.rig), speed=16.7, yaw_rate=0.0,
                    steer=0.0)
    assert abs(out.lane.offset) < 1e-6 and out.healthy and np.isfinite(out.steer)
    with pytest.raises(ValueError, match="exactly one"):
        pipe.step(0.0, speed=1.0, yaw_rate=0.0, steer=0.0)
    with pytest.raises(ValueError, match="perception_model"):
        pipe.step(0.0, images=np.zeros((3, 240, 320, 3), np.uint8), speed=1.0, yaw_rate=0.0,
                  steer=0.0)
    with pytest.raises(ValueError, match="max_reading_age_s"):
        Pipeline(make_controller("lqr"), max_reading_age_s=-1.0)


def test_the_readme_example_runs():
    text = README.read_text()
    block = re.search(r"<!-- pipeline example -->\s*```python\n(.*?)```", text, re.S)
    assert block, "README lost its pipeline example"
    namespace: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), namespace)
    assert np.isfinite(namespace["out"].steer)


def _middle_lane_labels(rig, phantom_row=None):
    """Exact labels of a clear three-lane road, the car in the middle lane; with
    ``phantom_row``, the middle camera also reports an obstacle whose contact row is that."""
    road = Road(RoadSpec(lanes=3, lane_width_m=3.5))
    percept = exact_labels(Scene.at(road, 100.0, road.lane_centre_d(1), 0.0), rig)
    if phantom_row is None:
        return percept
    x, obstacle = percept.x.copy(), percept.obstacle.copy()
    x[1, P_O], obstacle[1] = phantom_row, True
    return Percept(x, percept.lane, obstacle)


def test_a_one_tick_phantom_obstacle_starts_no_lane_change():
    """The paper's pipeline (no tracker) starts a lane change on one wrong reading (Algorithm
    1 on the raw gap, Algorithm 2 carries it through); the confirmed obstacles do not."""
    reading = dict(speed=11.1, yaw_rate=0.0, steer=0.0)
    started = {}
    for name, tracker in (("tracked", ObstacleTracker()), ("raw", None)):
        pipe = Pipeline(make_controller("nmpc"), tracker=tracker)
        clear = _middle_lane_labels(pipe.rig)
        for k in range(10):
            pipe.step(0.05 * k, percept=clear, **reading)
        phantom = _middle_lane_labels(pipe.rig, phantom_row=200.0)
        out = pipe.step(0.5, percept=phantom, **reading)
        assert out.view.o_c == math.inf if tracker else out.view.o_c < 20.0
        started[name] = out.started_change
    assert started == {"tracked": None, "raw": Intention.CHANGE_LEFT}


def test_no_lane_change_begins_on_an_unhealthy_map():
    """An obstacle ahead while the filter has had no line for 0.65 s (unhealthy): brake and
    stay in lane instead of a change."""
    reading = dict(speed=11.1, yaw_rate=0.0, steer=0.0)
    vp = VehicleParams()
    kf = LaneKalmanFilter(CameraRig(), vp.wheelbase_m, vp.cg_to_rear_m)
    pipe = Pipeline(make_controller("nmpc"), estimator=kf, tracker=None)
    clear = _middle_lane_labels(pipe.rig)
    for k in range(20):
        assert pipe.step(0.05 * k, percept=clear, **reading).healthy
    dark = clear.x.copy()
    dark[:, :4] = np.nan  # the lane lines lost, the obstacle row still read
    for k in range(20, 33):
        out = pipe.step(0.05 * k, percept=Percept(dark, clear.lane, clear.obstacle), **reading)
    assert not out.healthy
    blocked = _middle_lane_labels(pipe.rig, phantom_row=200.0)
    dark[1, P_O] = blocked.x[1, P_O]
    out = pipe.step(1.65, percept=Percept(dark, blocked.lane, blocked.obstacle), **reading)
    assert out.view.o_c < 20.0 and out.started_change is None
    assert out.plan.intention == Intention.BRAKE_STAY


@pytest.mark.parametrize("with_filter", [False, True])
def test_the_car_ahead_is_the_car_on_the_right_after_a_change_to_the_left(with_filter):
    """A stopped car 40 m ahead in the middle lane; the car slides into the left lane. From
    the tick perception's ego lane switches, the tracker reports that car on the right (not a
    phantom ahead for delete_ticks, nor a right lane free until it is confirmed again)."""
    road = Road(RoadSpec(lanes=3, lane_width_m=3.5))
    stopped = (SceneVehicle(190.0, road.lane_centre_d(1), lane=1),)
    vp = VehicleParams()
    kf = LaneKalmanFilter(CameraRig(), vp.wheelbase_m, vp.cg_to_rear_m) if with_filter else None
    pipe = Pipeline(make_controller("nmpc"), estimator=kf)
    d0, width, v, dt = road.lane_centre_d(1), 3.5, 10.0, 0.05
    length = 40.0  # a cosine lane change over 40 m: heading up to 0.14 rad

    def pose(s):
        """(d, heading, yaw rate) of the change beginning at s = 110 m."""
        u = min(1.0, max(0.0, (s - 110.0) / length))
        inside = 0.0 < u < 1.0
        slope = 0.5 * width * math.pi / length * math.sin(math.pi * u) * inside
        bend = 0.5 * width * (math.pi / length) ** 2 * math.cos(math.pi * u) * inside
        return d0 + 0.5 * width * (1 - math.cos(math.pi * u)), math.atan(slope), v * bend

    crossing = None
    for k in range(100):
        s = 100.0 + v * dt * k
        d, heading, yaw_rate = pose(s)
        percept = exact_labels(Scene.at(road, s, d, heading, stopped), pipe.rig)
        out = pipe.step(dt * k, percept=percept, speed=v, yaw_rate=yaw_rate, steer=0.0)
        if k >= 5 and d < d0 + 0.5 * width:
            assert math.isfinite(out.view.o_c) and out.view.o_r == math.inf, k
        if d > d0 + 0.5 * width and crossing is None:
            crossing = k
        if crossing is not None and k > crossing:  # the filter may see it a tick late
            assert out.view.o_c == math.inf and math.isfinite(out.view.o_r), k
    assert crossing is not None
