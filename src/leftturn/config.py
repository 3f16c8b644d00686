"""Frozen, validated specifications, loaded from TOML.

Every physical field carries its unit in its name (``_m``, ``_s``, ``_mps``, ``_mps2``,
``_vphpl``). Defaults are the paper's Table I, read as ``docs/interpretation.md`` says.
Specs are values: a sweep swaps instances, nothing reads class constants.
"""

from __future__ import annotations

import json
import tomllib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_serializer,
    model_validator,
)

from leftturn.errors import InputError, require_regular
from leftturn.provenance import file_sha256

# A through lane cannot carry more than about 1800-1900 veh/h (HCM base saturation flow).
SATURATION_VPHPL = 1800.0

MAX_SEED = 2**31 - 1
MAX_SEEDS = 1_000_000
"""A sweep names at most this many seeds (checked before any range is expanded)."""


def volume_problem(volume_vphpl: float) -> str | None:
    """Why an opposing volume cannot be studied (a message tail), or None: it must be in
    (0, ``SATURATION_VPHPL``] veh/h/lane, as ``demand.opposing_volume_vphpl`` is."""
    if 0.0 < volume_vphpl <= SATURATION_VPHPL:
        return None
    return f"{volume_vphpl:g} is outside (0, {SATURATION_VPHPL:g}]"


class _Spec(BaseModel):
    # Strict: "3.6" is not a width, true is not a lane count (ints are accepted as floats).
    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True, strict=True)


GENERATION_FIELDS = (
    "lane_width_m",
    "major_lanes",
    "minor_lanes",
    "major_speed_mps",
    "minor_speed_mps",
    "opposing_approach_m",
    "minor_length_m",
    "upstream_margin_m",
)
"""NetworkSpec fields that only shape the generated network."""


class NetworkSpec(_Spec):
    """Geometry and speed limits of the study intersection."""

    approach_length_m: float = Field(337.0, gt=50.0, le=5000.0)
    """Study approach: corridor start to the stop line of the leader's lane."""
    lane_width_m: float = Field(3.6, ge=2.5, le=5.0)
    major_lanes: int = Field(2, ge=1, le=4)
    """Lanes per direction on the major road; the innermost one is shared left + through."""
    minor_lanes: int = Field(1, ge=1, le=3)
    major_speed_mps: float = Field(13.4, gt=0.0, le=40.0)
    minor_speed_mps: float = Field(7.0, gt=0.0, le=40.0)
    opposing_approach_m: float = Field(400.0, gt=50.0, le=5000.0)
    """Length of the opposing approach (and of the follower's downstream road)."""
    minor_length_m: float = Field(200.0, gt=20.0, le=5000.0)
    upstream_margin_m: float = Field(30.0, ge=10.0, le=500.0)
    """Road before the corridor start, so vehicles enter the corridor already on the road."""
    net_file: str | None = None
    """A SUMO network (``.net.xml``) to run on instead of generating one; relative to the
    TOML file that names it. Its lanes, widths, speed limits, junction geometry and signal
    program are then read from it, and the generation fields above must stay unset."""
    net_file_sha256: str | None = None
    """Filled in when the spec is loaded: the network file's content, part of the
    scenario's identity (an edited file is a new scenario)."""
    approach_edge: str = Field("W2C", min_length=1)
    """The leader's and the follower's incoming edge."""
    turn_edge: str = Field("C2N", min_length=1)
    """The edge the leader turns left onto."""
    opposing_edge: str = Field("E2C", min_length=1)
    """The opposing through stream's incoming edge."""
    follower_movement: Literal["auto", "left", "through"] = "auto"
    """Where the follower goes: ``through`` from the leader's shared lane, or ``left``
    behind it; ``auto`` is through on a shared lane and left from a turn bay."""

    @model_validator(mode="after")
    def _generation_or_file(self) -> NetworkSpec:
        if self.net_file is None:
            if self.net_file_sha256 is not None:
                raise ValueError("net_file_sha256 is set only together with net_file")
            return self
        for name in GENERATION_FIELDS:
            if getattr(self, name) != NetworkSpec.model_fields[name].default:
                raise ValueError(
                    f"{name} is read from net_file; remove it (it would have no effect)"
                )
        return self


class DemandSpec(_Spec):
    """Opposing through traffic and the departure of the two studied vehicles."""

    opposing_volume_vphpl: float = Field(800.0, gt=0.0, le=SATURATION_VPHPL)
    min_headway_s: float = Field(1.0, ge=0.0, le=3.0)
    """Shift of the exponential headway distribution (0 gives a pure Poisson stream)."""
    speed_factor_mean: float = Field(0.9, gt=0.0, le=2.0)
    speed_factor_std: float = Field(0.1, ge=0.0, le=1.0)
    speed_factor_min: float = Field(0.7, gt=0.0, le=2.0)
    speed_factor_max: float = Field(1.1, gt=0.0, le=2.0)
    warmup_s: float = Field(90.0, ge=0.0, le=3600.0)
    """Opposing traffic runs this long before the leader departs (steady state)."""
    follower_delay_s: float = Field(8.0, ge=0.0, le=120.0)
    entry_speed_mps: float = Field(0.0, ge=0.0, le=40.0)
    """Speed of the leader and the follower at the corridor start: the paper's travel time
    runs "from the start point of the corridor from which the vehicle starts to move"."""
    duration_s: float = Field(1200.0, gt=0.0, le=36000.0)
    """How long opposing vehicles keep being generated, from time 0."""

    @model_validator(mode="after")
    def _cut_around_mean(self) -> DemandSpec:
        if not self.speed_factor_min < self.speed_factor_mean < self.speed_factor_max:
            raise ValueError(
                "speed_factor_min < speed_factor_mean < speed_factor_max must hold "
                f"(got {self.speed_factor_min}, {self.speed_factor_mean}, "
                f"{self.speed_factor_max})"
            )
        headway_mean_s = 3600.0 / self.opposing_volume_vphpl
        if self.min_headway_s >= headway_mean_s:
            raise ValueError(
                f"min_headway_s must be below the mean headway 3600/opposing_volume_vphpl "
                f"= {headway_mean_s:.3g} s (got {self.min_headway_s})"
            )
        return self


class SignalSpec(_Spec):
    """The signal at the study intersection."""

    mode: Literal["permissive", "fixed", "protected-permissive", "network"] = "permissive"
    """``permissive``: major road green (left turns yield, ``g``) all episode long (the
    paper's study). ``fixed``: a two-phase cycle, major then minor road, left turns
    permissive. ``protected-permissive``: the major road's left turns first get a protected
    arrow (``G``, opposing red), then turn permissively (``g``), then the minor road's green.
    ``network``: the program in ``network.net_file`` (the default with a net_file)."""
    protected_left_s: float = Field(8.0, gt=0.0, le=120.0)
    """The protected left-turn phase of ``protected-permissive``."""
    major_green_s: float = Field(40.0, gt=0.0, le=300.0)
    minor_green_s: float = Field(20.0, gt=0.0, le=300.0)
    yellow_s: float = Field(3.0, ge=0.0, le=10.0)


class VehicleSpec(_Spec):
    """Physical size and limits shared by the leader, follower and opposing cars."""

    length_m: float = Field(4.8, gt=2.0, le=20.0)
    width_m: float = Field(1.8, gt=1.0, le=3.0)
    min_gap_m: float = Field(2.5, ge=0.0, le=10.0)
    max_accel_mps2: float = Field(2.6, gt=0.0, le=10.0)
    comfort_decel_mps2: float = Field(1.5, gt=0.0, le=10.0)
    emergency_decel_mps2: float = Field(7.5, gt=0.0, le=12.0)
    yellow_stop_decel_mps2: float = Field(3.0, gt=0.0, le=12.0)
    """A human driver stops for a yellow light if that takes at most this deceleration."""

    @model_validator(mode="after")
    def _decel_order(self) -> VehicleSpec:
        if self.comfort_decel_mps2 > self.emergency_decel_mps2:
            raise ValueError(
                "comfort_decel_mps2 must not exceed emergency_decel_mps2 "
                f"(got {self.comfort_decel_mps2} > {self.emergency_decel_mps2})"
            )
        return self


class SimulationSpec(_Spec):
    step_length_s: float = Field(0.1, ge=0.001, le=0.5)
    """SUMO's step and the controllers' period, s. Allowed up to where the envelope is
    measured to hold (interpretation.md: at 1.0 s a turn kept 0.96 s of PET)."""
    """SUMO's step; its smallest is 1 ms."""
    time_limit_s: float = Field(900.0, gt=10.0, le=36000.0)
    """Episode ends this long after the leader's departure if not completed before."""
    record_range_m: float = Field(200.0, ge=0.0, le=2000.0)
    """Opposing vehicles within this distance of the intersection are recorded."""


