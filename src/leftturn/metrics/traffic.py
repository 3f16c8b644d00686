"""Metrics over the whole approach (``[traffic]``), from the recorded truth and SUMO's trip
information (pure functions of frames and files)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd

TRIP_COLUMNS = ["vid", "depart_s", "depart_delay_s", "time_loss_s", "arrived"]


def trips(path: Path) -> pd.DataFrame:
    """SUMO's ``tripinfo`` output (``--tripinfo-output.write-unfinished``): per vehicle its
    departure, its insertion delay and its time loss (the time lost driving below its ideal
    speed), s; ``arrived`` False for a vehicle still on the road at the end."""
    if not path.is_file():
        return pd.DataFrame(columns=TRIP_COLUMNS)
    rows = []
    for trip in ET.parse(path).getroot().iter("tripinfo"):
        rows.append(
            (
                trip.get("id", ""),
                float(trip.get("depart", "nan")),
                float(trip.get("departDelay", "0")),
                float(trip.get("timeLoss", "nan")),
                trip.get("vaporized", "") == "" and float(trip.get("arrival", "-1")) >= 0.0,
            )
        )
    return pd.DataFrame(rows, columns=TRIP_COLUMNS)


def delay_s(frame: pd.DataFrame) -> pd.Series:
    """Each vehicle's delay: its insertion delay (queued before the network's edge) plus
    its time loss, s."""
    return frame["depart_delay_s"] + frame["time_loss_s"]


def rear_end_pairs(
    traj: pd.DataFrame, length_m: float, ttc_threshold_s: float = 1.5
) -> tuple[int, float]:
    """(pairs, min TTC s) of consecutive vehicles on one lane whose time to collision
    fell below ``ttc_threshold_s`` at some step: the one behind closing in on the one just
    ahead, TTC = bumper gap / closing speed (a surrogate safety measure, here from the
    recorded bodies on the lanes SUMO placed them on, not from SSM's own model). Each
    (follower, leader) pair counts once; min TTC over every pair (inf: none closing)."""
    if traj.empty:
        return 0, math.inf
    f = traj[["time_s", "vid", "edge", "lane", "lane_pos_m", "speed_mps"]].sort_values(
        ["time_s", "edge", "lane", "lane_pos_m"], kind="mergesort"
    )
    same = (
        (f["time_s"].to_numpy()[1:] == f["time_s"].to_numpy()[:-1])
        & (f["edge"].to_numpy()[1:] == f["edge"].to_numpy()[:-1])
        & (f["lane"].to_numpy()[1:] == f["lane"].to_numpy()[:-1])
    )
    pos = f["lane_pos_m"].to_numpy()
    v = f["speed_mps"].to_numpy()
    # Row i behind row i + 1 (sorted by position along the lane).
    gap = pos[1:] - length_m - pos[:-1]
    closing = v[:-1] - v[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(same & (closing > 0.0), np.maximum(gap, 0.0) / closing, np.inf)
    vids = f["vid"].to_numpy()
    hit = np.flatnonzero(ttc < ttc_threshold_s)
    pairs = {(vids[i], vids[i + 1]) for i in hit}
    return len(pairs), float(ttc.min()) if ttc.size else math.inf


def first_on_edge_s(traj: pd.DataFrame, edge: str) -> pd.Series:
    """Per vehicle, the first recorded time on ``edge``, s (vehicles never on it absent)."""
    on = traj[traj["edge"] == edge]
    return on.groupby("vid")["time_s"].min()


def first_time_over_s(traj: pd.DataFrame, route_m: float) -> pd.Series:
    """Per vehicle, the first recorded time its odometer is at or past ``route_m``, s."""
    over = traj[traj["route_pos_m"] >= route_m]
    return over.groupby("vid")["time_s"].min()


def throughput_vph(times_s: pd.Series, start_s: float, duration_s: float) -> float:
    """Vehicles per hour among ``times_s`` that fall in [start, start + duration)."""
    n = int(((times_s >= start_s) & (times_s < start_s + duration_s)).sum())
    return n * 3600.0 / duration_s


def quantile(values: pd.Series, q: float) -> float:
    """The ``q`` quantile (NaN for no values)."""
    return float(values.quantile(q)) if len(values) else math.nan


HCM_CRITICAL_HEADWAY_S = 4.5
"""HCM 2010 (Ch. 31), permitted left turn: the critical headway t_cg, s."""
HCM_FOLLOW_UP_S = 2.5
"""HCM 2010 (Ch. 31), permitted left turn: the follow-up headway t_fh, s."""


def hcm_permitted_saturation_vph(
    opposing_vph: float,
    critical_headway_s: float = HCM_CRITICAL_HEADWAY_S,
    follow_up_s: float = HCM_FOLLOW_UP_S,
) -> float:
    """The Highway Capacity Manual's saturation flow of a permitted left turn through an
    opposing flow ``opposing_vph`` (all opposing lanes, veh/h), veh/h:
    s_p = v_o exp(-v_o t_cg / 3600) / (1 - exp(-v_o t_fh / 3600)) (gap acceptance in a
    random opposing stream)."""
    v = opposing_vph
    if v <= 0.0:
        return 3600.0 / follow_up_s
    return (
        v * math.exp(-v * critical_headway_s / 3600.0) / (1.0 - math.exp(-v * follow_up_s / 3600.0))
    )


def hcm_permitted_capacity_vph(
    opposing_vph: float,
    unsaturated_green_s: float,
    cycle_s: float,
    sneakers_per_cycle: float = 0.0,
) -> float:
    """A permitted left turn's capacity, veh/h: its saturation flow over the part of the
    green left after the opposing queue has cleared (g_u / C), plus the sneakers that
    clear at the end of each green (``sneakers_per_cycle``; 0 for a green without end)."""
    per_cycle = sneakers_per_cycle * 3600.0 / cycle_s if math.isfinite(cycle_s) else 0.0
    return hcm_permitted_saturation_vph(opposing_vph) * unsaturated_green_s / cycle_s + per_cycle


def queue_clearance_s(arrival_vph: float, saturation_vph: float, red_s: float) -> float:
    """How long the queue of one lane that stood through ``red_s`` takes to clear at the
    start of its green, discharging at ``saturation_vph`` while ``arrival_vph`` keeps
    arriving (a deterministic queue), s."""
    return arrival_vph * red_s / (saturation_vph - arrival_vph)
