"""Human-like driver model: Salvucci & Gray's two-point visual control of steering.

The paper's simulator has an "internal controller (driver model included)" that stands in for
the human who generates driving data (sec. V-B). We use the two-point visual control model of
Salvucci & Gray (2004, Perception 33:1233-1248): the driver watches the visual direction theta_n
of a near point (lane position) and theta_f of a far point (the road ahead) and steers by

    d(delta)/dt = k_f * d(theta_f)/dt + k_n * d(theta_n)/dt + k_I * theta_n,

here in discrete time at the control tick, plus what a human adds:

* a reaction delay on what is seen (perception-to-action latency),
* a first-order neuromuscular lag between the intended and the applied steering angle,
* motor noise on the steering rate,
* lane changes as in Salvucci & Gray: the near and far points move to the target lane, but along
  a smooth (minimum-jerk, quintic) lateral path of a per-driver duration instead of a jump, which
  a human does and a step of the points would not (it gives a steering impulse). A driver who
  sees an obstacle close ahead shortens the change (urgency), down to ``min_lane_change_s``,
  and on a car that answers the wheel less than the kinematic one (a felt yaw-rate gain g < 1,
  below) stretches it to its preferred duration / g, up to :data:`MAX_LANE_CHANGE_S` (our
  modelling choice, within the naturalistic spread of 2 s: a driver changes lanes more gently
  on a car it has felt to be slow, and only once it has felt it). Changes of 4.2-4.3 s on
  the wet, misaligned Fiala plant (felt gain about 0.8 at 60 km/h) overshot the left lane's
  centre by 1.0-1.2 m, past the road's edge; the same drivers' changes were 0.4-0.6 m over on
  the kinematic car (docs/plants.md). The glide back into its lane after a drift across a
  line is such a change too.

Points are computed from the observation only: D_o (target lane centre relative to the car), the
heading relative to the lane and the lane curvature (the road bends in view), so the model never
reads the simulator's truth.

Per-driver parameters are drawn by :func:`sample_driver`; their ranges and sources:

* near point 6-10 m ahead (Neumann & Deml 2011 test the model with a near region "about 8 m"),
* far point 1.5-2.1 s ahead on the planned path, at least 5 m beyond the near point. It stands
  in for Salvucci & Gray's far point (vanishing point, tangent point or lead car). Neumann &
  Deml's far region "0.9 s down the road" lies only 2 m beyond the near point at 40 km/h, which
  leaves the loop without heading damping once the delays below are added (a far point
  much nearer than 1.5 s lets some drivers' lateral oscillation grow until the wheels leave
  the road on ``lane-keep-straight``); 1.8 s also makes the
  far point's curve feed-forward match the steady-state steering angle L * kappa,
* reaction delay 0.15-0.25 s (visual-motor latency of steering corrections, order 0.2 s),
* neuromuscular time constant 0.08-0.20 s (order 0.1 s, as in Hess & Modjtahedzadeh's
  steering models; recalled, not checked),
* lane-change duration 4-6 s (naturalistic mean 6.28 s, s.d. 2.0 s, VTTI/NHTSA; Toledo &
  Zohar 5-6 s; the lower half, as obstacle-driven changes are quicker),
* gains +-20 % around our nominal values. Salvucci & Gray fitted k_f, k_n, k_I for their
  simulator's steering wheel; those do not carry over to road-wheel angles on another car, so the
  nominal gains here are tuned for a well-damped loop on the default car at 40-80 km/h, and
  scaled with speed as (v_ref / v) so that the loop's bandwidth stays near constant (drivers
  adapt their gain to speed), down to :data:`MIN_GAIN_SPEED_MPS`: below it they stop growing.
  At 5 m/s, after ISO 3888's urgent change back around the block, gains 2.2 times the
  nominal ones made the car on the tyre plants (their lag) rebound into the block it had just
  passed (2 of 10 seeds on each; none with the floor, and no other run of the ten scenarios
  changed its outcome, docs/plants.md),
* and divided by the car's yaw-rate gain as the driver feels it: a human operator adapts the
  gain to the controlled element so that the loop's crossover frequency stays put (McRuer &
  Jex 1967, the crossover model). With ``wheelbase_m`` known, the driver compares the yaw rate
  it feels with the kinematic car's yaw rate of its own wheel angle, taken from the steering's
  centre as the driver finds it (:class:`~hybrid_drive.yaw_gain.FeltYawGain`). On the
  kinematic car the ratio is 1 and nothing changes; an understeering car (the tyre plants:
  0.6-0.7 of the kinematic yaw rate at 80 km/h) gets the steering its curves need. Without
  adaptation the nominal gains leave the loop too weak there, and it swings across the lane in
  the curves of ``curved-highway``; without the centre a misaligned steering (0.5 degree) read
  as a car that does not turn, the driver's gains rose 2.5-fold and on the wet plant the car
  swung off the road in most drives (docs/plants.md),
* and the wheel held at the steering's centre as the driver finds it (a trim: the intended
  angle moves with the centre). Without it a misaligned car drifts until the two-point
  model's weak term on the near angle has built the offset, and a lane change begun in that
  drift overshot off the road (the wet plant of docs/plants.md; docs/decisions.md). The
  first tick's angle is the one the driver was holding: on a car started at its trim
  (``plant.start_trimmed``, the default) it has the centre in it already, and the felt centre
  starts from it (:class:`~hybrid_drive.yaw_gain.FeltYawGain`), so it is not added twice.

The near and far points lie on the road ahead as the navigation map gives it: its curvature
at the car and, where the map has one, its preview every few metres ahead
(:attr:`~hybrid_drive.types.ControlObservation.curvature_ahead`, integrated twice by
:func:`road_offset_ahead`). Salvucci & Gray's far point is on the road ahead (the tangent
point of a curve), so a driver sees a curve coming and turns in as the car reaches it. With
the curvature at the car alone the far point only moved once the car was in the curve: on the
tyre plants' curved-highway an understeering car then drifted 1.7 m out of its lane on the
R 250 m curve's entry and off the road (docs/plants.md).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from .._checks import require_positive
from ..types import CURVATURE_PREVIEW_STEP_M, ControlObservation, SteeringCommand
from ..yaw_gain import FeltYawGain

#: Speed at which the nominal gains apply [m/s] (40 km/h, the paper's test speed).
REFERENCE_SPEED_MPS = 40.0 / 3.6
#: Speed below which the gains stop growing as v_ref / v [m/s] (27 km/h: at most 1.5 times
#: the nominal gains).
MIN_GAIN_SPEED_MPS = 7.5
#: Longest lane change a driver stretches its preferred one to on a car that answers the wheel
#: less than the kinematic one [s] (the naturalistic mean 6.3 s plus one s.d. of 2.0 s).
MAX_LANE_CHANGE_S = 8.3


@dataclass(frozen=True)
class DriverParams:
    """Parameters of one driver of the two-point model.

    Attributes
    ----------
    near_distance_m : float
        Distance of the near point ahead [m].
    far_time_s : float
        Time headway of the far point [s].
    k_far, k_near : float
        Gains on the rates of the far and near visual angles [rad of road wheel per rad].
    k_int : float
        Gain on the near angle itself [rad of road wheel per rad per s].
    reaction_delay_s : float
        Delay between seeing and acting [s].
    neuromuscular_tau_s : float
        Time constant of the neuromuscular lag [s].
    noise_radps : float
        Standard deviation of the motor noise on the steering rate [rad/s of road wheel].
    lane_change_s : float
        Preferred lane-change duration [s].
    min_lane_change_s : float
        Shortest lane change under urgency [s].
    """

    near_distance_m: float = 8.0
    far_time_s: float = 1.8
    k_far: float = 0.25
    k_near: float = 0.04
    k_int: float = 0.01
    reaction_delay_s: float = 0.2
    neuromuscular_tau_s: float = 0.12
    noise_radps: float = 0.002
    lane_change_s: float = 5.0
    min_lane_change_s: float = 2.5

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"driver {name} must be a number >= 0, got {value!r}")
        require_positive(self, ("near_distance_m", "far_time_s", "lane_change_s",
                                "min_lane_change_s"), "driver ")
        if self.reaction_delay_s > 1.0:
            raise ValueError(f"driver reaction_delay_s must be <= 1 s, "
                             f"got {self.reaction_delay_s!r}")


def sample_driver(rng: np.random.Generator) -> DriverParams:
    """Draw one driver's parameters from the ranges of the module docstring.

    Parameters
    ----------
    rng : numpy.random.Generator

    Returns
    -------
    DriverParams
    """
    nominal = DriverParams()
    gain = rng.uniform(0.8, 1.2, size=3)
    return DriverParams(
        near_distance_m=float(rng.uniform(6.0, 10.0)),
        far_time_s=float(rng.uniform(1.5, 2.1)),
        k_far=float(nominal.k_far * gain[0]),
        k_near=float(nominal.k_near * gain[1]),
        k_int=float(nominal.k_int * gain[2]),
        reaction_delay_s=float(rng.uniform(0.15, 0.25)),
        neuromuscular_tau_s=float(rng.uniform(0.08, 0.20)),
        noise_radps=float(rng.uniform(0.5, 1.5) * nominal.noise_radps),
        lane_change_s=float(rng.uniform(4.0, 6.0)),
        min_lane_change_s=nominal.min_lane_change_s,
    )


def road_offset_ahead(x: float, curvature: float, ahead: tuple = (),
                      step_m: float = CURVATURE_PREVIEW_STEP_M) -> float:
    """Lateral position of the road's line ``x`` ahead, relative to its tangent at the car [m].

    Small angles: y(x) = integral from 0 to x of (x - s) kappa(s) ds, with kappa linear between
    ``curvature`` at the car and the preview ``ahead`` every ``step_m`` (held at its last
    value beyond it). Without a preview, 0.5 kappa x^2 (a constant curvature).

    Parameters
    ----------
    x : float
        Distance ahead along the road [m], >= 0.
    curvature : float
        Curvature at the car [1/m], positive turning left.
    ahead : tuple of float
        Curvature at ``step_m``, 2 ``step_m``, ... ahead [1/m].
    step_m : float
        Spacing of ``ahead`` [m].
    """
    knots = (curvature,) + tuple(ahead)
    theta = y = 0.0
    s = 0.0
    for k0, k1 in zip(knots, knots[1:]):
        if s + step_m >= x:
            break
        y += theta * step_m + step_m * step_m * (2.0 * k0 + k1) / 6.0
        theta += 0.5 * step_m * (k0 + k1)
        s += step_m
    else:
        k0 = k1 = knots[-1]
    u = x - s
    return y + theta * u + 0.5 * k0 * u * u + (k1 - k0) * u ** 3 / (6.0 * step_m)


def _quintic(u: float) -> float:
    """Minimum-jerk blend from 0 to 1 over u in [0, 1]."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


