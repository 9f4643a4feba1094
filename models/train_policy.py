"""``hybrid-drive train policy``: driving data from the driver model, then the LSTM trained on it.

Data (sec. V-B: the simulator "augments the data of driver behaviors"): the built-in scenarios
driven by human-like drivers, half sampled per run from the population
(:func:`~hybrid_drive.sim.driver.sample_driver`), half the nominal driver, each adapting to the
car's yaw-rate gain as the ``driver`` controller does, on the plants of ``plants`` in turn (the
kinematic bicycle by default), with noisy perception and the lane-state filter (the loop the
policy will drive in), seeds disjoint from the evaluation's (from 1000). Recovery data: in
``recovery_fraction`` of the runs an Ornstein-Uhlenbeck disturbance is added to the executed
steering while the label stays the driver's own command, so the data hold the driver's
corrections from states a clean demonstration never visits (a policy trained without it drifts:
docs/lstm.md quotes the measurement). Each tick gives C^t
(:func:`~hybrid_drive.models.lstm_policy.features`) and the driver's command; a sample is the
window of the 20 maps up to a tick (the first map repeated before the start, as in the loop).
The map's steering angle and the label are the kinematic car's angles of the same yaw rate,
through the driver's felt yaw-rate gain and steering centre
(:class:`~hybrid_drive.yaw_gain.FeltYawGain`): the policy learns the kinematic car wherever the
drives were, and steers another car through the same map
(:class:`~hybrid_drive.models.lstm_policy.LSTMController`, ``adapt_to_car``).

Training: Adam, mean squared error of the steering angle, validation on held-out runs each
epoch, early stopping, a checkpoint every epoch that ``--resume`` continues from, the seed of
everything, and the resolved settings, data summary and validation loss beside the weights.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from hybrid_drive._checks import require_int_at_least, require_positive
from hybrid_drive.sim.vehicle import VEHICLE_MODELS

from .fitting import fit
from .settings import POLICY_PLANTS, POLICY_RUNS
from .lstm_policy import D_O_FEATURE, N_FEATURES, SEQUENCE_LENGTH, LSTMPolicy, features

#: Scenarios the data come from (all built-ins).
TRAIN_SCENARIOS = ("paper-a", "paper-b", "paper-c", "paper-d", "paper-e", "paper-f",
                   "lane-keep-straight", "curved-highway", "iso3888-double-lane-change",
                   "nav-change-left", "nav-change-right")
_SEED_OFFSET = 1000


@dataclass(frozen=True)
class PolicyTrainSettings:
    """Settings of :func:`train_policy` (saved beside the weights).

    Attributes
    ----------
    runs_per_scenario : int
        Drives per scenario for training (each with its own sampled driver and seed).
    validation_runs_per_scenario : int
        Further drives per scenario held out for validation.
    sampled_driver_fraction : float
        Share of the runs driven by a driver sampled from the population; the others by the
        nominal driver (``DriverParams()``). The ``driver`` controller, and with it the DTW
        reference, is the seed's driver drawn from the same population.
    recovery_fraction : float
        Share of the runs with the steering disturbance (0 = clean demonstrations only).
    recovery_sigma_rad : float
        Stationary standard deviation of the disturbance [rad].
    recovery_time_s : float
        Its correlation time [s].
    plants : tuple of str
        Plants the drives are driven on, in turn (``plant.model`` values: kinematic, dynamic,
        nonlinear; a plant named twice gets twice the drives): the policy then learns the
        steering of an understeering car as well as the kinematic one's (its features carry
        the measured yaw rate and wheel angle, from which the car's response can be read).
        The default is the kinematic bicycle alone, the built-in scenarios' plant: policies
        trained on the tyre plants too held those plants but steered the kinematic car in
        long curves as an understeering one (docs/lstm.md).
    lane_change_weight : float
        Weight in the loss of a window whose last map has |D_o| above
        ``lane_change_offset_m`` (a lane change under way: about 12 % of the ticks) relative
        to the lane-keeping windows (1: every window alike).
    lane_change_offset_m : float
        That threshold on |D_o| [m].
    epochs, patience, batch_size : int
        Most epochs; epochs without improvement before stopping; windows per batch.
    learning_rate : float
    seed : int
    """

    runs_per_scenario: int = POLICY_RUNS
    validation_runs_per_scenario: int = 2
    sampled_driver_fraction: float = 0.5
    recovery_fraction: float = 0.5
    recovery_sigma_rad: float = 0.01
    recovery_time_s: float = 0.5
    plants: tuple = POLICY_PLANTS
    lane_change_weight: float = 1.0
    lane_change_offset_m: float = 0.5
    epochs: int = 12
    patience: int = 3
    batch_size: int = 256
    learning_rate: float = 2e-3
    seed: int = 0

    def __post_init__(self) -> None:
        require_int_at_least(self, ("runs_per_scenario", "validation_runs_per_scenario",
                                    "epochs", "patience", "batch_size"), 1, "train policy ")
        for name in ("recovery_fraction", "sampled_driver_fraction"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"train policy {name} must be in [0, 1], got {value!r}")
        require_positive(self, ("recovery_sigma_rad", "recovery_time_s", "learning_rate",
                                "lane_change_weight", "lane_change_offset_m"), "train policy ")
        require_int_at_least(self, ("seed",), 0, "train policy ")
        if not self.plants or any(p not in VEHICLE_MODELS for p in self.plants):
            raise ValueError(f"train policy plants must be some of {VEHICLE_MODELS}, got "
                             f"{self.plants!r}")
        object.__setattr__(self, "plants", tuple(self.plants))


class _Recorder:
    """Wraps the driver: records (C^t, the driver's command) and executes the command plus an
    Ornstein-Uhlenbeck disturbance (zero for a clean run)."""

    def __init__(self, driver, sigma: float, tau: float, dt: float, rng) -> None:
        self.driver, self.name = driver, "driver"
        self.sigma, self.a = sigma, math.exp(-dt / tau)
        self.rng = rng
        self.x: list[np.ndarray] = []
        self.y: list[float] = []

    def reset(self, seed: int | None = None) -> None:
        self.driver.reset(seed)
        self.noise = 0.0

    def step(self, obs):
        cmd = self.driver.step(obs)
        cmap, steer = obs.cmap, cmd.steer
        felt = self.driver.felt
        if felt is not None:  # the kinematic car's angles, as the policy steers (adapt_to_car)
            cmap, steer = felt.kinematic_map(cmap), felt.to_kinematic(steer)
        c = features(cmap)
        if np.isfinite(c).all() and math.isfinite(steer):
            self.x.append(c)
            self.y.append(steer)
        if self.sigma > 0:
            self.noise = self.a * self.noise + self.sigma * math.sqrt(1 - self.a ** 2) * float(
                self.rng.standard_normal())
            cmd.steer += self.noise
        return cmd


def drive_data(runs: int, seed_base: int, settings: PolicyTrainSettings, rng,
               progress=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """(C^t sequence (T, 21), the driver's commands (T,)) of ``runs`` drives per scenario."""
    from hybrid_drive.estimators import LaneKalmanFilter
    from hybrid_drive.sim import BUILTIN_SCENARIOS, NoisyPerception, SimSettings, simulate
    from hybrid_drive.sim.driver import DriverModel, DriverParams, sample_driver

    base = SimSettings()
    vp = base.vehicle
    out = []
    for k in range(runs):
        for i, name in enumerate(TRAIN_SCENARIOS):
            plant = settings.plants[(k + i) % len(settings.plants)]
            sim = replace(base, plant=replace(base.plant, model=plant))
            noisy = rng.random() < settings.recovery_fraction
            params = (sample_driver(rng) if rng.random() < settings.sampled_driver_fraction
                      else DriverParams())
            driver = DriverModel(vp.max_steer_rad, params, wheelbase_m=vp.wheelbase_m)
            recorder = _Recorder(driver, settings.recovery_sigma_rad if noisy else 0.0,
                                 settings.recovery_time_s, sim.control_dt_s, rng)
            perception = NoisyPerception()
            kf = LaneKalmanFilter.of(perception.rig, vp)
            simulate(BUILTIN_SCENARIOS[name], recorder, seed=seed_base + k, settings=sim,
                     perception=perception, estimator=kf)
            if recorder.x:
                out.append((np.stack(recorder.x), np.array(recorder.y, dtype=np.float32)))
            if progress is not None:
                progress.update(1)
    return out


def windows(runs: list[tuple[np.ndarray, np.ndarray]]) -> tuple[torch.Tensor, torch.Tensor]:
    """Every 20-map window of every run (start padded with the first map) and its label."""
    xs, ys = [], []
    for x, y in runs:
        padded = np.concatenate([np.repeat(x[:1], SEQUENCE_LENGTH - 1, axis=0), x])
        idx = np.arange(len(x))[:, None] + np.arange(SEQUENCE_LENGTH)[None, :]
        xs.append(padded[idx])
        ys.append(y)
    return torch.from_numpy(np.concatenate(xs)), torch.from_numpy(np.concatenate(ys))


def sample_weights(x: torch.Tensor, settings: PolicyTrainSettings) -> torch.Tensor:
    """Loss weight of each window (batch, 20, 21): ``lane_change_weight`` where the last map's
    |D_o| exceeds ``lane_change_offset_m``, else 1."""
    changing = x[:, -1, D_O_FEATURE].abs() > settings.lane_change_offset_m
    return torch.where(changing, settings.lane_change_weight, 1.0).to(torch.float32)


def train_policy(out: Path, settings: PolicyTrainSettings, resume: bool = False,
                 progress: bool = True) -> dict:
    """Collect the data, train, and write ``out`` (state dict), ``out.json`` (settings and
    results) and the checkpoint ``out.ckpt`` (deleted at the end).

    Returns
    -------
    dict
        The content of ``out.json``.
    """
    from tqdm import tqdm

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ckpt_path = out.with_suffix(out.suffix + ".ckpt")
    torch.manual_seed(settings.seed)
    rng = np.random.default_rng(settings.seed)
    t0 = time.perf_counter()
    n_runs = (settings.runs_per_scenario + settings.validation_runs_per_scenario) * len(
        TRAIN_SCENARIOS)
    with tqdm(total=n_runs, desc="driving data", unit="run", disable=not progress) as bar:
        train_runs = drive_data(settings.runs_per_scenario, _SEED_OFFSET + settings.seed * 100,
                                settings, rng, bar)
        val_runs = drive_data(settings.validation_runs_per_scenario,
                              _SEED_OFFSET + settings.seed * 100 + 50, settings, rng, bar)
    x_train, y_train = windows(train_runs)
    x_val, y_val = windows(val_runs)
    flat = x_train[:, -1].numpy()
    mean = flat.mean(axis=0)
    std = np.maximum(flat.std(axis=0), 1e-3)
    model = LSTMPolicy(mean, std)
    optimiser = torch.optim.Adam(model.parameters(), lr=settings.learning_rate)
    scale = 0.05  # rad: the loss is in units of this steering angle

    w_train = sample_weights(x_train, settings)

    def train_step(batch: torch.Tensor, generator: torch.Generator) -> float:
        w = w_train[batch]
        err = ((model(x_train[batch]) - y_train[batch]) / scale) ** 2
        loss = torch.sum(w * err) / torch.sum(w)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        return float(loss.detach())

    def validate() -> dict:
        return {"val_loss": float(torch.mean(((model(x_val) - y_val) / scale) ** 2))}

    result = fit(model, optimiser, train_step, len(x_train), validate, epochs=settings.epochs,
                 batch_size=settings.batch_size, patience=settings.patience, seed=settings.seed,
                 checkpoint=ckpt_path, resume=resume, progress=progress)
    best_state, best, history = result.best_state, result.best_loss, result.history
    tmp = out.with_name(f".{out.name}.tmp")
    torch.save(best_state, tmp)
    os.replace(tmp, out)
    report = {"settings": asdict(settings), "features": N_FEATURES,
              "sequence_length": SEQUENCE_LENGTH, "train_windows": len(x_train),
              "validation_windows": len(x_val), "best_validation_loss": best,
              "loss_unit": f"({scale} rad)^2", "history": history,
              "wall_time_s": time.perf_counter() - t0, "torch": torch.__version__}
    meta = out.with_suffix(".json")
    meta.write_text(json.dumps(report, indent=2) + "\n")
    ckpt_path.unlink(missing_ok=True)
    return report
