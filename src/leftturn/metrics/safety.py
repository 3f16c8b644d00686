"""Safety measures computed from the recorded ground truth (never from a controller's log)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from leftturn.scenario.geometry import JunctionMap
from leftturn.state import GREEN

RED = "ru"
"""SUMO link states that forbid crossing the stop line."""


def entry_gap_s(
    leader: pd.DataFrame,
    opposing: pd.DataFrame,
    junction: JunctionMap,
    buffer_in_m: float,
    buffer_out_m: float,
) -> float:
    """Time until an opposing vehicle occupies its conflict area, seen at the last step
    before the leader crosses its stop line, s (NaN if it never crosses).

    The quantity the base AVs' 5 s rule compares (their camera gives no acceleration: at
    constant speed), here from the simulator's truth and by this module's own arithmetic
    (the metric must not run the planner's code it checks): each opposing front still
    short of its area's far end, ``buffer_out_m`` and a length beyond, reaches the area
    ``buffer_in_m`` early at its recorded speed (at least 0.1 m/s).
    """
    crossed = leader[leader["route_pos_m"] >= junction.stop_line_route_m]
    if crossed.empty:
        return math.nan
    idx = leader.index.get_loc(crossed.index[0])
    if idx == 0:
        return math.nan
    t_prev = float(leader["time_s"].iloc[idx - 1])
    rows = opposing[opposing["time_s"] == t_prev]
    entry = {c.opposing_lane: c.opposing_in_m for c in junction.conflicts}
    far_end = {c.opposing_lane: c.opposing_out_m for c in junction.conflicts}
    best = math.inf
    for edge, lane, pos, speed in rows[["edge", "lane", "lane_pos_m", "speed_mps"]].itertuples(
        index=False
    ):
        where = junction.opposing_to_stop_line(edge, int(lane), float(pos))
        if where is None:
            continue
        k, to_line_m = where
        v = max(float(speed), 0.1)
        if to_line_m + far_end[k] + junction.vehicle_length_m + buffer_out_m <= 0.0:
            continue  # past the area
        best = min(best, max((to_line_m + entry[k] - buffer_in_m) / v, 0.0))
    return best


def _occupations(
    t_s: np.ndarray, s_m: np.ndarray, lo_m: float, hi_m: float
) -> list[tuple[float, float]]:
    """Time intervals in which a front position ``s_m(t)`` lies in ``[lo_m, hi_m]``, s.

    Boundary crossings are interpolated linearly between steps, so the result does not
    snap to the step grid. An interval still open at the last sample ends there.
    """
    inside = (s_m >= lo_m) & (s_m <= hi_m)
    if not inside.any():
        return []
    step = np.diff(inside.astype(np.int8))
    starts = list(np.flatnonzero(step == 1) + 1)  # first sample inside
    ends = list(np.flatnonzero(step == -1) + 1)  # first sample outside again
    if inside[0]:
        starts.insert(0, 0)
    if inside[-1]:
        ends.append(len(s_m))

    def cross(i: int, bound: float) -> float:
        # Between samples i-1 and i, where s passes ``bound``.
        s0, s1 = s_m[i - 1], s_m[i]
        f = 0.0 if s1 == s0 else float(min(max((bound - s0) / (s1 - s0), 0.0), 1.0))
        return float(t_s[i - 1] + f * (t_s[i] - t_s[i - 1]))

    out: list[tuple[float, float]] = []
    for a, b in zip(starts, ends, strict=True):
        start = float(t_s[a]) if a == 0 else cross(a, lo_m if s_m[a - 1] < lo_m else hi_m)
        end = float(t_s[-1]) if b >= len(s_m) else cross(b, hi_m if s_m[b] > hi_m else lo_m)
        out.append((start, end))
    return out


@dataclass(frozen=True)
class AreaOccupation:
    """Who occupied one conflict area when, from the recorded truth."""

    opposing_lane: int
    leader: list[tuple[float, float]]
    opposing: dict[str, list[tuple[float, float]]]


def merged_cut(opposing: pd.DataFrame, junction: JunctionMap) -> pd.DataFrame:
    """The recorded opposing rows without those of a turner once its rear is a body
    length into its exit (``JunctionMap.turner_conflicts``): a right-turner merges into the
    leader's turn road, and past the junction one of the two follows the other in one lane
    (car following, which the SSM's TTC measures); the conflict area of the merge, where
    the two swept bodies overlap, ends there. The paper's through stream passes as it is."""
    exits = {e for _, _, e, _ in junction.roads.opposing_turns}
    if not junction.turner_conflicts or opposing.empty or not exits:
        return opposing
    past = opposing["edge"].isin(exits).to_numpy() & (
        opposing["lane_pos_m"].to_numpy(dtype=float) > 2.0 * junction.vehicle_length_m
    )
    return opposing[~past]


def opposing_paths(opposing: pd.DataFrame, junction: JunctionMap) -> pd.DataFrame:
    """The recorded opposing rows on their through path, with ``path_lane`` and ``s_m``
    (the front's distance past the opposing stop line, negative before it)."""
    if opposing.empty:
        return opposing.assign(path_lane=[], s_m=[])
    # Where a row lies depends on its (edge, lane) alone, up to its position on the lane:
    # map the few distinct pairs, then every row at once.
    pos = opposing["lane_pos_m"].to_numpy(dtype=float)
    pair = opposing.groupby(["edge", "lane"], sort=False).ngroup().to_numpy()
    keys = opposing[["edge", "lane"]].drop_duplicates()
    path_lane = np.full(len(keys), -1)
    offset = np.full(len(keys), math.nan)
    for k, (edge, lane) in enumerate(keys.itertuples(index=False)):
        # distance to the stop line = offset - lane position, on every kind of lane
        where = junction.opposing_to_stop_line(str(edge), int(lane), 0.0)
        if where is not None:
            path_lane[k], offset[k] = where
    out = opposing.assign(path_lane=path_lane[pair], s_m=pos - offset[pair])
    return out[out["path_lane"] >= 0]


def area_occupations(
    leader: pd.DataFrame, paths: pd.DataFrame, junction: JunctionMap
) -> list[AreaOccupation]:
    """Occupation of each conflict area by the leader and by each opposing vehicle
    (``paths``: the recorded opposing rows as :func:`opposing_paths` gives them).

    The area is where the two vehicles' bodies swept along the network's lanes overlap
    (:class:`~leftturn.scenario.geometry.ConflictPoint`): a vehicle occupies it from when
    its front passes ``*_in_m`` until its rear passes ``*_out_m``. The PET itself is
    measured on the recorded bodies (``metrics.bodies``); this serves the forced-yield
    count, which asks where a braking vehicle was heading.
    """
    length = junction.vehicle_length_m
    s_lead = leader["route_pos_m"].to_numpy() - junction.stop_line_route_m
    t_lead = leader["time_s"].to_numpy()
    out = []
    for c in junction.conflicts:
        lead = _occupations(t_lead, s_lead, c.leader_in_m, c.leader_out_m + length)
        opp: dict[str, list[tuple[float, float]]] = {}
        on_lane = paths[paths["path_lane"] == c.opposing_lane]
        lo, hi = c.opposing_in_m, c.opposing_out_m + length
        # Each vehicle's rows together in recorded order, and only the vehicles that were
        # ever on the area (most of those recorded never reach it while recorded).
        codes, names = pd.factorize(on_lane["vid"], sort=True)
        order = np.argsort(codes, kind="stable")
        code = codes[order]
        t = on_lane["time_s"].to_numpy()[order]
        s_m = on_lane["s_m"].to_numpy()[order]
        first = np.searchsorted(code, np.arange(len(names)), side="left")
        last = np.searchsorted(code, np.arange(len(names)), side="right")
        for k in np.unique(code[(s_m >= lo) & (s_m <= hi)]):
            occ = _occupations(t[first[k] : last[k]], s_m[first[k] : last[k]], lo, hi)
            if occ:
                opp[str(names[k])] = occ
        out.append(AreaOccupation(c.opposing_lane, lead, opp))
    return out


def forced_yields(
    areas: list[AreaOccupation],
    paths: pd.DataFrame,
    junction: JunctionMap,
    decel_mps2: float,
    horizon_s: float,
    range_m: float,
) -> int:
    """Opposing vehicles that braked at ``decel_mps2`` or harder on their approach to a
    conflict area (within ``range_m`` before it) while the leader occupied it or was to
    enter it within ``horizon_s``: priority traffic forced to give way. ``paths`` as
    :func:`opposing_paths` gives them."""
    if paths.empty:
        return 0
    forced: set[str] = set()
    by_lane = {c.opposing_lane: c for c in junction.conflicts}
    for area in areas:
        if not area.leader:
            continue
        c = by_lane[area.opposing_lane]
        entry = c.opposing_in_m
        on_lane = paths[paths["path_lane"] == area.opposing_lane]
        if len(on_lane) < 2:
            continue
        # Each vehicle's rows together, in recorded (time) order; differences only
        # between consecutive rows of one vehicle.
        codes, names = pd.factorize(on_lane["vid"], sort=True)
        order = np.argsort(codes, kind="stable")
        vid = codes[order]
        t = on_lane["time_s"].to_numpy()[order]
        v = on_lane["speed_mps"].to_numpy()[order]
        s = on_lane["s_m"].to_numpy()[order]
        same = vid[1:] == vid[:-1]
        acc = np.diff(v) / np.maximum(np.diff(t), 1e-9)
        t1, s1 = t[1:], s[1:]
        hard = same & (acc <= -decel_mps2) & (s1 < entry) & (s1 >= entry - range_m)
        if "signal" in on_lane.columns:
            # Braking for its own yellow or red is the signal's doing, not the leader's.
            green = on_lane["signal"].astype(str).isin(list(GREEN)).to_numpy()[order]
            hard &= green[1:]
        tk, who = t1[hard], vid[1:][hard]
        near = np.zeros(tk.shape, dtype=bool)
        for a0, a1 in area.leader:
            near |= (a0 - horizon_s <= tk) & (tk <= a1)
        forced.update(str(names[k]) for k in np.unique(who[near]))
    return len(forced)


def violations(summary: dict, pet_margin_s: float, leader_controlled: bool) -> list[str]:
    """What broke the safety invariant in one episode, from its truth metrics (empty: none).

    A collision of any vehicle we control fails the run; so, when our controller drives
    the leader, does an opposing vehicle forced to brake or a post-encroachment time
    below the margin."""
    out = []
    if summary.get("controlled_collisions", 0):
        out.append(f"a controlled vehicle collided ({summary.get('collision_detail')})")
    if leader_controlled:
        yields = summary.get("opposing_forced_yields", 0)
        if yields:
            out.append(f"{yields} opposing vehicle(s) forced to brake for the leader")
        pet = summary.get("leader_min_pet_s", math.nan)
        if pet is not None and not math.isnan(pet) and pet < pet_margin_s - 1e-9:
            out.append(f"post-encroachment time {pet:.2f} s below the {pet_margin_s:g} s margin")
        if summary.get("leader_red_entries", 0):
            out.append("the leader crossed its stop line on red")
    return out


def red_entries(vehicle: pd.DataFrame, stop_line_route_m: float) -> int:
    """1 if the vehicle crossed its stop line while its signal showed red, else 0 (from the
    recorded trajectory: the signal at the last step before the crossing)."""
    if vehicle.empty or "signal" not in vehicle.columns:
        return 0
    pos = vehicle["route_pos_m"].to_numpy()
    over = np.flatnonzero(pos >= stop_line_route_m)
    if over.size == 0 or over[0] == 0:
        return 0
    return int(str(vehicle["signal"].iloc[over[0] - 1]) in RED)
