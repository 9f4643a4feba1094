"""One closed-loop run from names: what ``simulate``, ``compare``, ``demo`` and ``sweep`` share.

This is the run's composition: :func:`run_by_name` loads the scenario and, from the run's
:class:`~hybrid_drive.config.RunConfig`, builds the controller (with the fault plan for the
arbiter), the perception mode, the lane filter and the car-side
:class:`~hybrid_drive.pipeline.Pipeline` with its obstacle tracker, and hands them to
:func:`~hybrid_drive.sim.simulate`. The simulator itself builds none of them.
Every bad name or value raises ``ValueError`` with a message that names it.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

from .config import RunConfig


def single_threaded() -> None:
    """One thread per worker for BLAS and torch: workers share the cores, and a thread count
    must not change a result. Call before torch is imported (Ray sets it for its tasks)."""
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(name, "1")


def make_estimator(name: str | None, perception, config: RunConfig | None = None):
    """The lane-state filter by name (``kf`` or ``none``); the default is ``kf`` for noisy and
    cnn perception, ``none`` otherwise. Its settings are ``config.kf``; with ``cnn``
    perception the pixel error it assumes is the network's own validation error unless
    ``kf.pixel_sigma_px`` is set, and on a network whose anchors are on the tangent lines
    (weights trained before the paint anchors) its side-slip state is off unless
    ``kf.q_slip_rad`` is set: in a curve such a network reads the heading with a bias (about
    0.02 rad in curved-highway's R 250 m curve), which that state takes up as side slip
    instead of correcting the heading, and the LSTM then drifted across the lane line there
    (docs/lane-filter.md, "Side slip"). A network on the paint reads the curve's heading
    without that bias and keeps the state, which a tyre car's side slip needs.

    Raises
    ------
    ValueError
        ``kf`` with the camera-less ``state`` perception, or an unknown name.
    """
    config = config or RunConfig()
    if name is None:
        name = "kf" if perception.name in ("noisy", "cnn") else "none"
    if name == "none":
        return None
    if name != "kf":
        raise ValueError(f"unknown estimator {name!r} (available: kf, none)")
    if perception.name == "state":
        raise ValueError("--estimator kf needs camera perception (truth, noisy or cnn); "
                         "--perception state has no labels to filter")
    from .estimators import LaneKalmanFilter

    settings = config.kf
    if perception.renders:
        from .models.perception_cnn import validation_pixel_sigma

        # the network's own defaults, each yielding to a key the user set
        own = {"pixel_sigma_px": lambda: validation_pixel_sigma(perception.model)}
        if not perception.model.uses_curvature:
            own["q_slip_rad"] = lambda: 0.0
        settings = dataclasses.replace(settings, **{
            key: value() for key, value in own.items() if f"kf.{key}" not in config.explicit})
    return LaneKalmanFilter.of(perception.rig, config.vehicle, settings)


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
    config : RunConfig
        Every setting of the run (:mod:`hybrid_drive.config`).
    """

    scenario: object
    controller: str
    seed: int = 0
    perception: str = "truth"
    estimator: str | None = None
    faults: str = ""
    config: RunConfig = field(default_factory=RunConfig)


@dataclass
class Run:
    """A finished run and what built it (for the outputs)."""

    request: RunRequest
    result: object
    controller: object
    perception: object
    estimator: object | None
    faults: object | None


@dataclass
class Composition:
    """Everything a run is built from, before it is simulated.

    Attributes
    ----------
    scenario : Scenario
    settings : SimSettings
        The configuration's simulation settings (with its vehicle and cognitive settings).
    controller : SteeringController
    perception : Perception
    estimator : LaneKalmanFilter or None
    pipeline : Pipeline
        The car-side pipeline around the controller, the filter and the obstacle tracker.
    faults : FaultPlan or None
    """

    scenario: object
    settings: object
    controller: object
    perception: object
    estimator: object | None
    pipeline: object
    faults: object | None


def compose(request: RunRequest, controller=None) -> Composition:
    """Build everything ``request`` names, from its configuration; ``controller``, when
    given, is used instead of the one ``request.controller`` names (the Gymnasium
    environment's agent).

    Raises
    ------
    ValueError
        A bad scenario, controller, perception, estimator or fault spec (the message names it).
    """
    from .faults import FaultPlan, check_controller
    from .pipeline import Pipeline
    from .registry import ControllerContext, make_controller, make_perception
    from .sim import Scenario, load_scenario
    from .tracking import ObstacleTracker

    config = request.config
    scenario = (request.scenario if isinstance(request.scenario, Scenario)
                else load_scenario(request.scenario))
    settings = config.sim
    faults = FaultPlan.parse(request.faults) if request.faults else None
    if faults is not None:
        check_controller(faults.faults, request.controller)
    if controller is None:
        controller = make_controller(request.controller, ControllerContext(config=config,
                                                                           faults=faults))
    perception = make_perception(request.perception, config)
    estimator = make_estimator(request.estimator, perception, config)
    pipeline = Pipeline(controller, settings.vehicle, perception.rig, settings.cognitive,
                        estimator, perception.model if perception.renders else None,
                        settings.control_dt_s, settings.hold_s,
                        tracker=ObstacleTracker(config.tracker))
    return Composition(scenario, settings, controller, perception, estimator, pipeline, faults)


def run_by_name(request: RunRequest) -> Run:
    """Build everything ``request`` names (:func:`compose`) and simulate it.

    Raises
    ------
    ValueError
        A bad scenario, controller, perception, estimator or fault spec (the message names it).
    """
    from .sim import simulate

    c = compose(request)
    result = simulate(c.scenario, seed=request.seed, settings=c.settings,
                      perception=c.perception, faults=c.faults, pipeline=c.pipeline)
    return Run(request, result, c.controller, c.perception, c.estimator, c.faults)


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
    extra["config"] = run.request.config.to_dict()
    return extra