class MetricsSpec(_Spec):
    abrupt_decel_mps2: float = Field(3.0, gt=0.0, le=12.0)
    """Deceleration at or above which the follower is braking abruptly (about 0.3 g)."""
    abrupt_min_duration_s: float = Field(0.3, ge=0.0, le=10.0)
    """A braking run counts as an event only if it lasts this long (a sudden reduction of
    speed, not a one-step blip)."""
    abrupt_min_speed_mps: float = Field(3.0, ge=0.0, le=40.0)
    """... and only if it starts at this speed or more (not creeping in a queue)."""
    forced_yield_decel_mps2: float = Field(2.0, gt=0.0, le=12.0)
    """An opposing vehicle braking at least this hard near a conflict area the leader
    occupies (or is about to) was forced to give way."""
    forced_yield_horizon_s: float = Field(3.0, ge=0.0, le=30.0)
    """"About to": the leader enters the area within this time after the braking."""
    forced_yield_range_m: float = Field(60.0, gt=0.0, le=500.0)
    """Braking counts on the last this-many metres before the conflict area."""


class SafetySpec(_Spec):
    """The safety envelope every controlled left turn keeps (base AVs and the CAV alike).

    A vehicle enters the conflict areas only if, by its own prediction and with its own
    uncertainty, every opposing vehicle stays ``pet_margin_s`` away in post-encroachment
    time. The predicted occupations widen with sensor noise and with the time the
    prediction spans (so with the age and delay of the data).
    """

    pet_margin_s: float = Field(1.0, ge=0.0, le=10.0)
    """Post-encroachment time kept on each side of every conflict-area occupation, s."""
    noise_sigmas: float = Field(3.0, ge=0.0, le=10.0)
    """How many standard deviations of the sensors' error the windows are widened by."""
    opposing_speed_change_mps2: float = Field(0.0, ge=0.0, le=5.0)
    """Speed drift allowed for an opposing driver over the prediction horizon (constant
    speed is assumed; this widens the windows by 1/2 a t^2 of position)."""
    opposing_follows: bool = True
    """An opposing driver closing on a slower one ahead in its lane slows to Krauss's safe
    speed behind it (SUMO's driver: the vehicle's comfort deceleration, 1 s reaction):
    its occupation of the area is predicted to end as late as that makes it (false:
    each at its own speed, as if alone on its road)."""
    opposing_slow_for_limits: bool = True
    """An opposing driver slows ahead of a lower limit on its way (inside the junction or
    on the road beyond it), keeping its speed factor, at the vehicle's comfort
    deceleration, as SUMO's driver does: its occupation of the area is predicted to end
    as late as that makes it (false: at its own speed through the junction, the reading
    before; ``JunctionMap.limit_slowed_s``)."""
    queue_speed_mps: float = Field(5.0, ge=0.0, le=20.0)
    """An opposing vehicle slower than this (a queue at a light, a driver pulling away) is
    predicted to reach its conflict area as early as accelerating at the vehicle's
    max_accel_mps2 would bring it, and to stay in the way until seen faster. 0: constant
    speed for every vehicle."""
    red_stop_decel_mps2: float = Field(3.0, ge=0.0, le=12.0)
    """While the observer's own movement has a protected green (the opposing stream faces
    red until it ends), a moving opposing vehicle that can still stop before its stop line
    braking at most this is predicted to wait there for its green, and to come on from the
    line no earlier than at its present speed (by default what a human driver brakes for a
    yellow; SUMO's drivers brake harder for a red when they must). 0: at constant speed,
    through its red."""
    follow_headway_s: float = Field(0.0, ge=0.0, le=5.0)
    """The time gap an opposing driver is taken to keep at least to the one ahead of it in
    its lane, s: a vehicle behind a slower one leaves its conflict area no sooner than this,
    plus its length and minimum gap at the top speed, after it
    (planning.gaps.no_overtaking). 0 (the default): each vehicle is predicted as if alone
    on its road. 1.0 (SUMO's default tau) lifted one CAV turn's PET from 0.23 to 0.93 s and
    stalled 5 of 249 others that had turned safely (docs/interpretation.md, issue 21)."""
    strict_opposing: bool = True
    """Strict mode (the default): opposing SUMO drivers do not yield to the controlled
    leader, not even when it is already inside the junction (SUMO's
    ``junctionModel.ignoreIDs``), so a bad gap becomes a collision that SUMO's junction
    collision check detects instead of being rescued by them. They still yield to the human
    follower. False: courteous opposing drivers, who brake for the leader too (counted as
    forced yields)."""


class SensorSpec(_Spec):
    """On-board sensors. Zero deviations are the paper's perfect sensors."""

    gps_std_m: float = Field(0.0, ge=0.0, le=10.0)
    speed_std_mps: float = Field(0.0, ge=0.0, le=5.0)
    rear_camera_range_m: float = Field(200.0, gt=0.0, le=500.0)
    rear_camera_std_m: float = Field(0.0, ge=0.0, le=10.0)
    front_camera_range_m: float = Field(200.0, gt=0.0, le=500.0)
    front_camera_distance_std_m: float = Field(0.0, ge=0.0, le=20.0)
    front_camera_speed_std_mps: float = Field(0.0, ge=0.0, le=5.0)


class AggressiveDriverSpec(_Spec):
    """The paper's aggressive follower: speed limit, short headway, late hard braking."""

    accel_mps2: float = Field(2.5, gt=0.0, le=6.0)
    """Brisk acceleration up to the speed limit."""
    headway_s: float = Field(1.0, gt=0.0, le=5.0)
    """Time headway it closes up to behind a moving leader."""
    standstill_gap_m: float = Field(1.5, ge=0.0, le=10.0)
    trigger_decel_mps2: float = Field(3.5, gt=0.0, le=12.0)
    """It keeps its speed until stopping behind the leader needs at least this much."""
    hard_decel_mps2: float = Field(4.0, gt=0.0, le=12.0)
    """Once it brakes, it brakes at least this hard."""
    emergency_decel_mps2: float = Field(7.5, gt=0.0, le=12.0)

    @model_validator(mode="after")
    def _order(self) -> AggressiveDriverSpec:
        if not self.hard_decel_mps2 <= self.emergency_decel_mps2:
            raise ValueError("hard_decel_mps2 must not exceed emergency_decel_mps2")
        return self


class NormalDriverSpec(_Spec):
    """A careful driver: the Intelligent Driver Model."""

    accel_mps2: float = Field(1.5, gt=0.0, le=6.0)
    comfort_decel_mps2: float = Field(2.0, gt=0.0, le=6.0)
    headway_s: float = Field(2.0, gt=0.0, le=5.0)
    standstill_gap_m: float = Field(2.0, ge=0.0, le=10.0)
    delta: float = Field(4.0, gt=0.0, le=10.0)
    emergency_decel_mps2: float = Field(7.5, gt=0.0, le=12.0)


class SpectrumDriverSpec(_Spec):
    """A follower between the careful and the aggressive driver (the ``spectrum`` follower
    model): 0 is ``[normal]``, 1 is ``[aggressive]``."""

    level: float = Field(1.0, ge=0.0, le=1.0)
    """Aggressiveness in [0, 1]: headway, launch acceleration and how late it brakes move
    linearly from the careful driver's to the aggressive driver's."""


class BaseAVSpec(_Spec):
    """The two baseline AVs (Section IV): front-camera gap acceptance at the stop line."""

    accepted_gap_s: float = Field(5.0, gt=0.0, le=20.0)
    accel_mps2: float = Field(1.5, gt=0.0, le=6.0)
    """Base #1's acceleration up to the speed limit (no optimisation): a comfortable
    value, the top of base #2's a_in range."""
    decel_mps2: float = Field(1.5, gt=0.0, le=6.0)
    """Comfortable braking to the stop line (|a_dec| of eq. 18)."""
    turn_accel_mps2: float = Field(2.0, gt=0.0, le=6.0)
    """Acceleration into and through the turn."""
    stop_margin_m: float = Field(0.3, ge=0.0, le=5.0)
    """Stops this far before the stop line."""
    reaction_time_s: float = Field(0.5, ge=0.0, le=3.0)
    """t_r of eq. (18)."""
    v_in_min_mps: float = Field(11.5, gt=0.0, le=40.0)
    v_in_max_mps: float = Field(12.5, gt=0.0, le=40.0)
    a_in_min_mps2: float = Field(0.5, gt=0.0, le=6.0)
    a_in_max_mps2: float = Field(1.5, gt=0.0, le=6.0)
    t_max_s: float = Field(60.0, gt=0.0, le=600.0)
    base1_decision: Literal["stop", "rolling"] = "stop"
    """Base #1 "does not perform any optimization": it drives to the stop line, stops and
    looks (``stop``). ``rolling``: it may accept a gap while still rolling (the old rule)."""
    base2_decision: Literal["d_stop", "rolling"] = "d_stop"
    """Base #2 decides at d_stop (eq. 18) whether to pass without stopping or to stop
    (Fig. 5, profiles a and b). ``rolling``: at every step, like the old rule."""
    enter_to_wait: bool = True
    """As ``cav.enter_to_wait``: stopped at its line on a permissive green that ends, with
    the opposing greens ending no later, it waits inside the junction short of the first
    conflict area, and turns there by its own rule (beyond the paper; never on the
    paper's endless green). Off: the paper's baselines wait at their stop line, and on
    saturated permissive greens (Berlin-Rudow's and Hamburg's bays) no 5 s gap opens and
    they wait out the time limit where SUMO's driver turns at the green's end. (Off by
    default until ``inside_speed_up``: a base AV turning from inside broke the PET margin
    under the realistic preset, its camera predicting an opposing car speeding up from a
    signal upstream at constant speed; docs/results/junctions.md, fifth and eighth
    parts.)"""
    inside_speed_up: bool = True
    """Waiting inside the junction (``enter_to_wait``), it reckons every opposing car its
    camera sees as possibly speeding up, at the drivers' top acceleration
    (``vehicle.max_accel_mps2``) up to the fastest speed they drive, beside the
    constant-speed prediction: a camera frame gives a speed, not a speed change, and at a
    green's end the cars coming are those speeding up from a signal upstream or to make
    the yellow. Off: at constant speed, as at its stop line."""

    @model_validator(mode="after")
    def _bounds(self) -> BaseAVSpec:
        if not self.v_in_min_mps <= self.v_in_max_mps:
            raise ValueError("v_in_min_mps must not exceed v_in_max_mps")
        if not self.a_in_min_mps2 <= self.a_in_max_mps2:
            raise ValueError("a_in_min_mps2 must not exceed a_in_max_mps2")
        return self


