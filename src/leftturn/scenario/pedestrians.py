"""People on the crosswalks (``[pedestrians]``): which crosswalks the study junction has,
and the people who cross them, drawn from the episode's own generator and written as
explicit persons (depart time, walk, speed), as the opposing stream is written as explicit
vehicles: one seed gives every strategy the same people."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sumolib

from leftturn.config import ScenarioSpec
from leftturn.errors import InputError
from leftturn.scenario.demand import truncated_normal
from leftturn.scenario.roads import Roads, junction_crossings

PEDESTRIAN_PREFIX = "ped"
WALK_IN_M = 8.0
"""How far from the crosswalk a person starts, and ends, on the sidewalk, m."""


@dataclass(frozen=True)
class Crosswalk:
    """A crosswalk of the study junction: SUMO's crossing edge and the two roads (one per
    direction) whose sidewalks it joins."""

    edge: str
    """The crossing edge (``:<junction>_c<k>``)."""
    sides: tuple[str, str]
    """The normal edges whose sidewalks its two ends reach (the crossed road's two
    directions)."""
    target: bool
    """Does it cross the road the leader turns into?"""


@dataclass(frozen=True)
class Pedestrian:
    pid: str
    depart_s: float
    crosswalk: str
    """The crossing edge it walks over."""
    reverse: bool
    """Walks from ``sides[1]`` to ``sides[0]`` (else the other way)."""
    speed_mps: float
    late: bool = False
    """A late starter (``late_share``): steps off on a walk signal ended less than
    ``late_window_s`` ago."""


LATE_TYPE = "ped_late"
"""SUMO's type of the late starters (the rest walk as SUMO's default pedestrian)."""


def _walkable(edge) -> bool:
    return any(lane.allows("pedestrian") for lane in edge.getLanes())


def crosswalks(net: sumolib.net.Net, roads: Roads) -> tuple[Crosswalk, ...]:
    """The crosswalks of the study junction, the one over the leader's turn road marked
    ``target``: one over a two-way road joins the sidewalks of its two directions; one over
    a single carriageway (a divided road, a one-way street: most of a city import's) joins
    the sidewalks its two ends reach, over a refuge island and the next crossing if
    there is one."""
    out = []
    for edge in junction_crossings(net, roads.junction):
        crossed = [e for e in edge.getCrossingEdges() if _walkable(e)]
        if len(crossed) == 2:
            ids = tuple(sorted(e.getID() for e in crossed))
            out.append(Crosswalk(edge.getID(), ids, roads.turn_edge in ids))  # type: ignore[arg-type]
            continue
        sides = _end_sidewalks(edge)
        if sides is not None:
            over = {e.getID() for e in edge.getCrossingEdges()}
            out.append(Crosswalk(edge.getID(), sides, roads.turn_edge in over))
    return tuple(sorted(out, key=lambda c: (not c.target, c.edge)))


_ISLANDS = 3
"""How many crossings beyond a refuge island a crosswalk's far side is looked for."""


def _end_sidewalks(crossing) -> tuple[str, str] | None:
    """A sidewalk at each end of ``crossing`` (a normal edge's walkable lane on the walking
    area there, or past a refuge island and its next crossing), the crossed road's own
    first; None where an end leads to no sidewalk."""
    lane = crossing.getLanes()[0]
    crossed = {e.getID() for e in crossing.getCrossingEdges()}

    def sidewalks(area) -> list[str]:
        found = {
            x.getEdge().getID()
            for x in (*area.getIncoming(), *area.getOutgoingLanes())
            if x.getEdge().getFunction() == "" and x.allows("pedestrian")
        }
        return sorted(found, key=lambda e: (e not in crossed, e))

    def reach(areas) -> str | None:
        seen = {crossing.getID()}
        frontier = list(areas)
        for _ in range(_ISLANDS + 1):
            nxt = []
            for area in frontier:
                found = sidewalks(area)
                if found:
                    return found[0]
                for out in area.getOutgoingLanes():
                    e = out.getEdge()
                    if e.getFunction() == "crossing" and e.getID() not in seen:
                        seen.add(e.getID())
                        nxt += out.getOutgoingLanes()
            frontier = nxt
        return None

    a, b = reach(lane.getIncoming()), reach(lane.getOutgoingLanes())
    return None if a is None or b is None or a == b else (a, b)


def walked_crosswalks(spec: ScenarioSpec, found: tuple[Crosswalk, ...], roads: Roads):
    """The crosswalks people cross in this scenario (``pedestrians.crosswalks``); refuses
    a network without a crosswalk over the turn road."""
    if not any(c.target for c in found):
        raise InputError(
            f"pedestrians.volume_pph: the network has no crosswalk over the turn road "
            f"{roads.turn_edge!r} at junction {roads.junction!r} (a network with sidewalks "
            "and crossings is needed; the generated one has them with pedestrians on)"
        )
    return found if spec.pedestrians.crosswalks == "all" else tuple(c for c in found if c.target)


def pedestrian_stream(
    spec: ScenarioSpec, rng: np.random.Generator, walked: tuple[Crosswalk, ...]
) -> list[Pedestrian]:
    """Random arrivals on each crosswalk of ``walked``: exponential headways at
    ``volume_pph`` (both directions together, each person's direction a fair coin), a
    walking speed per person from the truncated normal, from ``t = 0`` (the warm-up's
    start) to the end of the episode's time limit. People are named ``ped<k>`` in order of
    departure."""
    p = spec.pedestrians
    mean_s = 3600.0 / p.volume_pph
    horizon = spec.demand.warmup_s + spec.simulation.time_limit_s
    drawn: list[tuple[float, str, bool, float]] = []
    for cw in walked:
        n = int(horizon / mean_s * 1.5) + 20
        times = np.cumsum(rng.exponential(mean_s, size=n))
        times = times[times < horizon]
        reverse = rng.random(size=times.size) < 0.5
        speeds = truncated_normal(
            rng,
            p.walk_speed_mean_mps,
            p.walk_speed_std_mps,
            p.walk_speed_min_mps,
            p.walk_speed_max_mps,
            max(times.size, 1),
        )
        drawn += [
            (float(t), cw.edge, bool(r), float(v))
            for t, r, v in zip(times, reverse, speeds, strict=False)
        ]
    drawn.sort()
    # Drawn after everything else: the same seed gives the same people whatever the share.
    late = rng.random(len(drawn)) < p.late_share if p.late_share > 0.0 else [False] * len(drawn)
    return [
        Pedestrian(f"{PEDESTRIAN_PREFIX}{k}", t, edge, r, v, bool(lt))
        for k, ((t, edge, r, v), lt) in enumerate(zip(drawn, late, strict=True))
    ]


def person_lines(
    net: sumolib.net.Net,
    junction: str,
    walked: tuple[Crosswalk, ...],
    people: list[Pedestrian],
    late_window_s: float = 0.0,
) -> list[tuple[float, str]]:
    """(depart s, XML) of each person: from the sidewalk of one side road, ``WALK_IN_M``
    before the junction, over its crosswalk, to the other side's sidewalk as far beyond.
    SUMO's pedestrians have priority on a crossing with its walk signal, and keep walking.
    Late starters walk as :data:`LATE_TYPE`, which steps onto a crossing whose walk signal
    ended less than ``late_window_s`` ago (its type first, at ``-inf``)."""
    by_edge = {c.edge: c for c in walked}
    lines: list[tuple[float, str]] = []
    if any(p.late for p in people):
        lines.append(
            (
                -math.inf,
                f'    <vType id="{LATE_TYPE}" vClass="pedestrian" '
                f'jmDriveAfterRedTime="{late_window_s:.2f}"/>',
            )
        )

    def near(edge_id: str) -> float:
        edge = net.getEdge(edge_id)
        length = edge.getLength()
        d = min(WALK_IN_M, 0.5 * length)
        # Near the junction end: the end of a road into it, the start of one out of it.
        return length - d if edge.getToNode().getID() == junction else d

    for p in people:
        a, b = by_edge[p.crosswalk].sides
        if p.reverse:
            a, b = b, a
        lines.append(
            (
                p.depart_s,
                f'    <person id="{p.pid}" depart="{p.depart_s:.3f}" departPos="{near(a):.2f}"'
                + (f' type="{LATE_TYPE}"' if p.late else "")
                + ">\n"
                f'        <walk from="{a}" to="{b}" arrivalPos="{near(b):.2f}" '
                f'speed="{p.speed_mps:.4f}"/>\n'
                "    </person>",
            )
        )
    return lines
