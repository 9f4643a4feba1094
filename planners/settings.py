"""The model-based controllers' settings, in a module of their own so that a configuration
(:mod:`hybrid_drive.config`) can hold them without loading CasADi, OSQP or python-control."""

from __future__ import annotations

from dataclasses import dataclass

from hybrid_drive._checks import require_int_at_least, require_non_negative, require_positive

SOLVERS = ("sqp", "ipopt")
#: Prediction models of the MPCs and the LQR (``nmpc.model``, ``lmpc.model``, ``lqr.model``).
PREDICTION_MODELS = ("kinematic", "dynamic")


def require_prediction_model(settings) -> None:
    """Raise ValueError unless ``settings.model`` is one of :data:`PREDICTION_MODELS`."""
    if settings.model not in PREDICTION_MODELS:
        raise ValueError(f"{type(settings).__name__} model must be one of {PREDICTION_MODELS}, "
                         f"got {settings.model!r}")


@dataclass(frozen=True)
class DisturbanceSettings:
    """The disturbance estimate of offset-free control (:mod:`~hybrid_drive.planners.
    disturbance`), which the MPCs and the LQR share.

    Attributes
    ----------
    offset_free : bool
        Estimate constant disturbances and control with them (offset-free MPC; the LQR takes
        its steady state and its delay compensation with them); False: the nominal model alone.
    disturbance_walk_lateral_mps, disturbance_walk_yaw_radps : float
        Random-walk densities of the lateral-drift and yaw-rate disturbances
        [m/s/sqrt(s)], [rad/s/sqrt(s)]: how fast the estimate follows a change.
    estimate_offset_std_m, estimate_heading_std_rad : float
        Noise of the measured offset and heading, as the estimate weighs them [m, rad].
    """

    offset_free: bool = True
    disturbance_walk_lateral_mps: float = 0.05
    disturbance_walk_yaw_radps: float = 0.02
    estimate_offset_std_m: float = 0.05
    estimate_heading_std_rad: float = 0.005

    def __post_init__(self) -> None:
        require_positive(self, ("disturbance_walk_lateral_mps", "disturbance_walk_yaw_radps",
                                "estimate_offset_std_m", "estimate_heading_std_rad"),
                         f"{type(self).__name__} ")


