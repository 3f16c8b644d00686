"""Traffic demand: the opposing through stream, the leader and the follower.

The opposing stream is drawn here, in Python, from the episode's own traffic generator and
written as explicit vehicles (depart time, lane, speed factor). SUMO's flows would draw from
SUMO's generator, which the controlled vehicles also touch; drawing it here makes one seed
give every strategy the very same opposing traffic (paired comparison).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from leftturn.config import ScenarioSpec
from leftturn.scenario.roads import Corridor, Roads

LEADER_ID = "leader"
FOLLOWER_ID = "follower"
OPPOSING_PREFIX = "opp"


@dataclass(frozen=True)
class OpposingVehicle:
    vid: str
    depart_s: float
    lane: int
    speed_factor: float
    movement: str = "through"
    """``through``, or ``right`` / ``left`` (``traffic.opposing_right_share``, ...)."""


_TURN_DRAWS = 101
"""The spawn key of the opposing turns' draws, apart from the episode's streams
(:class:`~leftturn.experiment.rng.EpisodeRandom` spawns 0-7)."""


def turn_draw(seed: int, vid: str) -> float:
    """A uniform draw in [0, 1) for opposing vehicle ``vid`` of episode ``seed``: it turns
    when the draw is below its lane's share. One draw per vehicle name, from a stream of
    its own: the opposing traffic is the same whatever the shares (paired comparison), and
    a vehicle that turns at a share of 0.2 turns at 0.4 too."""
    key = int.from_bytes(hashlib.sha256(vid.encode()).digest()[:8], "little")
    child = np.random.SeedSequence(seed, spawn_key=(_TURN_DRAWS, key))
    return float(np.random.default_rng(child).random())


def opposing_movements(
    spec: ScenarioSpec, vehicles: list[OpposingVehicle], roads: Roads, seed: int
) -> list[OpposingVehicle]:
    """The opposing stream with each vehicle's movement drawn: on a lane with a right turn
    (``roads.opposing_turns``) it turns right with ``traffic.opposing_right_share``, on one
    with a left turn left with ``opposing_left_share``, else it goes straight on."""
    tr = spec.traffic
    if not tr.opposing_turns:
        return vehicles
    turns = {(m, k) for m, k, *_ in roads.opposing_turns}
    out = []
    for v in vehicles:
        right = tr.opposing_right_share if ("right", v.lane) in turns else 0.0
        left = tr.opposing_left_share if ("left", v.lane) in turns else 0.0
        u = turn_draw(seed, v.vid)
        movement = "right" if u < right else ("left" if u < right + left else "through")
        out.append(replace(v, movement=movement))
    return out


def truncated_normal(
    rng: np.random.Generator, mean: float, std: float, low: float, high: float, size: int
) -> np.ndarray:
    """Draw ``size`` values of N(mean, std) cut to [low, high] by rejection."""
    out = np.empty(size)
    filled = 0
    while filled < size:
        draw = rng.normal(mean, std, size=max(2 * (size - filled), 16))
        keep = draw[(draw >= low) & (draw <= high)][: size - filled]
        out[filled : filled + keep.size] = keep
        filled += keep.size
    return out


def opposing_stream(
    spec: ScenarioSpec, rng: np.random.Generator, lanes: tuple[int, ...]
) -> list[OpposingVehicle]:
    """Random arrivals on each opposing through lane (``lanes``, SUMO indices):
    shifted-exponential headways.

    The mean headway is 3600 / volume; ``min_headway_s`` of it is a fixed shift, the rest
    exponential, so the expected volume is exactly the asked one.
    """
    d = spec.demand
    mean_s = 3600.0 / d.opposing_volume_vphpl
    vehicles: list[OpposingVehicle] = []
    for lane in lanes:
        # Enough draws to cover the duration with a wide margin, then cut.
        n_draw = int(d.duration_s / mean_s * 1.5) + 20
        headways = d.min_headway_s + rng.exponential(mean_s - d.min_headway_s, size=n_draw)
        # The first arrival is a forward recurrence time, not a full headway.
        headways[0] = rng.uniform(0.0, 1.0) * headways[0]
        departs = np.cumsum(headways)
        departs = departs[departs < d.duration_s]
        factors = truncated_normal(
            rng,
            d.speed_factor_mean,
            d.speed_factor_std,
            d.speed_factor_min,
            d.speed_factor_max,
            departs.size,
        )
        for k, (t, f) in enumerate(zip(departs, factors, strict=True)):
            vid = f"{OPPOSING_PREFIX}{lane}_{k}"
            vehicles.append(OpposingVehicle(vid, float(t), lane, float(f)))
    vehicles.sort(key=lambda v: (v.depart_s, v.lane))
    return vehicles


def leader_depart_s(spec: ScenarioSpec) -> float:
    return spec.demand.warmup_s


def follower_depart_s(spec: ScenarioSpec) -> float:
    return spec.demand.warmup_s + spec.demand.follower_delay_s


def vehicle_attributes(spec: ScenarioSpec) -> str:
    """The size and limits every vehicle type of the route file shares (no dawdling)."""
    v = spec.vehicle
    return (
        f'length="{v.length_m}" width="{v.width_m}" minGap="{v.min_gap_m}" '
        f'accel="{v.max_accel_mps2}" decel="{v.comfort_decel_mps2}" '
        f'emergencyDecel="{v.emergency_decel_mps2}" sigma="0"'
    )


def write_routes(
    spec: ScenarioSpec,
    vehicles: list[OpposingVehicle],
    path: Path,
    entry: Corridor,
    entry_speed_mps: float,
    roads: Roads,
    waiting_setback_m: float = 0.0,
    traffic: tuple[list[str], list[tuple[float, str]]] | None = None,
    ignored: tuple[str, ...] = (LEADER_ID,),
    persons: list[tuple[float, str]] | None = None,
) -> Path:
    """Write the route file: vehicle types, routes, and every vehicle sorted by departure.

    The studied vehicles enter at ``entry``; the opposing stream at the start of its lanes'
    chains (``roads.opposing_chains``; the opposing edge when there are none), each vehicle
    on the lane that leads to its own opposing lane. Where SUMO's waiting point for the
    left turn leaves a waiting car in an opposing lane (``waiting_setback_m`` > 0,
    :func:`~leftturn.scenario.geometry.waiting_setback_m`), the SUMO-driven turners (the
    leader under SUMO's driver, a follower turning from a bay) wait that much short of it
    (SUMO's ``jmStoplineGapMinor``).

    ``traffic``: the approach traffic's types and routes and its vehicles
    (:func:`~leftturn.scenario.traffic.route_parts`), which then replace the leader and
    the follower; ``ignored``: the controlled turners the opposing drivers' strict right
    of way ignores."""
    inner = entry.depart_lane
    corridor_start_m = entry.depart_pos_m
    approach = " ".join(entry.edges)
    opposing = " ".join(
        roads.opposing_chains[0].edges if roads.opposing_chains else (roads.opposing_edge,)
    )
    head = {
        k: c.first_lane_index
        for k, c in zip(roads.opposing_lanes, roads.opposing_chains, strict=False)
    }
    # Where a vehicle could take another lane than the junction map's (a chain over
    # several edges, a lane with two ways into one edge), it is told the lane it ends on
    # (on a Braunschweig dual left turn the leader took the other left lane, and the
    # envelope's areas were 6 m off the truth). In the paper's case nothing is added.
    if roads.pin_lanes:
        leader_end = f' arrivalLane="{roads.turn_lane}"'
        follower_end = f' arrivalLane="{roads.follower_exit_lane}"'
        opposing_end = dict(zip(roads.opposing_lanes, roads.opposing_exit_lanes, strict=True))
    else:
        leader_end = follower_end = ""
        opposing_end = {}
    # Strict mode: priority drivers do not give way to the controlled leader, not even
    # inside the junction, so a turn that cuts in front of them ends in a collision SUMO
    # detects. Towards everyone else (the human follower) they drive as SUMO's drivers do.
    # (A vehicle's own parameter: SUMO reads the ignore list from the vehicle, not its type.)
    close = (
        f'>\n        <param key="junctionModel.ignoreIDs" value="{" ".join(ignored)}"/>\n'
        "    </vehicle>"
        if spec.safety.strict_opposing and ignored
        else "/>"
    )
    common = vehicle_attributes(spec)
    # Read only while SUMO drives a vehicle: a controlled leader's own speed mode passes
    # SUMO's junction logic by.
    setback = f' jmStoplineGapMinor="{waiting_setback_m:.2f}"' if waiting_setback_m > 0 else ""
    lines = [
        "<routes>",
        # Automated and studied vehicles: no dawdling, exact speed limit.
        f'    <vType id="leader" vClass="passenger" color="0,160,255" speedFactor="1" '
        f"{common}{setback}/>",
        f'    <vType id="follower" vClass="passenger" color="255,60,60" speedFactor="1" '
        f"{common}{setback if roads.follower_turns else ''}/>",
        # Opposing drivers: their speed factor is drawn per vehicle; they keep their lane.
        f'    <vType id="opposing" vClass="passenger" color="200,200,200" {common} '
        f'lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0" lcCooperative="-1"/>',
        f'    <route id="leader_route" edges="{approach} {roads.turn_edge}"/>',
        f'    <route id="follower_route" edges="{approach} {roads.follower_edge}"/>',
        f'    <route id="opposing_route" edges="{opposing} {roads.opposing_exit_edge}"/>',
    ]
    moves = {(o.movement, o.lane) for o in vehicles}
    lines += [
        f'    <route id="opposing_{m}{k}_route" edges="{opposing} {exit_edge}"/>'
        for m, k, exit_edge, _ in roads.opposing_turns
        if (m, k) in moves
    ]
    studied = [
        (
            leader_depart_s(spec),
            f'    <vehicle id="{LEADER_ID}" type="leader" route="leader_route" '
            f'depart="{leader_depart_s(spec):.2f}" departLane="{inner}" '
            f'departPos="{corridor_start_m:.2f}" departSpeed="{entry_speed_mps:.2f}"'
            f"{leader_end}/>",
        ),
        (
            follower_depart_s(spec),
            f'    <vehicle id="{FOLLOWER_ID}" type="follower" route="follower_route" '
            f'depart="{follower_depart_s(spec):.2f}" departLane="{inner}" '
            f'departPos="{corridor_start_m:.2f}" departSpeed="{entry_speed_mps:.2f}"'
            f"{follower_end}/>",
        ),
    ]
    if traffic is not None:
        lines += traffic[0]
        studied = traffic[1]
    entries = studied + [
        (
            o.depart_s,
            f'    <vehicle id="{o.vid}" type="opposing" route="{_route_of(o)}" '
            f'depart="{o.depart_s:.3f}" departLane="{head.get(o.lane, o.lane)}" departPos="0" '
            f'departSpeed="max" speedFactor="{o.speed_factor:.6f}"'
            + (
                f' arrivalLane="{opposing_end[o.lane]}"'
                if o.lane in opposing_end and o.movement == "through"
                else ""
            )
            + close,
        )
        for o in vehicles
    ]
    entries += persons or []
    entries.sort(key=lambda e: e[0])
    lines += [e[1] for e in entries]
    lines.append("</routes>")
    path.write_text("\n".join(lines) + "\n")
    return path


def _route_of(o: OpposingVehicle) -> str:
    if o.movement == "through":
        return "opposing_route"
    return f"opposing_{o.movement}{o.lane}_route"
