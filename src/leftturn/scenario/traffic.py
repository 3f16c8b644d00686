"""Traffic on the study approach (``[traffic]``): which lanes carry which movements, the
arrivals, and the vehicles' routes.

Arrivals are drawn here, in Python, from the episode's approach generator (a stream of
its own: the opposing traffic of a seed stays the pair's). Every vehicle draws its
movement, its kind and its driver class from uniforms taken in the same order whatever the
shares are, so a vehicle that is a CAV at a CAV share of 0.25 is one at 0.5 too, and every
strategy and share of a seed sees the same arrivals (paired comparison).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import sumolib

from leftturn.config import ScenarioSpec
from leftturn.errors import InputError
from leftturn.scenario.demand import truncated_normal
from leftturn.scenario.roads import VCLASS, Corridor, Roads

Movement = Literal["left", "through", "right"]
Kind = Literal["cav", "hv"]

CAV_PREFIX = "cav"
HUMAN_PREFIX = "hv"

_DIRECTIONS: dict[str, tuple[str, ...]] = {
    "left": ("l", "L"),
    "through": ("s",),
    "right": ("r", "R"),
}


@dataclass(frozen=True)
class ApproachLanes:
    """The approach's lanes by movement, as the network's connections have them."""

    exits: dict[str, str]
    """Movement -> the edge it leaves the junction on."""
    lanes: dict[str, tuple[int, ...]]
    """Movement -> the approach edge's lane indices it may be driven from (the left turn
    from the study lane only)."""
    study_lane: int
    """The leader's lane on the approach edge (``Roads.approach_lane``)."""
    entry_lanes: int
    """Lanes of the entry edge (where every approach vehicle departs)."""
    single_edge: bool
    """The corridor lies on the approach edge alone (then a vehicle departs on the lane
    it drives to the junction)."""


def approach_lanes(net: sumolib.net.Net, roads: Roads, entry: Corridor) -> ApproachLanes:
    """Which movements each lane of the approach edge carries; refuses an approach
    without a through or a left movement from the study lane."""
    edge = net.getEdge(roads.approach_edge)
    exits: dict[str, str] = {"left": roads.turn_edge}
    lanes: dict[str, list[int]] = {"left": [roads.approach_lane], "through": [], "right": []}
    for lane in edge.getLanes():
        if not lane.allows(VCLASS):
            continue
        for c in lane.getOutgoing():
            if not c.getToLane().allows(VCLASS):
                continue
            for movement in ("through", "right"):
                if c.getDirection() in _DIRECTIONS[movement]:
                    exits.setdefault(movement, c.getTo().getID())
                    if (
                        c.getTo().getID() == exits[movement]
                        and lane.getIndex() not in lanes[movement]
                    ):
                        lanes[movement].append(lane.getIndex())
    entry_edge = net.getEdge(entry.edges[0])
    return ApproachLanes(
        exits=exits,
        lanes={k: tuple(sorted(v)) for k, v in lanes.items() if v},
        study_lane=roads.approach_lane,
        entry_lanes=len(entry_edge.getLanes()),
        single_edge=len(entry.edges) == 1,
    )


@dataclass(frozen=True)
class ApproachVehicle:
    """One arrival on the study approach."""

    vid: str
    kind: Kind
    movement: Movement
    lane: int
    """Its lane on the approach edge."""
    depart_s: float
    speed_factor: float
    aggressive: bool
    """For a human: drives the aggressive model (else the careful one)."""
    lane_is_study: bool = False
    """It drives the study lane (the leader's: every left-turner does)."""
    level: float = 1.0
    """For a human under ``traffic.aggressiveness = "spectrum"``: its level in [0, 1]."""


def approach_traffic(
    spec: ScenarioSpec, rng: np.random.Generator, lanes: ApproachLanes
) -> list[ApproachVehicle]:
    """The arrivals of the traffic period: one stream per approach lane, shifted-exponential
    headways at ``traffic.approach_volume_vphpl`` as the opposing stream has them, from
    the warm-up's end for ``traffic.duration_s``; each arrival then draws its movement by
    the shares and drives from a lane that carries it (the left turn from the study
    lane; through and right from their lanes, drawn evenly)."""
    tr, d = spec.traffic, spec.demand
    n_lanes = len({k for v in lanes.lanes.values() for k in v})
    mean_s = 3600.0 / tr.approach_volume_vphpl
    shift = min(d.min_headway_s, 0.5 * mean_s)
    t0 = d.warmup_s
    departs: list[float] = []
    for _ in range(n_lanes):
        n_draw = int(tr.duration_s / mean_s * 1.5) + 20
        headways = shift + rng.exponential(mean_s - shift, size=n_draw)
        headways[0] = rng.uniform(0.0, 1.0) * headways[0]
        times = np.cumsum(headways)
        departs.extend(float(t) for t in times[times < tr.duration_s])
    departs.sort()
    n = len(departs)
    # Every draw for every vehicle, whatever the shares: shares only move thresholds.
    u_move, u_lane, u_kind, u_class = (rng.random(n) for _ in range(4))
    factors = truncated_normal(
        rng, d.speed_factor_mean, d.speed_factor_std, d.speed_factor_min, d.speed_factor_max, n
    )
    # A movement the approach does not have gives its share to the others, in proportion
    # (a T-junction's stem: left and right alone).
    allowed = set(lanes.lanes)
    shares = {
        "left": tr.left_share,
        "right": tr.right_share,
        "through": 1.0 - tr.left_share - tr.right_share,
    }
    total = sum(v for k, v in shares.items() if k in allowed)
    if total <= 0.0:
        raise InputError(
            f"traffic: the shares give no arrival a movement this approach has "
            f"({', '.join(sorted(allowed))})"
        )
    left = shares["left"] / total if "left" in allowed else 0.0
    right = shares["right"] / total if "right" in allowed else 0.0
    out = []
    for k, t in enumerate(departs):
        movement: Movement
        if u_move[k] < left:
            movement = "left"
        elif u_move[k] < left + right:
            movement = "right"
        else:
            movement = "through"
        choices = lanes.lanes[movement]
        lane = choices[min(int(u_lane[k] * len(choices)), len(choices) - 1)]
        kind: Kind = "cav" if u_kind[k] < tr.cav_share else "hv"
        prefix = CAV_PREFIX if kind == "cav" else HUMAN_PREFIX
        out.append(
            ApproachVehicle(
                vid=f"{prefix}{k}",
                kind=kind,
                movement=movement,
                lane=lane,
                depart_s=t0 + t,
                speed_factor=float(factors[k]),
                aggressive=bool(
                    u_class[k] < tr.aggressive_share
                    if tr.aggressiveness == "classes"
                    else u_class[k] >= 0.5
                ),
                lane_is_study=lane == lanes.study_lane,
                level=float(u_class[k]),
            )
        )
    return out


