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

import numpy as np

from leftturn.planning.profiles import (
    FreeSolution,
    ProfileBatch,
    ProfileBounds,
    ProfileResult,
    inflow_problem,
    outflow_problem,
)

__all__ = [
    "ProfileBounds",
    "ApproachPlan",
    "PlanGrid",
    "cruise_grid",
    "outflow_for",
    "plan_for_arrival_grid",
    "plan_grid",
    "warm_plan_grid",
]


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
    inflow = inflow_problem(cruise_mps, rest, bounds).solve_analytic()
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


@dataclass(frozen=True)
class PlanGrid:
    """The trapezoids of many cruise speeds from one state, solved at once (arrays, one
    entry per cruise speed; ``arrival_s`` is infinite where a trapezoid does not fit)."""

    t0_s: float
    v0_mps: float
    distance_m: float
    rate_mps2: float
    bounds: ProfileBounds
    cruise_mps: np.ndarray
    change_s: np.ndarray
    cruise_s: np.ndarray
    inflow: ProfileBatch
    arrival_s: np.ndarray

    @property
    def fits(self) -> np.ndarray:
        return np.isfinite(self.arrival_s)

    def plan(self, i: int) -> ApproachPlan:
        """The trapezoid of entry ``i`` (which must fit) as an :class:`ApproachPlan`."""
        inflow = self.inflow.result(i)
        cruise = float(self.cruise_mps[i])
        change = float(self.change_s[i])
        return ApproachPlan(
            t0_s=self.t0_s,
            v0_mps=self.v0_mps,
            cruise_mps=cruise,
            rate_mps2=math.copysign(self.rate_mps2, cruise - self.v0_mps) if change > 0 else 0.0,
            change_s=change,
            cruise_s=float(self.cruise_s[i]),
            inflow=inflow,
            outflow=outflow_for(round(inflow.final_speed_mps, 6), self.bounds),
            start_m=-self.distance_m,
        )


@lru_cache(maxsize=64)
def _free_solution(cruise_key: bytes, bounds: ProfileBounds) -> FreeSolution:
    """The inflows of a cruise grid without their distance bound (a grid is reused every
    re-plan, so this is solved once per grid)."""
    cruise = np.frombuffer(cruise_key)
    problems = inflow_problem(1.0, 1.0, bounds).batch(cruise, np.full(cruise.shape, np.inf))
    return problems.free_solution()


def _trapezoids(v0_mps: float, distance_m: float, cruise: np.ndarray, rate_mps2: float, bounds):
    """(change s, distance left for cruise and inflow m, which fit a trapezoid at all)."""
    change_s = np.abs(cruise - v0_mps) / rate_mps2
    rest = distance_m - 0.5 * (v0_mps + cruise) * change_s
    ok = (cruise > bounds.inflow_final_speed_mps[1]) & (distance_m > 0.0) & (rest > 0.0)
    return change_s, rest, ok


@lru_cache(maxsize=16)
def _outflows_feasible(bounds: ProfileBounds, samples: int = 2001) -> bool:
    """Has every final speed the inflow may end with a feasible outflow? (Checked on a
    dense grid of them, once per set of bounds; for the paper's bounds, yes.)"""
    lo, hi = bounds.inflow_final_speed_mps
    v = np.linspace(lo, hi, samples)
    problems = outflow_problem(lo, bounds).batch(v, np.full(v.shape, np.inf))
    return bool(problems.solve_analytic().success.all())


def warm_plan_grid(cruise_mps: np.ndarray, bounds: ProfileBounds) -> None:
    """Solve now what :func:`plan_grid` caches for this grid and these bounds."""
    _free_solution(np.ascontiguousarray(cruise_mps, dtype=float).tobytes(), bounds)
    _outflows_feasible(bounds)


