"""The closed loop as a Gymnasium environment: ``hybrid_drive/LaneChange-v0``.

An episode is one run of :func:`hybrid_drive.sim.simulate` (:class:`~hybrid_drive.sim.ClosedLoop`)
with the agent in the controller's place: each step the agent's action is the tick's steering
command; perception, the lane filter, the obstacle tracker, the paper's Algorithms 1-2 (D_i,
D_o) and the speed command run as in ``simulate``. So an episode stepped with a registered
controller's commands is that controller's run, tick for tick (tested).

Observations (``observation=``)
    ``map``: the cognitive map C^t, the (21,) float32 vector of the paper's LSTM
    (:func:`hybrid_drive.models.lstm_policy.features`; names in ``info["features"]``);
    ``map-sequence``: the last 20 of them, (20, 21), oldest first, as the LSTM sees them. A
    map with NaN in it (no reading) repeats the last valid one; the first ticks repeat the
    first map (:class:`~hybrid_drive.models.lstm_policy.MapHistory`); before any valid map
    the vector is zeros. ``cameras``: the three rendered views, (3, 240, 320, 3) uint8 BGR
    (the network's images under ``--perception cnn``, else rendered for the agent alone).
    ``state``: the simulator's truth, :data:`STATE_FEATURES` (float32).
Actions (``action=``)
    ``steer``: road-wheel angle [rad] within the car's limit; ``steer-rate``: its rate
    [rad/s] within the actuator's, integrated from the last command. float64, so a
    controller's command passes unrounded. The speed is the paper's speed command.
Reward (:class:`RewardWeights`)
    Per step, -dt (w_track e^2 + w_jerk j^2 + w_rate r^2): e the lateral error to the centre
    of the target lane that D_o points to [m] (0 while there is no target), j the lateral
    jerk [m/s^3], r the road-wheel steering rate [rad/s], all from the run's log; the sum over
    an episode is an integral over time. A collision costs ``collision``, a lane departure
    ``departure``, once, and ends the episode.
Episodes
    ``terminated``: a collision, a lane departure (a wheel off the road), or the end position
    reached; ``truncated``: the scenario's time limit. At the end ``info["metrics"]`` holds
    ``simulate``'s metrics of the episode (:func:`~hybrid_drive.analysis.metrics.run_metrics`).
    The tick on which a collision or a departure is seen is logged with the present steering
    angle as its command (the agent acts on it no more).
Seeding
    ``reset(seed=s)`` is the run of ``simulate(..., seed=s)``; a reset without a seed draws the
    run's seed from the environment's generator.
Rendering
    ``render_mode="rgb_array"``: ``render_view="top"`` (default, the car from above,
    :func:`~.top_view.top_view`) or ``"camera"`` (the middle camera, RGB).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..config import RunConfig
from ..runs import RunRequest, compose
from ..types import ControlObservation, Intention, SteeringCommand
from .top_view import top_view

OBSERVATIONS = ("map", "map-sequence", "cameras", "state")
ACTIONS = ("steer", "steer-rate")
RENDER_VIEWS = ("top", "camera")
#: The ``state`` observation's entries, with their units.
STATE_FEATURES = (("lateral_error", "m"), ("heading_error", "rad"), ("curvature", "1/m"),
                  ("speed", "m/s"), ("yaw_rate", "rad/s"), ("steer", "rad"),
                  ("lat_accel", "m/s^2"), ("d_o", "m"), ("stay", "-"), ("change_left", "-"),
                  ("change_right", "-"), ("brake_stay", "-"))


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward (module docstring).

    Attributes
    ----------
    track : float
        Per m^2 s of lateral error to the target lane's centre.
    jerk : float
        Per (m/s^3)^2 s of lateral jerk.
    steer_rate : float
        Per (rad/s)^2 s of road-wheel steering rate.
    collision, departure : float
        Cost of a collision, of a lane departure (each ends the episode).
    """

    track: float = 1.0
    jerk: float = 0.01
    steer_rate: float = 1.0
    collision: float = 100.0
    departure: float = 100.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"reward weight {f.name} must be a number >= 0, got {value!r}")


class _Agent:
    """The controller's place in the pipeline: the environment's agent steers there."""

    name = "agent"

    def reset(self, seed: int | None = None) -> None:
        """Nothing to forget."""

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """Never called: the environment acts for the agent."""
        raise RuntimeError("the environment's agent is stepped through env.step")


