"""Occupation of the conflict areas by opposing vehicles (Sections III-B and III-C)."""

from __future__ import annotations

import math
from collections.abc import Iterable

from leftturn.scenario.geometry import JunctionMap


def first_occupation_s(
    approaches: Iterable[tuple[int, float, float]],
    junction: JunctionMap,
    buffer_in_m: float,
    buffer_out_m: float,
) -> float:
    """Time until the first of ``approaches`` occupies its lane's conflict area, s.

    ``approaches`` are (opposing lane, distance of the front to the opposing stop line in
    m, speed in m/s). A vehicle occupies the area from when its front is ``buffer_in_m``
    before the crossing point until its rear is ``buffer_out_m`` past it (interpretation.md,
    eqs. 8-11), at constant speed. 0 when one occupies it now; infinity for none coming.
    """
    best = math.inf
    length = junction.vehicle_length_m
    crossing = {c.opposing_lane: c.opposing_s_m for c in junction.conflicts}
    for lane, to_stop_line_m, speed_mps in approaches:
        to_crossing = to_stop_line_m + crossing[lane]
        if to_crossing > buffer_in_m:
            best = min(best, (to_crossing - buffer_in_m) / max(speed_mps, 0.1))
        elif -to_crossing < length + buffer_out_m:
            return 0.0
    return best
