"""The built-in controllers and perception modes, registered in one place, and the factories
that build them by name.

``--controller NAME`` and ``--perception NAME`` pick from here. Each factory reads its settings
from the run's :class:`~hybrid_drive.config.RunConfig` (through :class:`ControllerContext`) and
imports its heavy dependencies (torch, CasADi, OSQP, python-control) only when it builds, so
listing the names stays light. This module sits above everything it builds: the controllers,
the simulator and the networks import nothing from here, so the dependencies point one way
(docs/design.md, "Layering").

A plug-in registers a controller of its own with :func:`register`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from .config import RunConfig
from .controllers import POLICY_PREFIX, SteeringController
from .vehicle_params import VehicleParams


@dataclass(frozen=True)
class ControllerContext:
    """What a factory may know when it builds a controller.

    Attributes
    ----------
    vehicle : VehicleParams
        The car to be controlled (limits, wheelbase); the configuration's by default.
    control_dt_s : float
        Control period [s].
    config : RunConfig
        The run's settings (each controller reads its own section).
    faults : FaultPlan or None
        The run's fault plan (the arbiter injects the policy and NMPC faults).
    """

    vehicle: VehicleParams | None = None
    control_dt_s: float | None = None
    config: RunConfig = field(default_factory=RunConfig)
    faults: object | None = None

    def __post_init__(self) -> None:
        if self.vehicle is None:
            object.__setattr__(self, "vehicle", self.config.vehicle)
        if self.control_dt_s is None:
            object.__setattr__(self, "control_dt_s", self.config.sim.control_dt_s)


ControllerFactory = Callable[[ControllerContext], SteeringController]


class UnknownControllerError(ValueError):
    """No controller of that name is registered."""


def _driver(ctx: ControllerContext):
    from .sim.driver import DriverModel

    return DriverModel(ctx.vehicle.max_steer_rad, None, ctx.config.driver_overrides,
                       wheelbase_m=ctx.vehicle.wheelbase_m)


def _driver_nominal(ctx: ControllerContext):
    """The nominal driver without motor noise, the same at every seed: the population's typical
    driver as a deterministic controller. Against the ``driver`` reference (the seed's own
    driver, with its motor noise) it measures how close any controller that does not know that
    driver can come in DTW and Frechet distance."""
    from .sim.driver import DriverModel, DriverParams

    return DriverModel(ctx.vehicle.max_steer_rad, DriverParams(noise_radps=0.0),
                       wheelbase_m=ctx.vehicle.wheelbase_m)


def _nmpc(ctx: ControllerContext):
    from .planners.nmpc import NonlinearMPC

    return NonlinearMPC(ctx.vehicle, ctx.control_dt_s, ctx.config.nmpc)


def _lmpc(ctx: ControllerContext):
    from .planners.lmpc import LinearMPC

    return LinearMPC(ctx.vehicle, ctx.control_dt_s, ctx.config.lmpc)


def _lqr(ctx: ControllerContext):
    from .planners.lqr import LQR

    return LQR(ctx.vehicle, ctx.control_dt_s, ctx.config.lqr)


def _deepdriving(ctx: ControllerContext):
    from .planners.deepdriving import DeepDrivingRule

    return DeepDrivingRule(ctx.vehicle, ctx.control_dt_s)


def _lstm(ctx: ControllerContext):
    from .models.lstm_policy import LSTMController, load_policy

    policy = ctx.config.policy
    weights = None if policy.weights is None else Path(policy.weights)
    return LSTMController(load_policy(weights), ctx.vehicle, policy.adapt_to_car)


def _arbiter(mode: str) -> ControllerFactory:
    def build(ctx: ControllerContext):
        from .arbiter import make_arbiter

        learned = ctx.config.arbiter.learned
        return make_arbiter(_lstm(ctx) if learned == "lstm" else make_controller(learned, ctx),
                            ctx.vehicle, ctx.control_dt_s,
                            replace(ctx.config.arbiter, mode=mode), ctx.config.nmpc, ctx.faults)

    build.__doc__ = (f"The arbiter in its {mode!r} mode; its learned side is "
                     f"``arbiter.learned`` (the LSTM by default).")
    return build


_REGISTRY: dict[str, ControllerFactory] = {
    "driver": _driver,
    "driver-nominal": _driver_nominal,
    "deepdriving": _deepdriving,
    "lqr": _lqr,
    "lmpc": _lmpc,
    "nmpc": _nmpc,
    "lstm": _lstm,
    "arbiter": _arbiter("simplex"),
    "arbiter-learned-only": _arbiter("learned-only"),
    "arbiter-mpc-only": _arbiter("mpc-only"),
}


def register(name: str) -> Callable[[ControllerFactory], ControllerFactory]:
    """Decorator: register a controller factory of a plug-in under ``name``."""

    def wrap(factory: ControllerFactory) -> ControllerFactory:
        if name in _REGISTRY:
            raise ValueError(f"controller {name!r} is already registered")
        _REGISTRY[name] = factory
        return factory

    return wrap


def controller_names() -> list[str]:
    """Names of all registered controllers, sorted (``policy:FILE`` besides them)."""
    return sorted(_REGISTRY)


def check_controller_name(name: str) -> None:
    """Check that ``name`` is a registered controller or a usable ``policy:FILE`` (the file
    is loaded and run once: :class:`~hybrid_drive.models.external_policy.FilePolicy`).

    Raises
    ------
    UnknownControllerError
        An unknown name.
    ValueError
        A policy file that cannot be used (the message names the problem).
    """
    if name.startswith(POLICY_PREFIX):
        from .models.external_policy import load_policy_controller

        load_policy_controller(name)
    elif name not in _REGISTRY:
        raise UnknownControllerError(
            f"unknown controller {name!r} (available: {', '.join(sorted(_REGISTRY))}, "
            f"or policy:FILE)")


def make_controller(name: str, context: ControllerContext | None = None) -> SteeringController:
    """Build the controller registered as ``name``, or the policy of ``policy:FILE``.

    Raises
    ------
    UnknownControllerError
        If no controller has that name.
    ValueError
        A policy file that cannot be used.
    """
    if name.startswith(POLICY_PREFIX):
        from .models.external_policy import load_policy_controller

        return load_policy_controller(name)
    check_controller_name(name)
    return _REGISTRY[name](context or ControllerContext())


#: Perception modes: the car's own state (no cameras), exact labels of the scene, labels with
#: the noise model's errors, rendered cameras through the network.
PERCEPTION_MODES = ("state", "truth", "noisy", "cnn")


def make_perception(name: str, config: RunConfig | None = None, rig=None):
    """Build a perception mode by name from the run's settings (``vehicle``, ``labels``,
    ``noise``, ``cnn``).

    Raises
    ------
    ValueError
        An unknown name (or, for ``cnn``, weights that do not load).
    """
    from .camera import CameraRig
    from .sim.perception import NoisyPerception, StatePerception, TruthPerception

    config = config or RunConfig()
    rig = rig or CameraRig()
    if name == "cnn":
        from .models.cnn_perception import CNNPerception

        return CNNPerception(rig, config.cnn)
    if name == "state":
        return StatePerception(config.vehicle, rig)
    if name == "truth":
        return TruthPerception(rig, config.labels)
    if name == "noisy":
        return NoisyPerception(rig, config.noise, config.labels)
    raise ValueError(f"unknown perception mode {name!r}; choose one of "
                     f"{', '.join(PERCEPTION_MODES)}")
