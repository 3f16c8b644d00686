"""The roadside unit and its V2I channel (Section III-B).

The unit's camera sees the opposing approach; each step the unit broadcasts every opposing
vehicle's lane, distance to the stop line and speed. A CAV within radio range receives the
message after ``delay_s``, unless it is lost (probability ``loss``), both drawn from the
episode's V2I generator. The paper's channel is perfect (no delay, no loss), the default.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from leftturn.config import V2ISpec
from leftturn.scenario.geometry import JunctionMap
from leftturn.sim.backend import VehicleState


class OpposingReport(NamedTuple):
    """One opposing vehicle in a roadside unit's message (a tuple: a message has dozens)."""

    lane: int
    to_stop_line_m: float
    speed_mps: float


@dataclass(frozen=True, slots=True)
class V2IMessage:
    sent_s: float
    vehicles: tuple[OpposingReport, ...]


class RoadsideUnit:
    """Observes the opposing approach (within its camera coverage) and builds messages."""

    def __init__(self, spec: V2ISpec, junction: JunctionMap) -> None:
        self._spec = spec
        self._junction = junction

    @property
    def reach_m(self) -> float:
        """Every vehicle its coverage takes in lies this close to the centre, m: at most
        ``coverage_m`` along its lane before the stop line (a lane is never shorter than
        the straight line), the stop line at most ``opposing_stop_line_m`` from the centre.
        Past the stop line it reports what it is handed: those are behind their areas."""
        return self._spec.coverage_m + self._junction.opposing_stop_line_m

    def broadcast(self, t_s: float, nearby: dict[str, VehicleState]) -> V2IMessage:
        cover = self._spec.coverage_m
        return V2IMessage(
            t_s,
            tuple(
                OpposingReport(lane, to_stop, s.speed_mps)
                for s, lane, to_stop in self._junction.opposing_view(nearby)
                if to_stop <= cover
            ),
        )


@dataclass
class V2IReceiver:
    """The CAV's radio: what arrived, in range, after the channel's delay and losses."""

    spec: V2ISpec
    rng: np.random.Generator
    _in_flight: deque[tuple[float, V2IMessage]] = field(default_factory=deque, init=False)
    latest: V2IMessage | None = field(default=None, init=False)
    received: int = field(default=0, init=False)
    lost: int = field(default=0, init=False)

    def step(self, t_s: float, message: V2IMessage, distance_to_rsu_m: float) -> V2IMessage | None:
        """Offer this step's broadcast; return the newest message delivered by now."""
        if distance_to_rsu_m <= self.spec.range_m:
            if self.spec.loss > 0.0 and self.rng.random() < self.spec.loss:
                self.lost += 1
            else:
                self._in_flight.append((t_s + self.spec.delay_s, message))
        while self._in_flight and self._in_flight[0][0] <= t_s + 1e-9:
            self.latest = self._in_flight.popleft()[1]
            self.received += 1
        return self.latest
