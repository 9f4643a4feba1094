"""The sweep file: validation names the key and value; expansion is the full grid, in order,
with the parameters applied to the scenario."""

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.sim import BUILTIN_SCENARIOS
from hybrid_drive.sweep import SpecError, load_spec, spec_from_dict

BASE = {"scenarios": ["paper-a"], "controllers": ["lqr"]}


def test_the_grid_is_every_combination_in_order():
    spec = spec_from_dict({
        "scenarios": ["paper-a", "paper-b"], "controllers": ["lqr", "nmpc"], "seeds": [3, 5],
        "faults": ["", "dropout:views=left"],
        "parameters": {"road.lane_width_m": [3.25, 3.75], "speed_kmh": [30, 50, 70]}})
    tasks = spec.tasks()
    assert len(tasks) == 2 * 6 * 2 * 2 * 2
    assert [t.index for t in tasks] == list(range(len(tasks)))
    assert len({t.key for t in tasks}) == len(tasks)
    first = tasks[0]
    assert (first.scenario_name, first.request.controller, first.request.seed,
            first.request.faults) == ("paper-a", "lqr", 3, "")
    assert first.parameters == {"road.lane_width_m": 3.25, "speed_kmh": 30}
    assert first.variant == "paper-a [road.lane_width_m=3.25, speed_kmh=30]"
    # seeds vary fastest, then controllers, faults, parameters, scenarios
    assert [t.request.seed for t in tasks[:2]] == [3, 5]
    assert tasks[2].request.controller == "nmpc"
    assert tasks[4].request.faults == "dropout:views=left"
    assert tasks[8].parameters == {"road.lane_width_m": 3.25, "speed_kmh": 50}
    assert tasks[48].scenario_name == "paper-b"
    # the same spec gives the same keys (resume relies on it)
    assert [t.key for t in spec.tasks()] == [t.key for t in tasks]


def test_parameters_are_applied_to_the_scenario():
    base = BUILTIN_SCENARIOS["paper-a"]
    spec = spec_from_dict({**BASE, "parameters": {
        "road.lane_width_m": [3.0], "speed_kmh": [60], "road.curvature_1pm": [-0.002],
        "obstacles.distance_m": [70], "obstacles[1].reveal_time_s": [[30, 31]],
        "obstacles[0].speed_mps": [2.0]}})
    (task,) = spec.tasks()
    sc = task.request.scenario
    assert sc.road.lane_width_m == 3.0
    assert sc.desired_speed_mps == pytest.approx(60 / 3.6)
    assert all(seg.kind == "arc" and seg.curvature == -0.002 for seg in sc.road.segments)
    assert sum(s.length_m for s in sc.road.segments) == sum(
        s.length_m for s in base.road.segments)
    assert [ob.distance_m for ob in sc.obstacles] == [70.0, 70.0]
    assert sc.obstacles[0].reveal_time_s == base.obstacles[0].reveal_time_s
    assert sc.obstacles[1].reveal_time_s == (30.0, 31.0)
    assert [ob.speed_mps for ob in sc.obstacles] == [2.0, 0.0]
    assert task.scenario_name == "paper-a" and sc.duration_s == base.duration_s


def test_driver_and_noise_parameters_reach_the_run():
    spec = spec_from_dict({**BASE, "perception": "noisy", "parameters": {
        "driver.reaction_delay_s": [0.3], "noise.line_sigma_px": [5.0]}})
    (task,) = spec.tasks()
    assert task.request.config.driver_overrides == {"reaction_delay_s": 0.3}
    assert task.request.config.noise.line_sigma_px == 5.0
    # the driver model takes the override on top of the seed's drawn driver
    import numpy as np

    from hybrid_drive.sim.driver import DriverModel, sample_driver
    from hybrid_drive.registry import make_perception

    model = DriverModel(0.5, overrides=task.request.config.driver_overrides)
    model.reset(7)
    drawn = sample_driver(np.random.default_rng(7))
    assert model.params.reaction_delay_s == 0.3
    assert model.params.k_far == drawn.k_far and model.params.far_time_s == drawn.far_time_s
    with pytest.raises(ValueError, match="unknown driver parameter 'patience'"):
        DriverModel(0.5, overrides={"patience": 1.0})
    noisy = make_perception("noisy", task.request.config)
    assert noisy.noise.line_sigma_px == 5.0 and noisy.noise.outlier_px == 60.0


def test_a_range_table_is_evenly_spaced():
    spec = spec_from_dict({**BASE, "parameters": {"speed_kmh": {"from": 30, "to": 60,
                                                                "steps": 4}}})
    assert spec.parameters["speed_kmh"] == [30, 40, 50, 60]