class ConflictSpec(_Spec):
    """The buffers around a conflict area (eqs. 8-11, interpretation.md): a vehicle
    occupies it from its front ``sigma + t`` before where its body first overlaps the
    area to its rear ``sigma`` past where its body last does. The paper's ``w_car/2`` on
    either side is the area's own extent at a right angle; here the area comes from the
    bodies swept along the network's lane shapes (``scenario.geometry.body_extents``),
    at any angle and on curved paths."""

    sigma_m: float = Field(0.6, ge=0.0, le=5.0)
    t_m: float = Field(1.2, ge=0.0, le=5.0)
    path_model: Literal["network", "parabola"] = "network"
    """Where the controllers think the left-turn path runs: the built network's junction
    geometry (default), or the paper's parabola (eq. 7, a = 2.5 w_l, b = 3 w_l)."""

    def buffers_m(self) -> tuple[float, float]:
        """(before the area's entry, after its exit), m."""
        return self.sigma_m + self.t_m, self.sigma_m


class EnvSpec(_Spec):
    """The left turn as a reinforcement-learning environment (``leftturn.env``, ``[env]``):
    the reward's weights, the safety shield and the observation's layout. Nothing here
    changes an episode of ``run`` or ``sweep`` but the ``policy`` strategy's (which reads
    the same observation); a default ``[env]`` is left out of the scenario's identity."""

    leader_time_per_s: float = Field(1.0, ge=0.0, le=1e3)
    """Reward per second until the leader reaches its target road (charged as -weight), 1/s."""
    follower_time_per_s: float = Field(1.0, ge=0.0, le=1e3)
    """Reward per second until the follower reaches its own, 1/s."""
    abrupt_brake: float = Field(10.0, ge=0.0, le=1e6)
    """Reward per onset of the follower braking harder than ``metrics.abrupt_decel_mps2``
    (from the truth)."""
    jerk_per_m2ps5: float = Field(0.01, ge=0.0, le=1e3)
    """Reward per (m/s^3)^2 s of the leader's true jerk."""
    violation: float = Field(1000.0, ge=0.0, le=1e9)
    """Reward once for a safety violation measured from the truth (a collision, a forced
    yield, a PET below the margin, a red entry)."""
    safety_shield: bool = True
    """The envelope vetoes an entry it cannot prove safe
    (:class:`~leftturn.control.learned.Shield`)."""
    brake_limit: Literal["comfort", "emergency"] = "comfort"
    """The action's lower bound: ``vehicle.comfort_decel_mps2`` or ``emergency_decel_mps2``."""
    nearest_per_lane: int = Field(3, ge=1, le=10)
    """How many opposing vehicles per lane the observation holds (padded, with a mask)."""
    max_opposing_lanes: int = Field(3, ge=1, le=6)
    """Opposing lanes the observation has room for (a junction with more is refused)."""
    horizon_s: float = Field(60.0, gt=0.0, le=600.0)
    """Times in the observation are clipped here, s."""
    shield_min_speed_mps: float = Field(4.0, gt=0.0, le=20.0)
    """Once committed to the turn, the shield keeps the vehicle at least this fast (after
    braking down to it at ``vehicle.comfort_decel_mps2``, or speeding up to it at
    ``shield_floor_accel_mps2``), so it clears the areas when its proof said, m/s."""
    shield_floor_accel_mps2: float = Field(1.0, gt=0.0, le=5.0)
    """How fast a committed vehicle below the floor speed must at least speed up, m/s^2."""


_DEFAULT_ENV = EnvSpec()


class TrafficSpec(_Spec):
    """Traffic on the study approach instead of the paper's pair (``[traffic]``, issue
    "traffic, not a pair"): arrivals on every approach lane, turning shares, a share of
    CAVs and the human drivers' aggressiveness drawn per vehicle. Off (``approach_volume_vphpl
    = 0``, the default) an episode is the paper's leader and follower; a default
    ``[traffic]`` is left out of the scenario's identity (docs/traffic.md)."""

    approach_volume_vphpl: float = Field(0.0, ge=0.0, le=SATURATION_VPHPL)
    """Arrivals per approach lane, veh/h/lane (0: the paper's pair). Drawn as the opposing
    stream is (``demand.min_headway_s``, the speed factors), from a generator of its own."""
    left_share: float = Field(0.3, ge=0.0, le=1.0)
    """Share of approach vehicles that turn left (they use the study lane)."""
    right_share: float = Field(0.1, ge=0.0, le=1.0)
    """Share that turn right (from the lanes that allow it)."""
    cav_share: float = Field(0.0, ge=0.0, le=1.0)
    """Share of approach vehicles that are CAVs. A left-turning CAV runs the episode's
    strategy; any other CAV drives the plain automated policy (the IDM driver of
    ``[normal]`` on the study lane, SUMO's driver without dawdling on the others)."""
    aggressive_share: float = Field(0.5, ge=0.0, le=1.0)
    """Share of human drivers that drive the paper's aggressive model (``[aggressive]``);
    the rest drive the careful one (``[normal]``)."""
    aggressiveness: Literal["classes", "spectrum"] = "classes"
    """``classes``: a human is the aggressive driver with ``aggressive_share``, else the
    careful one; ``spectrum``: each human draws a level uniform in [0, 1] and drives the
    spectrum model at it (``[spectrum]``'s interpolation; SUMO's drivers take the
    aggressive type from 0.5 up)."""
    human_model: Literal["models", "sumo"] = "models"
    """``models``: humans on the study lane drive the follower models above (the rest
    SUMO's driver with their class's headway); ``sumo``: every human is SUMO's own driver
    (the realism anchor's setting)."""
    follow_through: bool = True
    """Two situation-aware CAVs in a row: the second may follow the first through its gap,
    once the first is committed, if its own plan keeps the margin to the first at every
    conflict area, to every opposing vehicle, and never needs more than the safe following
    speed behind it (false: its stop line stays closed until the first is off its path)."""
    opposing_right_share: float = Field(0.0, ge=0.0, le=1.0)
    """Share of the opposing vehicles on a lane that has a right turn which take it: on a
    four-way junction they merge into the leader's turn road (the envelope's merge areas,
    docs/traffic.md). It applies with or without approach traffic."""
    opposing_left_share: float = Field(0.0, ge=0.0, le=1.0)
    """Share of the opposing vehicles on a lane that has a left turn which take it (they
    give way to the approach's through traffic, inside the junction)."""
    opposing_turn_decel_mps2: float = Field(1.0, gt=0.0, le=10.0)
    """The gentlest deceleration the envelope reckons an opposing driver slows for its turn
    with (and one behind it), reaching the turn's speed at its stop line: the latest it
    leaves an area, m/s^2 (SUMO's drivers brake at their ``decel``, harder)."""
    duration_s: float = Field(600.0, gt=0.0, le=7200.0)
    """How long approach vehicles arrive after the warm-up, s: the traffic period the
    summary measures."""
    clearance_s: float = Field(120.0, ge=0.0, le=3600.0)
    """After the last arrival the episode runs on until every vehicle reached its road,
    for at most this long, s. A vehicle still on its way then (an approach over its
    capacity) is measured as far as it came (``vehicles_unfinished``)."""

    @model_validator(mode="after")
    def _shares(self) -> TrafficSpec:
        if self.left_share + self.right_share > 1.0 + 1e-12:
            raise ValueError(
                "left_share + right_share must be at most 1 "
                f"(got {self.left_share} + {self.right_share})"
            )
        if self.opposing_left_share + self.opposing_right_share > 1.0 + 1e-12:
            raise ValueError(
                "opposing_left_share + opposing_right_share must be at most 1 "
                f"(got {self.opposing_left_share} + {self.opposing_right_share})"
            )
        if self.approach_volume_vphpl > 0.0:
            mean_s = 3600.0 / self.approach_volume_vphpl
            if mean_s <= 1.0:
                raise ValueError(
                    "approach_volume_vphpl must leave a mean headway above 1 s "
                    f"(got {self.approach_volume_vphpl:g} veh/h/lane)"
                )
        return self

    @property
    def enabled(self) -> bool:
        return self.approach_volume_vphpl > 0.0

    @property
    def opposing_turns(self) -> bool:
        """Opposing vehicles turn (else the paper's through stream)."""
        return self.opposing_left_share > 0.0 or self.opposing_right_share > 0.0


