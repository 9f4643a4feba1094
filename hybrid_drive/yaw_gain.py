"""The car's yaw-rate gain as a driver feels it, and the steering's centre.

A human operator adapts to the controlled element so that the loop's crossover stays put
(McRuer & Jex 1967, the crossover model). The driver model (:mod:`hybrid_drive.sim.driver`)
and the LSTM policy (:mod:`hybrid_drive.models.lstm_policy`) both learnt or were tuned on the
kinematic bicycle; :class:`FeltYawGain` says how this car differs from it, from what the car
side measures:

* the **gain**: the least-squares ratio, with exponential forgetting
  (:data:`YAW_GAIN_MEMORY_S`) and a prior of 1 (:data:`YAW_GAIN_PRIOR`), of the measured yaw
  rate to the kinematic car's yaw rate of the same wheel angle, v tan(delta - centre) / L. An
  understeering car (the tyre plants: 0.6-0.7 of the kinematic yaw rate at 80 km/h) has a gain
  below 1, the kinematic car 1;
* the **centre**: the steering angle that drives straight, from the ticks on a straight
  road: each tick's angle less the angle of its measured yaw rate, atan(r L / (g v))
  (:data:`CENTRE_MEMORY_S`). A misaligned steering (the wheels 0.5 degree off) otherwise reads
  as a car that does not turn at all for the angle held on a straight: the felt gain fell to
  its lower bound (docs/plants.md). Taking only the ticks where the car did not turn as the
  centre misses the first seconds of a misaligned car (it turns until steered back) and takes
  the car's own corrections on a straight for a centre, which made the LSTM's steering on the
  kinematic car less smooth (docs/decisions.md). On the kinematic car with exact labels this
  centre is 0 and the gain 1 (to rounding).

:meth:`FeltYawGain.to_kinematic` and :meth:`FeltYawGain.from_kinematic` map a wheel angle of
this car to the kinematic car's angle of the same steady yaw rate and back:
tan(delta_kin) = gain tan(delta - centre).
"""

from __future__ import annotations

import math
from dataclasses import replace

from .types import CognitiveMap, ControlObservation

#: Memory of the felt yaw-rate gain: time constant of its exponential forgetting [s].
YAW_GAIN_MEMORY_S = 3.0
#: Weight of the prior gain 1, as the squared kinematic yaw rate it equals over 1 s
#: [(rad/s)^2 s]: evidence from yaw rates above about 0.03 rad/s outweighs it.
YAW_GAIN_PRIOR = 0.03 ** 2
#: Range of the felt yaw-rate gain (relative to the kinematic car's).
YAW_GAIN_RANGE = (0.4, 1.5)
#: Memory of the steering's centre (the angle held on a straight road): time constant of its
#: exponential forgetting [s]; its prior, the first tick's angle where that tick is on a
#: straight road (the angle the car was driven straight with before: 0 on a car let go with the
#: wheel at 0, the centre on one started at its trim), else 0, weighs as much as
#: :data:`CENTRE_PRIOR_S` of driving straight [s].
CENTRE_MEMORY_S = 2.0
CENTRE_PRIOR_S = 0.1
#: A straight road, for the centre: |curvature| below this [1/m].
STRAIGHT_CURVATURE = 1e-4
#: Least speed of the kinematic yaw rate [m/s] (the driver's own floor on v).
MIN_SPEED_MPS = 1.0


class FeltYawGain:
    """The felt yaw-rate gain and steering centre of one car (module docstring).

    Parameters
    ----------
    wheelbase_m : float
        The car's wheelbase L [m] (the kinematic yaw rate's).

    Attributes
    ----------
    gain : float
        Measured over kinematic yaw rate, within :data:`YAW_GAIN_RANGE` (1 before any
        evidence).
    centre : float
        The steering angle that drives straight [rad] (0 before any evidence; its prior the
        first tick's angle where the road is straight there, :data:`CENTRE_PRIOR_S`).
    """

    def __init__(self, wheelbase_m: float) -> None:
        self.wheelbase_m = wheelbase_m
        self.reset()

    def reset(self) -> None:
        """Forget the car: gain 1, centre 0."""
        self._gain_sums = [0.0, 0.0]  # sum of r_felt r_kin and of r_kin^2, forgetting
        self._centre_sums = [0.0, 0.0]  # sum of the angle held straight and of the time
        self._centre_prior: float | None = None  # None: the first tick is yet to come
        self.gain = 1.0
        self.centre = 0.0

    def update(self, obs: ControlObservation) -> None:
        """Take in one tick: the measured yaw rate (``obs.cmap.yaw_rate``) against the
        kinematic car's of ``obs.steer``; the centre where the road (``obs.lane.curvature``)
        is straight. A tick without a finite yaw rate is skipped."""
        felt = obs.cmap.yaw_rate
        if not math.isfinite(felt):
            return
        kappa = obs.lane.curvature
        v = max(obs.speed, MIN_SPEED_MPS)
        on_straight = math.isfinite(kappa) and abs(kappa) < STRAIGHT_CURVATURE
        first = self._centre_prior is None
        if first:
            self._centre_prior = 0.0
        if on_straight:
            # the angle that drives straight: this tick's, less the one of its yaw rate
            straight = obs.steer - math.atan(felt * self.wheelbase_m / (self.gain * v))
            if first:
                self._centre_prior = straight
            keep = math.exp(-obs.dt / CENTRE_MEMORY_S)
            self._centre_sums[0] = keep * self._centre_sums[0] + straight * obs.dt
            self._centre_sums[1] = keep * self._centre_sums[1] + obs.dt
            self.centre = ((CENTRE_PRIOR_S * self._centre_prior + self._centre_sums[0])
                           / (CENTRE_PRIOR_S + self._centre_sums[1]))
        kinematic = v * math.tan(obs.steer - self.centre) / self.wheelbase_m
        keep = math.exp(-obs.dt / YAW_GAIN_MEMORY_S)
        self._gain_sums[0] = keep * self._gain_sums[0] + felt * kinematic * obs.dt
        self._gain_sums[1] = keep * self._gain_sums[1] + kinematic * kinematic * obs.dt
        gain = (YAW_GAIN_PRIOR + self._gain_sums[0]) / (YAW_GAIN_PRIOR + self._gain_sums[1])
        self.gain = min(max(gain, YAW_GAIN_RANGE[0]), YAW_GAIN_RANGE[1])

    def to_kinematic(self, steer: float) -> float:
        """The kinematic car's wheel angle [rad] with the steady yaw rate of this car's
        ``steer`` [rad]."""
        return math.atan(self.gain * math.tan(steer - self.centre))

    def kinematic_map(self, cmap: CognitiveMap) -> CognitiveMap:
        """``cmap`` with its wheel angle the kinematic car's (:meth:`to_kinematic`): the map
        as a policy learnt on the kinematic car reads it."""
        return replace(cmap, steer=self.to_kinematic(cmap.steer))

    def from_kinematic(self, steer: float) -> float:
        """This car's wheel angle [rad] with the steady yaw rate of the kinematic car's
        ``steer`` [rad] (the inverse of :meth:`to_kinematic`)."""
        return self.centre + math.atan(math.tan(steer) / self.gain)
