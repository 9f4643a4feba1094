"""Performance figures for ``hybrid-drive bench`` (medians over repeats, measured in one run)."""

from __future__ import annotations

import os
import platform
import statistics
import time

import numpy as np


def _median_us(fn, number: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(times)


def run_bench(repeats: int = 5) -> dict:
    """Measure the simulator's speed.

    Figures
    -------
    sim_realtime_factor
        Simulated seconds per wall second of a whole closed-loop run of the driver model on
        ``paper-a`` at state level (no images): road construction, perception, the paper's
        algorithms, the controller, 100 Hz physics and logging; median over ``repeats`` runs.
    sim_control_tick_us
        Wall time per 20 Hz control tick of that run (median) [us].
    frenet_projection_us
        One warm-started Cartesian-to-Frenet projection on ``curved-highway`` [us].
    vehicle_physics_step_us
        One 100 Hz step of the kinematic bicycle with its actuator [us].
    """
    from .controllers import make_controller
    from .sim import BUILTIN_SCENARIOS, SimSettings, Vehicle, simulate
    from .sim.road import Road
    from .types import SPEED, STATE_SIZE

    scenario = BUILTIN_SCENARIOS["paper-a"]
    controller = make_controller("driver")
    simulate(scenario, controller, seed=0)  # warm-up
    factors, tick_us, sim_s = [], [], 0.0
    for _ in range(repeats):
        result = simulate(scenario, controller, seed=0)
        sim_s = result.sim_time_s
        factors.append(result.sim_time_s / result.wall_time_s)
        tick_us.append(result.wall_time_s / len(result.log["t"]) * 1e6)

    road = Road(BUILTIN_SCENARIOS["curved-highway"].road)
    x, y = road.to_cartesian(400.0, 5.0)
    x, y = float(x), float(y)
    _, _, _, hint = road.to_frenet(x, y)
    frenet = _median_us(lambda: road.to_frenet(x, y, hint), 2000, repeats)

    state = np.zeros(STATE_SIZE)
    state[SPEED] = 11.0
    vehicle = Vehicle(SimSettings().vehicle, "kinematic", 0.01, state)
    physics = _median_us(lambda: vehicle.advance(0.01, 11.0, 1), 2000, repeats)
    return {
        "sim_realtime_factor": round(statistics.median(factors), 1),
        "sim_realtime_factor_min": round(min(factors), 1),
        "sim_scenario": scenario.name,
        "sim_controller": "driver",
        "sim_simulated_s": round(sim_s, 2),
        "sim_control_tick_us": round(statistics.median(tick_us), 2),
        "frenet_projection_us": round(frenet, 3),
        "vehicle_physics_step_us": round(physics, 3),
        "repeats": repeats,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "platform": platform.platform()},
    }
