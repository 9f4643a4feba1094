"""UN Regulation 79's lane-change test for automatically commanded steering (ACSF category C),
applied to every lane change of a run.

Pass conditions (UN Regulation No. 79, ACSF category C lane-change test, and its measurement
annex):

- lateral acceleration at the centre of gravity, beyond the lane curvature's v^2 kappa, after a
  4th-order Butterworth low-pass at 0.5 Hz on data at 100 Hz or more, not above 1 m/s^2;
- lateral jerk, the 500 ms moving average of the derivative of that filtered acceleration, not
  above 5 m/s^3;
- the manoeuvre done in less than 5 s (passenger car) as one continuous movement.

Choices where the text leaves room:

- the signal is the simulator's lateral acceleration at the physics rate (100 Hz by default,
  ``RunResult.fine_log``), filtered causally over the whole run (``scipy.signal.sosfilt``, as a
  measuring system filters on line), so the filter has settled before a change begins;
- the manoeuvre runs, as R79 defines it, from the moment the outer edge of the leading front
  wheel touches the boundary crossed to the moment the trailing rear wheel has fully crossed it
  (wheel positions from the centre of gravity's lateral position, the heading and the track;
  tyre width neglected); the acceleration and jerk limits are checked over the lane-change
  procedure, from the tick Algorithm 2 began the change to the end of the manoeuvre;
- one continuous movement: the lateral velocity towards the target lane never reverses during
  the manoeuvre (a reversal below 0.05 m/s is taken as noise);
- R79's "lateral movement not before 1 s after the procedure starts" needs a direction-indicator
  phase that this system does not have; it is reported as ``movement_delay_s`` (the time from
  the procedure's start to the manoeuvre's start), not judged.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from ..types import Intention

MAX_LATERAL_ACCEL_MPS2 = 1.0
MAX_LATERAL_JERK_MPS3 = 5.0
MAX_MANOEUVRE_S = 5.0
FILTER_ORDER, FILTER_CUTOFF_HZ = 4, 0.5
JERK_WINDOW_S = 0.5
MIN_RATE_HZ = 100.0
_REVERSAL_MPS = 0.05


def filtered_lateral_accel(fine_log: dict, curvature_accel: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, filtered lateral acceleration, jerk) of a physics-rate trace.

    Parameters
    ----------
    fine_log : dict
        ``t`` [s] and ``lat_accel`` [m/s^2] at 100 Hz or more.
    curvature_accel : numpy.ndarray, optional
        The lane curvature's share v^2 kappa at the same instants [m/s^2], taken off first.

    Raises
    ------
    ValueError
        If the trace is sampled below 100 Hz.
    """
    t, a = np.asarray(fine_log["t"], float), np.asarray(fine_log["lat_accel"], float)
    if t.size < 2:
        return t, a, np.zeros_like(a)
    fs = 1.0 / float(np.median(np.diff(t)))
    if fs < MIN_RATE_HZ - 1e-6:
        raise ValueError(f"R79 needs lateral acceleration at {MIN_RATE_HZ:g} Hz or more, "
                         f"got {fs:.1f} Hz")
    if curvature_accel is not None:
        a = a - curvature_accel
    sos = signal.butter(FILTER_ORDER, FILTER_CUTOFF_HZ, fs=fs, output="sos")
    filtered = signal.sosfilt(sos, a)
    derivative = np.gradient(filtered, t)
    n = max(1, int(round(JERK_WINDOW_S * fs)))
    jerk = np.convolve(derivative, np.ones(n) / n, mode="full")[:derivative.size]
    return t, filtered, jerk


def lane_change_checks(result) -> list[dict]:
    """The R79 lane-change test for each lane change of a
    :class:`~hybrid_drive.sim.RunResult` (module docstring).

    Returns
    -------
    list of dict
        Per change: ``direction``, ``start_t``, ``manoeuvre_start_t``, ``manoeuvre_s``,
        ``movement_delay_s``, ``max_lateral_accel_mps2``, ``max_lateral_jerk_mps3``,
        ``continuous``, ``accel_ok``, ``jerk_ok``, ``duration_ok``, ``passed``. A change whose
        manoeuvre never ended (the car never fully crossed) has ``manoeuvre_s`` NaN and fails.
    """
    log, vp, road = result.log, result.settings.vehicle, result.road
    t, d, heading = log["t"], log["d"], log["heading_error"]
    fine = result.fine_log
    kappa_fine = np.interp(fine["t"], t, log["curvature_true"] * log["speed"] ** 2)
    tf, acc, jerk = filtered_lateral_accel(fine, kappa_fine)
    half = 0.5 * vp.track_m
    out = []
    for lc in result.lane_changes:
        left = lc.direction == Intention.CHANGE_LEFT
        sign = 1.0 if left else -1.0
        i0 = int(np.searchsorted(t, lc.start_t))
        lane0 = int(log["lane_index"][i0])
        boundary = road.lane_width * (lane0 + 1 if left else lane0)
        sin_h = np.sin(heading)
        # leading front wheel's outer edge, trailing rear wheel's inner edge, towards the target
        front = sign * (d + vp.cg_to_front_m * sin_h) + half
        rear = sign * (d - vp.cg_to_rear_m * sin_h) - half
        after = np.arange(t.size) >= i0
        touch = np.flatnonzero(after & (front >= sign * boundary))
        start_m = float(t[touch[0]]) if touch.size else math.nan
        crossed = np.flatnonzero(after & (rear >= sign * boundary) & (t >= start_m)) \
            if touch.size else np.array([], int)
        end_m = float(t[crossed[0]]) if crossed.size else math.nan
        duration = end_m - start_m
        if math.isfinite(duration):
            inside = (t >= start_m) & (t <= end_m)
            lateral_v = sign * np.gradient(d, t)[inside]
            continuous = bool(np.all(lateral_v > -_REVERSAL_MPS))
            window = (tf >= lc.start_t) & (tf <= end_m)
        else:
            continuous = False
            window = tf >= lc.start_t
        max_a = float(np.max(np.abs(acc[window]))) if window.any() else math.nan
        max_j = float(np.max(np.abs(jerk[window]))) if window.any() else math.nan
        accel_ok = bool(max_a <= MAX_LATERAL_ACCEL_MPS2)
        jerk_ok = bool(max_j <= MAX_LATERAL_JERK_MPS3)
        duration_ok = bool(duration < MAX_MANOEUVRE_S)
        out.append({"direction": "left" if left else "right", "start_t": float(lc.start_t),
                    "manoeuvre_start_t": start_m, "manoeuvre_s": duration,
                    "movement_delay_s": start_m - float(lc.start_t),
                    "max_lateral_accel_mps2": max_a, "max_lateral_jerk_mps3": max_j,
                    "continuous": continuous, "accel_ok": accel_ok, "jerk_ok": jerk_ok,
                    "duration_ok": duration_ok,
                    "passed": accel_ok and jerk_ok and duration_ok and continuous})
    return out
