"""Obstacle confirmation between perception and Algorithm 1: phantom obstacles out.

The paper's pipeline feeds each camera's obstacle row straight into Algorithm 1 (sec. III-A),
so one wrong reading starts a lane change that Algorithm 2 carries through. This is the
obstacle tracker the paper does not have, in the spirit of a radar tracker's M-of-N track
confirmation: per camera view (the obstacle of the left, ego and right lane),

* a **new obstacle** counts only after ``confirm_ticks`` detections in a row from *trusted*
  frames whose gaps agree with a stopped or slower obstacle ahead: between the last gap minus
  the distance travelled, less a tolerance, and the last gap plus the tolerance, with the
  tolerance ``gate_m + gate_fraction * gap`` (perception's error grows with distance: eq. 6);
* a **confirmed obstacle** follows every consistent trusted detection; ``delete_ticks``
  trusted frames in a row that see no obstacle in that lane end it (the car passed it, or it
  drove away), and until then it is dead-reckoned as stopped: one missed detection of the
  car beside the car (a network sees a near obstacle in most frames, not in all) must not
  free the lane for Algorithm 1's change into it, which Algorithm 2 then carries through;
* an **untrusted frame** (the camera held after a dropout, a frozen or late frame, or, with the
  lane filter, a frame whose lane lines the filter's gate rejected) changes nothing that is
  confirmed: a confirmed obstacle is dead-reckoned as stopped (its gap shrinks by the distance
  travelled, the conservative guess for a car ahead), and candidates start again;
* a detection that disagrees with a confirmed obstacle starts a candidate; when that one is
  confirmed it replaces the old (another car cut in, or the first was passed and a farther
  one is seen).

A view whose lane does not exist (gap 0 from eq. 2-6) passes through unchanged. The tracks are
per lane relative to perception's ego lane, so when the car crosses into another lane they move
one view over with it (``lane_shift``): the obstacle that was ahead is now beside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ._checks import require_int_at_least, require_positive


@dataclass(frozen=True)
class TrackerSettings:
    """Settings of :class:`ObstacleTracker`.

    Attributes
    ----------
    confirm_ticks : int
        Consecutive consistent trusted detections before a new obstacle counts [ticks]. 3 at
        20 Hz is 0.1 s of added latency for a real obstacle (1.1 m at 40 km/h).
    gate_m : float
        Absolute part of the tolerance on the gap's change from one tick to the next [m].
    gate_fraction : float
        Part of the tolerance proportional to the gap [-] (an obstacle row error of 1 px is
        about 17 % of the distance at 40 m, eq. 6).
    delete_ticks : int
        Consecutive trusted frames without the obstacle before a confirmed one ends [ticks]. 4
        at 20 Hz holds a passed obstacle 0.2 s longer (the return to its lane waits 2.2 m at
        40 km/h); a network that misses a near obstacle in a quarter of its frames misses it
        4 frames in a row in 0.4 % of them, if the misses were independent.
    """

    confirm_ticks: int = 3
    gate_m: float = 2.0
    gate_fraction: float = 0.25
    delete_ticks: int = 4

    def __post_init__(self) -> None:
        require_int_at_least(self, ("confirm_ticks", "delete_ticks"), 1, "tracker ")
        require_positive(self, ("gate_m", "gate_fraction"), "tracker ")


class _Track:
    """One lane's obstacle: the confirmed gap (``inf``: none), the candidate, and the trusted
    frames in a row that have not seen the confirmed one."""

    __slots__ = ("gap", "candidate", "count", "misses")

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.gap, self.candidate, self.count, self.misses = math.inf, math.inf, 0, 0


class ObstacleTracker:
    """Confirmed obstacle gaps of the three views (module docstring).

    Parameters
    ----------
    settings : TrackerSettings, optional
    """

    def __init__(self, settings: TrackerSettings | None = None) -> None:
        self.settings = settings or TrackerSettings()
        self.reset()

    def reset(self) -> None:
        """Forget every obstacle (a new drive)."""
        self._tracks = [_Track(), _Track(), _Track()]

    def _agrees(self, previous: float, gap: float, travelled: float) -> bool:
        tol = self.settings.gate_m + self.settings.gate_fraction * previous
        return previous - travelled - tol <= gap <= previous + tol

    def shift(self, lanes: int) -> None:
        """Move the tracks with a lane crossing: ``lanes`` +1 / -1 when perception's ego lane
        became the one to its left / right (the left view's obstacle is now ahead, the one
        ahead beside on the right), 0 for none."""
        if lanes == 1:
            self._tracks = [_Track(), self._tracks[0], self._tracks[1]]
        elif lanes == -1:
            self._tracks = [self._tracks[1], self._tracks[2], _Track()]
        elif lanes:
            self.reset()

    def step(self, gaps: tuple[float, float, float], trusted: tuple[bool, bool, bool],
             exists: tuple[bool, bool, bool], travelled_m: float) -> tuple[float, float, float]:
        """Advance one tick.

        Parameters
        ----------
        gaps : tuple of float
            Perceived free distance ahead in the left, ego and right lane (eq. 6; ``inf``: no
            obstacle) [m].
        trusted : tuple of bool
            Whether each view's reading of this tick can be believed (module docstring).
        exists : tuple of bool
            Whether each view's lane exists; a missing lane's gap passes through.
        travelled_m : float
            Distance the car moved since the previous tick [m].

        Returns
        -------
        tuple of float
            The confirmed gaps, in the same order [m].
        """
        travelled = max(0.0, travelled_m) if math.isfinite(travelled_m) else 0.0
        out = []
        for track, gap, ok, lane in zip(self._tracks, gaps, trusted, exists):
            if not lane:
                track.clear()
                out.append(gap)
                continue
            coasted = max(0.0, track.gap - travelled) if math.isfinite(track.gap) else math.inf
            if not ok or math.isnan(gap):
                track.gap, track.candidate, track.count = coasted, math.inf, 0
            elif math.isinf(gap):
                track.misses += 1
                if not math.isfinite(coasted) or track.misses >= self.settings.delete_ticks:
                    track.clear()
                else:
                    track.gap, track.candidate, track.count = coasted, math.inf, 0
            elif math.isfinite(track.gap) and self._agrees(track.gap, gap, travelled):
                track.gap, track.candidate, track.count, track.misses = gap, math.inf, 0, 0
            else:
                if track.count and self._agrees(track.candidate, gap, travelled):
                    track.count += 1
                else:
                    track.count = 1
                track.candidate = gap
                track.gap = coasted
                if track.count >= self.settings.confirm_ticks:
                    track.gap, track.candidate, track.count, track.misses = gap, math.inf, 0, 0
            out.append(track.gap)
        return out[0], out[1], out[2]


__all__ = ["ObstacleTracker", "TrackerSettings"]
