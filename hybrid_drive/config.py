"""One typed configuration of a run: every settings class, addressable as ``section.key``.

:class:`RunConfig` assembles the settings of the simulation, the car, perception, the lane
filter, the paper's algorithms, the obstacle tracker, the arbiter, the three model-based
controllers, the driver model and the learned policy. It is loaded from TOML
(:func:`load_config`, one table per section), overridden by ``--set section.key=value``
(:func:`parse_assignment`, :meth:`RunConfig.with_values`) and swept (any key is a sweep
parameter); every run writes it into its ``settings.json`` (:meth:`RunConfig.to_dict`).

Sections (:data:`SECTIONS`) and the class behind each:

=========== ======================================================== ==========================
section     settings class                                            used by
=========== ======================================================== ==========================
sim         :class:`~hybrid_drive.sim.SimSettings` (time steps, hold) the simulator
vehicle     :class:`~hybrid_drive.vehicle_params.VehicleParams`       plant and controllers
cognitive   :class:`~hybrid_drive.cognitive.CognitiveSettings`        Algorithms 1-2, speed
plant       :class:`~hybrid_drive.sim.vehicle.PlantSettings`          the simulated car only
tracker     :class:`~hybrid_drive.tracking.TrackerSettings`           the obstacle tracker
kf          :class:`~hybrid_drive.estimators.LaneFilterSettings`      the lane filter
noise       :class:`~hybrid_drive.sim.NoiseModel`                     ``--perception noisy``
labels      :class:`~hybrid_drive.sim.LabelSettings`                  the label modes
cnn         :class:`~hybrid_drive.models.settings.PerceptionSettings` ``--perception cnn``
arbiter     :class:`~hybrid_drive.arbiter.ArbiterSettings`            the ``arbiter*``
nmpc        :class:`~hybrid_drive.planners.settings.NMPCSettings`     ``nmpc``, the arbiter
lmpc        :class:`~hybrid_drive.planners.settings.LMPCSettings`     ``lmpc``
lqr         :class:`~hybrid_drive.planners.settings.LQRSettings`      ``lqr``
policy      :class:`~hybrid_drive.models.settings.PolicySettings`     ``lstm``, the arbiter
driver      :class:`~hybrid_drive.sim.DriverParams` (overrides)       ``driver``, the reference
=========== ======================================================== ==========================

Two choices. ``vehicle``, ``cognitive`` and ``plant`` are the fields of the simulation
settings of the same name (one source of truth), so ``sim`` holds only its scalar fields. The
plant's model, friction and disturbances are a section of their own, not ``vehicle`` keys:
``vehicle`` is what the controllers know of the car, ``plant`` what only the simulated car
has. ``driver`` holds overrides, not a full parameter set: the driver model draws its
parameters per seed (a population of drivers), and ``driver.k_far = 0.3`` fixes that one on
top of the seed's driver.
``arbiter.mode`` is the controller's name (``arbiter``, ``arbiter-learned-only``, ...), not a
key. A key left at its default stays the mode's default where a mode has its own: with
``--perception cnn`` the filter's ``kf.pixel_sigma_px`` is the network's measured pixel error
unless it is set.

Importing this module loads no solver, filterpy or torch: the planners' and the filter's
settings live in light modules of their own.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

from .arbiter import ArbiterSettings
from .cognitive import CognitiveSettings
from .estimators.settings import LaneFilterSettings
from .models.settings import PerceptionSettings, PolicySettings
from .planners.settings import LMPCSettings, LQRSettings, NMPCSettings
from .sim.driver import DriverParams
from .sim.labels import LabelSettings
from .sim.perception import NoiseModel
from .sim.simulator import SimSettings
from .sim.vehicle import PlantSettings
from .tracking import TrackerSettings
from .vehicle_params import VehicleParams

class ConfigError(ValueError):
    """A bad configuration key or value; the message names the key."""


#: Section name -> (path of the settings inside RunConfig, settings class).
SECTIONS: dict[str, tuple[tuple[str, ...], type]] = {
    "sim": (("sim",), SimSettings),
    "vehicle": (("sim", "vehicle"), VehicleParams),
    "cognitive": (("sim", "cognitive"), CognitiveSettings),
    "plant": (("sim", "plant"), PlantSettings),
    "tracker": (("tracker",), TrackerSettings),
    "kf": (("kf",), LaneFilterSettings),
    "noise": (("noise",), NoiseModel),
    "labels": (("labels",), LabelSettings),
    "cnn": (("cnn",), PerceptionSettings),
    "arbiter": (("arbiter",), ArbiterSettings),
    "nmpc": (("nmpc",), NMPCSettings),
    "lmpc": (("lmpc",), LMPCSettings),
    "lqr": (("lqr",), LQRSettings),
    "policy": (("policy",), PolicySettings),
    "driver": ((), DriverParams),
}
#: Fields that are not keys: set elsewhere (the nested sections, the controller's name).
_NOT_KEYS = {"sim": {"vehicle", "cognitive", "plant"}, "arbiter": {"mode"}}


@dataclass(frozen=True)
class RunConfig:
    """Every setting of a run (module docstring); the defaults are the project's.

    Attributes
    ----------
    sim : SimSettings
        Time steps and hold, with the ``vehicle`` and ``cognitive`` sections inside.
    tracker, kf, noise, labels, cnn, arbiter, nmpc, lmpc, lqr, policy
        The settings of each section.
    driver : tuple of (str, float)
        :class:`~hybrid_drive.sim.DriverParams` fields fixed on top of the seed's driver.
    explicit : frozenset of str
        The keys set by a file or ``--set`` (a mode's own default yields to these only).
    """

    sim: SimSettings = field(default_factory=SimSettings)
    tracker: TrackerSettings = field(default_factory=TrackerSettings)
    kf: LaneFilterSettings = field(default_factory=LaneFilterSettings)
    noise: NoiseModel = field(default_factory=NoiseModel)
    labels: LabelSettings = field(default_factory=LabelSettings)
    cnn: PerceptionSettings = field(default_factory=PerceptionSettings)
    arbiter: ArbiterSettings = field(default_factory=ArbiterSettings)
    nmpc: NMPCSettings = field(default_factory=NMPCSettings)
    lmpc: LMPCSettings = field(default_factory=LMPCSettings)
    lqr: LQRSettings = field(default_factory=LQRSettings)
    policy: PolicySettings = field(default_factory=PolicySettings)
    driver: tuple[tuple[str, float], ...] = ()
    explicit: frozenset = frozenset()

    @property
    def vehicle(self) -> VehicleParams:
        """The car."""
        return self.sim.vehicle

    @property
    def cognitive(self) -> CognitiveSettings:
        """Settings of Algorithms 1-2 and of the speed command."""
        return self.sim.cognitive

    @property
    def driver_overrides(self) -> dict:
        """``driver`` as a dict (field -> value)."""
        return dict(self.driver)

    def with_values(self, values: dict) -> RunConfig:
        """This configuration with ``{"section.key": value}`` set, in order.

        Values are Python values (TOML's); text from the command line goes through
        :func:`parse_assignment` first.

        Raises
        ------
        ConfigError
            An unknown section or key, a value of the wrong type, or one the settings class
            rejects (the message names the key).
        """
        config = self
        for key, value in values.items():
            config = config._with_value(key, value)
        return config

    def _with_value(self, key: str, value) -> RunConfig:
        section, name, kind = _field_of(key)
        value = _coerce(key, value, kind)
        explicit = self.explicit | {key}
        if section == "driver":
            overrides = {**dict(self.driver), name: value}
            _build(key, value, lambda: dataclasses.replace(DriverParams(), **overrides))
            return dataclasses.replace(self, driver=tuple(sorted(overrides.items())),
                                       explicit=explicit)
        path = SECTIONS[section][0]
        owners = [self]
        for part in path:
            owners.append(getattr(owners[-1], part))
        new = _build(key, value, lambda: dataclasses.replace(owners[-1], **{name: value}))
        for owner, part in zip(reversed(owners[:-1]), reversed(path)):
            new = dataclasses.replace(owner, **{part: new})
        return dataclasses.replace(new, explicit=explicit)

    def section(self, name: str):
        """The settings object of section ``name`` (``driver``: the overrides as a dict)."""
        if name == "driver":
            return self.driver_overrides
        obj = self
        for part in SECTIONS[name][0]:
            obj = getattr(obj, part)
        return obj

    def to_dict(self) -> dict:
        """Every key's value by section (JSON data), as ``settings.json`` records it."""
        out = {}
        for name in SECTIONS:
            obj = self.section(name)
            out[name] = (dict(obj) if name == "driver" else
                         {k: _plain(getattr(obj, k)) for k in section_keys(name)})
        out["explicit"] = sorted(self.explicit)
        return out


def section_keys(section: str) -> list[str]:
    """The keys of a section, in the settings class's order."""
    cls = SECTIONS[section][1]
    skip = _NOT_KEYS.get(section, set())
    return [f.name for f in dataclasses.fields(cls) if f.name not in skip]


def all_keys() -> list[str]:
    """Every ``section.key``."""
    return [f"{s}.{k}" for s in SECTIONS for k in section_keys(s)]


def parse_assignment(text: str) -> tuple[str, object]:
    """``section.key=value`` from the command line -> (key, value) with the value typed by
    the key's field (``true``/``false`` for flags, ``none`` for an optional path).

    Raises
    ------
    ConfigError
    """
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    _, _, kind = _field_of(key)
    return key, _parse_text(key, raw, kind)


def load_config(path, base: RunConfig | None = None) -> RunConfig:
    """A configuration from a TOML file: one table per section, e.g. ``[nmpc]
    horizon_steps = 30``; keys it leaves out keep their defaults (or ``base``'s).

    Raises
    ------
    ConfigError
        Unreadable or malformed file, or a bad key or value (the message names it).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read config file {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed config file {path}: {exc}") from None
    values = {}
    for section, table in data.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: {section!r} must be a table [{section}] of keys")
        values.update({f"{section}.{k}": v for k, v in table.items()})
    try:
        return (base or RunConfig()).with_values(values)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def to_toml(config: RunConfig) -> str:
    """``config`` as a TOML file :func:`load_config` reads back to the same settings (a key
    whose value is None is written as a comment: TOML has no null)."""
    lines = []
    for section, values in config.to_dict().items():
        if section == "explicit":
            continue
        lines.append(f"[{section}]")
        if section == "driver" and not values:
            lines.append("# the seed's driver; e.g. k_far = 0.3 fixes one parameter "
                         f"({', '.join(section_keys('driver'))})")
        for key, value in values.items():
            lines.append(f"# {key} = none (the default)" if value is None
                         else f"{key} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


# --- helpers ---------------------------------------------------------------------------------

def _field_of(key: str) -> tuple[str, str, object]:
    """(section, field, the field's type) of ``key``; ConfigError if unknown."""
    section, dot, name = key.partition(".")
    if section not in SECTIONS or not dot:
        raise ConfigError(f"unknown configuration key {key!r} (sections: "
                          f"{', '.join(SECTIONS)})")
    keys = section_keys(section)
    if name not in keys:
        raise ConfigError(f"unknown configuration key {key!r} ({section} keys: "
                          f"{', '.join(keys)})")
    return section, name, typing.get_type_hints(SECTIONS[section][1])[name]


def _kinds(kind) -> tuple:
    """The plain types a field's annotation allows (``str | None`` -> (str, NoneType))."""
    args = typing.get_args(kind)
    return args if args else (kind,)


def _coerce(key: str, value, kind):
    """``value`` (a TOML / Python value) as the field's type, or ConfigError."""
    kinds = _kinds(kind)
    if value is None and type(None) in kinds:
        return None
    if bool in kinds:
        if isinstance(value, bool):
            return value
    elif int in kinds and float not in kinds:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif float in kinds:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif str in kinds:
        if isinstance(value, str):
            return value
    raise ConfigError(f"{key}: expected {_describe(kinds)}, got {value!r}")


def _parse_text(key: str, raw: str, kind):
    kinds = _kinds(kind)
    if type(None) in kinds and raw.lower() == "none":
        return None
    if bool in kinds:
        if raw.lower() in ("true", "false"):
            return raw.lower() == "true"
    elif int in kinds and float not in kinds:
        try:
            return int(raw)
        except ValueError:
            pass
    elif float in kinds:
        try:
            return float(raw)
        except ValueError:
            pass
    elif str in kinds:
        return raw
    raise ConfigError(f"--set {key}={raw}: expected {_describe(kinds)}")


def _describe(kinds) -> str:
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string",
             type(None): "none"}
    return " or ".join(names.get(k, getattr(k, "__name__", str(k))) for k in kinds)


def _build(key: str, value, make):
    """``make()`` with the settings class's ValueError turned into a ConfigError on ``key``."""
    try:
        return make()
    except ValueError as exc:
        raise ConfigError(f"{key} = {value!r}: {exc}") from None


def _plain(value):
    return str(value) if isinstance(value, Path) else value