_DEFAULT_TRAFFIC = TrafficSpec()


class PedestrianSpec(_Spec):
    """People on the crosswalks (``[pedestrians]``, issue "pedestrians on the crosswalks").
    With ``volume_pph > 0`` the generated intersection gets sidewalks on every road and a
    crosswalk on every arm, each walk signal green with the parallel vehicle green; people
    arrive at the crosswalks at random, walk at speeds of their own and never yield to a
    turning vehicle. Off (the default) the network, the episodes and the scenario's
    identity are today's (docs/pedestrians.md)."""

    volume_pph: float = Field(0.0, ge=0.0, le=5000.0)
    """People per hour crossing each crosswalk of ``crosswalks``, both directions together
    (0: no pedestrians, no sidewalks)."""
    sidewalks: bool = False
    """Build the sidewalks and crosswalks even without people (they are built whenever
    ``volume_pph > 0``): a study comparing volumes of people, none included, compares them
    on one network."""
    crosswalks: Literal["target", "all"] = "target"
    """``target``: people cross the road the leader turns into only; ``all``: every arm's
    crosswalk at ``volume_pph``."""
    walk_speed_mean_mps: float = Field(1.34, gt=0.0, le=3.0)
    """Mean walking speed, m/s (each person draws one: a normal truncated to the bounds)."""
    walk_speed_std_mps: float = Field(0.26, ge=0.0, le=1.5)
    walk_speed_min_mps: float = Field(0.7, gt=0.0, le=3.0)
    walk_speed_max_mps: float = Field(2.0, gt=0.0, le=4.0)
    sidewalk_width_m: float = Field(2.0, ge=1.0, le=6.0)
    """Width of the generated sidewalks (and so of the crosswalks, twice it), m."""
    pet_margin_s: float = Field(2.0, ge=0.0, le=10.0)
    """The issue's ``pedestrian_pet_margin_s``: a controlled vehicle's occupation of a
    crosswalk keeps this far from every person's, s (people are more vulnerable and less
    predictable than cars: more than the vehicles' ``safety.pet_margin_s``)."""
    speed_change_mps: float = Field(0.3, ge=0.0, le=2.0)
    """How much faster or slower than seen a walking person may go on, m/s (the envelope
    widens each predicted occupation by it)."""
    sensing_range_m: float = Field(40.0, gt=0.0, le=200.0)
    """How far from a crosswalk the roadside unit's camera reports people, m; one unseen
    beyond it may come walking at ``walk_speed_max_mps``."""
    late_share: float = Field(0.0, ge=0.0, le=1.0)
    """Share of people who are late starters: one reaching the kerb less than
    ``late_window_s`` after its walk signal ended steps off anyway (the flashing "don't
    walk"; SUMO's ``jmDriveAfterRedTime`` for people). 0: everybody waits for the green."""
    late_window_s: float = Field(5.0, gt=0.0, le=30.0)
    """How long after the walk signal ends a late starter still steps off, s."""

    @model_validator(mode="after")
    def _speeds(self) -> PedestrianSpec:
        lo, mean, hi = self.walk_speed_min_mps, self.walk_speed_mean_mps, self.walk_speed_max_mps
        if not lo <= mean <= hi:
            raise ValueError(
                "walk_speed_min_mps <= walk_speed_mean_mps <= walk_speed_max_mps must hold "
                f"(got {lo:g}, {mean:g}, {hi:g})"
            )
        return self

    @model_serializer(mode="wrap")
    def _without_default_late(self, handler: Any) -> Any:
        # Without late starters their window changes nothing: both stay out of the dump,
        # so a scenario with people keeps the identity it had before they existed.
        data = handler(self)
        if isinstance(data, dict) and self.late_share == 0.0 and self.late_window_s == 5.0:
            data.pop("late_share", None)
            data.pop("late_window_s", None)
        return data

    @property
    def enabled(self) -> bool:
        return self.volume_pph > 0.0

    @property
    def walkable(self) -> bool:
        """Does the generated network have sidewalks and crosswalks?"""
        return self.sidewalks or self.enabled


_DEFAULT_PEDESTRIANS = PedestrianSpec()


class CAVSpec(_Spec):
    """The situation-aware CAV (Section III)."""

    accel_mps2: float = Field(1.5, gt=0.0, le=6.0)
    """Rate of the trapezoid's speed change towards the cruise speed."""
    peak_margin_mps: float = Field(2.24, ge=0.0, le=10.0)
    """The cruise speed may exceed the limit by this much (5 mph), only to catch a gap."""
    min_cruise_mps: float = Field(3.0, gt=0.0, le=20.0)
    stop_margin_m: float = Field(0.3, ge=0.0, le=5.0)
    check_decel_mps2: float = Field(3.0, gt=0.0, le=10.0)
    """The camera check runs from where a stop at this deceleration is still possible."""
    replan_s: float = Field(0.5, gt=0.0, le=10.0)
    inflow_speed_min_mps: float = Field(0.1, ge=0.0, le=10.0)
    inflow_speed_max_mps: float = Field(2.5, gt=0.0, le=10.0)
    inflow_jerk_slope_min_mps4: float = Field(0.1, gt=0.0, le=5.0)
    inflow_jerk_slope_max_mps4: float = Field(0.8, gt=0.0, le=5.0)
    inflow_max_duration_s: float = Field(60.0, gt=0.0, le=600.0)
    aggressive_inflow_max_duration_s: float = Field(60.0, gt=0.0, le=600.0)
    """T_min-inflow,max behind an aggressive follower: the paper's 60 s (Sec. V-C) by
    default. The brisk variant (7 s: the CAV keeps its speed longer and slows more briskly,
    within every jerk bound; ``studies/variant-brisk-inflow.toml``) is the earlier reading of
    "can vary based on the traffic conditions"."""
    hurry_by: Literal["class", "level"] = "class"
    """What sets how far above the limit it may cruise: the class (the paper: the whole
    ``peak_margin_mps`` behind an aggressive follower, none otherwise) or the estimated
    aggressiveness level (that share of the margin, in quarters)."""
    plan_beyond_coverage: bool = True
    """Plan on the gaps the roadside unit reports even where a car not yet seen could
    still arrive; re-planning and the camera check cover it."""
    initial_jerk_max_mps3: float = Field(1.5, gt=0.0, le=10.0)
    outflow_speed_min_mps: float = Field(6.0, gt=0.0, le=40.0)
    outflow_speed_max_mps: float = Field(7.0, gt=0.0, le=40.0)
    outflow_jerk_slope_min_mps4: float = Field(-0.6, ge=-5.0, lt=0.0)
    outflow_jerk_slope_max_mps4: float = Field(-0.2, ge=-5.0, lt=0.0)
    outflow_min_duration_s: float = Field(5.0, ge=0.0, le=60.0)
    outflow_max_duration_s: float = Field(10.0, gt=0.0, le=60.0)
    go_rolling: bool = False
    """Coming to its stop line at no more than ``inflow_speed_max_mps`` (the last 2.08 m
    of its braking), it turns without stopping first where a gap is open then, checked
    as the pull-away from standing is (the envelope, the camera, the signal when it
    crosses): the paper's "start the left-turn right away when the required gap is
    available". Off (the default until the studies that depend on it are run again with
    it, ``docs/results/junctions.md``, tenth part): it comes down to standing at the line
    first, then pulls away."""
    launch: Literal["briskest", "gentlest"] = "briskest"
    """How it pulls away from standing (or rolling in) at its stop line: the outflow of
    eq. (16) with T_min-outflow,max (not printed; it "depends on the minor street
    corridor") as short as the printed bounds on the initial jerk and the slope of jerk
    allow (``briskest``, the default: it waited because no gap came, and then makes "a
    left-turn as soon as possible", Sec. V-C), or at ``outflow_max_duration_s``
    (``gentlest``: eq. (16)'s min |J_T| then takes the longest the slope bound allows,
    8.1 s from standstill to 9 m/s where 6.0 s would do; the reading before issue 21's
    ninth part). An outflow that follows an inflow is eq. (16) as it was either way."""
    outflow_speed_from: Literal["network", "spec"] = "network"
    """Where the outflow's final speed bounds come from. ``network`` (default): up to the
    minor road's speed, as eq. (16) and Sec. IV say ("based on the minor street speed
    limit"), capped by the turn path's own speed (the network's), the bounds' width kept
    below it, never below the printed bounds (the paper's junction: 7.0 m/s, so [6, 7] as
    printed, its episodes the same to the bit). ``spec``: ``outflow_speed_min_mps`` and
    ``outflow_speed_max_mps`` as printed, on any junction (a 6-7 m/s turn across a
    junction whose roads run at 13.9 m/s; the default before issue 21's car-following
    prediction, docs/interpretation.md)."""
    enter_to_wait: bool = True
    """Waiting at its stop line on a permissive green whose end the SPaT gives, with the
    opposing greens ending no later, it enters the junction and waits short of the first
    conflict area, to turn when the opposing stream stops at its red, as drivers do at the
    end of a green (beyond the paper; a green without an end, as in the paper's study,
    never triggers it)."""
    enter_to_wait_within_s: float = Field(6.0, gt=0.0, le=600.0)
    """It enters only once its green has at most this long to run: standing closer to the
    areas, its jerk-limited start from standstill occupies them longer, so during the
    green the stop line is the better place to wait for a gap."""

    @model_validator(mode="after")
    def _bounds(self) -> CAVSpec:
        pairs = [
            ("inflow_speed_min_mps", "inflow_speed_max_mps"),
            ("inflow_jerk_slope_min_mps4", "inflow_jerk_slope_max_mps4"),
            ("outflow_speed_min_mps", "outflow_speed_max_mps"),
            ("outflow_jerk_slope_min_mps4", "outflow_jerk_slope_max_mps4"),
            ("outflow_min_duration_s", "outflow_max_duration_s"),
        ]
        for lo, hi in pairs:
            if getattr(self, lo) >= getattr(self, hi):
                raise ValueError(f"{lo} must be below {hi}")
        return self


