"""The vehicle's own position along its route: odometry fused with GPS.

A GPS fix alone jitters by its error every step; a controller that tracks a position plan
would turn that jitter into speed commands. The vehicle knows its own speed well (wheel
odometry), so the position is predicted from the speed and only nudged towards each GPS fix
(a steady-state Kalman filter). With perfect sensors it returns the GPS position exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from leftturn.sensing.sensors import EgoReading


@dataclass
class Localiser:
    """1-D Kalman filter: x_k = x_{k-1} + v_k dt (odometry), z_k = x_k + GPS error."""

    gps_std_m: float
    speed_std_mps: float
    _x: float | None = field(default=None, init=False)
    _p: float = field(default=0.0, init=False)
    _t: float = field(default=0.0, init=False)

    def update(self, reading: EgoReading) -> EgoReading:
        if self.gps_std_m == 0.0:
            return reading  # a perfect fix needs no filter
        z = reading.route_pos_m
        r = self.gps_std_m**2
        if self._x is None:
            self._x, self._p, self._t = z, r, reading.t_s
            return reading
        dt = reading.t_s - self._t
        self._t = reading.t_s
        # SUMO (Euler) moves each step at the speed it reports at the step's end.
        self._x += reading.speed_mps * dt
        self._p += (max(self.speed_std_mps, 0.01) * dt) ** 2
        k = self._p / (self._p + r)
        self._x += k * (z - self._x)
        self._p *= 1.0 - k
        return replace(reading, route_pos_m=self._x)