class DriverModel:
    """The two-point driver as a :class:`~hybrid_drive.controllers.SteeringController`.

    Parameters
    ----------
    max_steer : float
        Road-wheel steering limit of the car [rad].
    params : DriverParams or None
        A fixed driver; None draws a new driver from the seed at every :meth:`reset`.
    overrides : dict, optional
        :class:`DriverParams` fields set on top of the fixed or drawn driver (a sweep's
        ``driver.*`` parameters); a bad name or value raises ``ValueError``.
    wheelbase_m : float, optional
        The car's wheelbase [m]: with it the driver adapts its gains to the yaw-rate gain it
        feels (module notes); None: no adaptation.
    """

    name = "driver"

    def __init__(self, max_steer: float, params: DriverParams | None = None,
                 overrides: dict | None = None, wheelbase_m: float | None = None) -> None:
        self.max_steer = max_steer
        self.wheelbase_m = wheelbase_m
        self.fixed_params = params
        self.overrides = dict(overrides or {})
        unknown = sorted(set(self.overrides) - {f.name for f in fields(DriverParams)})
        if unknown:
            raise ValueError(f"unknown driver parameter {unknown[0]!r} (available: "
                             f"{', '.join(f.name for f in fields(DriverParams))})")
        self.reset(0)

    def reset(self, seed: int | None = None) -> None:
        """Start a run; draws the driver (if not fixed) and the noise from ``seed``."""
        self._rng = np.random.default_rng(seed)
        self.params = replace(self.fixed_params or sample_driver(self._rng), **self.overrides)
        self._seen: deque[tuple[float, float]] | None = None
        self._prev: tuple[float, float] | None = None
        self._intended = 0.0
        self._applied = 0.0
        self._last_d_o: float | None = None
        self._plan_start = 0.0
        self._plan_offset = 0.0  # planned position relative to the target at the plan's start
        self._plan_duration = 1.0
        self._started = False
        #: The car's felt yaw-rate gain and steering centre; None without ``wheelbase_m``.
        self.felt = None if self.wheelbase_m is None else FeltYawGain(self.wheelbase_m)

    @property
    def yaw_gain(self) -> float:
        """The car's yaw-rate gain as the driver feels it (1: the kinematic car's; 1 without
        adaptation)."""
        return 1.0 if self.felt is None else self.felt.gain

    @property
    def steer_centre(self) -> float:
        """The steering angle that drives straight, as the driver has found it [rad]."""
        return 0.0 if self.felt is None else self.felt.centre

    @property
    def planned_lane_change_s(self) -> float:
        """Duration of the latest lane change this driver planned [s] (1 before any)."""
        return self._plan_duration

    def _stretched_lane_change_s(self) -> float:
        """This driver's lane change on this car [s]: the preferred duration divided by the
        felt yaw-rate gain where the car answers the wheel less than the kinematic one (up to
        :data:`MAX_LANE_CHANGE_S`, never shorter than preferred; module notes)."""
        preferred = self.params.lane_change_s
        return max(preferred, min(preferred / min(self.yaw_gain, 1.0), MAX_LANE_CHANGE_S))

    def _planned(self, t: float) -> float:
        """Planned lateral position relative to the target lane centre at time ``t`` [m]."""
        return self._plan_offset * (1.0 - _quintic((t - self._plan_start) / self._plan_duration))

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """One control tick of the two-point model."""
        p, t, dt = self.params, obs.t, obs.dt
        cmap = obs.cmap
        v = max(obs.speed, 1.0)
        first = not self._started
        if first:
            self._intended = self._applied = obs.steer
            self._started = True
        d_o = cmap.d_o
        half_lane = 0.5 * obs.lane.lane_width
        if self._last_d_o is not None and abs(d_o - self._last_d_o) > half_lane:
            # A new target lane: keep the aim point where it was, then glide to the new lane.
            now = self._planned(t) + self._last_d_o - d_o
            urgency = 1.4 * cmap.o_c / v if math.isfinite(cmap.o_c) else math.inf
            self._plan_start, self._plan_offset = t, now
            self._plan_duration = max(p.min_lane_change_s,
                                      min(self._stretched_lane_change_s(), urgency))
        self._last_d_o = d_o

        heading, kappa = obs.lane.heading, obs.lane.curvature
        x_n = p.near_distance_m
        x_f = max(p.far_time_s * v, x_n + 5.0)
        ahead = obs.curvature_ahead
        y_n = (d_o + self._planned(t + x_n / v) - heading * x_n
               + road_offset_ahead(x_n, kappa, ahead))
        y_f = (d_o + self._planned(t + x_f / v) - heading * x_f
               + road_offset_ahead(x_f, kappa, ahead))
        angles = (math.atan2(y_n, x_n), math.atan2(y_f, x_f))

        lag_ticks = int(round(p.reaction_delay_s / dt))
        if self._seen is None:
            self._seen = deque([angles] * lag_ticks)
        self._seen.append(angles)
        theta_n, theta_f = self._seen.popleft()
        if self._prev is None:
            self._prev = (theta_n, theta_f)
        if self.felt is not None:  # the wheel held at the centre as the driver finds it
            centre = self.felt.centre
            self.felt.update(obs)
            if not first:  # the first tick's angle is the one held: it has the centre in it
                self._intended += self.felt.centre - centre
        scale = REFERENCE_SPEED_MPS / max(v, MIN_GAIN_SPEED_MPS) / self.yaw_gain
        rate = (p.k_far * (theta_f - self._prev[1]) + p.k_near * (theta_n - self._prev[0])) / dt
        rate += p.k_int * theta_n
        rate = scale * rate + p.noise_radps * float(self._rng.standard_normal())
        self._prev = (theta_n, theta_f)
        lim = self.max_steer
        self._intended = min(max(self._intended + rate * dt, -lim), lim)
        alpha = 1.0 - math.exp(-dt / p.neuromuscular_tau_s) if p.neuromuscular_tau_s > 0 else 1.0
        self._applied += alpha * (self._intended - self._applied)
        return SteeringCommand(self._applied, self.name)
