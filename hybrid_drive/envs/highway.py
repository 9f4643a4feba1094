"""Our controllers on highway-env's car, beside highway-env's own lane change (the optional
extra ``.[peers]``; ``hybrid-drive highway``).

highway-env (Leurent 2018) is the environment users of Gymnasium already know. Its
``highway-v0`` is configured as a straight road of two 4 m lanes without traffic, the car in
the right lane at a constant speed, simulated at 100 Hz (its kinematic bicycle: 5 m between
the axles, the centre of gravity midway, the steering angle applied at once):

- ``highway-env``: its own lane change, the ``LANE_LEFT`` meta-action of
  ``DiscreteMetaAction`` (its ``ControlledVehicle``: a cascaded proportional controller on the
  lateral position and the heading), with the target speed held at the car's;
- any of our controllers (a registered name or ``policy:FILE``): the car is driven through
  ``ContinuousAction`` (lateral only). Every 0.05 s the adapter reads the car's lane
  position and heading, builds the basic cognitive map of eq. 2-6 from them (no camera: the
  exact lane geometry; no obstacle), and the car-side :class:`~hybrid_drive.pipeline.Pipeline`
  runs Algorithms 1-2 and the controller with G_navi = left from ``change_at_s`` until the
  change completes. The controller's road-wheel angle is for our car (its own wheelbase L):
  the adapter sends the angle that gives highway-env's car the same path curvature,
  atan(5 m / L tan delta), held for the five 100 Hz steps of the tick.

highway-env's frame has y to the right of the driving direction; the adapter turns lateral
positions, headings and angles into ours (left positive). The lane change is then judged as
``simulate``'s are: UN R79's lane-change test (:mod:`hybrid_drive.analysis.r79`) on the
100 Hz lateral acceleration (the speed times the yaw rate, as our kinematic plant's), and the
time from the command to the target lane's centre within 0.2 m.

A policy trained in our environment (``policy:FILE``) runs here as any controller does. The
other way round, a policy trained on highway-env's observations (its ``Kinematics`` table of
nearby vehicles) has no counterpart among ours, so it is not offered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

#: highway-env's car: the distance between its axles (its LENGTH; the CG midway) and width [m].
HIGHWAY_WHEELBASE_M, HIGHWAY_WIDTH_M = 5.0, 2.0
HIGHWAY_LANE_WIDTH_M = 4.0
_LANES = 2  # the road's lanes; the car starts in the right one
OWN = "highway-env"
_SIM_HZ, _TICK = 100, 5  # highway-env steps per second, and per control tick of ours
_SETTLED_M = 0.2


@dataclass(frozen=True)
class HighwayRun:
    """One lane change on highway-env's road.

    Attributes
    ----------
    driver : str
        ``highway-env`` or our controller's name.
    speed_mps : float
    t, d, heading : numpy.ndarray
        At 100 Hz: time [s], lateral position from the road's right edge [m], heading to the
        road [rad] (ours: left positive).
    lat_accel : numpy.ndarray
        Lateral acceleration at 100 Hz [m/s^2].
    change_at_s : float
        When the change was commanded [s].
    """

    driver: str
    speed_mps: float
    t: np.ndarray
    d: np.ndarray
    heading: np.ndarray
    lat_accel: np.ndarray
    change_at_s: float

    def metrics(self) -> dict:
        """R79's lane-change test of the change and its duration (module docstring)."""
        from ..analysis.r79 import lane_change_checks
        from ..sim.simulator import LaneChange
        from ..types import Intention

        target = 1.5 * HIGHWAY_LANE_WIDTH_M
        err = np.abs(self.d - target)
        lane = np.floor(self.d / HIGHWAY_LANE_WIDTH_M).astype(int)
        tick = slice(None, None, _TICK)
        log = {"t": self.t[tick], "d": self.d[tick], "heading_error": self.heading[tick],
               "curvature_true": np.zeros_like(self.t[tick]),
               "speed": np.full_like(self.t[tick], self.speed_mps), "lane_index": lane[tick]}
        crossed = np.flatnonzero(lane >= 1)
        change = LaneChange(Intention.CHANGE_LEFT, self.change_at_s,
                            float(self.t[crossed[0]]) if crossed.size else math.nan)
        vehicle = SimpleNamespace(track_m=HIGHWAY_WIDTH_M, cg_to_front_m=0.5 * HIGHWAY_WHEELBASE_M,
                                  cg_to_rear_m=0.5 * HIGHWAY_WHEELBASE_M)
        result = SimpleNamespace(log=log, settings=SimpleNamespace(vehicle=vehicle),
                                 road=SimpleNamespace(lane_width=HIGHWAY_LANE_WIDTH_M),
                                 fine_log={"t": self.t, "lat_accel": self.lat_accel},
                                 lane_changes=[change])
        check = lane_change_checks(result)[0]
        settled = np.flatnonzero((self.t >= change.crossed_t) & (err <= _SETTLED_M)) \
            if crossed.size else np.array([], int)
        return {"driver": self.driver, "speed_mps": self.speed_mps,
                "lane_change_s": float(self.t[settled[0]] - self.change_at_s)
                if settled.size else math.nan,
                "manoeuvre_s": check["manoeuvre_s"],
                "max_lateral_accel_mps2": check["max_lateral_accel_mps2"],
                "max_lateral_jerk_mps3": check["max_lateral_jerk_mps3"],
                "peak_unfiltered_lateral_accel_mps2": float(np.max(np.abs(self.lat_accel))),
                "r79_passed": check["passed"]}