class V2ISpec(_Spec):
    """The roadside unit and its channel. Perfect by default, as in the paper."""

    range_m: float = Field(300.0, gt=0.0, le=2000.0)
    """Radio range around the intersection (DSRC)."""
    coverage_m: float = Field(300.0, gt=0.0, le=2000.0)
    """How far up the opposing approach the unit's camera sees."""
    delay_s: float = Field(0.0, ge=0.0, le=5.0)
    loss: float = Field(0.0, ge=0.0, lt=1.0)
    """Probability that one message is lost."""


class WeatherSpec(_Spec):
    """The road and the air (beyond the paper): ``dry`` is the paper's, ``wet`` and
    ``snow`` lower the friction (every deceleration and acceleration, SUMO's vehicle
    parameters included, is capped at friction x g), shorten the cameras' ranges, add to
    their noise, and make human drivers slower and keep longer headways
    (:data:`WEATHER_PRESETS`, docs/interpretation.md)."""

    preset: Literal["dry", "wet", "snow"] = "dry"


class CooperationSpec(_Spec):
    """Connected vehicles in the opposing stream (beyond the paper, Sec. VI). Asked over
    V2V by the left-turning CAV, a connected opposing vehicle that would otherwise enter a
    conflict area while the CAV needs it slows down, within comfort limits, so that it
    enters only after the CAV has left (docs/interpretation.md)."""

    cav_share: float = Field(0.0, ge=0.0, le=1.0)
    """Share of the opposing vehicles that are connected (each drawn from the seed, so a
    vehicle connected at one share is connected at every larger one)."""
    v2v_range_m: float = Field(300.0, gt=0.0, le=2000.0)
    comfort_decel_mps2: float = Field(1.0, gt=0.0, le=3.0)
    """The most a cooperating vehicle slows at (kept below the forced-yield threshold)."""
    min_speed_mps: float = Field(6.0, gt=0.0, le=20.0)
    """It slows down to no less than this (it never stops for the CAV). Above
    ``safety.queue_speed_mps``: slower, the CAV would read it as a queue about to launch
    and see no gap behind it (a cooperator crawling to the area closes the gap it was
    asked to open)."""
    max_delay_s: float = Field(10.0, gt=0.0, le=60.0)
    """The most one vehicle lets itself be delayed, over the whole episode, s."""
    margin_s: float = Field(1.5, ge=0.0, le=10.0)
    """It enters the conflict area at least this long after the CAV's requested window."""


class IntentSpec(_Spec):
    """Bayes classification of the follower (Section III-A, interpretation.md)."""

    accel_aggressive_mean_mps2: float = Field(2.0, gt=0.0, le=6.0)
    accel_normal_mean_mps2: float = Field(-2.0, ge=-6.0, lt=0.0)
    accel_std_mps2: float = Field(4.0 / 3.0, gt=0.0, le=5.0)
    headway_aggressive_mean_s: float = Field(1.0, gt=0.0, le=10.0)
    headway_normal_mean_s: float = Field(2.0, gt=0.0, le=10.0)
    headway_std_s: float = Field(0.5, gt=0.0, le=5.0)
    prior: float = Field(0.5, gt=0.0, lt=1.0)
    latch_s: float = Field(0.5, ge=0.0, le=10.0)
    """A certainty held this long settles the class."""
    min_speed_mps: float = Field(3.0, ge=0.0, le=20.0)
    """Evidence counts only while the follower moves at least this fast: launching from a
    queue, with the headway of a standing queue, every driver would read aggressive."""
    estimator: Literal["kalman", "raw"] = "kalman"
    kalman_jerk_psd: float = Field(4.0, gt=0.0, le=1000.0)
    level_accel_careful_mps2: float = Field(1.5, gt=0.0, le=6.0)
    """The launch acceleration the CAV takes a careful driver (level 0) to show, m/s^2."""
    level_accel_aggressive_mps2: float = Field(2.5, gt=0.0, le=6.0)
    """The same for an aggressive driver (level 1): the level estimate is where the
    follower's observed launch (``level_accel_quantile`` of its estimated accelerations
    while moving) lies between the two (docs/interpretation.md)."""
    level_accel_quantile: float = Field(0.9, gt=0.0, le=1.0)

    @model_validator(mode="after")
    def _level_ends(self) -> IntentSpec:
        if self.level_accel_careful_mps2 >= self.level_accel_aggressive_mps2:
            raise ValueError("level_accel_careful_mps2 must be below level_accel_aggressive_mps2")
        return self


