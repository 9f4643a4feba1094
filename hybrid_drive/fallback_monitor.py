"""Is the fallback itself failing? The NMPC's predictions against what the car then did.

A solver can report success while its commands do not do what it planned: a wrong model (a
plant far from the kinematic bicycle), a wrong calibration, a fault between the solver and the
actuator. The arbiter's safety check trusts the NMPC's plans, so it would pass such a failure
on unnoticed: the tracking error grows while every solve succeeds.

The monitor keeps, on every tick the NMPC drives, its plan's offset to the target
``lookahead_s`` ahead, and when that time comes compares it with the measured offset. A
divergence beyond ``divergence_m`` on ``ticks`` consecutive comparisons is a failing fallback.
A change of target (D_o jumps by more than :data:`TARGET_JUMP_M`, a lane change's new lane) or
a tick the NMPC does not drive drops the pending predictions: they were made for another
target or another driver.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

#: A jump of D_o beyond this between ticks is a new target, not motion [m].
TARGET_JUMP_M = 1.0


class FallbackMonitor:
    """Prediction against measurement for the driving NMPC (module docstring).

    Parameters
    ----------
    lookahead_s : float
        How far ahead the plan's prediction is checked [s].
    divergence_m : float
        Offset divergence that counts [m].
    ticks : int
        Consecutive diverged comparisons that make a failing fallback.
    delay_s : float
        The plan's first state is this far ahead of the tick (the actuation delay) [s].
    """

    def __init__(self, lookahead_s: float, divergence_m: float, ticks: int,
                 delay_s: float) -> None:
        self.lookahead_s, self.divergence_m, self.ticks = lookahead_s, divergence_m, ticks
        self.delay_s = delay_s
        self.reset()

    def reset(self) -> None:
        """Nothing pending, no divergence."""
        self._pending: deque = deque()
        self._run = 0
        self._last_d_o = math.nan
        #: The last comparison's divergence [m] (NaN: none this tick).
        self.divergence = math.nan

    @property
    def failing(self) -> bool:
        """The divergence has exceeded ``divergence_m`` on ``ticks`` comparisons in a row."""
        return self._run >= self.ticks

    def update(self, t: float, offset: float, d_o: float, plan, step_s: float,
               driving: bool) -> float:
        """Compare the predictions due at ``t`` with the measured ``offset`` (e_y = -D_o [m])
        and record this tick's plan (``plan``: (commands, states) of the NMPC, or None);
        the divergence [m] (NaN without a comparison)."""
        self.divergence = math.nan
        jumped = math.isfinite(self._last_d_o) and abs(d_o - self._last_d_o) > TARGET_JUMP_M
        self._last_d_o = d_o
        if not driving or plan is None or not math.isfinite(offset) or jumped:
            self._pending.clear()
            self._run = 0
            return self.divergence
        while self._pending and self._pending[0][0] <= t + 1e-9:
            self.divergence = abs(offset - self._pending.popleft()[1])
        if math.isfinite(self.divergence):
            self._run = self._run + 1 if self.divergence > self.divergence_m else 0
        states = plan[1]
        at = (self.lookahead_s - self.delay_s) / step_s
        if 0.0 <= at <= len(states) - 1:
            predicted = float(np.interp(at, np.arange(len(states)), states[:, 0]))
            self._pending.append((t + self.lookahead_s, predicted))
        return self.divergence
