"""Following a vehicle ahead (traffic): Krauss's safe speed, and whether a planned course
keeps it behind the committed course of a CAV ahead on the same path.

A CAV behind a committed CAV may plan into the same gap (docs/traffic.md, "two CAVs in a
row") only if its own plan never needs a speed above the safe following speed behind the
one ahead: the episode cuts any command to that speed, and a plan cut short would occupy
the conflict areas later than it proved.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from leftturn.sensing.v2v import CourseAhead

CAV_REACTION_S = 1.0
"""The reaction time of a CAV's safe following speed, s (its SUMO type's ``tau``)."""


def safe_following_mps(
    v_mps: float,
    lead_speed_mps: float,
    gap_m: float,
    decel_mps2: float,
    tau_s: float,
    min_gap_m: float,
) -> float:
    """Krauss's safe speed behind a vehicle ahead: the speed from which, reacting after
    ``tau_s`` and braking at ``decel_mps2``, it stops behind where the vehicle ahead stops
    braking as hard, ``min_gap_m`` short of it, m/s (>= 0)."""
    g = gap_m - min_gap_m
    mean = 0.5 * (v_mps + lead_speed_mps)
    return max(0.0, lead_speed_mps + (g - lead_speed_mps * tau_s) / (mean / decel_mps2 + tau_s))


def following_cap_mps(
    v_mps: float,
    lead_speed_mps: float,
    gap_m: float,
    comfort_decel_mps2: float,
    emergency_decel_mps2: float,
    min_gap_m: float,
    dt_s: float,
) -> float:
    """The most a controlled vehicle may be commanded behind one ``gap_m`` ahead of it on
    its route: Krauss's safe speed (its comfort deceleration, :data:`CAV_REACTION_S`), but
    never a harder slowdown in one step than its emergency deceleration, m/s."""
    cap = safe_following_mps(
        v_mps, lead_speed_mps, gap_m, comfort_decel_mps2, CAV_REACTION_S, min_gap_m
    )
    return max(cap, v_mps - emergency_decel_mps2 * dt_s)


def ahead_at(course: CourseAhead, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Front position (m from the stop line) and speed (m/s) of the CAV ahead at ``t_s``:
    interpolated between its samples, at its last speed past them (it speeds up there,
    so that is the least it does). Before its first sample it is where that says."""
    ts = np.asarray(course.t_s)
    pos = np.asarray(course.pos_m)
    spd = np.asarray(course.speed_mps)
    p = np.interp(t_s, ts, pos)
    v = np.interp(t_s, ts, spd)
    beyond = t_s > ts[-1]
    if beyond.any():
        p = np.where(beyond, pos[-1] + spd[-1] * (t_s - ts[-1]), p)
    return p, v


def keeps_behind(
    own_position: Callable[[float], float],
    own_speed: Callable[[float], float],
    t0_s: float,
    t1_s: float,
    course: CourseAhead,
    length_m: float,
    min_gap_m: float,
    decel_mps2: float,
    tau_s: float,
    dt_s: float,
    slack_m: float,
) -> bool:
    """Does a planned course (front position from the stop line, m, and speed, m/s, at
    absolute times) from ``t0_s`` to ``t1_s`` keep every step's speed at or below the safe
    following speed behind the CAV ahead (its ``length_m`` body, the gap short by
    ``slack_m`` for the errors of both), and its body behind that one's?"""
    if t1_s <= t0_s:
        return True
    n = int(np.ceil((t1_s - t0_s) / dt_s)) + 1
    t = t0_s + dt_s * np.arange(n)
    p_ahead, v_ahead = ahead_at(course, t)
    for k in range(n - 1):
        gap = p_ahead[k] - length_m - own_position(float(t[k])) - slack_m
        if gap < 0.0:
            return False
        v = own_speed(float(t[k]))
        cap = safe_following_mps(v, float(v_ahead[k]), gap, decel_mps2, tau_s, min_gap_m)
        if own_speed(float(t[k + 1])) > cap + 1e-6:
            return False
    return True
