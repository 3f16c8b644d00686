"""Human follower driver models: the paper's aggressive driver and a careful (IDM) one.

A driver model maps what the driver perceives of the vehicle ahead to an acceleration. It
is a model of a human, so it perceives the vehicle ahead directly (no sensor layer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from leftturn.config import AggressiveDriverSpec, NormalDriverSpec
from leftturn.sensing.perception import LeadPerception


@dataclass(frozen=True, slots=True)
class DriverObservation:
    t_s: float
    speed_mps: float
    speed_limit_mps: float
    lead: LeadPerception | None
    dt_s: float


def required_decel_mps2(v_mps: float, lead: LeadPerception, standstill_gap_m: float) -> float:
    """Constant deceleration that stops the closing-in without contact, m/s^2 (>= 0).

    The largest of three readings: matching the leader's speed within the gap left; when
    the leader brakes, stopping behind the point where the leader itself will stop; and,
    closing in on a braking leader, its deceleration plus the closing-in's.
    """
    # Inside its standstill gap a driver aims to stop halfway to contact instead: the
    # answer stays finite (no one-step slam at the standstill gap) and grows as the bumper
    # gap closes, so it still never touches.
    space = max(lead.gap_m - standstill_gap_m, 0.5 * max(lead.gap_m, 0.01))
    dv = v_mps - lead.speed_mps
    need = dv * dv / (2.0 * space) if dv > 0.0 else 0.0
    if lead.accel_mps2 < -0.1:
        lead_stop = lead.speed_mps**2 / (2.0 * -lead.accel_mps2)
        need = max(need, v_mps * v_mps / (2.0 * (space + lead_stop)))
        if dv > 0.0 and lead.speed_mps > 0.0:
            # Closing in on a braking leader: its deceleration plus the closing-in's, if
            # that closing-in would end before the leader stops (beyond, the leader's stop
            # above binds; mirroring a leader's hard braking from far behind was a one-step
            # spike of the follower's).
            if 2.0 * space / dv < lead.speed_mps / -lead.accel_mps2:
                need = max(need, -lead.accel_mps2 + dv * dv / (2.0 * space))
    return need


@dataclass
class AggressiveDriver:
    """Holds the speed limit, closes up to a short headway, ignores the leader slowing down
    until stopping behind it needs ``trigger_decel_mps2``, then brakes hard (at least
    ``hard_decel_mps2``, up to ``emergency_decel_mps2``) until it has matched the leader's
    speed; after that it keeps braking just as much as it needs until it needs no more.
    """

    spec: AggressiveDriverSpec
    aggressiveness = 1.0
    """Its level on the spectrum (:class:`SpectrumDriver`): the aggressive end."""
    gap_gain_per_s2: float = 0.5
    damping_per_s: float = 1.0
    creep_speed_mps: float = 4.0
    release_decel_mps2: float = 0.5
    cruise_damping_per_s: float = 0.3
    state: str = field(default="cruise", init=False)
    """``cruise``, ``hard`` (the late hard braking) or ``matched`` (braking as needed)."""
    encounter: bool = field(default=False, init=False)
    """It has braked hard behind this leader and not yet fallen back: from then on it
    brakes as the closing-in needs (it brakes hard once per encounter, not over and over
    behind a leader that keeps slowing)."""

    def accel(self, obs: DriverObservation) -> float:
        s = self.spec
        v = obs.speed_mps
        free = _clip((obs.speed_limit_mps - v) / obs.dt_s, -s.hard_decel_mps2, s.accel_mps2)
        lead = obs.lead
        if lead is None:
            self.state = "cruise"
            self.encounter = False
            return free
        need = required_decel_mps2(v, lead, s.standstill_gap_m)
        if (
            self.encounter
            and lead.speed_mps > v + 0.5
            and (lead.gap_m > s.standstill_gap_m + v * s.headway_s)
        ):
            self.encounter = False  # the leader pulls away: the encounter is over
        if self.state == "hard" and v <= lead.speed_mps + 0.3:
            self.state = "matched"
        if self.state == "matched" and need < self.release_decel_mps2:
            self.state = "cruise"
        if self.state == "cruise" and need >= s.trigger_decel_mps2:
            self.state = "hard"
        if self.state == "hard":
            self.encounter = True
            # The hard floor is for braking from speed; creeping up in a queue is gentle.
            floor = s.hard_decel_mps2 if v >= self.creep_speed_mps else 0.0
            return -min(s.emergency_decel_mps2, max(need, floor))
        if self.state == "matched":
            return -min(s.emergency_decel_mps2, need)
        # Closing up to (and then holding) a short time headway. Above queue speeds it does
        # not anticipate the leader's speed (no relative-speed term), which is what makes it
        # late to brake; creeping in a queue it does, like anyone.
        damping = self.damping_per_s * _clip(
            (2.0 * self.creep_speed_mps - v) / self.creep_speed_mps, 0.0, 1.0
        )
        # A little relative-speed damping at any speed keeps the gap law from overshooting
        # into a hard brake while it merely follows a moving leader that holds its speed;
        # for a leader that slows down or stands it is still late to brake (the trigger above).
        if self.encounter or (lead.accel_mps2 > -0.1 and lead.speed_mps >= self.creep_speed_mps):
            damping = max(damping, self.cruise_damping_per_s)
        follow = self.gap_gain_per_s2 * (lead.gap_m - s.standstill_gap_m - v * s.headway_s)
        follow += damping * (lead.speed_mps - v)
        acc = min(free, follow)
        if (v < self.creep_speed_mps or self.encounter) and need > 0.0:
            # Creeping up in a queue it brakes as the closing-in needs, smoothly to a stop.
            acc = min(acc, -need)
        return _clip(acc, -s.hard_decel_mps2, s.accel_mps2)


@dataclass
class NormalDriver:
    """Intelligent Driver Model (Treiber et al. 2000) with a 2 s headway."""

    spec: NormalDriverSpec
    aggressiveness = 0.0
    """Its level on the spectrum (:class:`SpectrumDriver`): the careful end."""

    def accel(self, obs: DriverObservation) -> float:
        s = self.spec
        v = obs.speed_mps
        v0 = max(obs.speed_limit_mps, 0.1)
        a = s.accel_mps2 * (1.0 - (v / v0) ** s.delta)
        if obs.lead is not None:
            dv = v - obs.lead.speed_mps
            s_star = s.standstill_gap_m + max(
                0.0,
                v * s.headway_s + v * dv / (2.0 * math.sqrt(s.accel_mps2 * s.comfort_decel_mps2)),
            )
            gap = max(obs.lead.gap_m, 0.1)
            a -= s.accel_mps2 * (s_star / gap) ** 2
        return _clip(a, -s.emergency_decel_mps2, s.accel_mps2)


@dataclass
class SpectrumDriver:
    """A driver of aggressiveness ``level`` in [0, 1] between :class:`NormalDriver` (0)
    and :class:`AggressiveDriver` (1).

    Both models run with parameters taken ``level`` of the way from the careful driver's
    to the aggressive driver's (time headway, standstill gap, launch acceleration, and how
    late it brakes: the aggressive model's trigger deceleration starts from the careful
    driver's comfortable deceleration), and the acceleration is theirs weighted by
    ``1 - level`` and ``level``. At 0 and 1 it is exactly the careful or the aggressive
    driver; in between, headway and launch grow shorter and stronger, and braking later and
    harder, with the level.
    """

    normal: NormalDriverSpec
    aggressive: AggressiveDriverSpec
    level: float
    _careful: NormalDriver = field(init=False)
    _bold: AggressiveDriver = field(init=False)

    def __post_init__(self) -> None:
        lam = self.level
        n, a = self.normal, self.aggressive

        def mix(x: float, y: float) -> float:
            return (1.0 - lam) * x + lam * y

        headway = mix(n.headway_s, a.headway_s)
        gap = mix(n.standstill_gap_m, a.standstill_gap_m)
        launch = mix(n.accel_mps2, a.accel_mps2)
        self._careful = NormalDriver(
            n.model_copy(
                update={"headway_s": headway, "standstill_gap_m": gap, "accel_mps2": launch}
            )
        )
        self._bold = AggressiveDriver(
            a.model_copy(
                update={
                    "headway_s": headway,
                    "standstill_gap_m": gap,
                    "accel_mps2": launch,
                    "trigger_decel_mps2": mix(n.comfort_decel_mps2, a.trigger_decel_mps2),
                }
            )
        )

    @property
    def aggressiveness(self) -> float:
        return self.level

    def accel(self, obs: DriverObservation) -> float:
        if self.level <= 0.0:
            return self._careful.accel(obs)
        if self.level >= 1.0:
            return self._bold.accel(obs)
        # Both models see every step (the aggressive one keeps its braking state).
        bold = self._bold.accel(obs)
        return (1.0 - self.level) * self._careful.accel(obs) + self.level * bold


def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` for one float (a scalar call to NumPy costs more than the model)."""
    return float(min(max(x, lo), hi))


def next_speed(v_mps: float, accel_mps2: float, dt_s: float) -> float:
    """Speed after one step at ``accel_mps2``, never below zero."""
    return max(0.0, v_mps + accel_mps2 * dt_s)
