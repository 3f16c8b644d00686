"""The paper's parabolic left-turn path (Section III-C, eq. 7)."""

from __future__ import annotations

import math


def parabolic_arc_length(a_m: float, b_m: float) -> float:
    """Eq. (7): arc length of a parabola with axis length ``a_m`` and chord ``b_m``, m.

    AL = sqrt(b^2 + 16 a^2) / 2 + b^2 / (8 a) ln((4 a + sqrt(b^2 + 16 a^2)) / b).
    The paper takes a = 2.5 w_l and b = 3 w_l for two lanes per direction.
    """
    if a_m <= 0.0 or b_m <= 0.0:
        raise ValueError(f"a_m and b_m must be positive (got {a_m}, {b_m})")
    root = math.sqrt(b_m * b_m + 16.0 * a_m * a_m)
    return 0.5 * root + b_m * b_m / (8.0 * a_m) * math.log((4.0 * a_m + root) / b_m)


def paper_turn_length_m(lane_width_m: float) -> float:
    """The left-turn path length of the paper's model for a lane width, m."""
    return parabolic_arc_length(2.5 * lane_width_m, 3.0 * lane_width_m)
