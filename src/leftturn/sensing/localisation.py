"""The vehicle's own state along its route: odometry and its own commands fused with GPS.

A GPS fix alone jitters by its error every step; a controller that tracks a position plan
would turn that jitter into speed commands. Raw wheel-speed noise is as bad: a controller
that adds its acceleration to a noisy speed reading makes its speed a random walk. The
vehicle knows what it commanded, so its speed is predicted from its last command and only
nudged towards each speed reading, and its position is predicted from that speed and
nudged towards each GPS fix (two steady-state Kalman filters). With perfect sensors it
returns the reading exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from leftturn.sensing.sensors import EgoReading


@dataclass
class Localiser:
    """Speed: v_k = u_{k-1} + actuation error, z = v_k + speed error. Position:
    x_k = x_{k-1} + v_k dt, z = x_k + GPS error."""

    gps_std_m: float
    speed_std_mps: float
    actuation_std_mps: float = 0.05
    """How far the vehicle's speed may be from what it was commanded, one step later."""
    _x: float | None = field(default=None, init=False)
    _p: float = field(default=0.0, init=False)
    _v: float | None = field(default=None, init=False)
    _pv: float = field(default=0.0, init=False)
    _t: float = field(default=0.0, init=False)

    def steady_position_std_m(self, dt_s: float) -> float:
        """The position filter's error once settled, m (0 with a perfect GPS)."""
        if self.gps_std_m == 0.0:
            return 0.0
        r, rv = self.gps_std_m**2, self.speed_std_mps**2
        qv = self.actuation_std_mps**2
        p, pv = r, rv
        for _ in range(2000):
            pv += qv
            pv = pv * rv / (pv + rv) if rv > 0.0 else 0.0
            p += pv * dt_s * dt_s + (0.01 * dt_s) ** 2
            p = p * r / (p + r)
        return math.sqrt(p)

    def update(self, reading: EgoReading, commanded_mps: float | None = None) -> EgoReading:
        """Fuse one reading; ``commanded_mps`` is the speed commanded at the last step."""
        speed = self._speed(reading.speed_mps, commanded_mps)
        if self.gps_std_m == 0.0:
            if speed is reading.speed_mps:
                return reading  # perfect sensors: the reading is the truth, unchanged
            return replace(reading, speed_mps=speed)  # a perfect fix needs no filter
        z = reading.route_pos_m
        r = self.gps_std_m**2
        if self._x is None:
            self._x, self._p, self._t = z, r, reading.t_s
            return replace(reading, speed_mps=speed)
        dt = reading.t_s - self._t
        self._t = reading.t_s
        # SUMO (Euler) moves each step at the speed it reports at the step's end.
        self._x += speed * dt
        self._p += self._pv * dt * dt + (0.01 * dt) ** 2
        k = self._p / (self._p + r)
        self._x += k * (z - self._x)
        self._p *= 1.0 - k
        return replace(reading, route_pos_m=self._x, speed_mps=speed)

    def _speed(self, z: float, commanded_mps: float | None) -> float:
        if self.speed_std_mps == 0.0:
            self._v = z
            return z
        rv = self.speed_std_mps**2
        if self._v is None or commanded_mps is None:
            if self._v is None:
                self._v, self._pv = z, rv
                return z
            prior = self._v
        else:
            prior = commanded_mps
        self._pv += self.actuation_std_mps**2
        k = self._pv / (self._pv + rv)
        self._v = max(0.0, prior + k * (z - prior))
        self._pv *= 1.0 - k
        return self._v
