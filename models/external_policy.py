"""A steering policy from a file: ``--controller policy:FILE``.

A policy trained elsewhere (Stable-Baselines3, CleanRL, behaviour cloning through the Gymnasium
environment of :mod:`hybrid_drive.envs`) runs behind the one controller interface, alone or as
the arbiter's learned side (``--set arbiter.learned=policy:FILE``).

Files
-----
``FILE`` is a TorchScript file (``.pt`` / ``.ts``, ``torch.jit.save``) or an ONNX file
(``.onnx``) that maps one observation to the steering action; beside it, ``FILE`` with the
suffix ``.json``, a small JSON object:

``observation`` (required)
    ``map``: the cognitive map C^t, the (1, 21) float32 :func:`~.lstm_policy.features`
    vector; ``map-sequence``: the last 20 of them, (1, 20, 21), oldest first, as the paper's
    LSTM sees them (:class:`~.lstm_policy.MapHistory`). These are the environment's
    observation modes of the same names; its ``cameras`` and ``state`` modes have no
    controller-side equivalent (a controller never sees the simulator's state).
``action`` (default ``steer``)
    ``steer``: road-wheel angle [rad]; ``steer-rate``: its rate [rad/s], integrated over the
    control period from the last command.

The output has exactly one element. Loading runs no Python from the file: TorchScript and ONNX
Runtime execute only their own graphs. At load the policy is run once on the observation of a
car at rest in a 3.5 m lane: a wrong input size, an output that is not one number or is not
finite is a :class:`PolicyFileError`. At run time a NaN output is passed on as NaN (the
arbiter rejects it as ``learned_nan``; alone, the pipeline holds the present angle) and an
out-of-range one as it is (the arbiter rejects it as ``learned_out_of_range``; alone, the
car's actuator saturates).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_drive.controllers import POLICY_PREFIX
from hybrid_drive.types import CognitiveMap, ControlObservation, Intention, SteeringCommand

from .lstm_policy import SEQUENCE_LENGTH, MapHistory, features

#: Observation modes a file policy may read (the environment's controller-side ones).
OBSERVATIONS = ("map", "map-sequence")
ACTIONS = ("steer", "steer-rate")
_TORCHSCRIPT = (".pt", ".ts", ".pth")


class PolicyFileError(ValueError):
    """A policy file or its JSON that cannot be used; the message says what is wrong."""


@dataclass(frozen=True)
class PolicySpec:
    """The JSON beside a policy file.

    Attributes
    ----------
    observation : str
        ``map`` or ``map-sequence``.
    action : str
        ``steer`` [rad] or ``steer-rate`` [rad/s].
    """

    observation: str
    action: str = "steer"

    @property
    def shape(self) -> tuple[int, ...]:
        """The observation's shape, batch of one included."""
        return (1, 21) if self.observation == "map" else (1, SEQUENCE_LENGTH, 21)


def spec_path(path: Path) -> Path:
    """The JSON beside ``path``."""
    return path.with_suffix(".json")


