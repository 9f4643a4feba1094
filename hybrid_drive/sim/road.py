"""Multi-lane roads of straight lines, circular arcs and clothoids, with Frenet coordinates.

The reference line is the right road edge (boundary 0). A point is given in Frenet coordinates
(s, d): s the arc length along the reference line [m], d the lateral distance to its left [m].
Lane ``i`` spans ``i * w <= d < (i + 1) * w`` for lane width ``w``.

The reference line's curvature is piecewise linear in s (constant on lines and arcs, linear on
clothoids), so its heading is known in closed form; positions are integrated with the trapezoidal
rule on a 0.05 m grid (error below 1e-5 m over a kilometre of a 250 m arc; a test checks it
against the closed-form circle) and kept every 0.25 m for look-ups.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: Spacing of the stored reference-line samples [m].
SAMPLE_SPACING_M = 0.25
_INTEGRATION_SUBSTEPS = 5

SEGMENT_KINDS = ("straight", "arc", "clothoid")
MARKING_KINDS = ("solid", "dashed")


@dataclass(frozen=True)
class Segment:
    """One piece of the reference line.

    Attributes
    ----------
    kind : str
        ``"straight"``, ``"arc"`` or ``"clothoid"``.
    length_m : float
        Arc length of the piece [m], > 0.
    curvature : float
        Curvature of an arc, positive turning left [1/m] (``1 / radius``); ignored otherwise.
        A clothoid takes its curvature linearly from the end of the piece before it to the start
        of the piece after it.
    """

    kind: str
    length_m: float
    curvature: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in SEGMENT_KINDS:
            raise ValueError(f"segment kind must be one of {SEGMENT_KINDS}, got {self.kind!r}")
        if not (math.isfinite(self.length_m) and self.length_m > 0):
            raise ValueError(f"segment length_m must be positive, got {self.length_m!r}")
        if not math.isfinite(self.curvature) or abs(self.curvature) > 0.2:
            raise ValueError(
                f"segment curvature must be finite with radius >= 5 m, got {self.curvature!r}")
        if self.kind == "arc" and self.curvature == 0:
            raise ValueError("an arc segment needs a non-zero curvature (radius)")


@dataclass(frozen=True)
class RoadSpec:
    """Geometry of a road.

    Attributes
    ----------
    lanes : int
        Number of lanes, >= 1.
    lane_width_m : float
        Width of every lane [m] (the paper uses 3.5 m and 4 m), > 0.
    segments : tuple of Segment
        Pieces of the reference line, in driving order.
    markings : tuple of str
        Marking of each boundary, right edge first (``lanes + 1`` entries, "solid" or "dashed");
        empty means solid edges and dashed lines between lanes.
    """

    lanes: int = 2
    lane_width_m: float = 3.5
    segments: tuple[Segment, ...] = (Segment("straight", 1000.0),)
    markings: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if not (isinstance(self.lanes, int) and 1 <= self.lanes <= 8):
            raise ValueError(f"lanes must be an integer in [1, 8], got {self.lanes!r}")
        if not (math.isfinite(self.lane_width_m) and 0 < self.lane_width_m <= 10):
            raise ValueError(f"lane_width_m must be in (0, 10] m, got {self.lane_width_m!r}")
        if not self.segments:
            raise ValueError("a road needs at least one segment")
        if self.markings:
            if len(self.markings) != self.lanes + 1:
                raise ValueError(f"markings needs lanes + 1 = {self.lanes + 1} entries, "
                                 f"got {len(self.markings)}")
            for m in self.markings:
                if m not in MARKING_KINDS:
                    raise ValueError(f"marking must be one of {MARKING_KINDS}, got {m!r}")
        if self.segments[0].kind == "clothoid" and len(self.segments) == 1:
            raise ValueError("a clothoid segment needs a neighbour to take its curvature from")


def _segment_curvatures(segments: tuple[Segment, ...]) -> list[tuple[float, float]]:
    """Start and end curvature of every segment (clothoids join their neighbours)."""
    ends = []
    for i, seg in enumerate(segments):
        if seg.kind == "straight":
            ends.append((0.0, 0.0))
        elif seg.kind == "arc":
            ends.append((seg.curvature, seg.curvature))
        else:
            before = segments[i - 1] if i > 0 else None
            after = segments[i + 1] if i + 1 < len(segments) else None
            k0 = before.curvature if before is not None and before.kind == "arc" else 0.0
            k1 = after.curvature if after is not None and after.kind == "arc" else 0.0
            ends.append((k0, k1))
    return ends


class Road:
    """A road built from a :class:`RoadSpec`, with Frenet/Cartesian conversion.

    Parameters
    ----------
    spec : RoadSpec
    """

    def __init__(self, spec: RoadSpec) -> None:
        self.spec = spec
        self.lanes = spec.lanes
        self.lane_width = spec.lane_width_m
        self.markings = spec.markings or (
            ("solid",) + ("dashed",) * (spec.lanes - 1) + ("solid",))
        self._starts = np.cumsum([0.0] + [seg.length_m for seg in spec.segments])
        self.length = float(self._starts[-1])
        self._kappa_ends = _segment_curvatures(spec.segments)

        n = int(math.floor(self.length / SAMPLE_SPACING_M)) + 1
        fine = np.linspace(0.0, (n - 1) * SAMPLE_SPACING_M, (n - 1) * _INTEGRATION_SUBSTEPS + 1)
        heading = self.heading_at(fine)
        c, s_ = np.cos(heading), np.sin(heading)
        h = fine[1] - fine[0] if fine.size > 1 else 0.0
        x = np.concatenate([[0.0], np.cumsum(0.5 * h * (c[1:] + c[:-1]))])
        y = np.concatenate([[0.0], np.cumsum(0.5 * h * (s_[1:] + s_[:-1]))])
        step = slice(None, None, _INTEGRATION_SUBSTEPS)
        self.s = fine[step]
        self.x, self.y, self.heading = x[step], y[step], heading[step]
        # Python lists: scalar look-ups in the simulation loop are several times faster on them.
        self._xl, self._yl = self.x.tolist(), self.y.tolist()
        self._cl, self._sl = np.cos(self.heading).tolist(), np.sin(self.heading).tolist()
        self._hl = self.heading.tolist()
        self._kl = self.curvature_at(self.s).tolist()
        self._n = len(self._xl)

    # --- curvature and heading in closed form ------------------------------------------------
    def curvature_at(self, s):
        """Curvature of the reference line at arc length ``s`` [1/m] (array or scalar)."""
        s = np.asarray(s, dtype=float)
        i = np.clip(np.searchsorted(self._starts, s, side="right") - 1, 0,
                    len(self.spec.segments) - 1)
        k0 = np.array([k[0] for k in self._kappa_ends])[i]
        k1 = np.array([k[1] for k in self._kappa_ends])[i]
        length = np.diff(self._starts)[i]
        u = np.clip((s - self._starts[i]) / length, 0.0, 1.0)
        return k0 + (k1 - k0) * u

    def heading_at(self, s):
        """Heading of the reference line at arc length ``s`` [rad] (array or scalar)."""
        s = np.asarray(s, dtype=float)
        k = np.array(self._kappa_ends)
        lengths = np.diff(self._starts)
        seg_turn = 0.5 * (k[:, 0] + k[:, 1]) * lengths
        start_heading = np.concatenate([[0.0], np.cumsum(seg_turn)])
        i = np.clip(np.searchsorted(self._starts, s, side="right") - 1, 0, len(lengths) - 1)
        u = np.clip(s - self._starts[i], 0.0, lengths[i])
        slope = (k[i, 1] - k[i, 0]) / lengths[i]
        return start_heading[i] + k[i, 0] * u + 0.5 * slope * u * u

    def sample_curvature(self, index: int) -> float:
        """Curvature at sample ``index`` (as returned by :meth:`to_frenet`) [1/m]; fast."""
        return self._kl[index]

    def curvature_ahead(self, index: int, step_m: float, count: int) -> tuple:
        """Curvature at ``step_m``, 2 ``step_m`` ... ``count`` ``step_m`` beyond sample ``index``
        along the reference line [1/m] (the last sample's beyond the road's end); fast."""
        stride = max(1, int(round(step_m / SAMPLE_SPACING_M)))
        last = self._n - 1
        return tuple(self._kl[min(index + k * stride, last)] for k in range(1, count + 1))

    # --- lanes ---------------------------------------------------------------------------------
    def boundary_d(self, k: int) -> float:
        """Lateral position of boundary ``k`` (0 = right edge) [m]."""
        return k * self.lane_width

    def lane_centre_d(self, lane: int) -> float:
        """Lateral position of the centre of ``lane`` [m]."""
        return (lane + 0.5) * self.lane_width

    def lane_of(self, d: float) -> int:
        """Index of the lane containing lateral position ``d``; -1 or ``lanes`` off the road."""
        return max(-1, min(self.lanes, int(math.floor(d / self.lane_width))))

    # --- conversions ---------------------------------------------------------------------------
    def to_cartesian(self, s, d):
        """Convert Frenet (s, d) to world (x, y) [m]; arrays broadcast. Extrapolates the ends."""
        s = np.asarray(s, dtype=float)
        d = np.asarray(d, dtype=float)
        sc = np.clip(s, 0.0, self.s[-1])
        x = np.interp(sc, self.s, self.x)
        y = np.interp(sc, self.s, self.y)
        th = np.interp(sc, self.s, self.heading)
        extra = s - sc
        x = x + extra * np.cos(th) - d * np.sin(th)
        y = y + extra * np.sin(th) + d * np.cos(th)
        return x, y

    def to_frenet(self, x: float, y: float, hint: int = -1) -> tuple[float, float, float, int]:
        """Project a world point onto the reference line.

        Parameters
        ----------
        x, y : float
            World position [m].
        hint : int
            Sample index to start a local search from (the previous call's index), which makes
            the projection O(1) in a simulation loop; negative searches all samples.

        Returns
        -------
        s, d : float
            Frenet coordinates [m].
        heading : float
            Reference-line heading at s [rad].
        index : int
            Sample index to pass as the next hint.
        """
        xl, yl, cl, sl, last = self._xl, self._yl, self._cl, self._sl, self._n - 2
        if last < 0:
            raise ValueError("road too short to project onto")
        if hint < 0:
            i = int(np.argmin((self.x - x) ** 2 + (self.y - y) ** 2))
        else:
            i = hint
        i = min(max(i, 0), last)
        for _ in range(64):
            along = (x - xl[i]) * cl[i] + (y - yl[i]) * sl[i]
            if along < 0.0 and i > 0:
                i = max(0, i - max(1, int(-along // SAMPLE_SPACING_M)))
            elif along >= SAMPLE_SPACING_M and i < last:
                i = min(last, i + int(along // SAMPLE_SPACING_M))
            else:
                break
        along = (x - xl[i]) * cl[i] + (y - yl[i]) * sl[i]
        # Interpolate on this sample interval; beyond the road's ends the remainder along the
        # tangent (along2) extrapolates.
        uc = min(max(along / SAMPLE_SPACING_M, 0.0), 1.0)
        th = self._hl[i] + uc * (self._hl[i + 1] - self._hl[i])
        px = xl[i] + uc * (xl[i + 1] - xl[i])
        py = yl[i] + uc * (yl[i + 1] - yl[i])
        c, sn = math.cos(th), math.sin(th)
        along2 = (x - px) * c + (y - py) * sn
        d = -(x - px) * sn + (y - py) * c
        return (i + uc) * SAMPLE_SPACING_M + along2, d, th, i
