"""The sweep file: what a sweep runs, validated and expanded into one task per run.

A sweep file is TOML (or JSON with the same keys). Every key but ``scenarios`` and
``controllers`` is optional::

    name = "width-and-speed"              # default: the file's stem
    scenarios = ["paper-a", "my.toml"]    # built-in names or files (relative to this file)
    controllers = ["nmpc", "arbiter"]
    seeds = 3                             # seeds 0, 1, 2; or a list: [0, 7, 9]
    perception = "truth"                  # state | truth | noisy | cnn
    estimator = "kf"                      # kf | none; default: the perception mode's
    faults = ["", "policy-saturated"]     # --faults specs; "" is the run without faults
    reference = true                      # driver-model reference runs for DTW / Frechet

    [parameters]                          # each a list of values, or {from, to, steps}
    "road.lane_width_m" = [3.25, 3.5, 3.75]
    speed_kmh = { from = 30, to = 60, steps = 4 }
    "obstacles.distance_m" = [50, 100]
    "obstacles[1].reveal_time_s" = [[20, 26], 30]   # a window [earliest, latest] or a time
    "road.curvature_1pm" = [0, 0.002]
    "driver.reaction_delay_s" = [0.15, 0.3]
    "noise.line_sigma_px" = [1, 3, 5]                # needs perception = "noisy"

Parameters (:data:`PARAMETERS`; every combination of their values is run, the grid):

- ``road.lane_width_m``: the width of every lane [m];
- ``road.curvature_1pm``: the road's curvature [1/m, positive left]: every straight and arc
  segment becomes an arc of this curvature (0: a straight), clothoids still join their
  neighbours; obstacles stay at their distances along the road;
- ``speed_kmh``: the desired speed [km/h] (duration and road length stay the scenario's);
- ``obstacles.distance_m``, ``obstacles.reveal_time_s``, ``obstacles.speed_mps``: every
  obstacle of the scenario; ``obstacles[N].KEY``: obstacle N only;
- any run setting ``section.key`` of :mod:`hybrid_drive.config` (``nmpc.horizon_steps``,
  ``arbiter.emergency``, ``kf.q_curvature_per_m``, ``vehicle.mass_kg``, ``driver.k_far``,
  ``noise.line_sigma_px`` with ``perception = "noisy"``, ...; ``hybrid-drive config`` lists
  them), its values of the key's type.

The optional ``[config]`` table holds settings for every run, in the shape of a
``--config`` file (``[config.nmpc]`` ``horizon_steps = 30``); parameters override it.

Runs are ordered scenario, parameter combination, fault, controller, seed; each has an index
and a key (a hash of everything that defines it) that the result store and ``--resume`` use.
Every scenario variant is built and validated here, before anything runs, so a bad value is
reported with its key before the sweep starts.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..runs import RunRequest

SPEC_KEYS = ("name", "scenarios", "controllers", "seeds", "perception", "estimator", "faults",
             "reference", "parameters", "config")

#: Sweepable scenario parameters (``obstacles[N].KEY`` and every run setting besides).
PARAMETERS = {
    "road.lane_width_m": "width of every lane [m]",
    "road.curvature_1pm": "curvature of the road's straights and arcs [1/m, positive left]",
    "speed_kmh": "desired speed [km/h]",
    "obstacles.distance_m": "distance ahead of the car when the obstacle appears [m]",
    "obstacles.reveal_time_s": "time (or [earliest, latest] window) of appearance [s]",
    "obstacles.speed_mps": "obstacle speed [m/s]",
}

#: Most runs one sweep file may expand to.
MAX_RUNS = 1_000_000


class SpecError(ValueError):
    """An invalid sweep file; the message names the offending key and value."""


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep, as a worker receives it.

    Attributes
    ----------
    index : int
        Position in the sweep's expansion (the order of the module docstring).
    key : str
        Hash of everything that defines the run (hex, 16 characters).
    variant : str
        Scenario name with its parameter values, e.g. ``paper-a [speed_kmh=60]``.
    scenario_name : str
        The base scenario's name.
    parameters : dict
        The parameter values of this run, by key.
    request : RunRequest
        The run itself; its scenario is the variant, already built.
    reference : bool
        Also drive the driver model (no faults) for DTW and Frechet distance.
    """

    index: int
    key: str
    variant: str
    scenario_name: str
    parameters: dict
    request: RunRequest
    reference: bool = True


