"""Jerk-polynomial speed profiles: inflow (eq. 15) and outflow (eq. 16) on eqs. (12)-(14), (17).

With a_0 = 0, eqs. (12)-(14) give J(t) = J0 + j' t, a(t) = J0 t + j' t^2 / 2 and
v(t) = v0 + J0 t^2 / 2 + j' t^3 / 6; eq. (17) the distance v0 T + J0 T^3 / 6 + j' T^4 / 24.
The constraint a(T) = 0 fixes J0 = -j' T / 2, hence

    v_T = v0 - j' T^3 / 12,   J_T = j' T / 2,   d_T = T (v0 + v_T) / 2.

Each problem is solved two ways that must agree: with SciPy (SLSQP over the four decision
variables of the paper) and analytically (the reduction above leaves one variable, v_T, on
which the optimum lies at a bound or a switch between active constraints).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from leftturn.config import CAVSpec
from leftturn.planning.conflicts import HALVINGS


@dataclass(frozen=True)
class JerkProfile:
    """Eqs. (12)-(14) with a_0 = 0 over [0, T]; afterwards the speed v(T) is held."""

    v0_mps: float
    initial_jerk_mps3: float
    jerk_slope_mps4: float
    duration_s: float

    def _t(self, t_s: float) -> float:
        return min(max(t_s, 0.0), self.duration_s)

    def jerk(self, t_s: float) -> float:
        """Eq. (12), m/s^3."""
        if t_s > self.duration_s:
            return 0.0
        return self.initial_jerk_mps3 + self.jerk_slope_mps4 * self._t(t_s)

    def acceleration(self, t_s: float) -> float:
        """Eq. (13), m/s^2."""
        if t_s > self.duration_s:
            return 0.0
        t = self._t(t_s)
        return self.initial_jerk_mps3 * t + 0.5 * self.jerk_slope_mps4 * t * t

    def speed(self, t_s: float) -> float:
        """Eq. (14), m/s."""
        t = self._t(t_s)
        return (
            self.v0_mps + 0.5 * self.initial_jerk_mps3 * t * t + self.jerk_slope_mps4 * t**3 / 6.0
        )

    def position(self, t_s: float) -> float:
        """Eq. (17) at t (d_0 = 0), m; beyond T it goes on at v(T)."""
        t = self._t(t_s)
        d = (
            self.v0_mps * t
            + self.initial_jerk_mps3 * t**3 / 6.0
            + self.jerk_slope_mps4 * t**4 / 24.0
        )
        return d + max(t_s - self.duration_s, 0.0) * self.speed(self.duration_s)

    def position_fn(self, lead_m: float = 0.0) -> Callable[[float], float]:
        """``t -> position(t) - lead_m`` (``position`` itself if ``lead_m`` is 0), m, as
        one plain function: the same arithmetic in the same order, so the same float to
        the bit, with v(T) read once."""
        v0, j0, js, dur = self._terms()
        v_end = self.speed(dur)

        def position(t_s: float) -> float:
            # min(max(t_s, 0.0), dur) and max(t_s - dur, 0.0) spelt out: the builtins'
            # results, NaN and signed zeros included, without their calls.
            t = 0.0 if 0.0 > t_s else t_s
            t = dur if dur < t else t
            past = t_s - dur
            past = 0.0 if 0.0 > past else past
            return v0 * t + j0 * t**3 / 6.0 + js * t**4 / 24.0 + past * v_end

        if not lead_m:
            return position

        def shifted(t_s: float) -> float:
            return position(t_s) - lead_m

        return shifted

    def reach_fn(self, lead_m: float = 0.0, t_end_s: float = 60.0) -> Callable[[float], float]:
        """``target -> first_time_at_s(position_fn(lead_m), target, t_end_s)``, s: the
        first time in [0, ``t_end_s``] the position less ``lead_m`` reaches ``target`` m
        (infinite if it does not), by the same 48 halvings with the position's arithmetic
        inline, so the same float to the bit.

        The CAV's root finding bisects some 45 times per conflict area and plan: the calls
        of a position function per halving were the larger part of a CAV episode's run
        time (a profile: 3.9 million in one 990 s episode with people on the crosswalk)."""
        v0, j0, js, dur = self._terms()
        v_end = self.speed(dur)
        lead = lead_m if lead_m else 0.0  # x - 0.0 is x, bit for bit
        position = self.position_fn(lead_m)
        at_start, at_end = position(0.0), position(t_end_s)

        def reach(target_m: float) -> float:
            if at_start >= target_m:
                return 0.0
            if at_end < target_m:
                return math.inf
            lo, hi = 0.0, t_end_s
            for _ in range(HALVINGS):
                mid = 0.5 * (lo + hi)
                t = 0.0 if 0.0 > mid else mid
                t = dur if dur < t else t
                past = mid - dur
                past = 0.0 if 0.0 > past else past
                if v0 * t + j0 * t**3 / 6.0 + js * t**4 / 24.0 + past * v_end - lead >= target_m:
                    hi = mid
                else:
                    lo = mid
            return hi

        return reach

    def _terms(self) -> tuple[float, float, float, float]:
        return self.v0_mps, self.initial_jerk_mps3, self.jerk_slope_mps4, self.duration_s


@dataclass(frozen=True)
class ProfileResult:
    """A solved inflow or outflow problem."""

    success: bool
    message: str
    duration_s: float
    """T."""
    initial_jerk_mps3: float
    """J0."""
    jerk_slope_mps4: float
    """j'."""
    final_speed_mps: float
    final_jerk_mps3: float
    """J_T, the minimised quantity."""
    distance_m: float
    """Eq. (17)."""
    profile: JerkProfile

    def speed(self, t_s: float) -> float:
        return self.profile.speed(t_s)

    def acceleration(self, t_s: float) -> float:
        return self.profile.acceleration(t_s)

    def position(self, t_s: float) -> float:
        return self.profile.position(t_s)

    def position_fn(self, lead_m: float = 0.0) -> Callable[[float], float]:
        return self.profile.position_fn(lead_m)

    def reach_fn(self, lead_m: float = 0.0, t_end_s: float = 60.0) -> Callable[[float], float]:
        return self.profile.reach_fn(lead_m, t_end_s)


