"""Per-episode metrics computed from recorded trajectories (pure functions)."""

from __future__ import annotations

import numpy as np
import pandas as pd


def travel_time_s(
    traj: pd.DataFrame,
    target_edge: str,
    enter_route_m: float | None = None,
    step_s: float | None = None,
) -> float:
    """Corridor start (departure) to the front reaching the start of ``target_edge``, s.

    The crossing is interpolated within the step in which the vehicle is first seen on the
    target edge (its lane position over its speed), so the result does not snap to the
    0.1 s grid. A target edge shorter than a step's travel may never be seen: the vehicle
    arrives at its end within the step. Then, with ``enter_route_m`` (where the target
    starts along the route) and ``step_s``, the crossing is the last recorded step's
    position driven on at its speed, if that reaches the target within one step. NaN if
    the vehicle never reached the target.
    """
    if traj.empty:
        return float("nan")
    t0 = float(traj["time_s"].iloc[0])
    on = traj[traj["edge"] == target_edge]
    if on.empty:
        if enter_route_m is None or step_s is None:
            return float("nan")
        last = traj.iloc[-1]
        v = float(last["speed_mps"])
        ahead = enter_route_m - float(last["route_pos_m"])
        if v <= 0.0 or ahead < 0.0 or ahead > v * step_s:
            return float("nan")
        return float(last["time_s"]) + ahead / v - t0
    first = on.iloc[0]
    idx = traj.index.get_loc(on.index[0])
    t_prev = float(traj["time_s"].iloc[idx - 1]) if idx > 0 else float(first["time_s"])
    back = float(first["lane_pos_m"]) / max(float(first["speed_mps"]), 1e-6)
    t_enter = max(t_prev, float(first["time_s"]) - back)
    return t_enter - t0


def abrupt_braking_events(
    accel_mps2: np.ndarray,
    threshold_mps2: float,
    speed_mps: np.ndarray | None = None,
    step_s: float = 0.1,
    min_duration_s: float = 0.0,
    min_speed_mps: float = 0.0,
) -> int:
    """Number of "sudden reductions of speed" (the paper's words): maximal runs of
    deceleration >= ``threshold_mps2`` that last at least ``min_duration_s`` and start at a
    speed of at least ``min_speed_mps`` (the speed just before the run).

    With the defaults every run counts, however short or slow (the old definition).
    """
    hard = np.asarray(accel_mps2) <= -threshold_mps2
    if hard.size == 0:
        return 0
    starts = np.flatnonzero(hard & ~np.concatenate(([False], hard[:-1])))
    ends = np.flatnonzero(hard & ~np.concatenate((hard[1:], [False])))
    v = None if speed_mps is None else np.asarray(speed_mps)
    count = 0
    for a, b in zip(starts, ends, strict=True):
        if (b - a + 1) * step_s < min_duration_s - 1e-9:
            continue
        if v is not None and min_speed_mps > 0.0:
            # The speed it was braking from: the sample before the run began.
            v0 = v[a - 1] if a > 0 else v[a] - float(np.asarray(accel_mps2)[a]) * step_s
            if v0 < min_speed_mps:
                continue
        count += 1
    return count


def hardest_decel_mps2(accel_mps2: np.ndarray) -> float:
    """Largest deceleration (positive number), m/s^2; 0 if it never brakes."""
    a = np.asarray(accel_mps2)
    return float(max(0.0, -a.min())) if a.size else 0.0


def stops(speed_mps: np.ndarray, threshold_mps: float = 0.1) -> int:
    """Number of times the speed falls below ``threshold_mps`` (from above)."""
    slow = np.asarray(speed_mps) < threshold_mps
    if slow.size == 0:
        return 0
    starts = slow & ~np.concatenate(([True], slow[:-1]))
    return int(starts.sum())


def waiting_time_s(speed_mps: np.ndarray, step_s: float, threshold_mps: float = 0.1) -> float:
    """Time spent below ``threshold_mps``, s (SUMO's own definition of waiting)."""
    return float((np.asarray(speed_mps) < threshold_mps).sum() * step_s)


def opposing_delay_s(opp: pd.DataFrame, free_speed_mps: float, step_s: float) -> float:
    """The time the opposing vehicles recorded lost against driving at ``free_speed_mps``,
    per vehicle, s: the sum over their recorded steps of ``step_s (1 - v / free)`` (no
    credit for driving faster), over the vehicles seen."""
    if opp.empty:
        return 0.0
    lost = np.clip(1.0 - opp["speed_mps"].to_numpy(float) / free_speed_mps, 0.0, 1.0)
    return float(lost.sum() * step_s / opp["vid"].nunique())


def first_time_at_s(traj: pd.DataFrame, position_m: float) -> float:
    """When the front first reaches ``position_m`` along its route, interpolated, s
    (NaN if it never does)."""
    pos = traj["route_pos_m"].to_numpy()
    t = traj["time_s"].to_numpy()
    idx = np.flatnonzero(pos >= position_m)
    if idx.size == 0:
        return float("nan")
    i = int(idx[0])
    if i == 0 or pos[i] == pos[i - 1]:
        return float(t[i])
    f = (position_m - pos[i - 1]) / (pos[i] - pos[i - 1])
    return float(t[i - 1] + f * (t[i] - t[i - 1]))


def leader_phases_s(
    traj: pd.DataFrame,
    stop_line_m: float,
    lane_clear_m: float,
    travel_time_s: float,
    near_m: float = 10.0,
) -> dict[str, float]:
    """The leader's travel time taken apart, s: ``approach`` (corridor start to ``near_m``
    before the stop line), ``stopline`` (from there over the stop line: slowing, waiting,
    pulling away), ``clear_lane`` (stop line until its rear is off the follower's through
    path, at ``lane_clear_m`` past the line) and ``crossing`` (from there to the start of
    its target road). They add up to the travel time; NaN where it never got that far."""
    if traj.empty:
        return dict.fromkeys(("approach", "stopline", "clear_lane", "crossing"), float("nan"))
    t0 = float(traj["time_s"].iloc[0])
    t_near = first_time_at_s(traj, stop_line_m - near_m)
    t_line = first_time_at_s(traj, stop_line_m)
    t_clear = first_time_at_s(traj, stop_line_m + lane_clear_m)
    return {
        "approach": t_near - t0,
        "stopline": t_line - t_near,
        "clear_lane": t_clear - t_line,
        "crossing": t0 + travel_time_s - t_clear,
    }
