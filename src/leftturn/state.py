"""What the simulation shows at one step, as plain values: a vehicle's true state and
what a signal shows a movement.

A neutral module: the backend (``sim``) makes these, the sensors and controllers read
them, and none of them imports another for it. Nothing here knows SUMO's bindings.
"""

from __future__ import annotations

import math
from typing import NamedTuple

GREEN = "gGoO"
"""SUMO link states a vehicle may enter on: ``G``/``g`` green (protected / yield) and
``O``/``o`` off (no signal; major / minor)."""
PROTECTED = "GO"
"""SUMO link states with priority over every foe."""


def is_green(state: str) -> bool:
    """May a vehicle enter on link state ``state`` (one SUMO character)?"""
    return state in GREEN


class VehicleState(NamedTuple):
    """Ground truth of one vehicle at one step (the backend makes it; the sensors measure
    it and the recorder keeps it; a tuple: the backend makes one for every vehicle nearby,
    every step)."""

    vid: str
    edge: str
    lane_index: int
    lane_pos_m: float
    x_m: float
    y_m: float
    speed_mps: float
    accel_mps2: float
    odometer_m: float
    """Distance driven since departure."""
    angle_deg: float = math.nan
    """Heading, SUMO's navigational degrees: 0 north, clockwise. With ``x_m``/``y_m`` (the
    front bumper's centre) and the vehicle's length and width it places the body, which
    the truth metric measures (``metrics.bodies``)."""


class LinkSignal(NamedTuple):
    """What the signal shows one movement (SUMO's link state characters; a tuple: the
    backend makes one per link every step)."""

    state: str
    """``G`` protected green, ``g`` permissive green (yield), ``y`` yellow, ``r`` red,
    ``u`` red-yellow, ``o``/``O`` off."""
    time_to_change_s: float
    """Until the signal's next phase change (inf: it never changes)."""
    next_state: str
    """What the movement shows after that change."""
    foes: tuple[LinkSignal, ...] = ()
    """The same for each movement this one yields to (the opposing through lanes, in the
    order of ``Roads.opposing_lanes``), as the roadside unit's SPaT carries them: a
    permissive turner knows when the opposing stream faces red and for how long."""
    state_left_s: float = math.nan
    """Until the movement's own state changes, looking through the program's next phases
    (a SPaT message's end time of the movement's state; the earliest possible for an
    actuated program), s (NaN: not known; inf: it never changes)."""

    @property
    def green(self) -> bool:
        return is_green(self.state)

    @property
    def protected(self) -> bool:
        return self.state in PROTECTED


ALWAYS_PERMISSIVE = LinkSignal("g", float("inf"), "g")
"""An unsignalised movement that yields: a permanent permissive green."""