def plan_grid(
    t0_s: float,
    v0_mps: float,
    distance_m: float,
    cruise_mps: np.ndarray,
    rate_mps2: float,
    bounds: ProfileBounds,
    rows: np.ndarray | None = None,
    cached: bool = True,
) -> PlanGrid:
    """The trapezoid of each cruise speed (:func:`plan_approach`, vectorised).

    ``cruise_mps`` is a grid reused from call to call (``cached``: its distance-free
    inflows are solved once); ``rows`` picks the entries to plan (all: None).
    """
    cr = np.ascontiguousarray(cruise_mps, dtype=float)
    if cached:
        free = _free_solution(cr.tobytes(), bounds)
    else:
        free = inflow_problem(1.0, 1.0, bounds).batch(cr, np.full(cr.shape, np.inf)).free_solution()
    if rows is not None:
        cr = cr[rows]
        free = FreeSolution(*(a[rows] for a in free))
    change_s, rest, ok = _trapezoids(v0_mps, distance_m, cr, rate_mps2, bounds)
    # A row that cannot fit gets an unbounded distance: the cheap case of the solver.
    problems = inflow_problem(1.0, 1.0, bounds).batch(cr, np.where(ok, rest, np.inf))
    inflow = problems.solve_analytic(free=free)
    cruise_m = rest - inflow.distance_m
    ok &= inflow.success & (cruise_m >= -1e-6)
    if not _outflows_feasible(bounds):
        finals = np.round(inflow.final_speed_mps, 6)
        for v_t in np.unique(finals[ok]):
            if not outflow_for(float(v_t), bounds).success:
                ok &= finals != v_t
    cruise_s = np.maximum(cruise_m, 0.0) / cr
    arrival = np.where(ok, t0_s + change_s + cruise_s + inflow.duration_s, np.inf)
    return PlanGrid(
        t0_s, v0_mps, distance_m, rate_mps2, bounds, cr, change_s, cruise_s, inflow, arrival
    )


def cruise_grid(cruise_bounds_mps: tuple[float, float], step_mps: float = 0.25) -> np.ndarray:
    """Cruise speeds from the lower to the upper bound, about ``step_mps`` apart."""
    lo, hi = cruise_bounds_mps
    n = max(int(math.ceil((hi - lo) / step_mps)), 1)
    return lo + (hi - lo) * np.arange(n + 1) / n


def plan_for_arrival_grid(
    grid: PlanGrid,
    arrival_s: float,
    coarse: int | None = None,
    aim_after_s: float = 0.05,
    tolerance_s: float = 0.02,
    points: int = 24,
    rounds: int = 3,
) -> ApproachPlan | None:
    """The plan of :func:`plan_for_arrival`, from a grid.

    Among the first ``coarse`` entries (all: None), the fitting trapezoid that crosses the
    stop line soonest at or after ``arrival_s``; where one of them crosses earlier, the
    cruise speeds between the two are searched for one that crosses within
    ``tolerance_s`` after ``arrival_s + aim_after_s``: first the grid's other entries
    that lie between, then ``points`` evenly across the narrowing bracket (solved at
    once) for up to ``rounds`` rounds. None if no coarse entry arrives that late.
    """
    n = grid.cruise_mps.size if coarse is None else coarse
    fits, arr, cr = grid.fits[:n], grid.arrival_s[:n], grid.cruise_mps[:n]
    late = np.flatnonzero(fits & (arr >= arrival_s))
    if late.size == 0:
        return None
    b = int(late[np.argmin(arr[late])])
    early = np.flatnonzero(fits & (arr < arrival_s))
    if early.size == 0:
        return grid.plan(b)
    aim = arrival_s + aim_after_s
    a_mps = float(cr[early[np.argmax(arr[early])]])
    b_mps = float(cr[b])
    best_grid, best = grid, b
    sources = [(grid, np.arange(n, grid.cruise_mps.size))]
    for k in range(rounds + 1):
        src, idx = sources[-1]
        lo, hi = min(a_mps, b_mps), max(a_mps, b_mps)
        inside = idx[(src.cruise_mps[idx] >= lo) & (src.cruise_mps[idx] <= hi) & src.fits[idx]]
        hits = inside[src.arrival_s[inside] >= aim]
        if hits.size:
            i = int(hits[np.argmin(src.arrival_s[hits])])
            if src.arrival_s[i] < best_grid.arrival_s[best] or best_grid.arrival_s[best] < aim:
                best_grid, best = src, i
        if best_grid.arrival_s[best] >= aim and best_grid.arrival_s[best] < aim + tolerance_s:
            break
        if k == rounds or best_grid.arrival_s[best] < aim:
            # Nothing in the bracket reaches the aim (its late end arrives before it): the
            # late end is the plan, as bisecting toward the aim would find.
            break
        # Narrow the bracket to the closest entries either side of the aim seen so far.
        below = inside[src.arrival_s[inside] < aim]
        if below.size:
            a_mps = float(src.cruise_mps[below[np.argmax(src.arrival_s[below])]])
        if best_grid.arrival_s[best] >= aim:
            b_mps = float(best_grid.cruise_mps[best])
        # Evenly across the bracket: one pass usually lands within the tolerance.
        span = np.linspace(0.0, 1.0, points + 2)[1:-1]
        fine = plan_grid(
            grid.t0_s,
            grid.v0_mps,
            grid.distance_m,
            a_mps + (b_mps - a_mps) * span,
            grid.rate_mps2,
            grid.bounds,
            cached=False,
        )
        sources.append((fine, np.arange(fine.cruise_mps.size)))
    return best_grid.plan(best)
