"""The car's physical and actuator parameters, shared by the simulator and the controllers.

The default geometry is that of a first-generation CHERY TIGGO (T11), the paper's car (sec. IV):
wheelbase 2.51 m, length 4.285 m, width 1.765 m, track 1.505 m, kerb mass about 1500 kg
(manufacturer's data sheet figures; the paper gives the car's name only). The tyre, inertia and
actuator values are typical compact-SUV figures, not the TIGGO's own, which are not published.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ._checks import require_positive


@dataclass(frozen=True)
class VehicleParams:
    """Physical and actuator parameters of the car.

    Attributes
    ----------
    wheelbase_m : float
        Distance between the axles, L [m]. CHERY TIGGO: 2.51.
    cg_to_front_m : float
        Distance from the CG to the front axle, l_f [m]; l_r = L - l_f.
    length_m, width_m : float
        Footprint of the body [m], centred on the middle of the wheelbase.
    track_m : float
        Distance between the left and right wheels [m].
    max_steer_rad : float
        Road-wheel steering-angle limit [rad] (0.61 rad = 35 degrees).
    max_steer_rate_radps : float
        Road-wheel steering-rate limit [rad/s] (0.7 rad/s = 40 degrees/s, the low end of the
        40-60 degrees/s that production MPCs constrain to).
    steer_time_constant_s : float
        Time constant of the first-order steering lag [s]; 0 for none.
    actuation_delay_s : float
        Pure delay between a steering command and the actuator [s]; 0 for none.
    max_accel_mps2, max_decel_mps2 : float
        Acceleration and braking limits [m/s^2], both positive.
    speed_gain_per_s : float
        Gain of the proportional speed law [1/s].
    mass_kg : float
        Mass [kg] (dynamic model).
    yaw_inertia_kgm2 : float
        Yaw moment of inertia [kg m^2] (dynamic model).
    cornering_front_npr, cornering_rear_npr : float
        Cornering stiffness of the front and rear axle [N/rad] (dynamic model).
    steering_ratio : float
        Steering-wheel angle over road-wheel angle [-]; used for steering-wheel metrics.
    min_dynamic_speed_mps : float
        Below this speed the dynamic model falls back to the kinematic one (the linear tyre
        model is singular at standstill) [m/s].
    """

    wheelbase_m: float = 2.51
    cg_to_front_m: float = 1.10
    length_m: float = 4.285
    width_m: float = 1.765
    track_m: float = 1.505
    max_steer_rad: float = 0.61
    max_steer_rate_radps: float = 0.70
    steer_time_constant_s: float = 0.10
    actuation_delay_s: float = 0.05
    max_accel_mps2: float = 2.5
    max_decel_mps2: float = 7.0
    speed_gain_per_s: float = 1.0
    mass_kg: float = 1500.0
    yaw_inertia_kgm2: float = 2600.0
    cornering_front_npr: float = 85000.0
    cornering_rear_npr: float = 95000.0
    steering_ratio: float = 16.0
    min_dynamic_speed_mps: float = 3.0

    @property
    def understeer_gradient(self) -> float:
        """K_us = (m / L) (l_r / C_f - l_f / C_r) [rad/(m/s^2)] of the single-track model with
        linear tyres: the steering a curve needs is delta = (L + K_us v^2) kappa (Gillespie,
        *Fundamentals of Vehicle Dynamics*, eq. 6-15); positive, the car understeers (the
        default car: about 0.003 rad/(m/s^2), 1.7 degrees per g, a mild understeer)."""
        return self.mass_kg / self.wheelbase_m * (self.cg_to_rear_m / self.cornering_front_npr
                                                  - self.cg_to_front_m / self.cornering_rear_npr)

    @property
    def sideslip_gradient(self) -> float:
        """k_beta = m l_f / (L C_r) [rad/(m/s^2)]: the steady-state side slip at the centre of
        gravity of the single-track model with linear tyres is beta = l_r kappa - k_beta a_y,
        the rear axle's slip angle m a_y l_f / (L C_r) taken from the kinematic l_r kappa
        (Milliken & Milliken, *Race Car Vehicle Dynamics*, ch. 5; the default car: about
        0.007 rad/(m/s^2))."""
        return self.mass_kg * self.cg_to_front_m / (self.wheelbase_m * self.cornering_rear_npr)

    def __post_init__(self) -> None:
        positive = ("wheelbase_m", "cg_to_front_m", "length_m", "width_m", "track_m",
                    "max_steer_rad", "max_steer_rate_radps", "max_accel_mps2", "max_decel_mps2",
                    "speed_gain_per_s", "mass_kg", "yaw_inertia_kgm2", "cornering_front_npr",
                    "cornering_rear_npr", "steering_ratio", "min_dynamic_speed_mps")
        require_positive(self, positive, "vehicle ")
        for name in ("steer_time_constant_s", "actuation_delay_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 <= value <= 2):
                raise ValueError(f"vehicle {name} must be in [0, 2] s, got {value!r}")
        if self.cg_to_front_m >= self.wheelbase_m:
            raise ValueError(f"vehicle cg_to_front_m ({self.cg_to_front_m}) must be less than "
                             f"wheelbase_m ({self.wheelbase_m})")
        if self.max_steer_rad >= 1.2:
            raise ValueError(f"vehicle max_steer_rad must be below 1.2 rad, "
                             f"got {self.max_steer_rad}")

    @property
    def cg_to_rear_m(self) -> float:
        """Distance from the CG to the rear axle, l_r [m]."""
        return self.wheelbase_m - self.cg_to_front_m

    @property
    def footprint_offset_m(self) -> float:
        """Distance from the CG forward to the centre of the footprint [m]."""
        return self.cg_to_front_m - 0.5 * self.wheelbase_m