def test_a_zero_curvature_is_a_straight_road():
    spec = spec_from_dict({"scenarios": ["curved-highway"], "controllers": ["lqr"],
                           "parameters": {"road.curvature_1pm": [0]}})
    road = spec.tasks()[0].request.scenario.road
    assert all(seg.curvature == 0 for seg in road.segments if seg.kind != "clothoid")


@pytest.mark.parametrize("data, match", [
    ({"controllers": ["lqr"]}, "scenarios is required"),
    ({**BASE, "colour": 1}, "unknown key 'colour'"),
    ({**BASE, "scenarios": ["nowhere"]}, "unknown scenario 'nowhere'"),
    ({**BASE, "controllers": ["pid"]}, "unknown controller 'pid'"),
    ({**BASE, "seeds": 0}, r"seeds must be a count in \[1, 100000\].*got 0"),
    ({**BASE, "seeds": [1, 1]}, "seeds must be a count or a list of distinct"),
    ({**BASE, "perception": "lidar"}, "perception must be one of .*got 'lidar'"),
    ({**BASE, "estimator": "ukf"}, "estimator must be kf or none, got 'ukf'"),
    ({**BASE, "faults": ["dropout:views=top"]}, "faults: "),
    ({**BASE, "faults": ["policy-saturated"]}, "faults: .*arbiter"),
    ({**BASE, "reference": "yes"}, "reference must be true or false, got 'yes'"),
    ({**BASE, "parameters": {"road.lanes": [3]}}, "unknown parameter 'road.lanes'"),
    ({**BASE, "parameters": {"speed_kmh": ["fast"]}},
     r"parameters.speed_kmh: each value must be a number, got 'fast'"),
    ({**BASE, "parameters": {"speed_kmh": []}}, "parameters.speed_kmh must list at least"),
    ({**BASE, "parameters": {"speed_kmh": [40, 40]}}, "lists a value twice"),
    ({**BASE, "parameters": {"speed_kmh": {"from": 1, "to": 2}}}, r"\{from, to, steps\}"),
    ({**BASE, "parameters": {"speed_kmh": {"from": 1, "to": 2, "steps": 1}}},
     r"steps must be an integer in \[2, 10000\], got 1"),
    ({**BASE, "parameters": {"obstacles.distance_m": [[1, 2]]}}, "each value must be a number"),
    ({**BASE, "parameters": {"driver.patience": [1]}}, "unknown parameter 'driver.patience'"),
    ({**BASE, "parameters": {"driver.reaction_delay_s": [2.0]}},
     "parameters.driver.reaction_delay_s = 2.0: .*<= 1 s"),
    ({**BASE, "parameters": {"noise.line_sigma_px": [1.0]}},
     "parameters.noise.line_sigma_px needs perception = 'noisy', got 'truth'"),
    ({**BASE, "perception": "noisy", "parameters": {"noise.miss_probability": [1.5]}},
     r"noise miss_probability must be in \[0, 1\], got 1.5"),
    ({**BASE, "parameters": {"nmpc.horizn": [10]}},
     "unknown parameter 'nmpc.horizn'.*nmpc keys: offset_free.*horizon_steps"),
    ({**BASE, "parameters": {"nmpc.horizon_steps": [10.5]}},
     "parameters.nmpc.horizon_steps: expected an integer, got 10.5"),
    ({**BASE, "parameters": {"arbiter.emergency": ["no"]}},
     "parameters.arbiter.emergency: expected true or false, got 'no'"),
    ({**BASE, "config": {"nmpc": {"horizon_steps": 1}}}, "config: nmpc.horizon_steps = 1"),
    ({**BASE, "config": {"horizon_steps": 1}}, "config must be a table of sections"),
])
def test_an_invalid_spec_names_the_key_and_value(data, match):
    with pytest.raises(SpecError, match=match):
        spec_from_dict(data)


@pytest.mark.parametrize("parameters, match", [
    ({"obstacles[2].distance_m": [50]}, "obstacles\\[2\\].distance_m: scenario 'paper-a' has "
                                        "2 obstacles"),
    ({"road.lane_width_m": [12]},
     r"road.lane_width_m = 12 make scenario .paper-a. invalid: .*\(0, 10\]"),
    ({"speed_kmh": [500]}, "speed_kmh = 500 make scenario 'paper-a' invalid: desired speed"),
    ({"obstacles.distance_m": [2]}, "distance_m = 2 make .* on or behind the car"),
    ({"road.curvature_1pm": [0.5]}, "curvature_1pm = 0.5 make .*radius >= 5 m"),
])
def test_an_impossible_variant_is_refused_before_anything_runs(parameters, match):
    spec = spec_from_dict({**BASE, "parameters": parameters})
    with pytest.raises(SpecError, match=match):
        spec.tasks()


