"""Run metrics: safety, tracking, smoothness, and the SAE J2944 steering-wheel reversal rate."""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from ..controllers import POLICY_PREFIX

#: Lateral error under which a lane change counts as settled in the target lane [m].
LANE_CHANGE_SETTLED_M = 0.2


def rms(x: np.ndarray) -> float:
    """Root mean square of ``x`` (NaN for an empty array)."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def steering_reversal_rate(angle_deg: np.ndarray, fs_hz: float, cutoff_hz: float,
                           gap_deg: float) -> float:
    """Steering-wheel reversals per minute, as standardised in SAE J2944.

    The algorithm of Markkula & Engström (2006), SAE J2944's reference: low-pass filter the
    steering-wheel angle with a 2nd-order Butterworth filter (applied forward and backward, so
    without phase shift), find its stationary points, then count the upward reversals (a rise of
    at least ``gap_deg`` from the lowest stationary point since the last counted reversal) and
    likewise the downward ones.

    Parameters
    ----------
    angle_deg : numpy.ndarray
        Steering-wheel angle sampled at ``fs_hz`` [deg].
    fs_hz : float
        Sampling rate [Hz].
    cutoff_hz : float
        Low-pass cut-off [Hz]: 0.6 with a 3 degree gap (visual load), 2 with 0.1 degree
        (cognitive load).
    gap_deg : float
        Minimum angle change of a reversal [deg].

    Returns
    -------
    float
        Reversals per minute of signal (0 for a signal shorter than the filter needs).
    """
    theta = np.asarray(angle_deg, dtype=float)
    duration_min = theta.size / fs_hz / 60.0
    if theta.size < 16 or duration_min <= 0:
        return 0.0
    b, a = signal.butter(2, cutoff_hz, fs=fs_hz)
    filtered = signal.filtfilt(b, a, theta)
    slope = np.sign(np.diff(filtered))
    # Stationary points: where the slope changes sign (plateaus keep the previous sign).
    for i in range(1, slope.size):
        if slope[i] == 0:
            slope[i] = slope[i - 1]
    turns = np.flatnonzero(slope[1:] != slope[:-1]) + 1
    points = filtered[np.concatenate([[0], turns, [filtered.size - 1]])]

    def upward(values: np.ndarray) -> int:
        count, k = 0, 0
        for j in range(1, values.size):
            if values[j] - values[k] >= gap_deg:
                count += 1
                k = j
            elif values[j] < values[k]:
                k = j
        return count

    return (upward(points) + upward(-points)) / duration_min


def lane_change_durations(log: dict, lane_changes: list) -> list[float]:
    """Duration of each lane change [s].

    From the tick at which the planner began it (D_i became a change) to the first tick after
    the car crossed into the target lane at which the lateral error to the target is within
    :data:`LANE_CHANGE_SETTLED_M`. A change that never settles is left out.
    """
    t, err = log["t"], np.abs(log["lateral_error"])
    out = []
    for lc in lane_changes:
        if math.isnan(lc.crossed_t):
            continue
        after = np.flatnonzero((t >= lc.crossed_t) & (err <= LANE_CHANGE_SETTLED_M))
        if after.size:
            out.append(float(t[after[0]] - lc.start_t))
    return out


def _wrap_lane(err: np.ndarray, width: np.ndarray) -> np.ndarray:
    """An offset difference taken to the nearest lane: within +-width/2 [m]."""
    return (err + 0.5 * width) % width - 0.5 * width


def estimation_metrics(log: dict) -> dict:
    """Perception and estimator errors against the truth (issue "Kalman lane-state estimator").

    ``raw_rms_offset_m`` / ``raw_rms_heading_rad``: perception alone (the geometry of eq. 2-6
    on the labels, after the sample and hold of dropped cameras) against the true offset to the
    lane centre and heading; ``estimate_rms_offset_m`` / ``estimate_rms_heading_rad``: the
    filter's estimate; ``nis_in_bounds_fraction``: share of the ticks with fused lines whose
    normalised innovation squared lies inside its two-sided 95 % chi-square interval;
    ``estimate_max_jump_m``: the largest change of the estimate's error from one tick to the
    next (a step at a lane crossing would show here); ``estimate_healthy_fraction``. Offset
    differences are taken to the nearest lane, so a lane index that switches a tick earlier in
    one signal than in the other does not count as a lane-width error. The estimator keys are
    None without an estimator.
    """
    from scipy.stats import chi2

    width = log["lane_width_true"]
    raw = _wrap_lane(log["offset_perceived"] - log["offset_true"], width)
    out = {"raw_rms_offset_m": rms(_finite(raw)),
           "raw_rms_heading_rad": rms(_finite(log["heading_perceived"] - log["heading_error"]))}
    est = _wrap_lane(log["est_offset"] - log["offset_true"], width)
    ran = np.isfinite(est)
    if not ran.any():
        return {**out, "estimate_rms_offset_m": None, "estimate_rms_heading_rad": None,
                "nis_in_bounds_fraction": None, "estimate_max_jump_m": None,
                "estimate_healthy_fraction": None}
    dof, nis = log["kf_nis_dof"], log["kf_nis"]
    fused = dof > 0
    nis, dof = nis[fused], dof[fused]
    inside = (nis >= chi2.ppf(0.025, dof)) & (nis <= chi2.ppf(0.975, dof))
    return {**out,
            "estimate_rms_offset_m": rms(est[ran]),
            "estimate_rms_heading_rad": rms(_finite(log["est_heading"] - log["heading_error"])),
            "nis_in_bounds_fraction": float(np.mean(inside)) if fused.any() else None,
            "estimate_max_jump_m": float(np.max(np.abs(np.diff(est[ran])))) if ran.sum() > 1
            else 0.0,
            "estimate_healthy_fraction": float(np.mean(log["est_healthy"][ran]))}


def driver_similarity(log: dict, driver_log: dict) -> dict:
    """How close a run's lateral trajectory is to the driver model's on the same scenario and
    seed: ``dtw_to_driver_m`` (dynamic time warping, dtaidistance, of the lateral positions d
    tick by tick: the square root of the summed squared differences along the best warping
    path [m]) and ``frechet_to_driver_m`` (discrete Frechet distance, similaritymeasures,
    between the (s, d) paths sampled at 10 Hz, every second tick: the O(n m) recursion costs
    0.7 s a run at 20 Hz [m])."""
    from dtaidistance import dtw
    import similaritymeasures

    a = np.ascontiguousarray(log["d"], dtype=np.double)
    b = np.ascontiguousarray(driver_log["d"], dtype=np.double)
    path_a = np.column_stack([log["s"], log["d"]])[::2]
    path_b = np.column_stack([driver_log["s"], driver_log["d"]])[::2]
    return {"dtw_to_driver_m": float(dtw.distance_fast(a, b)),
            "frechet_to_driver_m": float(similaritymeasures.frechet_dist(path_a, path_b))}


def arbiter_metrics(log: dict, learned: str = "lstm") -> dict:
    """How a run shared the car between its controllers (issue "Arbiter").

    ``arbiter_switches``: changes of the active controller; ``time_on_learned_fraction``: share
    of ticks on the learned policy (an arbiter's learned side, the LSTM or a ``policy:FILE``
    alone); ``fallback_reasons``: ticks per reason among the ticks off
    the learned policy (the arbiter's ``diag_reason``; empty for other controllers);
    ``minimal_risk_activations``: starts of a minimal-risk manoeuvre.
    """
    source = log["active_controller"]
    n = len(source)
    switches = int(np.sum(source[1:] != source[:-1])) if n > 1 else 0
    # an arbiter says which side drives (its learned side may be any policy); else by name
    on_learned = log["diag_arbiter_state"] == 0 if "diag_arbiter_state" in log \
        else np.array([s == learned or str(s).startswith(POLICY_PREFIX) for s in source], bool)
    reasons: dict[str, int] = {}
    if "diag_reason" in log:
        for reason in log["diag_reason"][~on_learned]:
            reasons[str(reason)] = reasons.get(str(reason), 0) + 1
    risk = source == "minimal_risk"
    activations = int(risk[0]) + int(np.sum(risk[1:] & ~risk[:-1])) if n else 0
    return {"arbiter_switches": switches,
            "time_on_learned_fraction": float(np.mean(on_learned)) if n else 0.0,
            "fallback_reasons": dict(sorted(reasons.items())),
            "minimal_risk_activations": activations}


def _finite(values: np.ndarray) -> np.ndarray:
    return values[np.isfinite(values)]


def run_metrics(result) -> dict:
    """The ``metrics.json`` content of a :class:`~hybrid_drive.sim.RunResult`.

    Keys (docs/design.md, "The command line"): ``completed``, ``collisions``,
    ``lane_departures``, ``lane_changes``, ``rms_lateral_error_m`` and
    ``max_abs_lateral_error_m`` (to the D_o target lane centre, over the ticks with a
    target; ``target_unknown_fraction`` is the share of ticks without one, when perception
    gave no D_o),
    ``steering_rate_rms_radps`` (road wheel), ``lateral_jerk_rms_mps3``,
    ``steering_reversal_rate_per_min`` (SAE J2944, 0.6 Hz / 3 degrees of steering wheel),
    ``max_lateral_accel_mps2``, ``sim_time_s``, ``wall_time_s``; and
    ``steering_reversal_rate_2hz_per_min`` (2 Hz / 0.1 degree), ``lane_changes_started``,
    ``lane_change_durations_s``, ``mean_lane_change_duration_s``, ``scenario``, ``controller``,
    ``seed``; the perception / estimator errors of :func:`estimation_metrics`; the controller
    shares of :func:`arbiter_metrics`; and ``r79_lane_changes`` (UN R79's lane-change test of
    every change, :func:`hybrid_drive.analysis.r79.lane_change_checks`).
    """
    from .r79 import lane_change_checks

    log = result.log
    dt = result.settings.control_dt_s
    fs = 1.0 / dt
    steer = log["steer"]
    wheel_deg = np.degrees(steer) * result.settings.vehicle.steering_ratio
    durations = lane_change_durations(log, result.lane_changes)
    completed_changes = sum(1 for lc in result.lane_changes if not math.isnan(lc.complete_t))
    err = np.asarray(log["lateral_error"], dtype=float)
    known = err[np.isfinite(err)]  # the ticks on which perception gave a target (D_o)
    return {
        "scenario": result.scenario.name,
        "controller": result.controller,
        "seed": result.seed,
        "completed": bool(result.completed),
        "collisions": int(result.collisions),
        "lane_departures": int(result.lane_departures),
        "lane_changes": int(completed_changes),
        "lane_changes_started": len(result.lane_changes),
        "lane_change_durations_s": durations,
        "mean_lane_change_duration_s": float(np.mean(durations)) if durations else None,
        "rms_lateral_error_m": rms(known),
        "max_abs_lateral_error_m": float(np.max(np.abs(known))) if known.size else math.nan,
        "target_unknown_fraction": 1.0 - known.size / err.size if err.size else 0.0,
        "steering_rate_rms_radps": rms(np.diff(steer) / dt),
        "lateral_jerk_rms_mps3": rms(np.diff(log["lat_accel"]) / dt),
        "steering_reversal_rate_per_min": steering_reversal_rate(wheel_deg, fs, 0.6, 3.0),
        "steering_reversal_rate_2hz_per_min": steering_reversal_rate(wheel_deg, fs, 2.0, 0.1),
        "max_lateral_accel_mps2": float(np.max(np.abs(log["lat_accel"]))) if err.size else 0.0,
        "sim_time_s": float(result.sim_time_s),
        "wall_time_s": float(result.wall_time_s),
        **estimation_metrics(log),
        **arbiter_metrics(log),
        "r79_lane_changes": lane_change_checks(result),
    }

