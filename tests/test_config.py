"""The typed run configuration: every section reaches what it configures; bad keys and values
are refused with a message naming the key; TOML round trip."""

import dataclasses

import pytest
from hypothesis import given, settings, strategies as st

from hybrid_drive.config import (SECTIONS, ConfigError, RunConfig, all_keys, load_config,
                                 parse_assignment, section_keys, to_toml)
from hybrid_drive.runs import RunRequest, compose
from hybrid_drive.sim.vehicle import PlantSettings


def _built(controller="nmpc", perception="truth", estimator=None, **values):
    config = RunConfig().with_values(values)
    return compose(RunRequest("paper-a", controller, 0, perception, estimator, "", config))


# One check per section: the value set by key reaches the object built for the run.
REACHES = {
    "sim": lambda: _built(**{"sim.hold_s": 0.3}).pipeline.hold_s == 0.3,
    "vehicle": lambda: _built("driver", **{"vehicle.max_steer_rad": 0.5}).controller.max_steer
    == 0.5 and _built(**{"vehicle.mass_kg": 1800.0}).pipeline.vehicle.mass_kg == 1800.0,
    "cognitive": lambda: _built(**{"cognitive.straddle_margin_m": 0.7})
    .pipeline.cognitive.straddle_margin_m == 0.7,
    "plant": lambda: _built(**{"plant.crosswind_n": 300.0, "plant.model": "nonlinear"})
    .settings.plant == PlantSettings("nonlinear", None, 0.0, 300.0),
    "tracker": lambda: _built(**{"tracker.confirm_ticks": 5})
    .pipeline.tracker.settings.confirm_ticks == 5,
    "kf": lambda: _built(estimator="kf", **{"kf.q_curvature_per_m": 1e-4})
    .estimator.settings.q_curvature_per_m == 1e-4,
    "noise": lambda: _built(perception="noisy", **{"noise.line_sigma_px": 5.0})
    .perception.noise.line_sigma_px == 5.0,
    "labels": lambda: _built(**{"labels.max_range_m": 200.0})
    .perception.labels.max_range_m == 200.0,
    "cnn": lambda: _built(perception="cnn", **{"cnn.scene_class": "heavy_urban"})
    .perception.settings.scene_class == "heavy_urban",
    "arbiter": lambda: _built("arbiter", **{"arbiter.commit_s": 0.5}).controller.settings
    .commit_s == 0.5,
    "nmpc": lambda: _built(**{"nmpc.horizon_steps": 30}).controller.settings.horizon_steps
    == 30,
    "lmpc": lambda: _built("lmpc", **{"lmpc.weight_rate": 0.5}).controller.settings
    .weight_rate == 0.5,
    "lqr": lambda: _built("lqr", **{"lqr.max_offset_m": 0.8}).controller.settings
    .max_offset_m == 0.8,
    "driver": lambda: _reset_driver(_built("driver", **{"driver.k_far": 0.3}).controller)
    .params.k_far == 0.3,
}


def _reset_driver(model):
    model.reset(3)
    return model


def test_every_section_has_a_reach_test():
    assert set(REACHES) | {"policy"} == set(SECTIONS)


@pytest.mark.parametrize("section", sorted(REACHES))
def test_a_key_of_each_section_reaches_what_it_configures(section):
    assert REACHES[section]()


def test_the_policy_section_names_the_weights_the_lstm_loads(tmp_path):
    missing = tmp_path / "none.pt"
    with pytest.raises(ValueError, match="none.pt not found"):
        _built("lstm", **{"policy.weights": str(missing)})
    with pytest.raises(ValueError, match="none.pt not found"):
        _built("arbiter", **{"policy.weights": str(missing)})


def test_a_set_key_beats_the_cnn_modes_own_filter_noise():
    own = _built(perception="cnn", estimator="kf").estimator.settings.pixel_sigma_px
    assert own != 3.0  # the network's validation error, not the default
    set_ = _built(perception="cnn", estimator="kf", **{"kf.pixel_sigma_px": 3.0})
    assert set_.estimator.settings.pixel_sigma_px == 3.0


@pytest.mark.parametrize("anchors", ["tangent", "paint"])
def test_a_network_on_the_tangent_lines_turns_the_side_slip_state_off_unless_it_is_set(
        tmp_path, anchors):
    """Anchors on the tangent lines read a curve's heading with a bias, which the side-slip
    state would take up (runs.make_estimator): off for them, unless set; on for the paint."""
    import torch

    from hybrid_drive.camera import CameraRig
    from hybrid_drive.estimators.settings import LaneFilterSettings
    from hybrid_drive.models.perception_cnn import Architecture, build_network, save_weights

    torch.manual_seed(0)
    weights = tmp_path / f"{anchors}.pt"
    save_weights(build_network(Architecture.for_rig(CameraRig(), kind="rows",
                                                    anchors=anchors)), weights)
    default = LaneFilterSettings().q_slip_rad
    assert default > 0
    own = _built(perception="cnn", estimator="kf", **{"cnn.weights": str(weights)})
    assert own.estimator.settings.q_slip_rad == (0.0 if anchors == "tangent" else default)
    assert _built(perception="noisy", estimator="kf").estimator.settings.q_slip_rad == default
    set_ = _built(perception="cnn", estimator="kf", **{"kf.q_slip_rad": 1e-3,
                                                       "cnn.weights": str(weights)})
    assert set_.estimator.settings.q_slip_rad == 1e-3


