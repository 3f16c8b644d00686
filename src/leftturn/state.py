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


class PersonState(NamedTuple):
    """Ground truth of one person on foot at one step (``[pedestrians]``)."""

    pid: str
    edge: str
    """Where it walks: a sidewalk's road, a walking area or a crossing (``:<j>_c<k>``)."""
    x_m: float
    y_m: float
    speed_mps: float
    angle_deg: float
    """Heading, SUMO's navigational degrees (0 north, clockwise)."""


class PersonSighting(NamedTuple):
    """A person on foot as a sensor reports it."""

    pid: str
    x_m: float
    y_m: float
    speed_mps: float
    angle_deg: float
    """Heading, SUMO's navigational degrees (0 north, clockwise)."""
    on_crossing: str | None = None
    """The crossing edge it walks on (None: a sidewalk or a walking area)."""
    position_std_m: float | None = None
    """Its tracker's position error, m, in each axis (None: the sensor's own)."""
    speed_std_mps: float | None = None
    """Its tracker's speed error, m/s (None: the sensor's own)."""


class CrosswalkSignal(NamedTuple):
    """A crosswalk's walk signal as the SPaT carries it: green now, or red until
    ``green_in_s`` from now (inf: not known to turn green), and red for ``red_for_s``
    (inf: long ago)."""

    green: bool
    green_in_s: float = math.inf
    red_for_s: float = math.inf


WALKING = CrosswalkSignal(True)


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
    promised: bool = True
    """The change comes at ``time_to_change_s`` (a fixed-time program). False: that is the
    earliest an actuated phase may end, and it may run on."""
    green_ends_s: float = math.nan
    """Until the end of the green (``g`` or ``G``) the movement shows, or, showing none, of
    the next green it will show, looking through the program's phases (a permissive green
    turning into a protected arrow ends with the arrow; the earliest possible for an
    actuated program), s (NaN: not known, or no green to come; inf: it never ends)."""

    @property
    def green(self) -> bool:
        return is_green(self.state)

    @property
    def protected(self) -> bool:
        return self.state in PROTECTED


ALWAYS_PERMISSIVE = LinkSignal("g", float("inf"), "g")
"""An unsignalised movement that yields: a permanent permissive green."""


def green_left_s(sig: LinkSignal) -> float:
    """How long the movement's green lasts at most by the SPaT, s: 0 when it shows no
    green, its next change when that ends the green, inf when the program gives no end
    (a change to another green, or none at all)."""
    if not is_green(sig.state):
        return 0.0
    return sig.time_to_change_s if not is_green(sig.next_state) else math.inf


def may_enter_to_wait(
    sig: LinkSignal,
    tolerance_s: float = 1.0,
    min_left_s: float = 2.0,
    within_s: float = math.inf,
) -> bool:
    """On a permissive green that ends, but not within ``min_left_s`` (time to roll over
    the stop line) unless a yellow comes next, with every opposing green (``sig.foes``)
    ending no later (``tolerance_s``): a turner that enters the junction to wait is
    cleared by the opposing stream's red before its own phase ends. ``within_s``: only
    once its green has at most that long to run."""
    if sig.state != "g":
        return False
    own = green_left_s(sig)
    # An actuated green past its minimum may end at any step (its change reads "now"):
    # a yellow still follows, and rolling over the line from standing takes under a
    # second of it.
    return (
        math.isfinite(own)
        and own <= within_s
        and (own >= min_left_s or sig.next_state in ("y", "Y"))
        and all(green_left_s(f) <= own + tolerance_s for f in sig.foes)
    )
