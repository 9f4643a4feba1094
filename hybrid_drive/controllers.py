"""One interface for every steering controller, and the registry that builds them by name.

Every controller (driver model, DeepDriving rule, LQR, linear MPC, NMPC, LSTM, arbiter) is a
:class:`SteeringController`: ``reset(seed)`` before a run, ``step(obs)`` once per control tick.
``--controller NAME`` on the command line picks one from :data:`_REGISTRY` through
:func:`make_controller`. Factories import their heavy dependencies (torch, casadi) lazily, so the
registry itself stays light.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Protocol, runtime_checkable

from .types import ControlObservation, SteeringCommand

if TYPE_CHECKING:
    from .sim.vehicle import VehicleParams


def default_vehicle() -> VehicleParams:
    """The default car (VehicleParams()), imported late: sim imports this module."""
    from .sim.vehicle import VehicleParams  # here, not above: sim imports this module

    return VehicleParams()


@runtime_checkable
class SteeringController(Protocol):
    """The shape of every steering controller (DESIGN.md)."""

    name: str

    def reset(self, seed: int | None = None) -> None:
        """Forget all state; ``seed`` fixes any randomness of the next run."""

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """The steering command for this tick; reads only ``obs``, never the simulator."""


@dataclass(frozen=True)
class ControllerContext:
    """What a factory may know when it builds a controller.

    Attributes
    ----------
    vehicle : VehicleParams
        Parameters of the car to be controlled (limits, wheelbase).
    control_dt_s : float
        Control period [s].
    options : dict
        Controller-specific options (e.g. fixed driver parameters).
    """

    vehicle: VehicleParams = field(default_factory=default_vehicle)
    control_dt_s: float = 0.05
    options: dict = field(default_factory=dict)


ControllerFactory = Callable[[ControllerContext], SteeringController]
_REGISTRY: dict[str, ControllerFactory] = {}


class UnknownControllerError(ValueError):
    """No controller of that name is registered."""


def register(name: str) -> Callable[[ControllerFactory], ControllerFactory]:
    """Decorator: register ``factory`` under ``name``."""

    def wrap(factory: ControllerFactory) -> ControllerFactory:
        if name in _REGISTRY:
            raise ValueError(f"controller {name!r} is already registered")
        _REGISTRY[name] = factory
        return factory

    return wrap


def controller_names() -> list[str]:
    """Names of all registered controllers, sorted."""
    _load_builtin()
    return sorted(_REGISTRY)


def make_controller(name: str, context: ControllerContext | None = None) -> SteeringController:
    """Build the controller registered as ``name``.

    Raises
    ------
    UnknownControllerError
        If no controller has that name.
    """
    _load_builtin()
    if name not in _REGISTRY:
        raise UnknownControllerError(
            f"unknown controller {name!r} (available: {', '.join(sorted(_REGISTRY))})")
    return _REGISTRY[name](context or ControllerContext())


def _load_builtin() -> None:
    """Import the modules that register the built-in controllers (light imports only)."""
    from . import arbiter  # noqa: F401  (registers arbiter, arbiter-learned-only, -mpc-only)
    from .models import registry as _models  # noqa: F401  (registers lstm)
    from .planners import registry  # noqa: F401  (registers nmpc, lmpc, lqr, deepdriving)
    from .sim import driver  # noqa: F401  (registers "driver")