def _result(
    v0: float, jslope: float, j0: float, duration: float, ok: bool, msg: str
) -> ProfileResult:
    prof = JerkProfile(v0, j0, jslope, duration)
    return ProfileResult(
        success=ok,
        message=msg,
        duration_s=duration,
        initial_jerk_mps3=j0,
        jerk_slope_mps4=jslope,
        final_speed_mps=prof.speed(duration),
        final_jerk_mps3=prof.jerk(duration),
        distance_m=prof.position(duration),
        profile=prof,
    )


def _failed(v0: float, msg: str) -> ProfileResult:
    return ProfileResult(False, msg, 0.0, 0.0, 0.0, v0, 0.0, 0.0, JerkProfile(v0, 0.0, 0.0, 0.0))


@dataclass(frozen=True)
class JerkProblem:
    """min |J_T| over (j', J0, v_T, T) subject to the bounds and a(T) = 0 (and eq. 17's
    distance within ``max_distance_m``). Inflow and outflow differ only in their bounds."""

    v0_mps: float
    final_speed_bounds_mps: tuple[float, float]
    initial_jerk_bounds_mps3: tuple[float, float]
    jerk_slope_bounds_mps4: tuple[float, float]
    duration_bounds_s: tuple[float, float]
    max_distance_m: float = math.inf

    # -- the reduction to v_T -----------------------------------------------------------
    def _upper_T(self, v_t: float) -> list[float]:
        dv = abs(self.v0_mps - v_t)
        jlo = min(abs(b) for b in self.jerk_slope_bounds_mps4)
        ups = [self.duration_bounds_s[1]]
        if dv > 0:
            ups.append((12.0 * dv / jlo) ** (1.0 / 3.0))
        if math.isfinite(self.max_distance_m):
            ups.append(2.0 * self.max_distance_m / (self.v0_mps + v_t))
        return ups

    def _lower_T(self, v_t: float) -> list[float]:
        dv = abs(self.v0_mps - v_t)
        jhi = max(abs(b) for b in self.jerk_slope_bounds_mps4)
        j0max = min(abs(b) for b in self.initial_jerk_bounds_mps3)
        return [
            self.duration_bounds_s[0],
            (12.0 * dv / jhi) ** (1.0 / 3.0),
            # |J0| = |j'| T / 2 = 6 |v0 - v_T| / T^2
            math.sqrt(6.0 * dv / j0max) if j0max > 0 else math.inf,
        ]

    def _sign_ok(self, v_t: float) -> bool:
        # j' = 12 (v0 - v_T) / T^3 must have the sign of its bounds.
        lo, hi = self.jerk_slope_bounds_mps4
        dv = self.v0_mps - v_t
        return (dv > 0 and lo > 0) or (dv < 0 and hi < 0)

    def solve_analytic(self) -> ProfileResult:
        """The optimum over v_T, in closed form (:class:`JerkProblems` with one row; where
        the distance bound is slack, the same arithmetic without arrays)."""
        free = self._free_scalar()
        if free is not None:
            return free
        return self.batch([self.v0_mps], [self.max_distance_m]).solve_analytic().result(0)

    def _free_scalar(self) -> ProfileResult | None:
        """:meth:`JerkProblems.free_solution` for this one problem, if it is the optimum
        (the same operations, on floats: the same result to the last bit)."""
        v0 = self.v0_mps
        lo, hi = self.final_speed_bounds_mps
        t_min, t_max = self.duration_bounds_s
        jlo, jhi, j0m, side = _consts(self.jerk_slope_bounds_mps4, self.initial_jerk_bounds_mps3)
        near = hi if v0 > hi else lo
        dv = side * (v0 - near)
        if not dv > 0.0:
            return None
        T = min(t_max, math.cbrt(12.0 * dv / jlo)) if jlo > 0 else t_max
        low = max(t_min, math.cbrt(12.0 * dv / jhi))
        low = max(low, math.sqrt(6.0 * dv / j0m)) if j0m > 0 else math.inf
        if not (T - low >= -1e-12 and lo <= near <= hi and T < math.inf):
            return None
        if not self.max_distance_m >= T * (v0 + near) / 2.0:
            return None
        jslope = 12.0 * (v0 - near) / T**3
        return _result(v0, jslope, -0.5 * jslope * T, T, True, "analytic")

    def batch(self, v0_mps, max_distance_m) -> JerkProblems:
        """The same bounds for many (v0, distance) pairs, solved at once."""
        return JerkProblems(
            np.asarray(v0_mps, dtype=float),
            np.asarray(max_distance_m, dtype=float),
            self.final_speed_bounds_mps,
            self.initial_jerk_bounds_mps3,
            self.jerk_slope_bounds_mps4,
            self.duration_bounds_s,
        )

    # -- the paper's four-variable problem, with SciPy -----------------------------------
    def solve(self) -> ProfileResult:
        """SLSQP on x = (j', J0, v_T, T), minimising J_T^2 (|J_T| without its kink)."""
        # Imported here: SciPy's optimiser takes longer to import than an episode's planning.
        from scipy.optimize import minimize

        v0 = self.v0_mps

        def parts(x):
            js, j0, vt, T = x
            return js, j0, vt, T

        def a_T(x):
            js, j0, _, T = parts(x)
            return j0 * T + 0.5 * js * T * T

        def v_T(x):
            js, j0, vt, T = parts(x)
            return v0 + 0.5 * j0 * T * T + js * T**3 / 6.0 - vt

        def d_T(x):
            js, j0, _, T = parts(x)
            return v0 * T + j0 * T**3 / 6.0 + js * T**4 / 24.0

        def objective(x):
            js, j0, _, T = parts(x)
            return (j0 + js * T) ** 2

        cons = [{"type": "eq", "fun": a_T}, {"type": "eq", "fun": v_T}]
        if math.isfinite(self.max_distance_m):
            cons.append({"type": "ineq", "fun": lambda x: self.max_distance_m - d_T(x)})
        bounds = [
            self.jerk_slope_bounds_mps4,
            self.initial_jerk_bounds_mps3,
            self.final_speed_bounds_mps,
            self.duration_bounds_s,
        ]
        best = None
        for start in self._starts():
            res = minimize(
                objective,
                start,
                method="SLSQP",
                bounds=bounds,
                constraints=cons,
                options={"ftol": 1e-14, "maxiter": 500},
            )
            ok = (
                res.success
                and abs(a_T(res.x)) < 1e-6
                and abs(v_T(res.x)) < 1e-6
                and d_T(res.x) <= self.max_distance_m + 1e-6
            )
            if ok and (best is None or res.fun < best.fun):
                best = res
        if best is None:
            return _failed(v0, "SLSQP found no feasible profile")
        js, j0, _, T = (float(v) for v in best.x)
        return _result(v0, js, j0, T, True, "SLSQP")

    def _starts(self) -> list[np.ndarray]:
        """Feasible-looking starting points: for a few v_T, the middle of T's range."""
        out = []
        lo, hi = self.final_speed_bounds_mps
        for v_t in np.linspace(lo, hi, 9):
            if not self._sign_ok(v_t):
                continue
            t_lo, t_hi = max(self._lower_T(v_t)), min(self._upper_T(v_t))
            if t_hi < t_lo:
                continue
            for f in (0.1, 0.5, 0.9):
                T = t_lo + f * (t_hi - t_lo)
                js = 12.0 * (self.v0_mps - v_t) / T**3
                out.append(np.array([js, -0.5 * js * T, v_t, T]))
        return out or [
            np.array(
                [
                    np.mean(self.jerk_slope_bounds_mps4),
                    0.0,
                    np.mean((lo, hi)),
                    np.mean(self.duration_bounds_s),
                ]
            )
        ]