class ScenarioSpec(_Spec):
    """Everything that defines the study intersection and its traffic."""

    network: NetworkSpec = NetworkSpec()
    demand: DemandSpec = DemandSpec()
    signal: SignalSpec = SignalSpec()
    vehicle: VehicleSpec = VehicleSpec()
    simulation: SimulationSpec = SimulationSpec()
    metrics: MetricsSpec = MetricsSpec()
    safety: SafetySpec = SafetySpec()
    sensors: SensorSpec = SensorSpec()
    aggressive: AggressiveDriverSpec = AggressiveDriverSpec()
    normal: NormalDriverSpec = NormalDriverSpec()
    spectrum: SpectrumDriverSpec = SpectrumDriverSpec()
    base_av: BaseAVSpec = BaseAVSpec()
    intent: IntentSpec = IntentSpec()
    v2i: V2ISpec = V2ISpec()
    cooperation: CooperationSpec = CooperationSpec()
    weather: WeatherSpec = WeatherSpec()
    conflict: ConflictSpec = ConflictSpec()
    cav: CAVSpec = CAVSpec()
    env: EnvSpec = EnvSpec()
    traffic: TrafficSpec = TrafficSpec()
    pedestrians: PedestrianSpec = PedestrianSpec()
    strategy: dict[str, dict[str, Any]] = Field(default_factory=dict)
    """A plug-in strategy's own parameters, ``[strategy.<name>]`` in TOML, each section
    validated by the model the strategy registered
    (:class:`~leftturn.registry.Strategy` ``params``) and kept with its defaults filled in
    (so the scenario's identity says what ran). The built-in strategies keep theirs in
    ``base_av`` and ``cav``."""

    @model_serializer(mode="wrap")
    def _without_default_env(self, handler: Any) -> Any:
        # [env] changes no episode but the policy strategy's: left at its defaults it stays
        # out of every dump, so the identity (scenario_hash) of every other scenario is
        # the one it had before the section existed.
        data = handler(self)
        if isinstance(data, dict) and self.env == _DEFAULT_ENV:
            data.pop("env", None)
        # The same for [traffic]: off, an episode is the paper's pair.
        if isinstance(data, dict) and self.traffic == _DEFAULT_TRAFFIC:
            data.pop("traffic", None)
        # And for [pedestrians]: off, there are none, and no sidewalks.
        if isinstance(data, dict) and self.pedestrians == _DEFAULT_PEDESTRIANS:
            data.pop("pedestrians", None)
        return data

    @model_validator(mode="before")
    @classmethod
    def _strategy_parameters(cls, data: Any) -> Any:
        """Each ``[strategy.<name>]`` through its strategy's parameter model."""
        if not isinstance(data, dict) or not data.get("strategy"):
            return data
        sections = data["strategy"]
        if not isinstance(sections, dict):
            raise ValueError(
                "strategy: must be a table of sections, e.g. [strategy.toy] "
                f"(got {_short(sections)})"
            )
        from leftturn.registry import strategies

        out = {}
        for name, values in sections.items():
            if name not in strategies:
                raise ValueError(
                    f"strategy.{name}: unknown strategy; allowed: {', '.join(strategies.names())}"
                )
            model = strategies.get(name).params
            if model is None:
                raise ValueError(f"strategy.{name}: the {name!r} strategy takes no parameters")
            if not isinstance(values, dict):
                raise ValueError(f"strategy.{name}: must be a table (got {_short(values)})")
            try:
                out[name] = model.model_validate(values).model_dump(mode="json")
            except ValidationError as err:
                first = err.errors()[0]
                where = ".".join(str(p) for p in first["loc"])
                msg = "unknown key" if first["type"] == "extra_forbidden" else first["msg"]
                raise ValueError(
                    f"strategy.{name}.{where}: {msg} (got {_short(first.get('input'))})"
                ) from None
        return {**data, "strategy": out}

    def strategy_params(self, name: str) -> Any:
        """Strategy ``name``'s parameters: its model filled from ``[strategy.<name>]`` (its
        defaults when the section is absent); None for a strategy that registered none."""
        from leftturn.registry import strategies

        model = strategies.get(name).params
        return None if model is None else model.model_validate(self.strategy.get(name, {}))

    @model_validator(mode="before")
    @classmethod
    def _signal_of_a_file(cls, data: Any) -> Any:
        """With a net_file, the file's own signal program unless the spec says otherwise."""
        if isinstance(data, dict):
            net = data.get("network")
            has_file = isinstance(net, dict) and net.get("net_file") is not None
            has_file = has_file or (isinstance(net, NetworkSpec) and net.net_file is not None)
            sig = data.get("signal")
            if has_file and (sig is None or (isinstance(sig, dict) and "mode" not in sig)):
                data = {**data, "signal": {**(sig or {}), "mode": "network"}}
        return data

    @model_validator(mode="after")
    def _entry_within_limit(self) -> ScenarioSpec:
        if self.cooperation.min_speed_mps <= self.safety.queue_speed_mps:
            raise ValueError(
                "cooperation.min_speed_mps must exceed safety.queue_speed_mps (got "
                f"{self.cooperation.min_speed_mps} <= {self.safety.queue_speed_mps}): a "
                "cooperating vehicle slower than that reads as a queue about to launch"
            )
        if (self.network.net_file is None) == (self.signal.mode == "network"):
            raise ValueError(
                'signal.mode "network" goes with network.net_file, and a net_file with it '
                f"(got mode {self.signal.mode!r}, net_file {self.network.net_file!r})"
            )
        end_s = self.demand.warmup_s + self.simulation.time_limit_s
        if self.demand.duration_s < end_s:
            raise ValueError(
                "demand.duration_s must cover demand.warmup_s + simulation.time_limit_s "
                f"(got {self.demand.duration_s} < {end_s}): the opposing stream would stop"
            )
        tr = self.traffic
        if tr.enabled and self.pedestrians.enabled:
            raise ValueError(
                "pedestrians.volume_pph: people on the crosswalks run with the paper's pair "
                "only, not yet with [traffic] (set one of them to 0)"
            )
        if tr.opposing_turns and self.pedestrians.enabled:
            raise ValueError(
                "traffic.opposing_right_share / opposing_left_share: opposing turns run "
                "without people on the crosswalks only, not yet with [pedestrians] (a "
                "right-turner waiting for people stands in the merge; set one of them to 0)"
            )
        if tr.opposing_turns and self.cooperation.cav_share > 0.0:
            raise ValueError(
                "traffic.opposing_right_share / opposing_left_share: opposing turns run "
                "with human opposing drivers only, not yet with cooperation.cav_share > 0"
            )
        if tr.enabled and tr.duration_s + tr.clearance_s > self.simulation.time_limit_s:
            raise ValueError(
                "traffic.duration_s + traffic.clearance_s must not exceed "
                f"simulation.time_limit_s (got {tr.duration_s} + {tr.clearance_s} > "
                f"{self.simulation.time_limit_s})"
            )
        if self.network.net_file is None and (
            self.demand.entry_speed_mps > self.network.major_speed_mps
        ):
            raise ValueError(
                "demand.entry_speed_mps must not exceed network.major_speed_mps "
                f"(got {self.demand.entry_speed_mps} > {self.network.major_speed_mps})"
            )
        return self

    def under_weather(self) -> ScenarioSpec:
        """The spec as the weather makes it (:data:`WEATHER_PRESETS`): what an episode
        runs. ``dry`` changes nothing; the spec itself keeps the values as given."""
        preset = WEATHER_PRESETS[self.weather.preset]
        if not preset:
            return self
        data = self.model_dump()
        cap = preset["friction"] * GRAVITY_MPS2
        # Every deceleration and acceleration a vehicle or driver can have: no tyre
        # transmits more than friction x g (the metrics' thresholds are definitions and
        # stay).
        for section, key in LIMITED_BY_FRICTION:
            data[section][key] = min(data[section][key], cap)
        for key in ("rear_camera_range_m", "front_camera_range_m"):
            data["sensors"][key] *= preset["range_factor"]
        for key, add in preset["added_noise"].items():
            data["sensors"][key] += add
        for key in ("speed_factor_mean", "speed_factor_min", "speed_factor_max"):
            data["demand"][key] *= preset["speed_factor"]
        for section in ("aggressive", "normal"):
            data[section]["headway_s"] *= preset["headway_factor"]
        return validate_scenario(data, source=f"weather {self.weather.preset!r}")

    def with_dimensions(self, point: dict[str, Any]) -> ScenarioSpec:
        """A copy with the values of sweep dimensions set (validated, each naming its
        dimension when refused)."""
        if not point:
            return self
        from leftturn.registry import sweep_dimensions

        data = self.model_dump()
        for name, value in point.items():
            dim = sweep_dimensions.get(name)
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if dim.kind is float and not number:
                raise InputError(f"{name}: {value!r} is not a number")
            if dim.kind is str and not isinstance(value, str):
                raise InputError(f"{name}: {value!r} is not a name")
            dim.apply(data, float(value) if dim.kind is float else value)
        return validate_scenario(data, source=", ".join(point))

    def with_volume(self, volume_vphpl: float) -> ScenarioSpec:
        """Return a copy with another opposing volume (validated)."""
        data = self.model_dump()
        data["demand"]["opposing_volume_vphpl"] = volume_vphpl
        return validate_scenario(data, source="--volume")


def _format_validation_error(err: ValidationError, source: str) -> str:
    first = err.errors()[0]
    # A whole-spec check names its own fields in its message.
    loc = ".".join(str(p) for p in first["loc"])
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    elif first["type"] == "value_error":
        msg = msg.removeprefix("Value error, ")
    got = first.get("input")
    got_txt = (
        "" if first["type"] == "value_error" or isinstance(got, dict) else f" (got {_short(got)})"
    )
    more = f" [+{len(err.errors()) - 1} more]" if len(err.errors()) > 1 else ""
    return f"{source}: {loc + ': ' if loc else ''}{msg}{got_txt}{more}"


def validate_scenario(data: dict[str, Any], source: str = "scenario") -> ScenarioSpec:
    """Validate a plain mapping into a :class:`ScenarioSpec`, raising :class:`InputError`."""
    try:
        return ScenarioSpec.model_validate(data)
    except ValidationError as err:
        raise InputError(_format_validation_error(err, source)) from None


def load_toml(path: Path) -> dict[str, Any]:
    require_regular(path, "", "a TOML file")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: not UTF-8 text (byte {err.start}); TOML must be UTF-8") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read ({err.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{path}: not valid TOML: {err}") from None
    except RecursionError:
        raise InputError(f"{path}: nested too deeply to be a leftturn TOML") from None
    if _depth(data) > MAX_TOML_DEPTH:
        raise InputError(
            f"{path}: nested deeper than {MAX_TOML_DEPTH} levels; a leftturn TOML needs a few"
        )
    return data


MAX_TOML_DEPTH = 16
"""Tables and arrays nested deeper than this are no leftturn spec (a spec needs 3)."""


