"""The trapezoidal approach to the initial point of deceleration (Section III-D, Fig. 4c).

From its current speed the CAV changes speed at a constant rate to a cruise speed, holds it
to the initial point of deceleration, follows the inflow profile (eq. 15) to the stop line,
then the outflow profile (eq. 16) into the minor road. The cruise speed is what times the
arrival to the chosen gap; it may not exceed the speed limit + 2.24 m/s (5 mph).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

from leftturn.planning.profiles import (
    ProfileBounds,
    ProfileResult,
    inflow_problem,
    outflow_problem,
)

__all__ = ["ProfileBounds", "ApproachPlan", "outflow_for", "plan_for_arrival", "reachable_plans"]


@lru_cache(maxsize=4096)
def _inflow(v0: float, distance: float, bounds: ProfileBounds) -> ProfileResult:
    return inflow_problem(v0, distance, bounds).solve_analytic()


@lru_cache(maxsize=1024)
def outflow_for(v0: float, bounds: ProfileBounds) -> ProfileResult:
    return outflow_problem(v0, bounds).solve_analytic()


@dataclass(frozen=True)
class ApproachPlan:
    """Speed and position over time from ``t0_s``, in the corridor's frame (m from the
    stop line: negative before it)."""

    t0_s: float
    v0_mps: float
    cruise_mps: float
    rate_mps2: float
    change_s: float
    cruise_s: float
    inflow: ProfileResult
    outflow: ProfileResult
    start_m: float
    """Position at t0, relative to the stop line (negative)."""

    @property
    def deceleration_point_s(self) -> float:
        """Time of the initial point of deceleration (absolute, s)."""
        return self.t0_s + self.change_s + self.cruise_s

    @property
    def arrival_s(self) -> float:
        """Time of crossing the stop line (absolute, s)."""
        return self.deceleration_point_s + self.inflow.duration_s

    def speed(self, t_s: float) -> float:
        t = t_s - self.t0_s
        if t <= self.change_s:
            return self.v0_mps + self.rate_mps2 * max(t, 0.0)
        t -= self.change_s
        if t <= self.cruise_s:
            return self.cruise_mps
        t -= self.cruise_s
        if t <= self.inflow.duration_s:
            return self.inflow.speed(t)
        return self.outflow.speed(t - self.inflow.duration_s)

    def position(self, t_s: float) -> float:
        """Position relative to the stop line at ``t_s`` (negative before it), m."""
        t = max(t_s - self.t0_s, 0.0)
        x = self.start_m
        tc = min(t, self.change_s)
        x += self.v0_mps * tc + 0.5 * self.rate_mps2 * tc * tc
        t -= tc
        if t <= 0.0:
            return x
        tc = min(t, self.cruise_s)
        x += self.cruise_mps * tc
        t -= tc
        if t <= 0.0:
            return x
        tc = min(t, self.inflow.duration_s)
        x += self.inflow.position(tc)
        t -= tc
        if t <= 0.0:
            return x
        return x + self.outflow.position(t)


def plan_approach(
    t0_s: float,
    v0_mps: float,
    distance_m: float,
    cruise_mps: float,
    rate_mps2: float,
    bounds: ProfileBounds,
) -> ApproachPlan | None:
    """The trapezoid with cruise speed ``cruise_mps``, or None if it does not fit."""
    if cruise_mps <= bounds.inflow_final_speed_mps[1] or distance_m <= 0.0:
        return None
    change_s = abs(cruise_mps - v0_mps) / rate_mps2
    change_m = 0.5 * (v0_mps + cruise_mps) * change_s
    rest = distance_m - change_m
    if rest <= 0.0:
        return None
    inflow = _inflow(round(cruise_mps, 6), round(rest, 6), bounds)
    if not inflow.success:
        return None
    cruise_m = rest - inflow.distance_m
    if cruise_m < -1e-6:
        return None
    outflow = outflow_for(round(inflow.final_speed_mps, 6), bounds)
    if not outflow.success:
        return None
    return ApproachPlan(
        t0_s=t0_s,
        v0_mps=v0_mps,
        cruise_mps=cruise_mps,
        rate_mps2=math.copysign(rate_mps2, cruise_mps - v0_mps) if change_s > 0 else 0.0,
        change_s=change_s,
        cruise_s=max(cruise_m, 0.0) / cruise_mps,
        inflow=inflow,
        outflow=outflow,
        start_m=-distance_m,
    )


def reachable_plans(
    t0_s: float,
    v0_mps: float,
    distance_m: float,
    cruise_bounds_mps: tuple[float, float],
    rate_mps2: float,
    bounds: ProfileBounds,
    step_mps: float = 0.25,
) -> list[ApproachPlan]:
    """Every trapezoid that fits, on a grid of cruise speeds, sorted by arrival time."""
    lo, hi = cruise_bounds_mps
    n = max(int(math.ceil((hi - lo) / step_mps)), 1)
    plans = []
    for k in range(n + 1):
        p = plan_approach(t0_s, v0_mps, distance_m, lo + (hi - lo) * k / n, rate_mps2, bounds)
        if p is not None:
            plans.append(p)
    plans.sort(key=lambda p: p.arrival_s)
    return plans


def plan_for_arrival(
    t0_s: float,
    v0_mps: float,
    distance_m: float,
    arrival_s: float,
    bracket: tuple[ApproachPlan, ApproachPlan],
    rate_mps2: float,
    bounds: ProfileBounds,
) -> ApproachPlan:
    """Between two fitting plans (one arriving no later, one no earlier than ``arrival_s``),
    bisect the cruise speed for the plan that crosses the stop line just after it."""
    early, late = bracket
    a, b = early.cruise_mps, late.cruise_mps  # a arrives before the target, b after
    best = late
    for _ in range(30):
        mid = 0.5 * (a + b)
        p = plan_approach(t0_s, v0_mps, distance_m, mid, rate_mps2, bounds)
        if p is None:
            break
        if p.arrival_s >= arrival_s:
            best, b = p, mid
        else:
            a = mid
        if abs(best.arrival_s - arrival_s) < 0.02:
            break
    return best
