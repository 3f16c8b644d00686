"""Safety measures computed from the recorded ground truth (never from a controller's log)."""

from __future__ import annotations

import math

import pandas as pd

from leftturn.planning.conflicts import first_occupation_s
from leftturn.scenario.geometry import JunctionMap


def entry_gap_s(
    leader: pd.DataFrame,
    opposing: pd.DataFrame,
    junction: JunctionMap,
    buffer_in_m: float,
    buffer_out_m: float,
) -> float:
    """Time until an opposing vehicle occupies its conflict area, seen at the last step
    before the leader crosses its stop line, s (NaN if it never crosses).

    The same quantity the base AVs' 5 s rule compares, here from the simulator's truth.
    """
    crossed = leader[leader["route_pos_m"] >= junction.stop_line_route_m]
    if crossed.empty:
        return math.nan
    idx = leader.index.get_loc(crossed.index[0])
    if idx == 0:
        return math.nan
    t_prev = float(leader["time_s"].iloc[idx - 1])
    rows = opposing[opposing["time_s"] == t_prev]
    approaches = []
    for edge, lane, pos, speed in rows[["edge", "lane", "lane_pos_m", "speed_mps"]].itertuples(
        index=False
    ):
        where = junction.opposing_to_stop_line(edge, int(lane), float(pos))
        if where is not None:
            approaches.append((where[0], where[1], float(speed)))
    return first_occupation_s(approaches, junction, buffer_in_m, buffer_out_m)