@dataclass(frozen=True)
class MPCSettings(DisturbanceSettings):
    """What the two MPCs share (see :mod:`~hybrid_drive.planners.nmpc` for the problem).

    Attributes
    ----------
    horizon_steps : int
        N, >= 2.
    step_s : float
        h [s]; the horizon is N h (default 20 x 0.1 = 2 s).
    weight_offset, weight_heading, weight_steer, weight_rate : float
        w_y (at ``reference_speed_mps``) [1/m^2], w_psi [1/rad^2], w_u [1/rad^2],
        w_du [s^2/rad^2].
    reference_speed_mps : float
        Speed at which ``weight_offset`` applies unscaled [m/s].
    max_lateral_accel_mps2 : float
        Lateral acceleration the plan may add to the curve's [m/s^2].
    max_heading_rad : float
        Bound on the planned heading to the lane about the curve's e_psi_ref [rad] (the
        approach angle of a lane change); widened to the current heading when that is larger.
        Without it a change begun slowly (behind a blocked lane) builds a heading that the
        lateral-acceleration limit cannot take back once the car has sped up; and a real car,
        slower to turn than the model, overshoots a change driven at a steep angle.
    model_understeer : bool
        Predict with the car's understeer gradient (the yaw rate v tan(delta) / (L + K_us v^2),
        :mod:`~hybrid_drive.planners.lateral`); False: the pure kinematic bicycle.
    model : str
        The prediction model: ``kinematic`` (the kinematic bicycle of
        :mod:`~hybrid_drive.planners.lateral`, with the understeer of ``model_understeer``)
        or ``dynamic`` (the single-track model with linear tyres of
        :mod:`~hybrid_drive.planners.single_track`, which the linear MPC takes linearised
        about the lane; ``model_understeer`` does not apply).
    recovery_offset_m : float
        Offset from the target [m] beyond which the car, once a lane change has reached its
        target, is taken to be leaving its lane (:class:`~hybrid_drive.planners.lateral.
        LeavingLane`): 0.87 m, where the side of a 1.765 m wide car is on the line of a 3.5 m
        lane, (3.5 - 1.765) / 2. It counts only towards a side without a free lane (the road's
        edge, or a lane blocked beside the car).
    recovery_lateral_accel_mps2 : float
        The lateral-acceleration band while the car is leaving its lane [m/s^2] (never
        narrower than ``max_lateral_accel_mps2``; at or below it, the band never yields): the
        comfort band yields to the correction back into the lane. 2.0 m/s^2, below the 3 m/s^2
        lateral limit of production lane keeping (openpilot) and a fifth of what a dry road
        gives; a car whose tyres turn it slower than the model overshoots a lane change, and a
        band kept at the change's comfort (0.8 m/s^2 for the NMPC) caps the countersteer until
        the car has left the road.
    offset_free, disturbance_walk_lateral_mps, disturbance_walk_yaw_radps
        The disturbance estimate (:class:`DisturbanceSettings`, with
        ``estimate_offset_std_m`` and ``estimate_heading_std_rad``).
    """

    horizon_steps: int = 20
    step_s: float = 0.1
    weight_offset: float = 1.0
    weight_heading: float = 2.0
    weight_steer: float = 1.0
    weight_rate: float = 0.3
    reference_speed_mps: float = 11.0
    max_lateral_accel_mps2: float = 2.5
    max_heading_rad: float = 0.18
    model_understeer: bool = True
    model: str = "kinematic"
    recovery_offset_m: float = 0.87
    recovery_lateral_accel_mps2: float = 2.0

    def __post_init__(self) -> None:
        super().__post_init__()
        require_prediction_model(self)
        if not (isinstance(self.horizon_steps, int) and 2 <= self.horizon_steps <= 200):
            raise ValueError(f"{type(self).__name__} horizon_steps must be an integer in "
                             f"[2, 200], got {self.horizon_steps!r}")
        prefix = f"{type(self).__name__} "
        require_positive(self, ("step_s", "reference_speed_mps", "max_lateral_accel_mps2",
                                "weight_offset", "max_heading_rad", "recovery_offset_m",
                                "recovery_lateral_accel_mps2"), prefix)
        require_non_negative(self, ("weight_heading", "weight_steer", "weight_rate"), prefix)


@dataclass(frozen=True)
class NMPCSettings(MPCSettings):
    """Settings of :class:`NonlinearMPC`: those of
    :class:`~hybrid_drive.planners.lateral.MPCSettings` and

    Attributes
    ----------
    solver : str
        ``sqp`` (fast, real-time iteration) or ``ipopt`` (reference).
    max_sqp_iter : int
        SQP iterations per tick for ``sqp``.
    step_s : float
        As in ``MPCSettings``, but 0.15 s by default: a 3 s horizon. At 0.8 m/s^2 a lane change
        takes about 4.5 s, and a 2 s horizon saw the end of one too late to take the heading
        back within the band on the tyre plants (a metre's overshoot off the road at 60 km/h
        on the wet one, docs/plants.md); the same 20 steps, so the same solve time.
    max_lateral_accel_mps2 : float
        As in ``MPCSettings``, but 0.8 m/s^2 by default: UN R79's 1 m/s^2 for an
        automatically commanded lane change, with a margin (the shared 2.5 m/s^2 fails it).
    """

    solver: str = "sqp"
    max_sqp_iter: int = 1
    step_s: float = 0.15
    max_lateral_accel_mps2: float = 0.8

    def __post_init__(self) -> None:
        super().__post_init__()
        require_int_at_least(self, ("max_sqp_iter",), 1, "NMPCSettings ")
        if self.solver not in SOLVERS:
            raise ValueError(f"NMPCSettings solver must be one of {SOLVERS}, got {self.solver!r}")