def read_spec(path: Path) -> PolicySpec:
    """Read and check the JSON beside the policy file ``path``.

    Raises
    ------
    PolicyFileError
        Missing, not JSON, unknown keys or values.
    """
    where = spec_path(path)
    if not where.is_file():
        raise PolicyFileError(f"policy {path}: {where} not found (a JSON object naming the "
                              f"observation: {{\"observation\": \"map\"}})")
    try:
        data = json.loads(where.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyFileError(f"policy {path}: {where} is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise PolicyFileError(f"policy {path}: {where} must hold a JSON object")
    unknown = sorted(set(data) - {"observation", "action"})
    if unknown:
        raise PolicyFileError(f"policy {path}: {where} has unknown keys {unknown} "
                              f"(known: observation, action)")
    observation, action = data.get("observation"), data.get("action", "steer")
    if observation not in OBSERVATIONS:
        raise PolicyFileError(f"policy {path}: observation must be one of "
                              f"{', '.join(OBSERVATIONS)}, got {observation!r}")
    if action not in ACTIONS:
        raise PolicyFileError(f"policy {path}: action must be one of {', '.join(ACTIONS)}, "
                              f"got {action!r}")
    return PolicySpec(observation, action)


def _first_line(exc: Exception) -> str:
    """The first line of an error from a runtime (its messages run to many lines)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class _TorchScript:
    def __init__(self, path: Path) -> None:
        import torch

        self._torch = torch
        try:
            self._module = torch.jit.load(str(path), map_location="cpu").eval()
        except Exception as exc:  # torch raises several types for a file it cannot read
            raise PolicyFileError(f"policy {path} is not a TorchScript file: {_first_line(exc)}") \
                from None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        torch = self._torch
        with torch.inference_mode():
            out = self._module(torch.from_numpy(x))
        return np.asarray(out.detach().numpy() if hasattr(out, "detach") else out, dtype=float)


class _Onnx:
    def __init__(self, path: Path) -> None:
        from .export import onnx_session

        try:
            self._session = onnx_session(path, threads=1)
        except Exception as exc:  # onnxruntime raises its own types for a bad file
            raise PolicyFileError(f"policy {path} is not an ONNX file: {_first_line(exc)}") \
                from None
        inputs = self._session.get_inputs()
        if len(inputs) != 1:
            raise PolicyFileError(f"policy {path} must take one input, takes {len(inputs)}")
        self._input = inputs[0].name

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(self._session.run(None, {self._input: x})[0], dtype=float)


def _rest_map() -> CognitiveMap:
    """A car at rest in the middle of a 3.5 m lane with lanes both sides, nothing ahead."""
    return CognitiveMap(1.75, -1.75, 5.25, 1.75, -1.75, -5.25, 0.0, math.inf, math.inf,
                        math.inf, 0.0, Intention.STAY, 0.0, 0.0, 0.0, 0.0)


class FilePolicy:
    """A policy file and its JSON, loaded and checked (module docstring).

    Parameters
    ----------
    path : str or Path

    Raises
    ------
    PolicyFileError
        Any problem with the file, its JSON or its output on a test observation.
    """

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if not path.is_file():
            raise PolicyFileError(f"policy file {path} not found")
        self.path = path
        self.spec = read_spec(path)
        runner = _Onnx if path.suffix.lower() == ".onnx" else (
            _TorchScript if path.suffix.lower() in _TORCHSCRIPT else None)
        if runner is None:
            raise PolicyFileError(f"policy {path}: the suffix must be .onnx (ONNX) or one of "
                                  f"{', '.join(_TORCHSCRIPT)} (TorchScript)")
        self._run = runner(path)
        probe = np.broadcast_to(features(_rest_map()), self.spec.shape).astype(np.float32)
        try:
            u = self(probe)
        except PolicyFileError:
            raise
        except Exception as exc:  # a graph that cannot take this input
            raise PolicyFileError(f"policy {path} does not take its {self.spec.observation} "
                                  f"observation of shape {self.spec.shape}: "
                                  f"{_first_line(exc)}") from None
        if not math.isfinite(u):
            raise PolicyFileError(f"policy {path} gives {u} for a car at rest in its lane")

    def __call__(self, observation: np.ndarray) -> float:
        """The action for one observation of :attr:`spec`'s shape (float32)."""
        out = self._run(np.ascontiguousarray(observation, dtype=np.float32))
        if out.size != 1:
            raise PolicyFileError(f"policy {self.path} must output one number for its "
                                  f"{self.spec.observation} observation of shape "
                                  f"{tuple(np.shape(observation))}, gives shape "
                                  f"{tuple(out.shape)}")
        return float(out.reshape(-1)[0])


class FilePolicyController:
    """The controller ``policy:FILE``: a :class:`FilePolicy` on the cognitive maps.

    Parameters
    ----------
    policy : FilePolicy
    name : str
        The controller's name (``policy:FILE`` as given).

    Notes
    -----
    Before the first valid map the present steering angle is held (``status`` 1), as the
    ``lstm`` controller does; a map with NaN in it repeats the last valid one (``status`` 1).
    Diagnostics: ``status`` (0 ok, 1 no new map, 2 output not finite), ``policy_output``.
    """

    def __init__(self, policy: FilePolicy, name: str | None = None) -> None:
        self.policy = policy
        self.name = name or f"{POLICY_PREFIX}{policy.path}"
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the maps and the last command."""
        self._history = MapHistory()
        self._last: float | None = None

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """The file's action on this tick's observation."""
        status = 0 if self._history.push(obs.cmap) else 1
        sequence = self._history.sequence()
        if sequence is None:
            return SteeringCommand(obs.steer, self.name, {"status": 1})
        x = sequence[-1][None] if self.policy.spec.observation == "map" else sequence[None]
        out = self.policy(x)
        if self.policy.spec.action == "steer-rate":
            last = obs.steer if self._last is None else self._last
            u = last + out * obs.dt
        else:
            u = out
        if not math.isfinite(u):
            return SteeringCommand(math.nan, self.name, {"status": 2, "policy_output": out})
        self._last = u
        return SteeringCommand(u, self.name, {"status": status, "policy_output": out})


def load_policy_controller(name: str) -> FilePolicyController:
    """The controller for ``policy:FILE``.

    Raises
    ------
    PolicyFileError
        The name lacks a file, or the file cannot be used.
    """
    path = name.removeprefix(POLICY_PREFIX)
    if path == name or not path:
        raise PolicyFileError(f"controller {name!r}: give a file, policy:FILE")
    return FilePolicyController(FilePolicy(path), name)
