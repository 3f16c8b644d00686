"""The follower's state from the rear camera and GPS (Section III-A, eqs. 1-4).

:class:`RawEstimator` is the paper's finite differences as printed; :class:`KalmanEstimator`
filters the same measurement (eq. 1's position) with a constant-acceleration model, so that
the derivatives stay sane under camera noise. Both return :class:`FollowerEstimate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class FollowerEstimate:
    t_s: float
    position_m: float
    speed_mps: float | None
    accel_mps2: float | None
    headway_s: float | None
    """Front-to-front distance over the follower's speed; None while it stands still."""


def follower_position_m(own_position_m: float, relative_position_m: float) -> float:
    """Eq. (1): p_follow = p + delta_p."""
    return own_position_m + relative_position_m


def finite_speed_mps(p1_m: float, p2_m: float, t1_s: float, t2_s: float) -> float:
    """Eq. (2): v_t2 = (p_follow,t2 - p_follow,t1) / (t2 - t1)."""
    return (p2_m - p1_m) / (t2_s - t1_s)


def finite_accel_mps2(v1_mps: float, v2_mps: float, t1_s: float, t2_s: float) -> float:
    """Eq. (3): a_t2 = (v_t2 - v_t1) / (t2 - t1)."""
    return (v2_mps - v1_mps) / (t2_s - t1_s)


def time_headway_s(relative_position_m: float, speed_mps: float) -> float | None:
    """Eq. (4): th = |delta_p| / v (None when the follower stands still)."""
    if speed_mps <= 0.05:
        return None
    return abs(relative_position_m) / speed_mps


@dataclass
class RawEstimator:
    """Eqs. (1)-(4) exactly, on consecutive measurements."""

    _last: tuple[float, float, float | None] | None = field(default=None, init=False)

    def update(self, t_s: float, own_position_m: float, relative_m: float) -> FollowerEstimate:
        p = follower_position_m(own_position_m, relative_m)
        v = a = None
        if self._last is not None and t_s > self._last[0]:
            t1, p1, v1 = self._last
            v = finite_speed_mps(p1, p, t1, t_s)
            if v1 is not None:
                a = finite_accel_mps2(v1, v, t1, t_s)
        self._last = (t_s, p, v)
        th = time_headway_s(relative_m, v) if v is not None else None
        return FollowerEstimate(t_s, p, v, a, th)

    def reset(self) -> None:
        self._last = None


@dataclass
class KalmanEstimator:
    """Constant-acceleration Kalman filter on eq. (1)'s position.

    Parameters
    ----------
    jerk_psd
        Spectral density of the white-noise jerk driving the model, m^2/s^5.
    position_std_m
        Standard deviation of the position measurement (GPS and camera together), m.
    """

    jerk_psd: float = 4.0
    position_std_m: float = 0.05
    _x: list[float] | None = field(default=None, init=False)
    """[position m, speed m/s, acceleration m/s^2]"""
    _P: list[list[float]] | None = field(default=None, init=False)
    _t: float = field(default=0.0, init=False)
    _dt: float = field(default=math.nan, init=False)
    _Q: list[list[float]] | None = field(default=None, init=False)

    def update(self, t_s: float, own_position_m: float, relative_m: float) -> FollowerEstimate:
        # Three states and one measurement: plain floats, a few microseconds a step (NumPy's
        # per-call cost is many times the arithmetic here).
        z = follower_position_m(own_position_m, relative_m)
        r = max(self.position_std_m, 1e-3) ** 2
        if self._x is None:
            self._x = [z, 0.0, 0.0]
            self._P = [[r, 0.0, 0.0], [0.0, 25.0, 0.0], [0.0, 0.0, 9.0]]
            self._t = t_s
            return FollowerEstimate(t_s, z, None, None, None)
        dt = t_s - self._t
        self._t = t_s
        x, P = self._x, self._P
        if dt > 0:
            if dt != self._dt:  # the step is constant: Q once
                self._dt = dt
                q = self.jerk_psd
                self._Q = [
                    [q * dt**5 / 20, q * dt**4 / 8, q * dt**3 / 6],
                    [q * dt**4 / 8, q * dt**3 / 3, q * dt**2 / 2],
                    [q * dt**3 / 6, q * dt**2 / 2, q * dt],
                ]
            h = dt * dt / 2
            # x <- F x and P <- F P F^T + Q with F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]].
            x = [x[0] + dt * x[1] + h * x[2], x[1] + dt * x[2], x[2]]
            fp = [
                [P[0][j] + dt * P[1][j] + h * P[2][j] for j in range(3)],
                [P[1][j] + dt * P[2][j] for j in range(3)],
                list(P[2]),
            ]
            P = [
                [
                    fp[i][0] + dt * fp[i][1] + h * fp[i][2],
                    fp[i][1] + dt * fp[i][2],
                    fp[i][2],
                ]
                for i in range(3)
            ]
            Q = self._Q
            P = [[P[i][j] + Q[i][j] for j in range(3)] for i in range(3)]
        # The measurement is the position alone (H = [1, 0, 0]).
        s = P[0][0] + r
        k = [P[0][0] / s, P[1][0] / s, P[2][0] / s]
        innov = z - x[0]
        self._x = [x[i] + k[i] * innov for i in range(3)]
        self._P = [[P[i][j] - k[i] * P[0][j] for j in range(3)] for i in range(3)]
        p, v, a = self._x
        return FollowerEstimate(t_s, p, v, a, time_headway_s(own_position_m - p, v))

    def reset(self) -> None:
        self._x = None