class LaneChangeEnv(gym.Env):
    """The closed loop with the agent steering (module docstring).

    Parameters
    ----------
    scenario : str
        A built-in scenario name or a ``.toml`` / ``.json`` scenario file.
    observation : str
        ``map``, ``map-sequence``, ``cameras`` or ``state``.
    action : str
        ``steer`` [rad] or ``steer-rate`` [rad/s].
    perception : str
        ``truth``, ``noisy`` or ``cnn`` (``state`` has no camera map).
    estimator : str or None
        ``kf``, ``none`` or None (the perception mode's default).
    faults : str
        A ``--faults`` spec of perception faults, ``map-curvature`` and ``actuator-lag`` (the
        policy and NMPC faults act inside the arbiter).
    config : RunConfig or dict, optional
        The run's settings, or ``{"section.key": value}`` on top of the defaults.
    reward : RewardWeights or dict, optional
    render_mode : str or None
        ``rgb_array`` or None.
    render_view : str
        ``top`` or ``camera``.

    Raises
    ------
    ValueError
        A bad name, spec, setting or weight (the message names it).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, scenario: str = "paper-c", observation: str = "map",
                 action: str = "steer", perception: str = "truth", estimator: str | None = None,
                 faults: str = "", config: RunConfig | dict | None = None,
                 reward: RewardWeights | dict | None = None, render_mode: str | None = None,
                 render_view: str = "top") -> None:
        from ..models.lstm_policy import FEATURES, SEQUENCE_LENGTH, MapHistory

        for name, value, allowed in (("observation", observation, OBSERVATIONS),
                                     ("action", action, ACTIONS),
                                     ("render_view", render_view, RENDER_VIEWS)):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be rgb_array or None, got {render_mode!r}")
        if perception == "state":
            raise ValueError("perception state gives no camera map; use truth, noisy or cnn")
        if not isinstance(config, RunConfig):
            config = RunConfig().with_values(dict(config or {}))
        self.reward_weights = reward if isinstance(reward, RewardWeights) \
            else RewardWeights(**dict(reward or {}))
        self._composition = compose(RunRequest(scenario, "agent", 0, perception, estimator,
                                               faults, config), controller=_Agent())
        c = self._composition
        self.vehicle = c.settings.vehicle
        self.dt = c.settings.control_dt_s
        self.observation_mode, self.action_mode = observation, action
        self.render_mode, self.render_view = render_mode, render_view
        self.feature_names = FEATURES if observation in ("map", "map-sequence") else \
            tuple(name for name, _ in STATE_FEATURES) if observation == "state" else ()
        width, height = c.perception.rig.image_size
        self.observation_space = {
            "map": spaces.Box(-np.inf, np.inf, (len(FEATURES),), np.float32),
            "map-sequence": spaces.Box(-np.inf, np.inf, (SEQUENCE_LENGTH, len(FEATURES)),
                                       np.float32),
            "cameras": spaces.Box(0, 255, (3, height, width, 3), np.uint8),
            "state": spaces.Box(-np.inf, np.inf, (len(STATE_FEATURES),), np.float32),
        }[observation]
        limit = self.vehicle.max_steer_rad if action == "steer" \
            else self.vehicle.max_steer_rate_radps
        self.action_space = spaces.Box(-limit, limit, (1,), np.float64)
        self._history = MapHistory()
        self._cameras = None
        if observation == "cameras" or render_view == "camera":
            from ..sim.render import SceneCameras

            cnn = config.cnn
            self._cameras = SceneCameras(c.perception.rig, cnn.scene_class, cnn.condition,
                                         cnn.noise_sigma)
        self._loop = None

    # --- the episode ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Begin a run: ``seed`` is ``simulate``'s seed of it (module docstring)."""
        from ..sim import ClosedLoop

        super().reset(seed=seed)
        run_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
        c = self._composition
        self._loop = ClosedLoop(c.scenario, seed=run_seed, settings=c.settings,
                                perception=c.perception, faults=c.faults, pipeline=c.pipeline)
        self._history.reset()
        if self._cameras is not None:
            self._cameras.reset(run_seed)
        self._observe()
        self._command = self._obs.steer
        self._previous = None  # (lat_accel, steer) of the last logged tick
        self._metrics = None
        return self._observation(), self._info(run_seed=run_seed, features=self.feature_names)

    def step(self, action):
        """Steer this tick with ``action``; the next observation, reward, terminated,
        truncated and info."""
        if self._loop is None:
            raise RuntimeError("reset the environment before stepping it")
        if self._metrics is not None:
            raise RuntimeError("the episode is over: reset the environment")
        a = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        u = a if self.action_mode == "steer" else self._command + a * self.dt
        self._command = u
        loop = self._loop
        collisions, departures = loop.collisions, loop.departures
        loop.act(SteeringCommand(u, "agent"))
        reward = self._reward(loop.last_row())
        terminated = loop.completed or loop.collisions > collisions
        if not loop.done:
            self._observe()
            hit = loop.collisions > collisions
            left_road = loop.departures > departures
            terminated = hit or left_road
            reward -= (self.reward_weights.collision * hit
                       + self.reward_weights.departure * left_road)
            if terminated:  # log the tick it was seen on, then end the run
                loop.act(SteeringCommand(self._obs.steer, "agent"))
        truncated = loop.done and not terminated
        info = self._info()
        if terminated or truncated:
            from ..analysis.metrics import run_metrics

            self._metrics = run_metrics(loop.result())
            info["metrics"] = self._metrics
        return self._observation(), reward, bool(terminated), bool(truncated), info

    @property
    def control_observation(self) -> ControlObservation:
        """What a registered controller would step on this tick (to drive the environment
        with one: reset it with :attr:`controller_seed`, send its command as the action)."""
        if self._loop is None:
            raise RuntimeError("reset the environment first")
        return self._obs

    @property
    def controller_seed(self) -> int:
        """The seed ``simulate`` resets its controller with in this episode's run."""
        if self._loop is None:
            raise RuntimeError("reset the environment first")
        return self._loop.controller_seed

    def result(self):
        """The episode so far as ``simulate``'s :class:`~hybrid_drive.sim.RunResult`."""
        if self._loop is None:
            raise RuntimeError("reset the environment first")
        return self._loop.result()

    def render(self):
        """The frame of the tick last observed, (H, W, 3) RGB uint8 (None without a
        render mode)."""
        if self.render_mode is None or self._loop is None:
            return None
        if self.render_view == "top":
            return top_view(self._loop.scene, self.vehicle)
        return np.ascontiguousarray(self._camera_images()[1][:, :, ::-1])

    # --- pieces -------------------------------------------------------------------------------
    def _observe(self) -> None:
        """Begin the next tick of the run (what the next observation is made of)."""
        self._obs = self._loop.observe()
        # the truth only the state observation reads (after a run's last tick it is gone)
        self._truth = self._loop.truth() if self.observation_mode == "state" else None
        self._images = None
        self._new_map = True

    def _camera_images(self) -> np.ndarray:
        if self._images is None:
            images = self._loop.images
            self._images = images if images is not None \
                else self._cameras.render(self._loop.scene)
        return self._images

    def _observation(self) -> np.ndarray:
        mode = self.observation_mode
        if mode == "cameras":
            return self._camera_images()
        if mode == "state":
            truth = self._truth
            cmap = self._obs.cmap
            onehot = [0.0] * 4
            onehot[int(cmap.intention)] = 1.0
            e = truth["lateral_error"]
            d_o = cmap.d_o
            return np.array([e if math.isfinite(e) else 0.0, truth["heading_error"],
                             truth["curvature"], cmap.speed, cmap.yaw_rate, cmap.steer,
                             truth["lat_accel"], d_o if math.isfinite(d_o) else 0.0, *onehot],
                            dtype=np.float32)
        if self._new_map:
            self._history.push(self._obs.cmap)
            self._new_map = False
        sequence = self._history.sequence()
        if sequence is None:
            sequence = np.zeros(self.observation_space.shape[-2:] if mode == "map-sequence"
                                else (1, self.observation_space.shape[0]), np.float32)
        return sequence[-1].copy() if mode == "map" else sequence

    def _reward(self, row: dict) -> float:
        w = self.reward_weights
        e = row["lateral_error"]
        e = e if math.isfinite(e) else 0.0
        jerk = rate = 0.0
        if self._previous is not None:
            jerk = (row["lat_accel"] - self._previous[0]) / self.dt
            rate = (row["steer"] - self._previous[1]) / self.dt
        self._previous = (row["lat_accel"], row["steer"])
        return -self.dt * (w.track * e * e + w.jerk * jerk * jerk + w.steer_rate * rate * rate)

    def _info(self, **extra) -> dict[str, Any]:
        cmap, obs = self._obs.cmap, self._obs
        return {"t": obs.t, "intention": Intention(cmap.intention).name, "d_o": cmap.d_o,
                "perception_age_s": obs.perception_age_s, **extra}