@dataclass(frozen=True)
class ProfileBatch:
    """Solved rows of :class:`JerkProblems` (arrays, one entry per row)."""

    v0_mps: np.ndarray
    success: np.ndarray
    final_speed_mps: np.ndarray
    duration_s: np.ndarray
    """T, s (0 where the row failed)."""
    jerk_slope_mps4: np.ndarray
    """j'; J0 = -j' T / 2 and J_T = j' T / 2."""

    @property
    def distance_m(self) -> np.ndarray:
        """Eq. (17) at T, m: T (v0 + v_T) / 2."""
        return self.duration_s * (self.v0_mps + self.final_speed_mps) / 2.0

    def result(self, i: int) -> ProfileResult:
        v0 = float(self.v0_mps[i])
        if not self.success[i]:
            return _failed(v0, "infeasible: no (v_T, T) meets every bound")
        js, T = float(self.jerk_slope_mps4[i]), float(self.duration_s[i])
        return _result(v0, js, -0.5 * js * T, T, True, "analytic")


@dataclass(frozen=True)
class JerkProblems:
    """:class:`JerkProblem` for many (v0, distance) pairs under one set of bounds.

    The reduction to v_T (module docstring) leaves, for each v_T, T at the smallest of its
    upper bounds (T_max; |j'| >= its lowest, i.e. T <= (12 |v0 - v_T| / j_lo)^(1/3); the
    distance, T <= 2 D / (v0 + v_T)), feasible while that is at least each lower bound
    (T_min; |j'| <= j_hi; |J0| = 6 |v0 - v_T| / T^2 <= J0_max). The objective
    6 |v0 - v_T| / T^2 has no interior minimum on a piece where one bound is active, so
    the optimum is at a final-speed bound or where two bounds cross. Every crossing has a
    closed form in |v0 - v_T| or in v0 + v_T, except those of the distance bound with the
    two jerk bounds and with J0_max, which are the roots of |v0 - v_T| (v0 + v_T)^p = c
    (p = 3 or 2) on its monotone pieces: found by a safeguarded Newton iteration. All
    candidates are evaluated at once; a superset of the crossings costs nothing in
    optimality, since every candidate is checked against every bound.
    """

    v0_mps: np.ndarray
    max_distance_m: np.ndarray
    final_speed_bounds_mps: tuple[float, float]
    initial_jerk_bounds_mps3: tuple[float, float]
    jerk_slope_bounds_mps4: tuple[float, float]
    duration_bounds_s: tuple[float, float]

    def _consts(self) -> tuple[float, float, float, float]:
        return _consts(self.jerk_slope_bounds_mps4, self.initial_jerk_bounds_mps3)

    def _evaluate(self, v0: np.ndarray, dist: np.ndarray, v_t: np.ndarray, free: bool = False):
        """(objective, T, feasible) at final speeds ``v_t`` (broadcast against v0, dist);
        ``free``: feasible only where the distance bound is not the active one. Call under
        ``np.errstate(all="ignore")``."""
        jlo, jhi, j0m, side = self._consts()
        t_min, t_max = self.duration_bounds_s
        lo, hi = self.final_speed_bounds_mps
        dv = side * (v0 - v_t)  # |v0 - v_T| where the sign is right, else <= 0
        T_free = np.minimum(t_max, np.cbrt(12.0 * dv / jlo)) if jlo > 0 else t_max
        up_dist = 2.0 * dist / (v0 + v_t)
        T = np.minimum(T_free, np.where(up_dist >= 0.0, up_dist, np.inf))
        low = np.maximum(t_min, np.cbrt(12.0 * dv / jhi))
        low = np.maximum(low, np.sqrt(6.0 * dv / j0m)) if j0m > 0 else np.inf
        ok = (dv > 0.0) & (T - low >= -1e-12) & (v_t >= lo) & (v_t <= hi) & (T < np.inf)
        if free:
            ok &= up_dist >= T_free
        return np.where(ok, 6.0 * dv / (T * T), np.inf), T, ok

    def _crossings(self, v0: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """Every final speed at which two of T's bounds cross, (k, n), NaN where none."""
        jlo, jhi, j0m, side = self._consts()
        t_min, t_max = self.duration_bounds_s
        lo, hi = self.final_speed_bounds_mps
        # Crossings fixed in |v0 - v_T|: T_max or T_min against a jerk or J0 bound.
        gaps = [jhi * t_max**3 / 12.0, j0m * t_max**2 / 6.0]
        # ... and in v0 + v_T: the distance bound against T_max, T_min.
        sums = [t for t in (t_max, t_min) if 0.0 < t < math.inf]
        # The distance bound against |j'| <= j_hi, |J0| <= J0_max, |j'| >= j_lo: the roots
        # of |v0 - v_T| (v0 + v_T)^p = k D^p.
        powers, ks = [3.0, 2.0], [2.0 * jhi / 3.0, 2.0 * j0m / 3.0]
        if jlo > 0:
            gaps += [jlo * t_max**3 / 12.0, jlo * t_min**3 / 12.0, 2.0 * j0m**3 / (3.0 * jlo**2)]
            powers.append(3.0)
            ks.append(2.0 * jlo / 3.0)
        # Only those that can land in [lo, hi] for some row (most bounds put them far out).
        v_min, v_max = float(v0.min()), float(v0.max())
        g = np.array(
            [side * x for x in gaps if math.isfinite(x) and _lands(v_min, v_max, side * x, lo, hi)]
        )
        pw = np.array(powers)
        rows = [
            np.array([lo, hi])[:, None] + 0.0 * v0,
            v0 - g[:, None],
            2.0 * dist / np.array(sums)[:, None] - v0,
            _poly_roots(v0, pw, np.array(ks)[:, None] * dist ** pw[:, None], lo, hi, side),
        ]
        return np.concatenate(rows, axis=0)

    def solve_analytic(self, free: FreeSolution | None = None) -> ProfileBatch:
        """Every row's optimum. ``free``: :meth:`free_solution` of these v0, if known."""
        v0, dist = self.v0_mps, self.max_distance_m
        with np.errstate(all="ignore"):
            # Without the distance bound the objective grows with |v0 - v_T|: the
            # final-speed bound nearest v0 is the optimum wherever it is feasible with the
            # distance bound slack (most rows), since that bound can only raise it elsewhere.
            near, T, ok_free, need_m = free or self.free_solution()
            ok = ok_free & (dist >= need_m)
            v_t = near.copy()
            dur = np.where(ok, T, 0.0)
            rest = np.flatnonzero(~ok & self._may_fit(v0, dist))
            if rest.size:
                v0r, dr = v0[rest], dist[rest]
                cands = self._crossings(v0r, np.where(np.isfinite(dr), dr, np.nan))
                obj_c, T_c, ok_c = self._evaluate(v0r, dr, cands)
                best = np.argmin(obj_c, axis=0)
                cols = np.arange(rest.size)
                ok[rest] = ok_c[best, cols]
                v_t[rest] = cands[best, cols]
                dur[rest] = np.where(ok[rest], T_c[best, cols], 0.0)
            slope = np.where(ok, 12.0 * (v0 - v_t) / dur**3, 0.0)
        return ProfileBatch(v0, ok, np.where(ok, v_t, v0), dur, slope)

    def _may_fit(self, v0: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """False where no final speed can meet the bounds (a necessary condition, cheap):
        T may not exceed the distance bound at its loosest (the lowest v0 + v_T) nor fall
        below the lower bounds at their loosest (the smallest |v0 - v_T|)."""
        jlo, jhi, j0m, side = self._consts()
        lo, hi = self.final_speed_bounds_mps
        if side == 0.0:
            return np.zeros(v0.shape, dtype=bool)
        if side > 0:
            a_min = np.maximum(v0 - hi, 0.0)
            slowest = np.full(v0.shape, lo)
        else:
            a_min = np.maximum(lo - v0, 0.0)
            slowest = np.maximum(lo, v0)
        longest = 2.0 * dist / (v0 + slowest)
        low = np.maximum(self.duration_bounds_s[0], np.cbrt(12.0 * a_min / jhi))
        if j0m > 0:
            low = np.maximum(low, np.sqrt(6.0 * a_min / j0m))
        return ~(longest < low)  # NaN (no distance bound) may fit

    def free_solution(self) -> FreeSolution:
        """Each row's optimum without the distance bound (it depends on v0 alone): the
        final-speed bound nearest v0, its T, whether it meets the other bounds, and the
        distance it needs, m."""
        v0 = self.v0_mps
        lo, hi = self.final_speed_bounds_mps
        near = np.where(v0 > hi, hi, lo)
        with np.errstate(all="ignore"):
            _, T, ok = self._evaluate(v0, np.full(v0.shape, np.inf), near)
            need = np.where(ok, T * (v0 + near) / 2.0, np.inf)
        return FreeSolution(near, T, ok, need)


@lru_cache(maxsize=64)
def _consts(
    slope_bounds: tuple[float, float], initial_bounds: tuple[float, float]
) -> tuple[float, float, float, float]:
    """(lowest |j'|, highest |j'|, highest |J0|, side) of a set of bounds. j' = 12 (v0 -
    v_T) / T^3 takes the sign of its bounds: positive bounds slow the vehicle (side 1, v_T
    < v0), negative ones speed it up (side -1); bounds across zero allow neither (0)."""
    jlo = min(abs(b) for b in slope_bounds)
    jhi = max(abs(b) for b in slope_bounds)
    j0m = min(abs(b) for b in initial_bounds)
    s_lo, s_hi = slope_bounds
    side = 1.0 if s_lo > 0.0 else (-1.0 if s_hi < 0.0 else 0.0)
    return jlo, jhi, j0m, side


def _lands(v_min: float, v_max: float, shift: float, lo: float, hi: float) -> bool:
    """Does v0 - shift fall in [lo, hi] for some v0 in [v_min, v_max]?"""
    return v_min - shift <= hi and v_max - shift >= lo


class FreeSolution(NamedTuple):
    """:meth:`JerkProblems.free_solution` (arrays, one entry per row)."""

    final_speed_mps: np.ndarray
    duration_s: np.ndarray
    feasible: np.ndarray
    distance_m: np.ndarray


def _poly_roots(
    v0: np.ndarray, powers: np.ndarray, c: np.ndarray, lo: float, hi: float, side: float
) -> np.ndarray:
    """Roots x in [lo, hi] of |v0 - x| (v0 + x)^p = c, for ``powers`` (F,) and ``c``
    (F, n), on the side of v0 that ``side`` says (1: x < v0, -1: x > v0): one row per
    family and monotone piece (below and above the turning point v0 (p - 1) / (p + 1) when
    x < v0; the one piece above v0 otherwise), NaN where a piece has none. All pieces
    with a sign change iterate together (safeguarded Newton). Call under
    ``np.errstate(all="ignore")``."""
    n, f = v0.shape[0], powers.shape[0]
    if side > 0:
        turn = v0 * ((powers - 1.0) / (powers + 1.0))[:, None]  # (F, n)
        xa = np.concatenate([np.full(turn.shape, lo), np.maximum(lo, turn)])
        xb = np.concatenate([np.minimum(hi, turn), np.tile(np.minimum(hi, v0), (f, 1))])
        pw = np.repeat(np.concatenate([powers, powers]), n)
        cc = np.concatenate([c, c])
    elif side < 0:
        xa = np.tile(np.maximum(lo, v0), (f, 1))
        xb = np.full(c.shape, hi)
        pw = np.repeat(powers, n)
        cc = c
    else:
        return np.full((0, n), np.nan)
    shape = xa.shape
    cc, xa, xb = cc.ravel(), xa.ravel(), xb.ravel()
    vv = np.tile(v0, shape[0])
    out = np.full(xa.shape, np.nan)
    fa = side * (vv - xa) * (vv + xa) ** pw - cc
    fb = side * (vv - xb) * (vv + xb) ** pw - cc
    live = np.flatnonzero((xb >= xa) & (fa * fb <= 0.0))  # NaN compares False
    if live.size:
        xa, xb, pw, cc, vv = xa[live], xb[live], pw[live], cc[live], vv[live]
        fa, fb = fa[live], fb[live]
        pos_a = fa > 0.0
        pm1 = pw - 1.0
        # Start where the chord crosses zero: close on these smooth pieces.
        x = np.clip(xa - fa * (xb - xa) / (fb - fa), xa, xb)
        x = np.where(np.isfinite(x), x, 0.5 * (xa + xb))
        for _ in range(80):
            s = vv + x
            sp1 = s**pm1
            a = vv - x
            fx = side * a * sp1 * s - cc
            right = (fx > 0.0) == pos_a  # the root lies between x and xb
            xa = np.where(right, x, xa)
            xb = np.where(right, xb, x)
            step = x - fx / (side * sp1 * (pw * a - s))
            step = np.where((step >= xa) & (step <= xb), step, 0.5 * (xa + xb))
            moved = np.abs(step - x).max()
            x = step
            # Newton converges quadratically: after a move this small the next one would be
            # below double precision, so it is taken without evaluating f again.
            if moved <= 1e-9 * max(float(np.abs(x).max()), 1.0):
                s = vv + x
                sp1 = s**pm1
                a = vv - x
                fx = side * a * sp1 * s - cc
                x = np.clip(x - fx / (side * sp1 * (pw * a - s)), xa, xb)
                break
        out[live] = x
    return out.reshape(shape)


@dataclass(frozen=True)
class ProfileBounds:
    """The bounds of eqs. (15) and (16), as the scenario's ``[cav]`` section sets them
    (:meth:`from_spec`; the printed values are CAVSpec's defaults, written only there)."""

    inflow_final_speed_mps: tuple[float, float]
    inflow_initial_jerk_mps3: tuple[float, float]
    inflow_jerk_slope_mps4: tuple[float, float]
    inflow_max_duration_s: float
    outflow_final_speed_mps: tuple[float, float]
    outflow_initial_jerk_mps3: tuple[float, float]
    outflow_jerk_slope_mps4: tuple[float, float]
    outflow_duration_s: tuple[float, float]

    @classmethod
    def from_spec(
        cls,
        spec: CAVSpec,
        inflow_max_duration_s: float | None = None,
        outflow_top_mps: float | None = None,
    ) -> ProfileBounds:
        """The bounds of a CAV spec; ``inflow_max_duration_s`` overrides T_max (behind an
        aggressive follower); ``outflow_top_mps`` moves the outflow's final speed bounds
        up to end there, their width kept (``cav.outflow_speed_from = "network"``; a top
        below the printed one leaves them)."""
        j = spec.initial_jerk_max_mps3
        out_lo, out_hi = spec.outflow_speed_min_mps, spec.outflow_speed_max_mps
        # Never below the printed bounds: from the inflow's slow arrival (at most
        # inflow_speed_max_mps) a lower one might be out of reach of a rising profile.
        if outflow_top_mps is not None and outflow_top_mps > out_hi:
            out_lo, out_hi = max(outflow_top_mps - (out_hi - out_lo), 0.5), outflow_top_mps
        return cls(
            inflow_final_speed_mps=(spec.inflow_speed_min_mps, spec.inflow_speed_max_mps),
            inflow_initial_jerk_mps3=(-j, j),
            inflow_jerk_slope_mps4=(
                spec.inflow_jerk_slope_min_mps4,
                spec.inflow_jerk_slope_max_mps4,
            ),
            inflow_max_duration_s=(
                spec.inflow_max_duration_s
                if inflow_max_duration_s is None
                else inflow_max_duration_s
            ),
            outflow_final_speed_mps=(out_lo, out_hi),
            outflow_initial_jerk_mps3=(-j, j),
            outflow_jerk_slope_mps4=(
                spec.outflow_jerk_slope_min_mps4,
                spec.outflow_jerk_slope_max_mps4,
            ),
            outflow_duration_s=(spec.outflow_min_duration_s, spec.outflow_max_duration_s),
        )


PAPER_BOUNDS = ProfileBounds.from_spec(CAVSpec())
"""The paper's printed bounds (the CAVSpec defaults)."""


@lru_cache(maxsize=256)
def briskest_launch(v0_mps: float, bounds: ProfileBounds) -> ProfileBounds:
    """``bounds`` with the outflow's T_max as short as its other bounds allow for a start
    at ``v0_mps``: the least T that reaches the lower final speed with |J0| and |j'|
    within theirs (|J0| = 6 dv / T^2, |j'| = 12 dv / T^3, a(T) = 0). Eq. (16)'s min |J_T|
    then ends at that speed in that time. Unchanged where that T is not below T_max, or
    where no outflow reaches the lower final speed (a start close below it, which T_min
    and the least |j'| leave no profile to it)."""
    t_min, t_max = bounds.outflow_duration_s
    dv = bounds.outflow_final_speed_mps[0] - v0_mps
    if not dv > 0.0:
        return bounds
    jlo = min(abs(b) for b in bounds.outflow_jerk_slope_mps4)
    jhi = max(abs(b) for b in bounds.outflow_jerk_slope_mps4)
    j0m = min(abs(b) for b in bounds.outflow_initial_jerk_mps3)
    shortest = max(t_min, math.cbrt(12.0 * dv / jhi), math.sqrt(6.0 * dv / j0m))
    if not shortest < t_max or shortest > math.cbrt(12.0 * dv / jlo):
        return bounds
    return replace(bounds, outflow_duration_s=(t_min, shortest))


def inflow_problem(
    v0_mps: float, distance_m: float, bounds: ProfileBounds = PAPER_BOUNDS
) -> JerkProblem:
    """Eq. (15): slow from ``v0_mps`` to reach the stop line within ``distance_m`` at a
    speed inside ``bounds.inflow_final_speed_mps``."""
    return JerkProblem(
        v0_mps,
        bounds.inflow_final_speed_mps,
        bounds.inflow_initial_jerk_mps3,
        bounds.inflow_jerk_slope_mps4,
        (0.0, bounds.inflow_max_duration_s),
        distance_m,
    )


def outflow_problem(v0_mps: float, bounds: ProfileBounds = PAPER_BOUNDS) -> JerkProblem:
    """Eq. (16): from the stop line up to the minor road's speed (j' as corrected)."""
    return JerkProblem(
        v0_mps,
        bounds.outflow_final_speed_mps,
        bounds.outflow_initial_jerk_mps3,
        bounds.outflow_jerk_slope_mps4,
        bounds.outflow_duration_s,
    )


def plan_inflow(
    v0_mps: float, distance_m: float, bounds: ProfileBounds = PAPER_BOUNDS
) -> ProfileResult:
    """The inflow profile (eq. 15), analytically; see :func:`inflow_problem`."""
    return inflow_problem(v0_mps, distance_m, bounds).solve_analytic()


def plan_outflow(v0_mps: float, bounds: ProfileBounds = PAPER_BOUNDS) -> ProfileResult:
    """The outflow profile (eq. 16), analytically; see :func:`outflow_problem`."""
    return outflow_problem(v0_mps, bounds).solve_analytic()