def _depth(value: Any, limit: int = MAX_TOML_DEPTH + 1) -> int:
    """How deep tables and arrays nest in ``value`` (counted up to ``limit``), iteratively:
    a hostile file must not exhaust the stack here either."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        if deepest > limit:
            return deepest
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return deepest


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters: an error line stays readable."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 3]}..."


def resolve_net_file(data: dict[str, Any], base: Path, source: str) -> dict[str, Any]:
    """Make ``network.net_file`` absolute (relative to ``base``, the TOML's folder) and
    record its content hash; refuses a missing file."""
    net = data.get("network")
    if not isinstance(net, dict) or net.get("net_file") is None:
        return data
    if not isinstance(net["net_file"], str):
        return data  # the strict types refuse it with the field's name
    path = Path(net["net_file"])
    path = path if path.is_absolute() else (base / path)
    require_regular(path, f"{source}: network.net_file:", "a SUMO network")
    digest = file_sha256(path)
    return {**data, "network": {**net, "net_file": str(path.resolve()), "net_file_sha256": digest}}


BUILTIN_SCENARIOS = {
    "table1": "table1.toml",
    "protected-permissive": "protected-permissive.toml",
}
"""Scenarios that ship with leftturn; ``--spec NAME`` loads one."""


def load_scenario(path: Path | str | None) -> ScenarioSpec:
    """Load a scenario spec from TOML, or a built-in one by name (``BUILTIN_SCENARIOS``);
    ``None`` gives the paper's defaults."""
    if path is None:
        return ScenarioSpec()
    path = Path(path)
    if not path.exists() and str(path) in BUILTIN_SCENARIOS:
        from importlib.resources import files

        text = files("leftturn").joinpath("data", BUILTIN_SCENARIOS[str(path)]).read_text()
        return validate_scenario(tomllib.loads(text), source=f"built-in scenario {path}")
    data = resolve_net_file(load_toml(path), path.parent, str(path))
    return validate_scenario(data, source=str(path))


def scenario_to_toml(spec: ScenarioSpec) -> str:
    """Render a resolved spec as TOML (sections and scalar values only)."""
    lines: list[str] = []
    dump = spec.model_dump()
    tables = [(k, v) for k, v in dump.items() if k != "strategy"]
    tables += [(f"strategy.{name}", v) for name, v in dump["strategy"].items()]
    for section, values in tables:
        lines.append(f"[{section}]")
        for key, value in values.items():
            if value is None:  # TOML has no null: an unset option stays a comment
                lines.append(f"# {key} = (unset)")
                continue
            lines.append(f"{key} = {_toml_scalar(value)}")
        lines.append("")
    return "\n".join(lines)


def _toml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return json.dumps(str(value))


GRAVITY_MPS2 = 9.81

LIMITED_BY_FRICTION = (
    ("vehicle", "max_accel_mps2"),
    ("vehicle", "comfort_decel_mps2"),
    ("vehicle", "emergency_decel_mps2"),
    ("vehicle", "yellow_stop_decel_mps2"),
    ("aggressive", "accel_mps2"),
    ("aggressive", "trigger_decel_mps2"),
    ("aggressive", "hard_decel_mps2"),
    ("aggressive", "emergency_decel_mps2"),
    ("normal", "accel_mps2"),
    ("normal", "comfort_decel_mps2"),
    ("normal", "emergency_decel_mps2"),
    ("base_av", "decel_mps2"),
    ("cav", "accel_mps2"),
    ("cav", "check_decel_mps2"),
)
"""(section, field) of every acceleration and deceleration the weather caps."""

WEATHER_PRESETS: dict[str, dict[str, Any]] = {
    # The paper's conditions: nothing changes (every limit is below 0.8 g already).
    "dry": {},
    # Friction of wet asphalt about 0.5 (dry 0.8-0.9), cameras see 80% as far through
    # spray and rain with more error, drivers 5% slower with 20% longer headways.
    "wet": {
        "friction": 0.5,
        "range_factor": 0.8,
        "added_noise": {
            "rear_camera_std_m": 0.3,
            "front_camera_distance_std_m": 0.5,
            "front_camera_speed_std_mps": 0.2,
        },
        "speed_factor": 0.95,
        "headway_factor": 1.2,
    },
    # Packed snow about 0.3: decelerations capped at 2.9 m/s^2; cameras see half as far
    # with three times the added error, GPS worse, drivers 20% slower with 50% longer
    # headways.
    "snow": {
        "friction": 0.3,
        "range_factor": 0.5,
        "added_noise": {
            "gps_std_m": 0.3,
            "rear_camera_std_m": 1.0,
            "front_camera_distance_std_m": 1.5,
            "front_camera_speed_std_mps": 0.5,
        },
        "speed_factor": 0.8,
        "headway_factor": 1.5,
    },
}


NOISE_PRESETS: dict[str, dict[str, dict[str, float]]] = {
    # The paper's perfect sensors and channel.
    "perfect": {},
    # Moderate noise and an imperfect link (docs/interpretation.md): GPS 0.5 m (a good
    # GNSS fix with correction), wheel speed 0.2 m/s, cameras 0.5-1.0 m and 0.5 m/s,
    # V2I 0.3 s late and 20% of messages lost.
    "realistic": {
        "sensors": {
            "gps_std_m": 0.5,
            "speed_std_mps": 0.2,
            "rear_camera_std_m": 0.5,
            "front_camera_distance_std_m": 1.0,
            "front_camera_speed_std_mps": 0.5,
        },
        "v2i": {"delay_s": 0.3, "loss": 0.2},
    },
}


def with_noise(spec: ScenarioSpec, preset: str) -> ScenarioSpec:
    """A copy of ``spec`` with the sensor and V2I noise of a named preset."""
    if preset not in NOISE_PRESETS:
        raise InputError(f"noise: unknown {preset!r}; allowed: {', '.join(NOISE_PRESETS)}")
    data = spec.model_dump()
    for section, values in NOISE_PRESETS[preset].items():
        data[section].update(values)
    return validate_scenario(data, source=f"noise preset {preset!r}")


@dataclass(frozen=True)
class SweepDimension:
    """One more axis a sweep can run over (``leftturn.registry.sweep_dimensions``): a list
    of values in the sweep TOML under the dimension's name, or its command-line flag. Each
    value is set into the scenario, so each is its own episode (and study)."""

    flag: str
    """The ``sweep`` flag that gives the values (``--aggressiveness``)."""
    column: str
    """The export column that carries an episode's value."""
    apply: Callable[[dict[str, Any], Any], None]
    """Sets one value into a scenario's ``model_dump()``."""
    read: Callable[[ScenarioSpec], Any] | None = None
    """An episode's value from its scenario, for ``column`` (None: another part writes
    the column, e.g. the follower's own level)."""
    kind: type = float
    follower: str | None = None
    """The follower model the dimension is a parameter of (the sweep then runs it)."""
    help: str = ""
    """What ``leftturn sweep --help`` says of the flag (units, an example)."""


def _setter(section: str, key: str) -> Callable[[dict[str, Any], Any], None]:
    def apply(data: dict[str, Any], value: Any) -> None:
        data[section][key] = value

    return apply


def _set_noise(data: dict[str, Any], scale: Any) -> None:
    for key, std in NOISE_PRESETS["realistic"]["sensors"].items():
        data["sensors"][key] = float(scale) * std


def _noise_of(spec: ScenarioSpec) -> float:
    """The sensors' noise as a multiple of the realistic preset's (the largest ratio)."""
    s = spec.sensors
    return max(getattr(s, k) / std for k, std in NOISE_PRESETS["realistic"]["sensors"].items())


AGGRESSIVENESS = SweepDimension(
    "--aggressiveness",
    "follower_aggressiveness",
    _setter("spectrum", "level"),
    follower="spectrum",
    help="Levels of the spectrum follower in [0, 1], e.g. 0,0.5,1.",
)


def _field(flag: str, column: str, section: str, key: str, kind: type = float, help: str = ""):
    """A dimension that is one scenario field, its value the episode's column."""
    return SweepDimension(
        flag,
        column,
        _setter(section, key),
        read=lambda spec: getattr(getattr(spec, section), key),
        kind=kind,
        help=help,
    )


V2I_DELAY = _field(
    "--v2i-delay", "v2i_delay_s", "v2i", "delay_s", help="V2I delays, s, e.g. 0,0.5,1."
)
V2I_LOSS = _field(
    "--v2i-loss", "v2i_loss", "v2i", "loss", help="Shares of V2I messages lost, e.g. 0,0.3."
)
CAV_SHARE = _field(
    "--cav-share",
    "opposing_cav_share",
    "cooperation",
    "cav_share",
    help="Shares of connected, cooperative opposing vehicles, e.g. 0,0.5,1.",
)


def _traffic_setter(key: str) -> Callable[[dict[str, Any], Any], None]:
    def apply(data: dict[str, Any], value: Any) -> None:
        # A default [traffic] is left out of a dump (the scenario's identity).
        data.setdefault("traffic", {})[key] = value

    return apply


def _traffic_field(flag: str, key: str, column: str, help: str) -> SweepDimension:
    """A dimension that is one ``[traffic]`` field, its value the episode's column."""
    return SweepDimension(
        flag,
        column,
        _traffic_setter(key),
        read=lambda spec: getattr(spec.traffic, key),
        help=help,
    )


TRAFFIC_CAV_SHARE = _traffic_field(
    "--traffic-cav-share",
    "cav_share",
    "traffic_cav_share",
    "Shares of CAVs in the approach traffic (the traffic section), e.g. 0,0.5,1.",
)
APPROACH_VOLUME = _traffic_field(
    "--approach-volume",
    "approach_volume_vphpl",
    "approach_volume_vphpl",
    "Approach traffic volumes, veh/h/lane, e.g. 300,500 (0: the pair).",
)
OPPOSING_RIGHT_SHARE = _traffic_field(
    "--opposing-right-share",
    "opposing_right_share",
    "opposing_right_share",
    "Shares of the opposing vehicles that turn right where their lane has the turn (the "
    "traffic section), e.g. 0,0.3.",
)
OPPOSING_LEFT_SHARE = _traffic_field(
    "--opposing-left-share",
    "opposing_left_share",
    "opposing_left_share",
    "Shares of the opposing vehicles that turn left where their lane has the turn (the "
    "traffic section), e.g. 0,0.15.",
)


def _pedestrian_setter(data: dict[str, Any], value: Any) -> None:
    # A default [pedestrians] is left out of a dump (the scenario's identity).
    data.setdefault("pedestrians", {})["volume_pph"] = value


PEDESTRIAN_VOLUME = SweepDimension(
    "--pedestrian-volume",
    "pedestrian_volume_pph",
    _pedestrian_setter,
    read=lambda spec: spec.pedestrians.volume_pph,
    help="People per hour on the crosswalk(s) (the pedestrians section), e.g. 0,600,1200.",
)
WEATHER = _field(
    "--weather", "weather", "weather", "preset", str, help="Weather presets, e.g. dry,wet,snow."
)
SENSOR_NOISE = SweepDimension(
    "--sensor-noise",
    "sensor_noise_scale",
    _set_noise,
    read=_noise_of,
    help="Sensor noise as multiples of the realistic preset, e.g. 0,1,2.",
)


class SweepSpec(_Spec):
    """Volumes x dimensions x seeds x strategies x follower types over one scenario; the
    paper's study by default. One seed gives every strategy the same opposing traffic
    (paired)."""

    volumes_vphpl: tuple[float, ...] = (600.0, 800.0, 1000.0)
    seeds: tuple[int, ...] = tuple(range(1, 31))
    strategies: tuple[str, ...] = ("base1", "base2", "situation-aware")
    followers: tuple[str, ...] = ("aggressive",)
    scenario: ScenarioSpec = ScenarioSpec()
    dimensions: dict[str, tuple[float | str, ...]] = Field(default_factory=dict)
    """More axes by name (``leftturn.registry.sweep_dimensions``): ``{"aggressiveness_levels":
    (0.0, 0.5, 1.0)}``. In TOML, each is a top-level list under its name."""

    @model_validator(mode="before")
    @classmethod
    def _gather_dimensions(cls, data: Any) -> Any:
        """Top-level lists named after a dimension go into ``dimensions``; a dimension of
        a follower model runs that model (unless followers says otherwise: refused)."""
        if not isinstance(data, dict):
            return data
        from leftturn.registry import sweep_dimensions

        data = dict(data)
        given_dims = data.get("dimensions") or {}
        if not isinstance(given_dims, dict):
            raise ValueError(
                "dimensions: must be a table of lists, e.g. dimensions.v2i_delays_s = [0, 1] "
                f"(got {_short(given_dims)})"
            )
        dims = dict(given_dims)
        for name in sweep_dimensions.names():
            if name in data:
                dims[name] = data.pop(name)
        for name in dims:
            if name not in sweep_dimensions:
                raise ValueError(
                    f"dimensions: unknown {name!r}; allowed: {', '.join(sweep_dimensions.names())}"
                )
            model = sweep_dimensions.get(name).follower
            if model is None:
                continue
            given = tuple(data.get("followers") or ())
            if not given or given == ("aggressive",):
                data["followers"] = (model,)
            elif set(given) != {model}:
                raise ValueError(
                    f"{name}: is a parameter of the {model!r} follower; followers must be "
                    f"({model!r},) (got {', '.join(given)})"
                )
        for name, values in dims.items():
            if not isinstance(values, list | tuple):
                raise ValueError(f"{name}: must be a list (got {_short(values)})")
        data["dimensions"] = {k: tuple(v) for k, v in dims.items()}
        return data

    @model_validator(mode="after")
    def _names(self) -> SweepSpec:
        from leftturn.registry import followers, strategies

        for field, registry in (("strategies", strategies), ("followers", followers)):
            values = getattr(self, field)
            if not values:
                raise ValueError(f"{field} must name at least one")
            for v in values:
                if v not in registry:
                    raise ValueError(
                        f"{field}: unknown {v!r}; allowed: {', '.join(registry.names())}"
                    )
        if not self.seeds or min(self.seeds) < 0 or max(self.seeds) > MAX_SEED:
            raise ValueError(f"seeds must be at least one integer in 0..{MAX_SEED}")
        if not self.volumes_vphpl:
            raise ValueError("volumes_vphpl must name at least one volume")
        for v in self.volumes_vphpl:
            if (why := volume_problem(v)) is not None:
                raise ValueError(f"volumes_vphpl: {why}")
            self.scenario.with_volume(v)  # the volume must fit the rest of the scenario
        for name, values in self.dimensions.items():
            if not values:
                raise ValueError(f"{name}: must name at least one value")
            for value in values:
                self.scenario.with_dimensions({name: value})  # each value must fit
        return self

    def dimension_points(self) -> list[dict[str, Any]]:
        """Every combination of the dimensions' values (one empty one without any)."""
        points: list[dict[str, Any]] = [{}]
        for name, values in self.dimensions.items():
            points = [{**p, name: v} for p in points for v in values]
        return points

    def n_episodes(self) -> int:
        return (
            len(self.volumes_vphpl)
            * len(self.dimension_points())
            * len(self.seeds)
            * len(self.strategies)
            * len(self.followers)
        )


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"1-5"``, ``"1,3,7"`` or a mix (``"1-3,10"``) -> seeds, in order (repeats are kept
    here; the sweep removes and reports them). Ranges are checked before expansion."""
    parts: list[tuple[int, int]] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part[1:]:
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                parts.append((lo, hi))
            elif part:
                parts.append((int(part), int(part)))
    except ValueError:
        raise InputError(f"--seeds: expected like 1-30 or 1,2,5 (got {_short(text)})") from None
    for lo, hi in parts:
        if lo < 0 or hi > MAX_SEED:
            raise InputError(f"--seeds: seeds must be in 0..{MAX_SEED} (got {_short(text)})")
    count = sum(hi - lo + 1 for lo, hi in parts)
    if count > MAX_SEEDS:
        raise InputError(f"--seeds: {count} seeds; at most {MAX_SEEDS} per sweep")
    if not parts:
        raise InputError(f"--seeds: expected like 1-30 or 1,2,5 (got {_short(text)})")
    return tuple(seed for lo, hi in parts for seed in range(lo, hi + 1))


def parse_list(flag: str, text: str) -> tuple[str, ...]:
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    if not items:
        raise InputError(f"{flag}: expected a comma-separated list (got {_short(text)})")
    return items


SWEEP_LISTS = ("volumes_vphpl", "seeds", "strategies", "followers")


def load_sweep(
    path: Path | None,
    overrides: dict[str, Any],
    notes: Callable[[str], None] | None = None,
) -> SweepSpec:
    """A sweep spec from TOML (top-level lists plus a ``[scenario.*]`` table), then flags.

    Repeated volumes, seeds, strategies or followers would run the same episode again: they
    are removed, and each removal is reported through ``notes``."""
    source = str(path) if path else "sweep"
    data: dict[str, Any] = load_toml(path) if path is not None else {}
    if path is not None and isinstance(data.get("scenario"), dict):
        data["scenario"] = resolve_net_file(data["scenario"], path.parent, source)
    data.update({k: v for k, v in overrides.items() if v is not None})
    from leftturn.registry import sweep_dimensions

    for field in (*SWEEP_LISTS, *sweep_dimensions.names()):
        if field not in data:
            continue
        values = data[field]
        if not isinstance(values, list | tuple):
            raise InputError(f"{source}: {field}: must be a list (got {_short(values)})")
        if field == "seeds" and len(values) > MAX_SEEDS:
            raise InputError(f"{source}: seeds: {len(values)} seeds; at most {MAX_SEEDS}")
        unique = _unique(values)
        if len(unique) < len(values) and notes is not None:
            # Counted once, not searched for each value: a million seeds take a second.
            counts = Counter(t for t in map(_tag, values) if t is not None)
            repeated = sorted({repr(v) for v in values if counts.get(_tag(v), 0) > 1})
            notes(
                f"{field}: removed {len(values) - len(unique)} repeated "
                f"({', '.join(repeated[:5])}{', ...' if len(repeated) > 5 else ''})"
            )
        data[field] = tuple(unique)
    try:
        return SweepSpec.model_validate(data)
    except ValidationError as err:
        raise InputError(_format_validation_error(err, source)) from None
    except InputError as err:
        raise InputError(f"{source}: {err}") from None


def _tag(v: Any) -> tuple[type, Any] | None:
    """What makes two sweep values one: ``1`` and ``1.0`` are one value, ``true`` stays
    apart (and is then refused by the strict types); None for an unhashable value."""
    tag = (bool if isinstance(v, bool) else float if isinstance(v, int | float) else type(v), v)
    try:
        hash(tag)
    except TypeError:
        return None
    return tag


def _unique(values: list[Any] | tuple[Any, ...]) -> list[Any]:
    """First occurrences, in order (:func:`_tag` says which are one)."""
    seen: set[tuple[type, Any]] = set()
    out = []
    for v in values:
        tag = _tag(v)
        if tag is None:
            out.append(v)
            continue
        if tag not in seen:
            seen.add(tag)
            out.append(v)
    return out
