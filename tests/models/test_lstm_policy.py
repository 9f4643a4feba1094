"""The LSTM policy: the paper's layer sizes, the loop's ring buffer equals the sequence mode,
safe loading with clear errors, training that resumes, and the committed weights in the loop."""

import math

import numpy as np
import pytest
import torch

from hybrid_drive.registry import make_controller
from hybrid_drive.models.lstm_policy import (DEFAULT_WEIGHTS, N_FEATURES, SEQUENCE_LENGTH,
                                             LSTMController, LSTMPolicy, PolicyError, features,
                                             load_policy)
from hybrid_drive.sim import BUILTIN_SCENARIOS, VehicleParams, simulate
from hybrid_drive.types import CognitiveMap, ControlObservation, Intention, LaneState


def test_layers_are_the_papers_table():
    policy = LSTMPolicy()
    assert policy.dense_in.in_features == N_FEATURES == 21 and policy.dense_in.out_features == 16
    assert policy.lstm.num_layers == 3 and policy.lstm.hidden_size == 64
    assert policy.dense_out.in_features == 64 and policy.dense_out.out_features == 1
    out = policy(torch.zeros(4, SEQUENCE_LENGTH, N_FEATURES))
    assert out.shape == (4,)


def _cmap(d_o=-0.3, intention=Intention.STAY):
    return CognitiveMap(1.75 + d_o, -1.75 + d_o, math.nan, math.nan, -5.25, -1.75, 0.01,
                        math.inf, 0.0, 60.0, 0.0, intention, 11.0, 0.02, 0.01, d_o)


def _obs(cmap):
    return ControlObservation(0.0, cmap, LaneState(-cmap.d_o, cmap.heading, 3.5, 0.0), 11.0,
                              0.0, 0.05)


def test_features_encode_missing_lanes_and_clear_lanes():
    c = features(_cmap())
    assert c.shape == (21,) and np.isfinite(c).all()
    assert c[2] == 0 and c[3] == 0 and c[-2] == 0 and c[-1] == 1  # no left lane, a right one
    assert c[7] == 100.0 and c[8] == 0.0  # clear (clipped) and blocked


def test_ring_buffer_gives_the_sequence_mode_output():
    torch.manual_seed(0)
    policy = LSTMPolicy().eval()
    ctrl = LSTMController(policy, VehicleParams(), adapt_to_car=False)  # the network alone
    maps = [_cmap(d_o=-0.3 + 0.02 * i) for i in range(30)]
    outputs = [ctrl.step(_obs(m)).steer for m in maps]
    window = torch.from_numpy(np.stack([features(m) for m in maps[-SEQUENCE_LENGTH:]]))[None]
    with torch.inference_mode():
        assert outputs[-1] == pytest.approx(float(policy(window)[0]), abs=1e-6)


def test_the_controller_leaves_the_process_thread_count_alone():
    """The network runs on one thread for its own step; a perception network beside it keeps
    the process's threads."""
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        ctrl = LSTMController(LSTMPolicy().eval(), VehicleParams())
        ctrl.step(_obs(_cmap(d_o=0.1)))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_nan_input_is_flagged_not_fed():
    ctrl = LSTMController(LSTMPolicy().eval(), VehicleParams())
    bad = _cmap(d_o=math.nan)
    first = ctrl.step(_obs(bad))
    assert first.diagnostics["status"] == 1 and first.steer == 0.0
    ctrl.step(_obs(_cmap()))
    again = ctrl.step(_obs(bad))
    assert again.diagnostics["status"] == 1 and math.isfinite(again.steer)


