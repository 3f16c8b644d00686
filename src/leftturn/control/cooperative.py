"""A connected opposing vehicle asked to keep out of the CAV's conflict area.

Pure kinematics, one vehicle at a time: can it delay its entry into the area until a
given time by slowing at no more than a comfortable deceleration, never below a minimum
speed; and what speed should it drive to do so. It only ever slows or holds its speed
while it cooperates: a vehicle that sped up again could arrive earlier than the CAV, which
saw it slow, predicted.
"""

from __future__ import annotations

import math


def latest_entry_s(t_s: float, v_mps: float, to_entry_m: float, decel_mps2: float,
                   min_speed_mps: float) -> float:  # fmt: skip
    """The latest time it can enter, ``to_entry_m`` ahead, slowing at ``decel_mps2`` down
    to ``min_speed_mps`` and holding it (s; ``t_s`` when already in)."""
    if to_entry_m <= 0.0:
        return t_s
    if v_mps <= min_speed_mps:
        return t_s + to_entry_m / max(v_mps, 1e-3)
    braking_m = (v_mps * v_mps - min_speed_mps * min_speed_mps) / (2.0 * decel_mps2)
    if braking_m <= to_entry_m:
        return t_s + (v_mps - min_speed_mps) / decel_mps2 + (to_entry_m - braking_m) / min_speed_mps
    # It reaches the area still slowing down: v t - a t^2 / 2 = distance.
    tau = (v_mps - math.sqrt(v_mps * v_mps - 2.0 * decel_mps2 * to_entry_m)) / decel_mps2
    return t_s + tau


def entry_time_s(t_s: float, v_mps: float, u_mps: float, to_entry_m: float,
                 decel_mps2: float) -> float:  # fmt: skip
    """When it enters, slowing from ``v_mps`` to ``u_mps`` at ``decel_mps2`` and then
    holding ``u_mps`` (s)."""
    braking_m = (v_mps * v_mps - u_mps * u_mps) / (2.0 * decel_mps2)
    if braking_m >= to_entry_m:
        tau = v_mps - math.sqrt(max(v_mps * v_mps - 2.0 * decel_mps2 * to_entry_m, 0.0))
        return t_s + tau / decel_mps2
    return t_s + (v_mps - u_mps) / decel_mps2 + (to_entry_m - braking_m) / max(u_mps, 1e-3)


def yielding_speed_mps(t_s: float, v_mps: float, to_entry_m: float, not_before_s: float,
                       decel_mps2: float, min_speed_mps: float) -> float:  # fmt: skip
    """The fastest speed ``u <= v`` that, reached by slowing at ``decel_mps2``, enters no
    earlier than ``not_before_s`` (``min_speed_mps`` if none does: as late as it can)."""
    if to_entry_m <= 0.0 or t_s + to_entry_m / max(v_mps, 1e-3) >= not_before_s:
        return v_mps  # at its speed it is late enough already: hold it
    lo, hi = min(min_speed_mps, v_mps), v_mps
    if entry_time_s(t_s, v_mps, lo, to_entry_m, decel_mps2) < not_before_s:
        return lo
    for _ in range(40):  # entry time falls as u rises: bisection to 1e-12 of the range
        mid = 0.5 * (lo + hi)
        if entry_time_s(t_s, v_mps, mid, to_entry_m, decel_mps2) >= not_before_s:
            lo = mid
        else:
            hi = mid
    return lo
