"""Sensing people on foot (``[pedestrians]``): the roadside unit's camera, which reports
every person near the junction over V2I (delayed and lost with the unit's message), and a
vehicle's front camera, which sees people within its range with its own errors."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from leftturn.sensing.tracking import PeopleTracker
from leftturn.state import CrosswalkSignal, PersonSighting, PersonState, VehicleState


def sighted(s: PersonState, crossings: frozenset[str], dx: float = 0.0, dy: float = 0.0,
            dv: float = 0.0) -> PersonSighting:  # fmt: skip
    """A person as a sensor reports it, off by (``dx``, ``dy``) m and ``dv`` m/s."""
    return PersonSighting(
        s.pid,
        s.x_m + dx,
        s.y_m + dy,
        max(s.speed_mps + dv, 0.0),
        s.angle_deg,
        s.edge if s.edge in crossings else None,
    )


def roadside_people(
    people: Mapping[str, PersonState],
    center_xy: tuple[float, float],
    range_m: float,
    crossings: frozenset[str],
) -> tuple[PersonSighting, ...]:
    """What the roadside unit's camera reports: every person within ``range_m`` of the
    junction's centre, as it is (the unit's camera is exact for cars too; its message's
    delay and loss apply)."""
    cx, cy = center_xy
    return tuple(
        sighted(s, crossings)
        for s in people.values()
        if math.hypot(s.x_m - cx, s.y_m - cy) <= range_m
    )


class PeopleCamera:
    """A vehicle's front camera, for people: within ``range_m`` of the vehicle, each
    position off by a Gaussian error of ``position_std_m`` in each axis and each speed by
    one of ``speed_std_mps``, from its own generator."""

    def __init__(
        self,
        range_m: float,
        position_std_m: float,
        speed_std_mps: float,
        rng: np.random.Generator,
        crossings: frozenset[str],
    ) -> None:
        self.range_m = range_m
        self.position_std_m = position_std_m
        self.speed_std_mps = speed_std_mps
        self.rng = rng
        self.crossings = crossings

    def measure(
        self, own: VehicleState, people: Mapping[str, PersonState]
    ) -> tuple[PersonSighting, ...]:
        out = []
        for s in people.values():
            if math.hypot(s.x_m - own.x_m, s.y_m - own.y_m) > self.range_m:
                continue
            if self.position_std_m > 0.0 or self.speed_std_mps > 0.0:
                dx, dy = self.rng.normal(0.0, self.position_std_m, size=2)
                dv = float(self.rng.normal(0.0, self.speed_std_mps))
                out.append(sighted(s, self.crossings, float(dx), float(dy), dv))
            else:
                out.append(sighted(s, self.crossings))
        return tuple(out)


@dataclass
class PeopleEyes:
    """A leader's sight of people: its front camera and the tracker behind it, and what
    the episode loop sets at each step (the people, the crosswalks' walk signals)."""

    camera: PeopleCamera
    tracker: PeopleTracker
    range_m: float = 0.0
    """How far from the junction the roadside unit's camera reports people, m."""
    people: Mapping[str, PersonState] = field(default_factory=dict)
    walks: tuple[tuple[str, CrosswalkSignal], ...] = ()

    def see(self, t_s: float, own: VehicleState) -> tuple[PersonSighting, ...]:
        """What the front camera sees of people at ``t_s``, tracked."""
        return self.tracker.update(t_s, self.camera.measure(own, self.people))