@pytest.mark.parametrize("text, message", [
    ("nmpc.horizn=3", "unknown configuration key 'nmpc.horizn' (nmpc keys: offset_free"),
    ("mpc.horizon_steps=3", "unknown configuration key 'mpc.horizon_steps' (sections: sim"),
    ("nmpc.horizon_steps=abc", "nmpc.horizon_steps=abc: expected an integer"),
    ("arbiter.emergency=maybe", "arbiter.emergency=maybe: expected true or false"),
    ("arbiter.mode=simplex", "unknown configuration key 'arbiter.mode'"),
    ("sim.vehicle=1", "unknown configuration key 'sim.vehicle'"),
    ("nmpc.horizon_steps", "expected section.key=value"),
])
def test_bad_assignments_name_the_key(text, message):
    with pytest.raises(ConfigError) as info:
        RunConfig().with_values(dict([parse_assignment(text)]))
    assert message in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("values, message", [
    ({"nmpc.horizon_steps": 1}, "nmpc.horizon_steps = 1: NMPCSettings horizon_steps"),
    ({"vehicle.cg_to_front_m": 3.0}, "vehicle.cg_to_front_m = 3.0: vehicle cg_to_front_m"),
    ({"nmpc.solver": "osqp"}, "nmpc.solver = 'osqp': NMPCSettings solver must be one of"),
    ({"cnn.arch": "resnet"}, "cnn.arch = 'resnet': arch must be one of rows, paper"),
    ({"driver.k_far": -1.0}, "driver.k_far = -1.0:"),
    ({"nmpc.horizon_steps": 2.5}, "nmpc.horizon_steps: expected an integer, got 2.5"),
    ({"kf.curvature": 1}, "kf.curvature: expected true or false, got 1"),
])
def test_values_the_settings_class_refuses_name_the_key(values, message):
    with pytest.raises(ConfigError) as info:
        RunConfig().with_values(values)
    assert message in str(info.value)


def test_vehicle_and_cognitive_live_in_the_simulation_settings():
    config = RunConfig().with_values({"vehicle.mass_kg": 1700.0,
                                      "cognitive.safety_headway_s": 3.0})
    assert config.sim.vehicle.mass_kg == 1700.0 and config.vehicle is config.sim.vehicle
    assert config.sim.cognitive.safety_headway_s == 3.0
    assert config.explicit == {"vehicle.mass_kg", "cognitive.safety_headway_s"}


def _value_for(key):
    """A valid non-default value for a scalar key (None if none is easy to derive)."""
    section, name = key.split(".", 1)
    from hybrid_drive.sim import DriverParams

    owner = DriverParams() if section == "driver" else RunConfig().section(section)
    default = getattr(owner, name)
    if isinstance(default, bool):
        return not default
    if isinstance(default, int):
        return default + 1
    if isinstance(default, float):
        return default * 1.01 if default else 0.01
    return None


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(all_keys()))
def test_every_numeric_or_flag_key_round_trips_through_toml(tmp_path_factory, key):
    value = _value_for(key)
    if value is None:
        return
    try:
        config = RunConfig().with_values({key: value})
    except ConfigError:
        return  # a value the class bounds (e.g. a fraction at its limit): not this test's job
    path = tmp_path_factory.mktemp("cfg") / "run.toml"
    path.write_text(to_toml(config))
    again = load_config(path)
    assert dataclasses.replace(again, explicit=frozenset()) == \
        dataclasses.replace(config, explicit=frozenset())


def test_every_section_lists_its_keys_and_the_defaults_round_trip(tmp_path):
    assert all(section_keys(s) or s == "driver" for s in SECTIONS)
    path = tmp_path / "defaults.toml"
    path.write_text(to_toml(RunConfig()))
    assert dataclasses.replace(load_config(path), explicit=frozenset()) == RunConfig()


@pytest.mark.parametrize("text, message", [
    ("[nmpc]\nhorizon_steps = 'ten'\n", "nmpc.horizon_steps: expected an integer"),
    ("horizon_steps = 3\n", "'horizon_steps' must be a table [horizon_steps]"),
    ("[nmpc\n", "malformed config file"),
])
def test_bad_config_files_name_the_file_and_the_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert message in str(info.value) and "bad.toml" in str(info.value)
