"""Base AV #2's travel-time minimisation, eqs. (18)-(19), after Fayazi and Vahidi (2018).

The AV enters the corridor, takes speed ``v_in``, accelerates at ``a_in`` to ``v_max`` and
holds it to the start of the stopping distance ``d_stop`` (eq. 18). Eq. (19) minimises the
time to get there over ``v_in`` and ``a_in`` within their bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def stopping_distance_m(v_max_mps: float, reaction_time_s: float, decel_mps2: float) -> float:
    """Eq. (18): d_stop = t_r v_max - v_max^2 / (2 a_dec), with a_dec < 0 (here |a_dec|)."""
    return reaction_time_s * v_max_mps + v_max_mps**2 / (2.0 * abs(decel_mps2))


def phase_times_s(d_in_m: float, v_max_mps: float, v_in_mps: float, a_in_mps2: float):
    """(dT1, dT2) of eq. (19): accelerating to v_max, then cruising at it."""
    dt1 = (v_max_mps - v_in_mps) / a_in_mps2
    dt2 = d_in_m / v_max_mps - (v_max_mps**2 - v_in_mps**2) / (2.0 * a_in_mps2 * v_max_mps)
    return dt1, dt2


@dataclass(frozen=True)
class TravelTimeResult:
    success: bool
    message: str
    v_in_mps: float
    a_in_mps2: float
    t_stop_s: float
    """T_stop - T_0: time from the optimisation to the start of d_stop, s."""
    dt1_s: float
    dt2_s: float


@dataclass(frozen=True)
class TravelTimeProblem:
    """Eq. (19): minimise T_stop - T_0 over (v_in, a_in) (T_stop follows from them).

    Parameters
    ----------
    d_in_m
        From the AV's position to the start of d_stop.
    v_max_mps
        Posted speed limit.
    """

    d_in_m: float
    v_max_mps: float
    v_in_bounds_mps: tuple[float, float] = (11.5, 12.5)
    a_in_bounds_mps2: tuple[float, float] = (0.5, 1.5)
    t_max_s: float = 60.0

    def objective(self, x: np.ndarray) -> float:
        dt1, dt2 = phase_times_s(self.d_in_m, self.v_max_mps, x[0], x[1])
        return dt1 + dt2

    def solve(self) -> TravelTimeResult:
        """SLSQP over the box bounds with dT2 >= 0 and T_stop <= T_max."""
        from scipy.optimize import minimize  # here: the import costs more than a solve

        x0 = np.array([np.mean(self.v_in_bounds_mps), np.mean(self.a_in_bounds_mps2)])
        cons = [
            {
                "type": "ineq",
                "fun": lambda x: phase_times_s(self.d_in_m, self.v_max_mps, x[0], x[1])[1],
            },
            {"type": "ineq", "fun": lambda x: self.t_max_s - self.objective(x)},
        ]
        res = minimize(
            self.objective,
            x0,
            method="SLSQP",
            bounds=[self.v_in_bounds_mps, self.a_in_bounds_mps2],
            constraints=cons,
            options={"ftol": 1e-12, "maxiter": 200},
        )
        v_in, a_in = (float(res.x[0]), float(res.x[1]))
        dt1, dt2 = phase_times_s(self.d_in_m, self.v_max_mps, v_in, a_in)
        feasible = dt2 >= -1e-6 and dt1 + dt2 <= self.t_max_s + 1e-6
        return TravelTimeResult(
            success=bool(res.success and feasible),
            message=str(res.message) if feasible else "infeasible: d_in too short or T_max",
            v_in_mps=v_in,
            a_in_mps2=a_in,
            t_stop_s=dt1 + dt2,
            dt1_s=dt1,
            dt2_s=max(dt2, 0.0),
        )

    def solve_closed_form(self) -> TravelTimeResult:
        """T = d_in / v_max + (v_max - v_in)^2 / (2 a_in v_max): falls in v_in (below v_max)
        and in a_in, so the optimum is the upper corner of the box."""
        v_in = min(self.v_in_bounds_mps[1], self.v_max_mps)
        a_in = self.a_in_bounds_mps2[1]
        dt1, dt2 = phase_times_s(self.d_in_m, self.v_max_mps, v_in, a_in)
        ok = dt2 >= 0.0 and dt1 + dt2 <= self.t_max_s
        return TravelTimeResult(ok, "closed form", v_in, a_in, dt1 + dt2, dt1, max(dt2, 0.0))
