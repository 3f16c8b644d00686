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
    committed: bool = False
    """It is turning on these windows: a promise made to it must hold whatever happens."""


class YieldPromise(NamedTuple):
    """A connected opposing vehicle's reply: at ``sent_s`` it was ``to_stop_line_m`` from
    its stop line at ``speed_mps`` in ``lane``, and it will not enter that lane's conflict
    area before ``not_before_s`` (nor speed up until then)."""

    lane: int
    to_stop_line_m: float
    speed_mps: float
    sent_s: float
    not_before_s: float


class CourseAhead(NamedTuple):
    """A committed CAV's course, sent over V2V to a CAV behind it on the same path
    (traffic, beyond the paper): when it occupies each conflict area (``windows``, absolute
    s, its own position error included) and where it is over time, sampled: at ``t_s``
    (absolute, s) its front is ``pos_m`` from the stop line they share (negative before
    it) at ``speed_mps``. Past the last sample it goes on at least at the last speed (it
    speeds up to the road's limit once clear of the areas)."""

    sent_s: float
    windows: tuple[LaneWindow, ...]
    t_s: tuple[float, ...]
    pos_m: tuple[float, ...]
    speed_mps: tuple[float, ...]
