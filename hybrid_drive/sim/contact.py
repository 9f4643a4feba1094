"""Collision and lane-departure checks on vehicle footprints."""

from __future__ import annotations

import math


def rectangle_corners(cx: float, cy: float, yaw: float, length: float,
                      width: float) -> list[tuple[float, float]]:
    """Corners of an oriented rectangle centred at (cx, cy) [m], counter-clockwise."""
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = 0.5 * length, 0.5 * width
    return [(cx + c * dx - s * dy, cy + s * dx + c * dy)
            for dx, dy in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))]


def rectangles_overlap(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> bool:
    """Separating-axis test for two convex quadrilaterals given by their corners."""
    for poly in (a, b):
        for i in range(4):
            x0, y0 = poly[i]
            x1, y1 = poly[(i + 1) % 4]
            nx, ny = y0 - y1, x1 - x0  # edge normal
            pa = [nx * x + ny * y for x, y in a]
            pb = [nx * x + ny * y for x, y in b]
            if max(pa) < min(pb) or max(pb) < min(pa):
                return False
    return True


def wheels_off_road(d: float, heading: float, cg_to_front: float, cg_to_rear: float,
                    track: float, road_width: float) -> bool:
    """True when any wheel centre is off the road (outside ``0 <= d <= road_width``).

    Parameters
    ----------
    d : float
        Lateral position of the CG from the right road edge [m].
    heading : float
        Heading relative to the road [rad].
    cg_to_front, cg_to_rear, track : float
        Wheel positions relative to the CG [m].
    road_width : float
        Distance between the outer road edges [m].

    Notes
    -----
    Wheel positions are projected with the local road direction; the error of neglecting the
    road's curvature over the 1.4 m from CG to axle is below 5 mm for radii over 200 m.
    """
    sh, ch = math.sin(heading), math.cos(heading)
    half = 0.5 * track
    for fx in (cg_to_front, -cg_to_rear):
        for fy in (half, -half):
            dw = d + fx * sh + fy * ch
            if dw < 0.0 or dw > road_width:
                return True
    return False