def test_loading_errors(tmp_path):
    with pytest.raises(PolicyError, match="not found"):
        load_policy(tmp_path / "none.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(DEFAULT_WEIGHTS.read_bytes()[:100])
    with pytest.raises(PolicyError, match="cannot be read"):
        load_policy(truncated)
    state = LSTMPolicy().state_dict()
    del state["mean"]
    torch.save(state, tmp_path / "nostats.pt")
    with pytest.raises(PolicyError, match="normalisation"):
        load_policy(tmp_path / "nostats.pt")
    other = LSTMPolicy().state_dict()
    other["dense_in.weight"] = torch.zeros(16, 30)
    torch.save(other, tmp_path / "other.pt")
    with pytest.raises(PolicyError, match="another network"):
        load_policy(tmp_path / "other.pt")


@pytest.mark.slow
def test_training_writes_weights_and_resumes(tmp_path):
    from hybrid_drive.models.train_policy import PolicyTrainSettings, train_policy

    settings = PolicyTrainSettings(runs_per_scenario=1, validation_runs_per_scenario=1,
                                   epochs=1, batch_size=512)
    out = tmp_path / "p.pt"
    report = train_policy(out, settings, progress=False)
    assert out.exists() and out.with_suffix(".json").exists() and report["history"]
    assert not out.with_suffix(".pt.ckpt").exists()
    policy = load_policy(out)
    assert isinstance(policy, LSTMPolicy)


@pytest.mark.parametrize("name", ["paper-c", "nav-change-right"])
def test_committed_weights_drive_clean(name):
    from hybrid_drive.estimators import LaneKalmanFilter
    from hybrid_drive.registry import make_perception

    vp = VehicleParams()
    perception = make_perception("noisy")
    kf = LaneKalmanFilter(perception.rig, vp.wheelbase_m, vp.cg_to_rear_m)
    result = simulate(BUILTIN_SCENARIOS[name], make_controller("lstm"), seed=0,
                      perception=perception, estimator=kf)
    assert result.completed and result.collisions == 0 and result.lane_departures == 0
    assert all(math.isfinite(lc.complete_t) for lc in result.lane_changes)


@pytest.mark.slow
def test_an_interrupted_training_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    from hybrid_drive.models.train_policy import PolicyTrainSettings, train_policy

    settings = PolicyTrainSettings(runs_per_scenario=1, validation_runs_per_scenario=1,
                                   epochs=2, patience=5, batch_size=1024)
    out = tmp_path / "p.pt"
    ckpt = tmp_path / "p.pt.ckpt"
    original = torch.optim.Adam.step

    def interrupt_in_epoch_two(self, *args, **kwargs):
        if ckpt.exists():  # epoch 1 is checkpointed: stop as a Ctrl-C would
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", interrupt_in_epoch_two)
    with pytest.raises(KeyboardInterrupt):
        train_policy(out, settings, progress=False)
    first = torch.load(ckpt, weights_only=True)["history"]
    assert len(first) == 1 and not out.exists()
    monkeypatch.setattr(torch.optim.Adam, "step", original)
    report = train_policy(out, settings, resume=True, progress=False)
    assert [h["epoch"] for h in report["history"]] == [1, 2]
    assert report["history"][0] == first[0]
    assert out.exists() and not ckpt.exists()


def test_lane_change_windows_weigh_more_in_the_loss():
    """The weight goes by the last map's |D_o| only; weight 1 is the plain mean."""
    from hybrid_drive.models.lstm_policy import D_O_FEATURE
    from hybrid_drive.models.train_policy import PolicyTrainSettings, sample_weights

    x = torch.zeros(4, SEQUENCE_LENGTH, N_FEATURES)
    x[:, -1, D_O_FEATURE] = torch.tensor([0.0, 0.4, -0.6, 3.5])
    x[0, :-1, D_O_FEATURE] = 3.5  # an earlier map in a change does not count
    weights = sample_weights(x, PolicyTrainSettings(lane_change_weight=5.0))
    assert weights.tolist() == [1.0, 1.0, 5.0, 5.0]
    assert sample_weights(x, PolicyTrainSettings()).tolist() == [1.0] * 4
    with pytest.raises(ValueError, match="lane_change_weight"):
        PolicyTrainSettings(lane_change_weight=0.0)


def test_training_drives_on_each_plant_in_turn(monkeypatch):
    """The drives go round the plants named in the settings; an unknown plant is refused."""
    from hybrid_drive.models import train_policy as tp

    with pytest.raises(ValueError, match="plants"):
        tp.PolicyTrainSettings(plants=("kinematic", "magic"))
    seen = []

    def record(scenario, controller, seed, settings, **kwargs):
        seen.append(settings.plant.model)

    monkeypatch.setattr("hybrid_drive.sim.simulate", record)
    tp.drive_data(1, 0, tp.PolicyTrainSettings(plants=("kinematic", "dynamic")),
                  np.random.default_rng(0))
    assert len(seen) == len(tp.TRAIN_SCENARIOS)
    assert seen[:4] == ["kinematic", "dynamic", "kinematic", "dynamic"]


WET_MISALIGNED = {"plant.model": "nonlinear", "plant.friction": 0.6,
                  "plant.steer_offset_rad": 0.0087}


@pytest.mark.parametrize("plant, scenario", [({"plant.model": "dynamic"}, "curved-highway"),
                                             (WET_MISALIGNED, "nav-change-left")])
def test_the_policy_steers_a_tyre_car_as_the_kinematic_car_it_learnt_on(plant, scenario):
    """The committed weights learnt the kinematic bicycle alone. On the linear-tyre car in
    curved-highway's curves (0.63 of the kinematic yaw rate at 80 km/h), and on the wet road
    with the wheels 0.5 degree off, the policy as it is leaves the road in every seed; steering
    through the car's felt yaw-rate gain and centre, in none."""
    from hybrid_drive.config import RunConfig
    from hybrid_drive.registry import ControllerContext

    departures = {}
    for adapt in (True, False):
        config = RunConfig().with_values({**plant, "policy.adapt_to_car": adapt})
        departures[adapt] = [
            simulate(BUILTIN_SCENARIOS[scenario],
                     make_controller("lstm", ControllerContext(config=config)), seed=seed,
                     settings=config.sim).lane_departures for seed in range(2)]
    assert departures[True] == [0, 0]
    assert min(departures[False]) >= 1


def test_on_the_kinematic_car_the_adaptation_stays_the_identity():
    """The car the policy learnt on, exact labels: through paper-a the felt gain stays 1 and
    the centre 0, and the policy steers as it was trained, within 1e-5 rad every tick."""
    from hybrid_drive.config import RunConfig
    from hybrid_drive.registry import ControllerContext

    logs = []
    for adapt in (True, False):
        config = RunConfig().with_values({"policy.adapt_to_car": adapt})
        controller = make_controller("lstm", ControllerContext(config=config))
        logs.append(simulate(BUILTIN_SCENARIOS["paper-a"], controller, seed=0).log)
        if adapt:
            assert controller.felt.gain == pytest.approx(1.0, abs=1e-6)
            assert abs(controller.felt.centre) < 1e-6
    assert np.abs(logs[0]["steer_cmd"] - logs[1]["steer_cmd"]).max() < 1e-5  # rad


def test_the_training_data_hold_the_kinematic_cars_angles():
    """What the adapted policy sees and sends: the recorder stores the map's steering angle
    and the driver's command as the kinematic car's angles of the same yaw rate, through the
    driver's felt gain and centre."""
    from hybrid_drive.models.lstm_policy import FEATURES
    from hybrid_drive.models.train_policy import _Recorder
    from hybrid_drive.sim.driver import DriverModel, DriverParams

    vp = VehicleParams()
    driver = DriverModel(vp.max_steer_rad, DriverParams(noise_radps=0.0),
                         wheelbase_m=vp.wheelbase_m)
    recorder = _Recorder(driver, 0.0, 0.5, 0.05, np.random.default_rng(0))
    recorder.reset(0)
    driver.felt.update = lambda obs: None  # a car already felt: gain 0.6, centre 0.01
    driver.felt.gain, driver.felt.centre = 0.6, 0.01
    cmap = _cmap()
    command = recorder.step(_obs(cmap))
    steer = FEATURES.index("steer")
    assert recorder.x[0][steer] == pytest.approx(math.atan(0.6 * math.tan(cmap.steer - 0.01)),
                                                 abs=1e-7)
    assert recorder.y[0] == pytest.approx(math.atan(0.6 * math.tan(command.steer - 0.01)))
