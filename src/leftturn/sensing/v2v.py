"""V2V between the left-turning CAV and connected opposing vehicles: its gap request."""

from __future__ import annotations

from typing import NamedTuple


class LaneWindow(NamedTuple):
    """When the CAV needs one opposing lane's conflict area, s (absolute)."""

    lane: int
    start_s: float
    end_s: float


class GapRequest(NamedTuple):
    """ "Keep out of these conflict areas over these windows": sent every step the CAV
    needs them, from where it is (x, y, m), so that only vehicles in radio range hear it."""

    sent_s: float
    x_m: float
    y_m: float
    windows: tuple[LaneWindow, ...]
