"""Fault injection for the closed loop (``--faults SPEC``).

A spec is one or more faults separated by ``;``, each ``KIND`` or ``KIND:key=value,...``::

    dropout:views=left+middle,start=12,duration=1.5;policy-wrong-sign

Kinds (where they act):

=====================  ==========================================================================
``dropout``            perception: the cameras of ``views`` deliver nothing (X is NaN)
``frozen``             perception: the cameras of ``views`` deliver the frame of the fault's
                       first tick again and again (its reading, and its age growing)
``nan``                perception: each of the 5 outputs of the cameras of ``views`` is NaN
                       with probability 0.5 each tick (a network that emits NaN)
``wrong``              perception: every output of the cameras of ``views`` uniform over the
                       image (columns 0-319, rows between the horizon and the bottom; the
                       obstacle flag a coin toss) each tick: wildly wrong, not missing
``latency``            perception: the readings arrive ``delay`` seconds late (default 0.3 s)
``policy-saturated``   learned policy: commands +max steering
``policy-oscillating`` learned policy: a square wave of +-``amplitude`` rad (default 0.2) at
                       ``hz`` (default 2 Hz)
``policy-wrong-sign``  learned policy: commands the negative of its output
``nmpc-fail``          NMPC: every solve fails (main plan and the arbiter's recovery check)
``nmpc-drift``         NMPC: its command reaches the car ``bias`` rad off (default 0.03) while
                       every solve reports success (a wrong calibration or model): the
                       failure the arbiter's fallback monitor is there for
``actuator-lag``       vehicle: steering time constant ``factor`` times the modelled one
                       (default 4: 0.4 s against the controllers' 0.1 s), whole run
``map-curvature``      navigation map: the road's curvature at the car and in the preview
                       ahead, as the map gives it to the network's read-out, the lane filter
                       and the controllers, off by ``kappa`` [1/m] (default 0.004: a 250 m
                       curve where the road runs straight): a wrong or outdated map
=====================  ==========================================================================

Keys: ``start`` [s] (default: drawn uniformly from 5-25 s with the run's seed, so a grid over
seeds hits every phase of a scenario), ``duration`` [s] (default 2; ``actuator-lag`` always the
whole run), ``views`` (``left``, ``middle``, ``right`` joined by ``+``, or ``all``; default all).
Policy and NMPC faults act inside the ``arbiter`` controllers only (they need both controllers);
perception faults, the map's curvature and the actuator lag act on every controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .camera import VIEWS

PERCEPTION_KINDS = ("dropout", "frozen", "nan", "wrong", "latency")
POLICY_KINDS = ("policy-saturated", "policy-oscillating", "policy-wrong-sign")
KINDS = PERCEPTION_KINDS + POLICY_KINDS + ("nmpc-fail", "nmpc-drift", "actuator-lag",
                                          "map-curvature")
#: The kinds that act inside the arbiter (they need the learned policy and the NMPC).
ARBITER_KINDS = POLICY_KINDS + ("nmpc-fail", "nmpc-drift")
_KEYS = {"start", "duration", "views", "delay", "amplitude", "hz", "factor", "bias", "kappa"}
#: Window the start of a fault is drawn from when the spec gives none [s].
START_WINDOW_S = (5.0, 25.0)


class FaultSpecError(ValueError):
    """A ``--faults`` spec is malformed; the message names the problem."""


def check_controller(faults, controller: str) -> None:
    """Refuse faults that act inside the arbiter for a controller that is not one.

    Raises
    ------
    FaultSpecError
        Naming the first such fault.
    """
    if controller.startswith("arbiter"):
        return
    inner = [f.kind for f in faults if f.kind in ARBITER_KINDS]
    if inner:
        raise FaultSpecError(f"fault {inner[0]} acts inside the arbiter (it needs the learned "
                             f"policy and the NMPC side by side); use --controller arbiter, "
                             f"arbiter-learned-only or arbiter-mpc-only")


@dataclass(frozen=True)
class Fault:
    """One injected fault (module docstring).

    Attributes
    ----------
    kind : str
    start_s : float
        Start [s]; NaN: drawn with the run's seed.
    duration_s : float
        [s]
    views : tuple of int
        Camera indices (0 left, 1 middle, 2 right).
    delay_s, amplitude_rad, hz, factor, bias_rad, kappa_per_m : float
        ``latency``'s delay [s], ``policy-oscillating``'s amplitude [rad] and frequency [Hz],
        ``actuator-lag``'s factor on the steering time constant, ``nmpc-drift``'s bias [rad],
        ``map-curvature``'s error of the map's curvature [1/m].
    """

    kind: str
    start_s: float = math.nan
    duration_s: float = 2.0
    views: tuple = (0, 1, 2)
    delay_s: float = 0.3
    amplitude_rad: float = 0.2
    hz: float = 2.0
    factor: float = 4.0
    bias_rad: float = 0.03
    kappa_per_m: float = 0.004

    def active(self, t: float) -> bool:
        """The fault acts at time ``t`` [s]."""
        if self.kind == "actuator-lag":
            return True
        return self.start_s <= t < self.start_s + self.duration_s


def _number(text: str, key: str, where: str, low: float, high: float = math.inf) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FaultSpecError(f"{where}: {key} must be a number, got {text!r}") from None
    if not (math.isfinite(value) and low <= value <= high):
        raise FaultSpecError(f"{where}: {key} must be in [{low:g}, {high:g}], got {text!r}")
    return value


def parse_faults(spec: str) -> tuple[Fault, ...]:
    """The faults of a ``--faults`` spec.

    Raises
    ------
    FaultSpecError
        Unknown kind or key, a bad value, or an empty spec.
    """
    faults = []
    for part in (p.strip() for p in spec.split(";")):
        if not part:
            continue
        kind, _, rest = part.partition(":")
        kind = kind.strip()
        if kind not in KINDS:
            raise FaultSpecError(f"unknown fault {kind!r} (kinds: {', '.join(KINDS)})")
        values: dict = {}
        for item in (i.strip() for i in rest.split(",") if i.strip()):
            key, eq, value = item.partition("=")
            key = key.strip()
            if not eq or key not in _KEYS:
                raise FaultSpecError(f"fault {kind}: {item!r} is not one of "
                                     f"{', '.join(sorted(_KEYS))} = value")
            where = f"fault {kind}"
            value = value.strip()
            if key == "views":
                names = VIEWS if value == "all" else tuple(value.split("+"))
                bad = [n for n in names if n not in VIEWS]
                if bad or not names:
                    raise FaultSpecError(f"{where}: views must be 'all' or names from "
                                         f"{', '.join(VIEWS)} joined by '+', got {value!r}")
                values["views"] = tuple(sorted({VIEWS.index(n) for n in names}))
            elif key == "start":
                values["start_s"] = _number(value, key, where, 0.0)
            elif key == "duration":
                values["duration_s"] = _number(value, key, where, 0.0)
            elif key == "delay":
                values["delay_s"] = _number(value, key, where, 0.0, 5.0)
            elif key == "amplitude":
                values["amplitude_rad"] = _number(value, key, where, 0.0, 1.0)
            elif key == "hz":
                values["hz"] = _number(value, key, where, 0.01, 10.0)
            elif key == "bias":
                values["bias_rad"] = _number(value, key, where, -0.6, 0.6)
            elif key == "kappa":
                values["kappa_per_m"] = _number(value, key, where, -0.05, 0.05)
            else:
                values["factor"] = _number(value, key, where, 1.0, 50.0)
        faults.append(Fault(kind, **values))
    if not faults:
        raise FaultSpecError("--faults needs at least one fault")
    return tuple(faults)


@dataclass
class FaultPlan:
    """The faults of one run and their effects (see the module docstring).

    Parameters
    ----------
    faults : tuple of Fault
    """

    faults: tuple = ()
    _rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0),
                                      repr=False)

    @classmethod
    def parse(cls, spec: str) -> "FaultPlan":
        """The plan of a ``--faults`` spec."""
        return cls(parse_faults(spec))

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kinds of fault in the plan."""
        return tuple(f.kind for f in self.faults)

    def reset(self, seed: int | None = None) -> None:
        """Draw the start of every fault without one, and seed the random faults."""
        rng = np.random.default_rng(seed)
        self.resolved = tuple(
            replace(f, start_s=float(rng.uniform(*START_WINDOW_S))) if math.isnan(f.start_s)
            else f for f in self.faults)
        self._rng = rng
        self._history: list = []
        self._frozen: dict = {}

    def _active(self, kind: str, t: float):
        return [f for f in getattr(self, "resolved", self.faults) if f.kind == kind
                and f.active(t)]

    # --- where the faults act -----------------------------------------------------------------
    def vehicle_params(self, vehicle):
        """The car as it really is: ``actuator-lag`` slows the steering."""
        for f in self.faults:
            if f.kind == "actuator-lag":
                vehicle = replace(vehicle, steer_time_constant_s=max(
                    vehicle.steer_time_constant_s, 0.01) * f.factor)
        return vehicle

    def percept(self, t: float, percept, rig):
        """The reading perception delivers at ``t`` under the perception faults."""
        from .geometry import Percept

        self._history.append((t, percept))
        while len(self._history) > 200:
            self._history.pop(0)
        x, lane, obstacle, age = percept.x, percept.lane, percept.obstacle, percept.age_s
        changed = False
        for f in self._active("latency", t):
            old = [p for (tp, p) in self._history if tp <= t - f.delay_s + 1e-9]
            if old:
                late = old[-1]
                x, lane, obstacle = late.x.copy(), late.lane.copy(), late.obstacle.copy()
                age, changed = late.age_s + f.delay_s, True
        for kind in ("frozen", "dropout", "nan", "wrong"):
            for f in self._active(kind, t):
                if not changed:
                    x, obstacle, changed = x.copy(), obstacle.copy(), True
                for v in f.views:
                    if kind == "frozen":
                        key = (id(f), v)
                        self._frozen.setdefault(key, (x[v].copy(), bool(obstacle[v]), t))
                        x[v], obstacle[v], since = self._frozen[key]
                        age = max(age, t - since)
                    elif kind == "dropout":
                        x[v] = np.nan
                    elif kind == "nan":
                        x[v] = np.where(self._rng.random(5) < 0.5, np.nan, x[v])
                    else:
                        width, height = rig.image_size
                        horizon = rig.cameras[v].intrinsics.cy
                        x[v, :4] = self._rng.uniform(0, width - 1, 4)
                        x[v, 4] = self._rng.uniform(horizon, height - 1)
                        obstacle[v] = bool(self._rng.random() < 0.5)
        return Percept(x, lane, obstacle, age) if changed else percept

    def policy_command(self, t: float, u: float, max_steer: float) -> float:
        """The learned policy's command under the policy faults [rad]."""
        for f in self._active("policy-saturated", t):
            u = max_steer
        for f in self._active("policy-wrong-sign", t):
            u = -u
        for f in self._active("policy-oscillating", t):
            phase = (t - f.start_s) * f.hz
            u = f.amplitude_rad if (phase % 1.0) < 0.5 else -f.amplitude_rad
        return u

    def mpc_fails(self, t: float) -> bool:
        """Every NMPC solve fails at ``t``."""
        return bool(self._active("nmpc-fail", t))

    def mpc_bias(self, t: float) -> float:
        """What ``nmpc-drift`` adds to the NMPC's command at ``t`` [rad] (its solves succeed)."""
        return sum(f.bias_rad for f in self._active("nmpc-drift", t))

    def map_curvature(self, t: float, curvature: float, ahead: tuple) -> tuple[float, tuple]:
        """The road's curvature at the car [1/m] and its preview ahead (a tuple) [1/m] as
        the map gives them at ``t`` under ``map-curvature``."""
        error = sum(f.kappa_per_m for f in self._active("map-curvature", t))
        if not error:
            return curvature, ahead
        return curvature + error, tuple(k + error for k in ahead)

    def active_kinds(self, t: float) -> list[str]:
        """The kinds acting at ``t`` (for the log)."""
        return [f.kind for f in getattr(self, "resolved", self.faults) if f.active(t)]
