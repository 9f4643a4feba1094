"""The Gymnasium environment: the checker, determinism, the episode's ends, and the same run
as ``simulate`` when a registered controller acts through it."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hybrid_drive.envs  # noqa: F401  (registers the id)
from hybrid_drive.envs import ENV_ID, OBSERVATIONS, LaneChangeEnv
from hybrid_drive.registry import make_controller
from hybrid_drive.runs import RunRequest, run_by_name
from hybrid_drive.sim.simulator import LOG_COLUMNS

pytestmark = pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum)")


@pytest.mark.parametrize("observation", OBSERVATIONS)
@pytest.mark.parametrize("action", ["steer", "steer-rate"])
def test_check_env_passes_for_every_mode(observation, action):
    env = gym.make(ENV_ID, scenario="paper-c", observation=observation, action=action,
                   render_mode="rgb_array")
    check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert len(info["features"]) == (obs.shape[-1] if observation != "cameras" else 0)


def _episode(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step([a])
        out.append((obs, reward))
        if terminated or truncated:
            break
    return out


def test_reset_with_a_seed_is_deterministic():
    env = LaneChangeEnv("paper-e", observation="map", perception="noisy")
    actions = np.random.default_rng(0).uniform(-0.01, 0.01, 60)
    first, second = _episode(env, 5, actions), _episode(env, 5, actions)
    assert np.array_equal(first[0], second[0])
    for (o1, r1), (o2, r2) in zip(first[1:], second[1:]):
        assert np.array_equal(o1, o2) and r1 == r2
    other = _episode(env, 6, actions)  # another seed: another noise draw
    assert not all(np.array_equal(a[0], b[0]) for a, b in zip(first[1:], other[1:]))


@pytest.mark.parametrize("scenario, perception", [("paper-c", "truth"), ("paper-f", "noisy")])
def test_a_controller_through_the_env_is_simulates_run(scenario, perception):
    """The NMPC's commands as actions give simulate's log, tick for tick, and its metrics."""
    reference = run_by_name(RunRequest(scenario, "nmpc", 4, perception)).result
    env = LaneChangeEnv(scenario, perception=perception)
    env.reset(seed=4)
    nmpc = make_controller("nmpc")
    nmpc.reset(env.controller_seed)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step([nmpc.step(env.control_observation).steer])
        done = terminated or truncated
    assert terminated and not truncated  # the end position, as simulate's run
    got = env.result()
    for name, _ in LOG_COLUMNS:
        assert np.array_equal(got.log[name], reference.log[name], equal_nan=True), name
    metrics = info["metrics"]
    assert metrics["completed"] and metrics["collisions"] == 0
    assert metrics["rms_lateral_error_m"] == pytest.approx(
        float(np.sqrt(np.nanmean(reference.log["lateral_error"] ** 2))))


def test_leaving_the_road_terminates_with_its_penalty():
    env = LaneChangeEnv("paper-a", observation="state")
    env.reset(seed=0)
    steps, reward, terminated = 0, 0.0, False
    while not terminated:
        _, reward, terminated, truncated, info = env.step([env.vehicle.max_steer_rad])
        steps += 1
        assert not truncated and steps < 400
    assert reward < -env.reward_weights.departure + 1e-9
    assert info["metrics"]["lane_departures"] == 1 and not info["metrics"]["completed"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step([0.0])


def test_the_time_limit_truncates(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text('duration_s = 2.0\n[road]\nsegments = [{kind = "straight", '
                    'length_m = 300}]\n')
    env = LaneChangeEnv(str(path), action="steer-rate")
    env.reset(seed=0)
    n, done = 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step([0.0])
        n, done = n + 1, terminated or truncated
    assert truncated and not terminated and n == 41  # ticks at 0, 0.05, ..., 2.0 s
    assert info["metrics"]["sim_time_s"] == pytest.approx(2.0)
    assert reward == pytest.approx(0.0, abs=1e-6)  # on the centre line, nothing moves


def test_steering_rate_actions_integrate():
    env = LaneChangeEnv("paper-a", observation="state", action="steer-rate")
    env.reset(seed=0)
    for _ in range(4):
        obs, *_ = env.step([0.1])
    steer_cmd = env.result().log["steer_cmd"]
    assert np.allclose(steer_cmd, 0.1 * env.dt * np.arange(1, 5))


def test_reward_is_the_documented_integral():
    env = LaneChangeEnv("paper-c", observation="map", reward={"jerk": 0.0, "steer_rate": 0.0})
    env.reset(seed=1)
    rewards = [env.step([0.002])[1] for _ in range(40)]
    err = env.result().log["lateral_error"]
    assert np.allclose(rewards, -env.dt * err ** 2)


def test_renders_top_view_and_camera():
    for view in ("top", "camera"):
        env = LaneChangeEnv("paper-c", render_mode="rgb_array", render_view=view)
        env.reset(seed=0)
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
        assert frame.std() > 5  # a picture, not a blank


def test_vector_envs_step():
    for vector in (gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv):
        envs = vector([lambda: gym.make(ENV_ID, scenario="paper-a")] * 2)
        obs, _ = envs.reset(seed=[1, 2])
        assert obs.shape == (2, 21)
        for _ in range(5):
            obs, reward, terminated, truncated, _ = envs.step(np.zeros((2, 1)))
        assert obs.shape == (2, 21) and reward.shape == (2,) and not terminated.any()
        envs.close()


@pytest.mark.parametrize("kwargs, message", [
    ({"observation": "pixels"}, "observation must be one of"),
    ({"action": "throttle"}, "action must be one of"),
    ({"perception": "state"}, "no camera map"),
    ({"reward": {"track": -1}}, "reward weight track"),
    ({"config": {"nmpc.horizon": 0}}, "nmpc"),
    ({"faults": "policy-wrong-sign"}, "inside the arbiter"),
    ({"scenario": "paper-z"}, "unknown scenario"),
])
def test_bad_arguments_name_the_problem(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LaneChangeEnv(**kwargs)