def _highway_env(action: dict, speed: float, duration_s: float):
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers highway-v0)

    env = gym.make("highway-v0", config={
        # the observation is not used: the cheapest that each action type allows
        "action": action, "observation": {"type": "TimeToCollision", "horizon": 1}
        if action["type"] == "DiscreteMetaAction" else {"type": "LidarObservation", "cells": 4},
        "lanes_count": _LANES, "vehicles_count": 0, "initial_lane_id": _LANES - 1,
        "simulation_frequency": _SIM_HZ, "policy_frequency": _SIM_HZ, "duration": duration_s,
        "offroad_terminal": False})
    env.reset(seed=0)
    car = env.unwrapped.vehicle
    car.speed = speed
    if hasattr(car, "target_speeds"):  # the meta-action car: hold its speed
        car.target_speeds = np.array([speed])
        car.speed_index = 0
        car.target_speed = speed
    return env, car


def _state(car) -> tuple[float, float, int]:
    """(lateral position from the right edge [m], heading to the road [rad], our lane index)
    of highway-env's car, in our frame (left positive)."""
    lane = car.road.network.get_lane(car.lane_index)
    s, lateral = lane.local_coordinates(car.position)
    ours = _LANES - 1 - car.lane_index[2]  # highway-env counts its lanes from the left
    d = (ours + 0.5) * HIGHWAY_LANE_WIDTH_M - lateral
    heading = -((car.heading - lane.heading_at(s) + math.pi) % (2 * math.pi) - math.pi)
    return float(d), float(heading), ours


def highway_lane_change(driver: str, speed_mps: float = 40 / 3.6, change_at_s: float = 2.0,
                        duration_s: float = 12.0, seed: int = 0) -> HighwayRun:
    """One left lane change on highway-env's road by ``driver`` (module docstring).

    Raises
    ------
    ValueError
        An unknown controller or a policy file that cannot be used.
    ImportError
        highway-env is not installed (the ``.[peers]`` extra).
    """
    from ..geometry import LaneView
    from ..pipeline import Pipeline
    from ..registry import make_controller
    from ..types import NavCommand

    own = driver == OWN
    controller = None if own else make_controller(driver)
    action = {"type": "DiscreteMetaAction"} if own else \
        {"type": "ContinuousAction", "longitudinal": False, "lateral": True}
    env, car = _highway_env(action, speed_mps, duration_s)
    dt = 1.0 / _SIM_HZ
    if not own:
        pipeline = Pipeline(controller, control_dt_s=_TICK * dt, tracker=None)
        pipeline.reset(seed)
        wheelbase = pipeline.vehicle.wheelbase_m
        steer_range = env.unwrapped.action_type.steering_range[1]
    ts, ds, hs, yaws = [], [], [], []
    steer_ours, action_value, nav = 0.0, 0.0, NavCommand.STAY
    last_heading = car.heading
    for k in range(int(duration_s * _SIM_HZ)):
        t = k * dt
        d, heading, lane = _state(car)
        ts.append(t), ds.append(d), hs.append(heading), yaws.append(car.heading)
        if own:
            meta = "LANE_LEFT" if k == int(round(change_at_s * _SIM_HZ)) else "IDLE"
            act = env.unwrapped.action_type.actions_indexes[meta]
        else:
            if k % _TICK == 0:
                if t >= change_at_s and nav == NavCommand.STAY and lane == 0:
                    nav = NavCommand.LEFT
                w = HIGHWAY_LANE_WIDTH_M
                e = d - (lane + 0.5) * w  # to the ego lane's centre, left positive
                left, right = lane < _LANES - 1, lane > 0
                nan = math.nan
                view = LaneView(0.5 * w - e, -0.5 * w - e,
                                1.5 * w - e if left else nan, 0.5 * w - e if left else nan,
                                -0.5 * w - e if right else nan, -1.5 * w - e if right else nan,
                                heading, math.inf, math.inf, math.inf)
                yaw_rate = -(car.heading - last_heading) / (_TICK * dt) if k else 0.0
                last_heading = car.heading
                out = pipeline.step(t, view=view, nav=nav, speed=car.speed, yaw_rate=yaw_rate,
                                    steer=steer_ours, desired_speed=speed_mps)
                if out.plan.completed is not None:
                    nav = NavCommand.STAY
                steer_ours = out.steer
                delta = -math.atan(HIGHWAY_WHEELBASE_M / wheelbase * math.tan(steer_ours))
                action_value = float(np.clip(delta / steer_range, -1.0, 1.0))
            act = np.array([action_value])
        env.step(act)
    env.close()
    # v r, as our kinematic plant's (ours: left positive)
    lat_accel = -speed_mps * np.gradient(np.unwrap(np.array(yaws)), dt)
    return HighwayRun(driver, speed_mps, np.array(ts), np.array(ds), np.array(hs), lat_accel,
                      change_at_s)
