"""One closed-loop run from names: what ``simulate``, ``compare`` and ``demo`` share.

:func:`run_by_name` loads the scenario, builds the controller (with the fault plan for the
arbiter), the perception mode, the lane filter and runs :func:`~hybrid_drive.sim.simulate`.
Every bad name or value raises ``ValueError`` with a message that names it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field


def make_estimator(name: str | None, perception, vehicle):
    """The lane-state filter by name (``kf`` or ``none``); the default is ``kf`` for noisy and
    cnn perception, ``none`` otherwise.

    Raises
    ------
    ValueError
        ``kf`` with the camera-less ``state`` perception, or an unknown name.
    """
    if name is None:
        name = "kf" if perception.name in ("noisy", "cnn") else "none"
    if name == "none":
        return None
    if name != "kf":
        raise ValueError(f"unknown estimator {name!r} (available: kf, none)")
    if perception.name == "state":
        raise ValueError("--estimator kf needs camera perception (truth, noisy or cnn); "
                         "--perception state has no labels to filter")
    from .estimators import LaneFilterSettings, LaneKalmanFilter

    settings = LaneFilterSettings()
    if perception.name == "cnn":  # the network's own measured pixel error as R
        from .models.perception_cnn import validation_pixel_sigma

        settings = LaneFilterSettings(pixel_sigma_px=validation_pixel_sigma(perception.model))
    return LaneKalmanFilter(perception.rig, vehicle.wheelbase_m, vehicle.cg_to_rear_m,
                            settings)


@dataclass(frozen=True)
class RunRequest:
    """A run by names.

    Attributes
    ----------
    scenario : str or Scenario
        Built-in name, a ``.toml`` / ``.json`` file, or a scenario itself (a sweep's variant).
    controller : str
        Registered controller name.
    seed : int
    perception : str
        ``state``, ``truth``, ``noisy`` or ``cnn``.
    estimator : str or None
        ``kf``, ``none`` or None (the default of the perception mode).
    faults : str
        A ``--faults`` spec (empty: none).
    perception_options : dict
        ``make_perception`` options (``cnn``: weights, scene class, condition; ``noisy``:
        noise).
    driver : dict
        :class:`~hybrid_drive.sim.driver.DriverParams` fields set on the driver model (the
        ``driver`` controller and the driver reference); empty: the seed's driver as drawn.
    """

    scenario: object
    controller: str
    seed: int = 0
    perception: str = "truth"
    estimator: str | None = None
    faults: str = ""
    perception_options: dict = field(default_factory=dict)
    driver: dict = field(default_factory=dict)


@dataclass
class Run:
    """A finished run and what built it (for the outputs)."""

    request: RunRequest
    result: object
    controller: object
    perception: object
    estimator: object | None
    faults: object | None


def run_by_name(request: RunRequest) -> Run:
    """Build everything ``request`` names and simulate it.

    Raises
    ------
    ValueError
        A bad scenario, controller, perception, estimator or fault spec (the message names it).
    """
    from .controllers import ControllerContext, make_controller
    from .faults import FaultPlan, check_controller
    from .sim import Scenario, SimSettings, load_scenario, simulate
    from .sim.perception import make_perception

    scenario = (request.scenario if isinstance(request.scenario, Scenario)
                else load_scenario(request.scenario))
    settings = SimSettings()
    faults = FaultPlan.parse(request.faults) if request.faults else None
    if faults is not None:
        check_controller(faults.faults, request.controller)
    options = {"faults": faults} if faults is not None else {}
    if request.controller == "driver" and request.driver:
        options["driver_overrides"] = request.driver
    controller = make_controller(request.controller, ControllerContext(
        vehicle=settings.vehicle, control_dt_s=settings.control_dt_s, options=options))
    perception = make_perception(request.perception, vehicle=settings.vehicle,
                                 **request.perception_options)
    estimator = make_estimator(request.estimator, perception, settings.vehicle)
    result = simulate(scenario, controller, seed=request.seed, settings=settings,
                      perception=perception, estimator=estimator, faults=faults)
    return Run(request, result, controller, perception, estimator, faults)


def run_settings(run: Run) -> dict:
    """What ``settings.json`` records beyond the scenario and the simulation settings."""
    params = getattr(run.controller, "params", None)
    extra = {"controller_params": params} if dataclasses.is_dataclass(params) else {}
    arbiter = getattr(run.controller, "settings", None)
    if run.request.controller.startswith("arbiter") and dataclasses.is_dataclass(arbiter):
        extra["arbiter"] = arbiter
    perception = run.perception
    extra["perception"] = {"mode": perception.name, "calibration": perception.rig.to_dict(),
                           **{k: v for k, v in vars(perception).items()
                              if dataclasses.is_dataclass(v) and k not in ("rig", "vehicle")}}
    extra["estimator"] = ({"name": run.estimator.name, "settings": run.estimator.settings}
                          if run.estimator is not None else {"name": "none"})
    extra["faults"] = {"spec": run.request.faults,
                       "resolved": list(getattr(run.faults, "resolved", ()))}
    return extra