@dataclass
class SweepSpec:
    """A validated sweep file.

    Attributes
    ----------
    name : str
    scenarios : list of str
        As written (files resolved against the spec's folder).
    controllers : list of str
    seeds : list of int
    perception : str
    estimator : str or None
    faults : list of str
    reference : bool
    parameters : dict
        Key -> list of values.
    config : dict
        ``section.key`` -> value: the settings of every run (the ``[config]`` table).
    source : dict
        The parsed file, for the record.
    """

    name: str
    scenarios: list
    controllers: list
    seeds: list
    perception: str = "truth"
    estimator: str | None = None
    faults: list = field(default_factory=lambda: [""])
    reference: bool = True
    parameters: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The resolved spec as JSON data."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "source"}

    def digest(self) -> str:
        """Hash of the resolved spec and of the scenarios it names, files' contents included
        (``--resume`` refuses a sweep whose spec or scenarios changed)."""
        from ..outputs import to_jsonable
        from ..sim import load_scenario

        return _hash({**self.to_dict(),
                      "scenario_data": [to_jsonable(load_scenario(s)) for s in self.scenarios]})

    def tasks(self) -> list[SweepTask]:
        """The runs, in order (module docstring); builds and validates every variant.

        Raises
        ------
        SpecError
            A variant that is not a valid scenario, naming the parameters that made it.
        """
        from ..config import RunConfig
        from ..sim import load_scenario

        base_config = RunConfig().with_values(self.config)
        keys = list(self.parameters)
        combos = list(itertools.product(*(self.parameters[k] for k in keys)))
        out = []
        for scenario_name in self.scenarios:
            base = load_scenario(scenario_name)
            for combo in combos:
                params = dict(zip(keys, combo))
                scenario = apply_parameters(base, params)
                variant = variant_name(base.name, params)
                config = base_config.with_values({k: v for k, v in params.items()
                                                  if _is_setting(k)})
                for faults in self.faults:
                    for controller in self.controllers:
                        for seed in self.seeds:
                            request = RunRequest(scenario, controller, seed, self.perception,
                                                 self.estimator, faults, config)
                            key = _hash({"scenario": scenario_name, "parameters": params,
                                         "config": self.config,
                                         "controller": controller, "seed": seed,
                                         "perception": self.perception,
                                         "estimator": self.estimator, "faults": faults,
                                         "reference": self.reference})
                            out.append(SweepTask(len(out), key, variant, base.name, params,
                                                 request, self.reference))
        return out


def variant_name(name: str, params: dict) -> str:
    """``name [key=value, ...]`` (just ``name`` without parameters)."""
    if not params:
        return name
    return f"{name} [" + ", ".join(f"{k}={_value_text(v)}" for k, v in params.items()) + "]"