@dataclass(frozen=True)
class LMPCSettings(MPCSettings):
    """Settings of :class:`LinearMPC`: those of
    :class:`~hybrid_drive.planners.lateral.MPCSettings`, with

    Attributes
    ----------
    model : str
        ``dynamic`` by default (the NMPC's default is ``kinematic``): on the kinematic model
        the linear MPC overshoots the tyre plants' lane changes at 60 km/h by most of a metre,
        and on noisy perception, with the disturbance estimate frozen at the target jump before
        it has settled, into the road's edge (docs/plants.md).
    step_s : float
        0.15 s by default, a 3 s horizon as the NMPC's: with 2 s its lane changes at 60 km/h
        on noisy perception overshot into the road edge on the tyre plants (7 of 12 navigation
        changes, 3 seeds on the dynamic and the dry Fiala plant; 0 with 3 s), the same 20
        steps (docs/plants.md).
    max_lateral_accel_mps2 : float
        1.5 m/s^2 by default: with the shared 2.5 m/s^2 its lane changes at 60 km/h overshoot
        by a metre on a dynamic plant (the car turns in later than the model) and leave the
        road (docs/plants.md).
    """

    model: str = "dynamic"
    step_s: float = 0.15
    max_lateral_accel_mps2: float = 1.5


@dataclass(frozen=True)
class LQRSettings(DisturbanceSettings):
    """Weights of :class:`LQR`: Q = diag(w_y(v), w_psi, w_delta), R = w_u.

    Attributes
    ----------
    weight_offset, weight_heading, weight_delta, weight_steer : float
        [1/m^2], [1/rad^2], [1/rad^2], [1/rad^2]; ``weight_offset`` at ``reference_speed_mps``.
    reference_speed_mps : float
    max_lateral_accel_mps2 : float
        The command saturates where the lateral acceleration beyond the curve's would exceed
        this, as the MPCs' constraint [m/s^2].
    max_offset_m : float
        The offset error the gain sees is limited to this [m].
    weight_integral : float
        w_z on the integral of the offset error, z = sum e_y dt [1/(m^2 s^2)]: integral action
        against a constant disturbance (a steering offset, a crosswind, understeer); 0: none.
    max_integral_steer_rad : float
        Anti-windup: the integral's share of the command is limited to this [rad]; it does not
        integrate while the offset error is beyond ``max_offset_m`` (a lane change).
    model_understeer : bool
        As the MPCs' ``model_understeer``: the gain is designed on the model with the car's
        understeer gradient.
    model : str
        The model the gain is designed on, as the MPCs' ``model``: ``kinematic`` (x = [e_y,
        e_psi, delta]) or ``dynamic`` (the default: the single-track model with linear tyres,
        x = [e_y, e_psi, delta, v_y, r], the yaw rate measured): on the kinematic model the
        LQR overshoots every lane change at 60 km/h on the tyre plants by most of a metre, and
        on noisy perception one of them crossed the road's edge (docs/plants.md).
    offset_free, disturbance_walk_lateral_mps, disturbance_walk_yaw_radps
        The MPCs' disturbance estimate (:class:`DisturbanceSettings`, with
        ``estimate_offset_std_m`` and ``estimate_heading_std_rad``): on by default, the
        steady state x_ref, u_ref and the delay compensation take it; its integral-free way to
        zero steady offset, which does not wind up through a lane change as the integral of
        ``weight_integral`` did (docs/plants.md).
    """

    weight_offset: float = 1.0
    weight_heading: float = 2.0
    weight_delta: float = 0.0
    weight_steer: float = 2.0
    reference_speed_mps: float = 11.0
    max_lateral_accel_mps2: float = 2.5
    max_offset_m: float = 0.5
    weight_integral: float = 0.0
    max_integral_steer_rad: float = 0.1
    model_understeer: bool = True
    model: str = "dynamic"

    def __post_init__(self) -> None:
        super().__post_init__()
        require_prediction_model(self)
        require_positive(self, ("weight_offset", "weight_steer", "reference_speed_mps",
                                "max_lateral_accel_mps2", "max_offset_m",
                                "max_integral_steer_rad"), "LQRSettings ")
        require_non_negative(self, ("weight_heading", "weight_delta", "weight_integral"),
                             "LQRSettings ")