def depart_lane(v: ApproachVehicle, lanes: ApproachLanes, entry: Corridor) -> int:
    """The lane a vehicle departs on: the study chain's first for the study lane, else its
    own lane of the approach edge (where the corridor runs over several edges, the other
    lanes' traffic enters at the approach edge's start: upstream, lanes may merge into the
    study lane's path, and a controlled driver does not give way at a merge)."""
    return entry.depart_lane if v.lane_is_study else v.lane


def route_parts(
    spec: ScenarioSpec,
    vehicles: list[ApproachVehicle],
    lanes: ApproachLanes,
    entry: Corridor,
    roads: Roads,
    common: str,
) -> tuple[list[str], list[tuple[float, str]]]:
    """The route file's vehicle types and routes for the approach traffic, and its
    vehicles as (depart time, line). ``common``: the size and limits every type shares.

    Every vehicle type is without dawdling (``sigma="0"``): SUMO's random draws would
    otherwise depend on which vehicles a strategy controls, and unpair the strategies'
    traffic. Humans that SUMO drives keep their class's headway and launch."""
    agg, nor = spec.aggressive, spec.normal
    types = [
        f'    <vType id="cav" vClass="passenger" color="0,160,255" speedFactor="1" tau="1.0" '
        f"{common}/>",
        f'    <vType id="hv_aggressive" vClass="passenger" color="255,60,60" '
        f'tau="{agg.headway_s:g}" {_with_accel(common, agg.accel_mps2)}/>',
        f'    <vType id="hv_normal" vClass="passenger" color="255,200,60" '
        f'tau="{nor.headway_s:g}" {_with_accel(common, nor.accel_mps2)}/>',
    ]
    approach = " ".join(entry.edges)
    routes = [
        f'    <route id="{m}_route" edges="{approach} {exit_edge}"/>'
        for m, exit_edge in lanes.exits.items()
    ]
    if not lanes.single_edge:
        routes += [
            f'    <route id="{m}_near_route" edges="{roads.approach_edge} {exit_edge}"/>'
            for m, exit_edge in lanes.exits.items()
        ]
    pinned = {"left": roads.turn_lane, "through": roads.follower_exit_lane}
    out = []
    for v in vehicles:
        vtype = "cav" if v.kind == "cav" else ("hv_aggressive" if v.aggressive else "hv_normal")
        end = (
            f' arrivalLane="{pinned[v.movement]}"'
            if roads.pin_lanes and v.lane_is_study and v.movement in pinned
            else ""
        )
        factor = "" if v.kind == "cav" else f' speedFactor="{v.speed_factor:.6f}"'
        near = not lanes.single_edge and not v.lane_is_study
        route = f"{v.movement}_near_route" if near else f"{v.movement}_route"
        pos = 0.0 if near else entry.depart_pos_m
        out.append(
            (
                v.depart_s,
                f'    <vehicle id="{v.vid}" type="{vtype}" route="{route}" '
                f'depart="{v.depart_s:.3f}" departLane="{depart_lane(v, lanes, entry)}" '
                f'departPos="{pos:.2f}" departSpeed="max"{factor}{end}/>',
            )
        )
    return types + routes, out


def _with_accel(common: str, accel_mps2: float) -> str:
    """``common`` with its ``accel`` replaced."""
    head, _, rest = common.partition('accel="')
    _, _, tail = rest.partition('"')
    return f'{head}accel="{accel_mps2:g}"{tail}'


def controlled_turners(vehicles: list[ApproachVehicle]) -> tuple[str, ...]:
    """The left-turning CAVs (the strategy drives them): the opposing drivers' strict
    right of way ignores them, as it ignores the pair's leader."""
    return tuple(v.vid for v in vehicles if v.kind == "cav" and v.movement == "left")
