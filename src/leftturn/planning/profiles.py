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
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize

from leftturn.config import CAVSpec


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

    def _slack(self, v_t: float) -> float:
        return min(self._upper_T(v_t)) - max(self._lower_T(v_t))

    def _objective_at(self, v_t: float) -> float:
        return 6.0 * abs(self.v0_mps - v_t) / min(self._upper_T(v_t)) ** 2

    def solve_analytic(self) -> ProfileResult:
        """The optimum over v_T: at a bound, or where the active constraint on T changes."""
        lo, hi = self.final_speed_bounds_mps
        fast = self._unconstrained_by_distance()
        if fast is not None:
            return fast
        grid = np.linspace(lo, hi, 41)
        cands = [lo, hi]

        def switches(f) -> None:
            vals = [f(v) for v in grid]
            for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:], strict=True):
                if fa == 0.0:
                    cands.append(a)
                elif fa * fb < 0.0:
                    cands.append(brentq(f, a, b, xtol=1e-14))

        n_up = len(self._upper_T(lo))
        for i in range(n_up):
            for k in range(i + 1, n_up):
                switches(lambda v, i=i, k=k: self._upper_T(v)[i] - self._upper_T(v)[k])
        switches(self._slack)
        best: tuple[float, float] | None = None
        for v in cands:
            if not self._sign_ok(v) or self._slack(v) < -1e-12:
                continue
            obj = self._objective_at(v)
            if best is None or obj < best[0] - 1e-15:
                best = (obj, v)
        if best is None:
            return _failed(self.v0_mps, "infeasible: no (v_T, T) meets every bound")
        v_t = best[1]
        T = min(self._upper_T(v_t))
        jslope = 12.0 * (self.v0_mps - v_t) / T**3
        return _result(self.v0_mps, jslope, -0.5 * jslope * T, T, True, "analytic")

    def _unconstrained_by_distance(self) -> ProfileResult | None:
        """Without the distance bound the objective falls as |v0 - v_T| shrinks, so the
        optimum is the final-speed bound nearest v0; if that fits the distance too, it is
        the optimum of the constrained problem as well (a shortcut, same answer)."""
        lo, hi = self.final_speed_bounds_mps
        v_t = hi if self.v0_mps > hi else lo
        if not self._sign_ok(v_t):
            return None
        dv = abs(self.v0_mps - v_t)
        jlo = min(abs(b) for b in self.jerk_slope_bounds_mps4)
        T = min(self.duration_bounds_s[1], (12.0 * dv / jlo) ** (1.0 / 3.0))
        if T < max(self._lower_T(v_t)) or T * (self.v0_mps + v_t) / 2.0 > self.max_distance_m:
            return None
        jslope = 12.0 * (self.v0_mps - v_t) / T**3
        return _result(self.v0_mps, jslope, -0.5 * jslope * T, T, True, "analytic")

    # -- the paper's four-variable problem, with SciPy -----------------------------------
    def solve(self) -> ProfileResult:
        """SLSQP on x = (j', J0, v_T, T), minimising J_T^2 (|J_T| without its kink)."""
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
    def from_spec(cls, spec: CAVSpec, inflow_max_duration_s: float | None = None) -> ProfileBounds:
        """The bounds of a CAV spec; ``inflow_max_duration_s`` overrides T_max (behind an
        aggressive follower)."""
        j = spec.initial_jerk_max_mps3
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
            outflow_final_speed_mps=(spec.outflow_speed_min_mps, spec.outflow_speed_max_mps),
            outflow_initial_jerk_mps3=(-j, j),
            outflow_jerk_slope_mps4=(
                spec.outflow_jerk_slope_min_mps4,
                spec.outflow_jerk_slope_max_mps4,
            ),
            outflow_duration_s=(spec.outflow_min_duration_s, spec.outflow_max_duration_s),
        )


PAPER_BOUNDS = ProfileBounds.from_spec(CAVSpec())
"""The paper's printed bounds (the CAVSpec defaults)."""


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
