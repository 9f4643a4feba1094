"""The paper's LSTM steering policy (sec. III-B, table "Parameters of recurrent neural network
with LSTM block") and its controller ``lstm``.

Network, exactly the table: a Dense layer from the cognitive map C^t to 16 (linear,
R^t = W C^t + b, eq. of sec. III-B), three LSTM layers of 64 (the first two return their
sequences, the last only its last step), a Dense layer to the steering angle S_a; input
sequences of 20 cognitive maps (one a control tick, 1 s).

C^t (documented choice of its entries and scaling, :func:`features`): the six lateral distances
of the three cameras X_m, X_l, X_r (a lane that does not exist enters as 0 with a flag), V_a,
the three obstacle distances (clipped at 100 m), D_i one-hot (4), V_states (speed, yaw rate,
steering angle), D_o and the road curvature: 21 numbers, normalised with the training set's
mean and standard deviation, which are saved with the weights (buffers of the module).

In the loop the controller keeps a ring buffer of the last 20 maps and runs the sequence mode
on it each tick, so its output is by construction the sequence mode's (a stateful mode that
carries the hidden state from tick to tick is faster but sees more than 20 maps; docs/lstm.md
quotes the measured difference).
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np
import torch
from torch import nn

from hybrid_drive.types import CognitiveMap, ControlObservation, SteeringCommand
from hybrid_drive.yaw_gain import FeltYawGain

SEQUENCE_LENGTH = 20
FEATURES = ("d_m_left", "d_m_right", "d_l_left", "d_l_right", "d_r_left", "d_r_right",
            "heading", "o_c", "o_l", "o_r", "stay", "change_left", "change_right", "brake_stay",
            "speed", "yaw_rate", "steer", "d_o", "curvature", "left_lane", "right_lane")
N_FEATURES = len(FEATURES)
D_O_FEATURE = FEATURES.index("d_o")
OBSTACLE_CLIP_M = 100.0
#: Default weights, produced by ``hybrid-drive train policy`` (docs/lstm.md has the command).
DEFAULT_WEIGHTS = Path(__file__).parent / "weights" / "lstm_policy.pt"


class PolicyError(ValueError):
    """Weights or inputs the policy cannot use; the message says what is wrong."""


def features(cmap: CognitiveMap) -> np.ndarray:
    """The (21,) vector C^t of one cognitive map (see the module docstring)."""
    left = math.isfinite(cmap.d_l_left) and math.isfinite(cmap.d_l_right)
    right = math.isfinite(cmap.d_r_left) and math.isfinite(cmap.d_r_right)
    onehot = [0.0] * 4
    onehot[int(cmap.intention)] = 1.0

    def clip(o: float) -> float:
        return OBSTACLE_CLIP_M if not o <= OBSTACLE_CLIP_M else max(o, 0.0)

    return np.array([
        cmap.d_m_left, cmap.d_m_right,
        cmap.d_l_left if left else 0.0, cmap.d_l_right if left else 0.0,
        cmap.d_r_left if right else 0.0, cmap.d_r_right if right else 0.0,
        cmap.heading, clip(cmap.o_c), clip(cmap.o_l), clip(cmap.o_r), *onehot,
        cmap.speed, cmap.yaw_rate, cmap.steer, cmap.d_o, cmap.curvature,
        float(left), float(right)], dtype=np.float32)


class LSTMPolicy(nn.Module):
    """Dense(21 -> 16), 3 x LSTM(64), Dense(64 -> 1); inputs normalised inside.

    Parameters
    ----------
    mean, std : numpy.ndarray, optional
        (21,) normalisation statistics of the training set (zeros / ones if not given).
    """

    def __init__(self, mean: np.ndarray | None = None, std: np.ndarray | None = None) -> None:
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(
            np.zeros(N_FEATURES) if mean is None else mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(
            np.ones(N_FEATURES) if std is None else std, dtype=torch.float32))
        self.dense_in = nn.Linear(N_FEATURES, 16)
        self.lstm = nn.LSTM(16, 64, num_layers=3, batch_first=True)
        self.dense_out = nn.Linear(64, 1)

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        """Steering angle S_a [rad] of sequences ``c`` (batch, 20, 21) -> (batch,)."""
        r = self.dense_in((c - self.mean) / self.std)
        h, _ = self.lstm(r)
        return self.dense_out(h[:, -1]).squeeze(-1)


def load_policy(path: Path | None = None) -> LSTMPolicy:
    """Load weights saved by training (``torch.save`` of a state dict, read with
    ``weights_only=True``: no code from the file runs).

    Raises
    ------
    PolicyError
        Missing, unreadable, or for another network (input size, layers), or without the
        normalisation statistics.
    """
    path = Path(path or DEFAULT_WEIGHTS)
    if not path.is_file():
        raise PolicyError(f"policy weights {path} not found (train them with "
                          f"'hybrid-drive train policy --out {path}')")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a corrupt file
        raise PolicyError(f"policy weights {path} cannot be read: {exc}") from None
    if not isinstance(state, dict) or "mean" not in state or "std" not in state:
        raise PolicyError(f"policy weights {path} lack the normalisation statistics")
    policy = LSTMPolicy()
    try:
        policy.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "mismatch"
        raise PolicyError(f"policy weights {path} are for another network: {first}") from None
    std = policy.std.numpy()
    if not (np.isfinite(policy.mean.numpy()).all() and np.isfinite(std).all()
            and (std > 0).all()):
        raise PolicyError(f"policy weights {path} hold invalid normalisation statistics")
    return policy.eval()


class MapHistory:
    """The last ``length`` cognitive maps as the LSTM sees them, as :func:`features` vectors.

    A map with NaN in it (no reading) is not kept: the last valid map is repeated instead;
    before the first valid map the history is empty; a history shorter than ``length`` is
    padded with its first map. The ``lstm`` controller and the Gymnasium environment's
    ``map`` / ``map-sequence`` observations (:mod:`hybrid_drive.envs`) read the same history.
    """

    def __init__(self, length: int = SEQUENCE_LENGTH) -> None:
        self.length = length
        self.reset()

    def reset(self) -> None:
        """Forget every map."""
        self._buffer: deque[np.ndarray] = deque(maxlen=self.length)

    def push(self, cmap: CognitiveMap) -> bool:
        """Add this tick's map; False when it had NaN in it (the last valid one repeated, or
        nothing kept before the first valid one)."""
        c = features(cmap)
        if np.isfinite(c).all():
            self._buffer.append(c)
            return True
        if self._buffer:
            self._buffer.append(self._buffer[-1])
        return False

    def sequence(self) -> np.ndarray | None:
        """(length, 21) float32, oldest first; None before the first valid map."""
        if not self._buffer:
            return None
        while len(self._buffer) < self.length:  # start: pad with the first map
            self._buffer.appendleft(self._buffer[0])
        return np.stack(self._buffer)


class LSTMController:
    """The learned steering controller ``lstm`` (ring buffer of the last 20 maps).

    Parameters
    ----------
    policy : LSTMPolicy
    vehicle : VehicleParams
        For the steering limit and the wheelbase.
    adapt_to_car : bool
        Steer this car as the kinematic bicycle the policy learnt on: the steering angle of
        the map is read as the kinematic car's angle of the same yaw rate, and the policy's
        command mapped back, through the car's felt yaw-rate gain and steering centre
        (:class:`~hybrid_drive.yaw_gain.FeltYawGain`, the driver model's adaptation; Notes).

    Notes
    -----
    A map with NaN in it (no reading) is not fed to the network: the last valid map is
    repeated and the command is flagged ``status`` 1; before the buffer has one valid map the
    current steering angle is held, flagged the same way. The network runs on one torch thread
    (at batch 1 more threads cost more than they give); the process's thread count is set back
    after each step (0.25 us a switch), so a perception network beside it keeps its threads.

    The policy was trained on drives of the kinematic bicycle. On an understeering car (the
    tyre plants yaw at 0.6-0.7 of its rate at 80 km/h) its curve steering is short by that
    ratio and its feedback too weak; a misaligned steering (0.5 degree) is a constant error it
    has never seen. With ``adapt_to_car`` the policy steers the car as a driver who adapts to
    the controlled element does (McRuer & Jex's crossover model): it sees the angle
    atan(g tan(delta - c)) and its command u becomes c + atan(tan(u) / g), with g and c the
    gain and centre felt so far. On the kinematic car g stays near 1 and c near 0.
    """

    name = "lstm"

    def __init__(self, policy: LSTMPolicy, vehicle, adapt_to_car: bool = True) -> None:
        self.policy = policy
        self.vehicle = vehicle
        #: The car's felt yaw-rate gain and steering centre; None: no adaptation.
        self.felt = FeltYawGain(vehicle.wheelbase_m) if adapt_to_car else None
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Empty the buffer (and forget the car)."""
        self._history = MapHistory()
        if self.felt is not None:
            self.felt.reset()

    @torch.inference_mode()
    def step(self, obs: ControlObservation) -> SteeringCommand:
        """Steering angle from the last 20 cognitive maps."""
        cmap = obs.cmap
        if self.felt is not None:
            self.felt.update(obs)
            cmap = self.felt.kinematic_map(cmap)
        status = 0 if self._history.push(cmap) else 1
        sequence = self._history.sequence()
        if sequence is None:
            return SteeringCommand(obs.steer, self.name, {"status": 1})
        x = torch.from_numpy(sequence)[None]
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            u = float(self.policy(x)[0])
        finally:
            torch.set_num_threads(threads)
        if self.felt is not None:
            u = self.felt.from_kinematic(u)
        lim = self.vehicle.max_steer_rad
        return SteeringCommand(min(max(u, -lim), lim), self.name, {"status": status})