def test_files_are_read_and_scenario_paths_are_relative_to_the_spec(tmp_path):
    (tmp_path / "road.toml").write_text(
        'duration_s = 10\n[road]\nsegments = [{kind = "straight", length_m = 300}]\n')
    (tmp_path / "s.toml").write_text('scenarios = ["road.toml"]\ncontrollers = ["lqr"]\n'
                                     '[parameters]\n"road.lane_width_m" = [3.0, 3.5]\n')
    spec = load_spec(tmp_path / "s.toml")
    assert spec.name == "s" and spec.scenarios == [str(tmp_path / "road.toml")]
    assert [t.variant for t in spec.tasks()] == ["road [road.lane_width_m=3]",
                                                 "road [road.lane_width_m=3.5]"]
    (tmp_path / "s.json").write_text(json.dumps(BASE))
    assert load_spec(tmp_path / "s.json").scenarios == ["paper-a"]


@pytest.mark.parametrize("name, text, match", [
    ("missing.toml", None, "sweep file not found"),
    ("bad.toml", "scenarios = [", "malformed sweep file"),
    ("bad.yaml", "a: 1", "must be .toml or .json"),
])
def test_unreadable_files_are_named(tmp_path, name, text, match):
    if text is not None:
        (tmp_path / name).write_text(text)
    with pytest.raises(SpecError, match=match):
        load_spec(tmp_path / name)


@settings(max_examples=25, deadline=None)
@given(widths=st.lists(st.floats(2.5, 4.5), min_size=1, max_size=3, unique=True),
       speeds=st.lists(st.integers(20, 100), min_size=1, max_size=3, unique=True),
       seeds=st.integers(1, 3))
def test_every_combination_once_with_its_values(widths, speeds, seeds):
    spec = spec_from_dict({**BASE, "seeds": seeds, "parameters": {
        "road.lane_width_m": widths, "speed_kmh": speeds}})
    tasks = spec.tasks()
    assert len(tasks) == len(widths) * len(speeds) * seeds
    assert len({t.key for t in tasks}) == len(tasks)
    combos = {(t.parameters["road.lane_width_m"], t.parameters["speed_kmh"], t.request.seed)
              for t in tasks}
    assert len(combos) == len(tasks)
    for t in tasks:
        sc = t.request.scenario
        assert sc.road.lane_width_m == t.parameters["road.lane_width_m"]
        assert math.isclose(sc.desired_speed_mps * 3.6, t.parameters["speed_kmh"])


def test_the_digest_follows_the_spec_and_the_scenario_files(tmp_path):
    road = tmp_path / "road.toml"
    road.write_text('duration_s = 10\n[road]\nsegments = [{kind = "straight", length_m = 300}]\n')
    spec = spec_from_dict({"scenarios": [str(road)], "controllers": ["lqr"]})
    digest = spec.digest()
    assert spec_from_dict({"scenarios": [str(road)], "controllers": ["lqr"]}).digest() == digest
    assert spec_from_dict({"scenarios": [str(road)], "controllers": ["lqr"],
                           "seeds": 2}).digest() != digest
    road.write_text('duration_s = 12\n[road]\nsegments = [{kind = "straight", length_m = 300}]\n')
    assert spec.digest() != digest


@pytest.mark.parametrize("name, runs", [("sweep.toml", 216), ("lstm-targets.toml", 900),
                                        ("plants-cnn.toml", 40), ("plants-cnn-tyre.toml", 200),
                                        ("plants-noisy.toml", 1800),
                                        ("kinematic-models-wet-noisy.toml", 200)])
def test_the_example_sweep_files_are_valid(name, runs):
    from pathlib import Path

    spec = load_spec(Path(__file__).parents[2] / "examples" / name)
    assert len(spec.tasks()) == runs


def test_any_run_setting_is_a_parameter_and_the_config_table_sets_every_run():
    spec = spec_from_dict({**BASE, "config": {"nmpc": {"max_lateral_accel_mps2": 1.0}},
                           "parameters": {"nmpc.horizon_steps": [15, 30],
                                          "arbiter.emergency": [True, False],
                                          "nmpc.solver": ["sqp"]}})
    tasks = spec.tasks()
    assert len(tasks) == 4
    configs = [t.request.config for t in tasks]
    assert [c.nmpc.horizon_steps for c in configs] == [15, 15, 30, 30]
    assert [c.arbiter.emergency for c in configs] == [True, False, True, False]
    assert all(c.nmpc.max_lateral_accel_mps2 == 1.0 for c in configs)
    assert tasks[1].variant == ("paper-a [nmpc.horizon_steps=15, arbiter.emergency=false, "
                                "nmpc.solver=sqp]")
    assert len({t.key for t in tasks}) == 4
    from hybrid_drive.sweep.execute import settings_columns

    row = settings_columns(tasks[1])
    assert row["param.nmpc.horizon_steps"] == 15.0 and row["param.arbiter.emergency"] is False