def _value_text(value) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(f"{v:g}" for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    return f"{value:g}"


def _is_setting(key: str) -> bool:
    """A run setting (``section.key`` of :mod:`hybrid_drive.config`), not a scenario
    parameter."""
    return key not in PARAMETERS and _OBSTACLE_KEY.match(key) is None


def _hash(data) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# --- applying parameters to a scenario ------------------------------------------------------

_OBSTACLE_KEY = re.compile(r"^obstacles(?:\[(\d+)\])?\.(distance_m|reveal_time_s|speed_mps)$")


def apply_parameters(scenario, params: dict):
    """The scenario with the road, speed and obstacle parameters of ``params`` applied
    (the run settings act elsewhere).

    Raises
    ------
    SpecError
        An obstacle index the scenario lacks, or a variant that is not a valid scenario.
    """
    from ..sim.road import Segment

    road, speed, obstacles = scenario.road, scenario.desired_speed_mps, list(scenario.obstacles)
    try:
        for key, value in params.items():
            if key == "road.lane_width_m":
                road = dataclasses.replace(road, lane_width_m=float(value))
            elif key == "road.curvature_1pm":
                kappa = float(value)
                road = dataclasses.replace(road, segments=tuple(
                    seg if seg.kind == "clothoid" else
                    Segment("arc" if kappa else "straight", seg.length_m, kappa)
                    for seg in road.segments))
            elif key == "speed_kmh":
                speed = float(value) / 3.6
            elif (m := _OBSTACLE_KEY.match(key)) is not None:
                index, name = m.groups()
                which = range(len(obstacles)) if index is None else [int(index)]
                if index is not None and int(index) >= len(obstacles):
                    raise SpecError(f"parameters.{key}: scenario {scenario.name!r} has "
                                    f"{len(obstacles)} obstacles")
                if name == "reveal_time_s":
                    window = tuple(float(v) for v in value) if isinstance(value, list) \
                        else (float(value), float(value))
                    update = {"reveal_time_s": window}
                else:
                    update = {name: float(value)}
                for i in which:
                    obstacles[i] = dataclasses.replace(obstacles[i], **update)
        return dataclasses.replace(scenario, road=road, desired_speed_mps=speed,
                                   obstacles=tuple(obstacles))
    except SpecError:
        raise
    except ValueError as exc:
        text = ", ".join(f"{k} = {_value_text(v)}" for k, v in params.items())
        raise SpecError(f"parameters {text} make scenario {scenario.name!r} invalid: "
                        f"{exc}") from None


# --- reading and validating ------------------------------------------------------------------

def load_spec(path) -> SweepSpec:
    """Read and validate a sweep file (``.toml`` or ``.json``).

    Raises
    ------
    SpecError
        Unreadable or malformed file, or an invalid key or value (the message names it).
    """
    path = Path(path)
    if path.suffix.lower() not in (".toml", ".json"):
        raise SpecError(f"sweep file must be .toml or .json, got {path}")
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except FileNotFoundError:
        raise SpecError(f"sweep file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read sweep file {path}: {exc}") from None
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise SpecError(f"malformed sweep file {path}: {exc}") from None
    try:
        return spec_from_dict(data, default_name=path.stem, folder=path.parent)
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from None


def spec_from_dict(data: dict, default_name: str = "sweep", folder: Path | None = None
                   ) -> SweepSpec:
    """Validate parsed sweep data (schema: module docstring); files among the scenarios are
    resolved against ``folder``.

    Raises
    ------
    SpecError
    """
    from ..controllers import POLICY_PREFIX
    from ..registry import check_controller_name
    from ..faults import FaultSpecError, check_controller, parse_faults
    from ..sim import BUILTIN_SCENARIOS, ScenarioError, load_scenario
    from ..registry import PERCEPTION_MODES

    if not isinstance(data, dict):
        raise SpecError("a sweep file must be a table of keys")
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        raise SpecError(f"unknown key {unknown[0]!r} (allowed: {', '.join(SPEC_KEYS)})")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise SpecError(f"name must be a non-empty string, got {name!r}")

    scenarios = _string_list(data, "scenarios")
    resolved = []
    for sc in scenarios:
        if sc not in BUILTIN_SCENARIOS and folder is not None and not Path(sc).is_absolute():
            sc = str(folder / sc)
        try:
            load_scenario(sc)
        except ScenarioError as exc:
            raise SpecError(f"scenarios: {exc}") from None
        resolved.append(sc)

    controllers = []
    for c in _string_list(data, "controllers"):
        path = c.removeprefix(POLICY_PREFIX)
        if path != c and folder is not None and not Path(path).is_absolute():
            c = POLICY_PREFIX + str(folder / path)  # resolved as scenario files are
        try:
            check_controller_name(c)
        except ValueError as exc:
            raise SpecError(f"controllers: {exc}") from None
        controllers.append(c)

    seeds = data.get("seeds", 1)
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if not 1 <= seeds <= 100_000:
            raise SpecError(f"seeds must be a count in [1, 100000] or a list, got {seeds!r}")
        seeds = list(range(seeds))
    elif (not isinstance(seeds, list) or not seeds or len(set(seeds)) != len(seeds)
          or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise SpecError(f"seeds must be a count or a list of distinct integers >= 0, "
                        f"got {seeds!r}")

    perception = data.get("perception", "truth")
    if perception not in PERCEPTION_MODES:
        raise SpecError(f"perception must be one of {', '.join(PERCEPTION_MODES)}, "
                        f"got {perception!r}")
    estimator = data.get("estimator")
    if estimator not in (None, "kf", "none"):
        raise SpecError(f"estimator must be kf or none, got {estimator!r}")
    if estimator == "kf" and perception == "state":
        raise SpecError("estimator = 'kf' needs camera perception (truth, noisy or cnn)")

    faults = data.get("faults", [""])
    if not isinstance(faults, list) or not faults or not all(isinstance(f, str) for f in faults):
        raise SpecError(f"faults must be a non-empty list of fault specs, got {faults!r}")
    for spec in faults:
        if not spec:
            continue
        if perception == "state":
            raise SpecError(f"faults: {spec!r} needs camera perception (truth, noisy or cnn)")
        try:
            parsed = parse_faults(spec)
            for c in controllers:
                check_controller(parsed, c)
        except FaultSpecError as exc:
            raise SpecError(f"faults: {exc}") from None

    reference = data.get("reference", True)
    if not isinstance(reference, bool):
        raise SpecError(f"reference must be true or false, got {reference!r}")

    config = _config_table(data.get("config", {}))
    parameters = _parameters(data.get("parameters", {}), perception, config)
    spec = SweepSpec(name, resolved, controllers, seeds, perception, estimator, faults,
                     reference, parameters, config, data)
    combos = math.prod(len(v) for v in parameters.values())
    total = len(resolved) * combos * len(faults) * len(controllers) * len(seeds)
    if total > MAX_RUNS:
        raise SpecError(f"the sweep expands to {total} runs, more than {MAX_RUNS}")
    return spec


def _string_list(data: dict, key: str) -> list[str]:
    if key not in data:
        raise SpecError(f"{key} is required")
    value = data[key]
    if isinstance(value, str):
        value = [value]
    if (not isinstance(value, list) or not value
            or not all(isinstance(v, str) and v for v in value)):
        raise SpecError(f"{key} must be a non-empty list of names, got {value!r}")
    if len(set(value)) != len(value):
        raise SpecError(f"{key} lists a name twice: {value!r}")
    return value


def _number(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def _values(key: str, raw) -> list:
    """The list of values of one parameter (a list, a single value, or {from, to, steps})."""
    if isinstance(raw, dict):
        if set(raw) != {"from", "to", "steps"}:
            raise SpecError(f"parameters.{key} must be a list of values or a table "
                            f"{{from, to, steps}}, got {raw!r}")
        lo, hi, steps = raw["from"], raw["to"], raw["steps"]
        if not (_number(lo) and _number(hi)):
            raise SpecError(f"parameters.{key}: from and to must be numbers, got {raw!r}")
        if isinstance(steps, bool) or not isinstance(steps, int) or not 2 <= steps <= 10_000:
            raise SpecError(f"parameters.{key}.steps must be an integer in [2, 10000], "
                            f"got {steps!r}")
        return [lo + (hi - lo) * i / (steps - 1) for i in range(steps)]
    values = raw if isinstance(raw, list) else [raw]
    if not values:
        raise SpecError(f"parameters.{key} must list at least one value")
    return values


def _config_table(table) -> dict:
    """The ``[config]`` table as ``section.key`` -> value, validated."""
    from ..config import ConfigError, RunConfig

    if not isinstance(table, dict) or not all(isinstance(v, dict) for v in table.values()):
        raise SpecError(f"config must be a table of sections ([config.nmpc] ...), got {table!r}")
    values = {f"{section}.{k}": v for section, keys in table.items() for k, v in keys.items()}
    try:
        RunConfig().with_values(values)
    except ConfigError as exc:
        raise SpecError(f"config: {exc}") from None
    return values


def _parameters(table, perception: str, config: dict) -> dict:
    from ..config import ConfigError, RunConfig

    if not isinstance(table, dict):
        raise SpecError(f"parameters must be a table, got {table!r}")
    base = RunConfig().with_values(config)
    out = {}
    for key, raw in table.items():
        values = _values(key, raw)
        if len(values) != len(set(json.dumps(v) for v in values)):
            raise SpecError(f"parameters.{key} lists a value twice: {values!r}")
        if _is_setting(key):
            if key.startswith("noise.") and perception != "noisy":
                raise SpecError(f"parameters.{key} needs perception = 'noisy', "
                                f"got {perception!r}")
            for v in values:
                try:
                    base.with_values({key: v})
                except ConfigError as exc:
                    raise SpecError(f"parameters.{exc}" if exc.args[0].startswith(key)
                                    else f"unknown parameter {key!r}: {exc} (scenario "
                                         f"parameters: {', '.join(PARAMETERS)}, "
                                         f"obstacles[N].KEY)") from None
            out[key] = values
            continue
        window_ok = key.endswith("reveal_time_s")
        for v in values:
            pair = (window_ok and isinstance(v, list) and len(v) == 2
                    and all(_number(x) for x in v))
            if not (_number(v) or pair):
                what = "a number or [earliest, latest]" if window_ok else "a number"
                raise SpecError(f"parameters.{key}: each value must be {what}, got {v!r}")
        out[key] = values
    return out
