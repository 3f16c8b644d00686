"""The study movement on a SUMO network: which roads the leader, the follower and the
opposing stream use, read from the network itself (generated or the user's own).

The user names three edges: the leader's and follower's incoming edge, the edge the
leader turns left onto, and the opposing through stream's incoming edge. The junction,
the shared lane, the follower's straight exit, the opposing stream's exit and lanes, and
the signal links follow from the network's connections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sumolib

from leftturn.errors import InputError

# The vehicle class of every studied vehicle (scenario.demand's vTypes): lanes and
# connections that do not allow it (sidewalks, bicycle and bus lanes) are not the study's.
VCLASS = "passenger"

# SUMO link directions (sumolib Connection.getDirection()).
_LEFT = ("l", "L")
_STRAIGHT = ("s",)


@dataclass(frozen=True)
class Roads:
    """Edge and lane ids of the study movement."""

    junction: str
    approach_edge: str
    turn_edge: str
    through_edge: str
    """Where the follower goes straight on from the shared lane."""
    opposing_edge: str
    opposing_exit_edge: str
    approach_lane: int
    """Index of the shared lane (left turn + through) on the approach edge."""
    opposing_lanes: tuple[int, ...]
    """Lanes of the opposing edge that carry through traffic."""
    tls: str | None
    """The traffic light controlling the junction (None: unsignalised)."""
    leader_link: int
    """Signal link index of the leader's left turn (-1 without a signal)."""
    follower_link: int
    """Signal link index of the follower's through movement."""
    opposing_links: tuple[int, ...] = ()
    """Signal link index of each opposing lane's through movement (as ``opposing_lanes``)."""


HEAD_ON_DEG = 45.0
"""An opposing approach arrives within this of head-on, degrees."""


def heading_rad(edge) -> float:
    """Direction of travel at the edge's downstream end, radians."""
    shape = edge.getShape()
    (x0, y0), (x1, y1) = shape[-2], shape[-1]
    return math.atan2(y1 - y0, x1 - x0)


def arrival_angle_deg(a, o) -> float:
    """How far from parallel two edges arrive, degrees (180: head-on)."""
    diff = (heading_rad(a) - heading_rad(o) + math.pi) % (2 * math.pi) - math.pi
    return math.degrees(abs(diff))


def _edge(net: sumolib.net.Net, edge_id: str, field: str) -> sumolib.net.edge.Edge:
    if not net.hasEdge(edge_id):
        raise InputError(f"network.{field}: no edge {edge_id!r} in the network")
    return net.getEdge(edge_id)


def _lane_connections(edge, to_edge_id: str, directions: tuple[str, ...]):
    """(lane index, connection) of each lane of ``edge`` with a connection to ``to_edge_id``
    in one of ``directions``."""
    out = []
    for lane in edge.getLanes():
        if not lane.allows(VCLASS):
            continue
        for c in lane.getOutgoing():
            if (
                c.getTo().getID() == to_edge_id
                and c.getDirection() in directions
                and c.getToLane().allows(VCLASS)
            ):
                out.append((lane.getIndex(), c))
    return out


def _straight_exit(edge) -> str | None:
    for lane in reversed(edge.getLanes()):
        if not lane.allows(VCLASS):
            continue
        for c in lane.getOutgoing():
            if c.getDirection() in _STRAIGHT and c.getToLane().allows(VCLASS):
                return c.getTo().getID()
    return None


def find_roads(net: sumolib.net.Net, approach: str, turn: str, opposing: str) -> Roads:
    """The study movement on ``net``; refuses (naming the field) a movement the study
    cannot run: no left turn, no shared lane, an opposing edge from elsewhere."""
    a = _edge(net, approach, "approach_edge")
    t = _edge(net, turn, "turn_edge")
    o = _edge(net, opposing, "opposing_edge")
    node = a.getToNode()
    if t.getFromNode().getID() != node.getID():
        raise InputError(
            f"network.turn_edge: {turn!r} does not leave junction {node.getID()!r}, where "
            f"approach_edge {approach!r} ends"
        )
    if o.getToNode().getID() != node.getID():
        raise InputError(
            f"network.opposing_edge: {opposing!r} does not end at junction {node.getID()!r}"
        )
    angle = arrival_angle_deg(a, o)
    if angle < 180.0 - HEAD_ON_DEG:
        raise InputError(
            f"network.opposing_edge: {opposing!r} arrives {180.0 - angle:.0f} degrees off "
            f"head-on against {approach!r}; allowed: within {HEAD_ON_DEG:g} degrees (the "
            "opposing through stream comes from the other side)"
        )
    lefts = _lane_connections(a, turn, _LEFT)
    if not lefts:
        raise InputError(
            f"network.turn_edge: no left-turn connection from {approach!r} to {turn!r}"
        )
    lane, left = max(lefts, key=lambda lc: lc[0])  # the innermost lane that turns left
    throughs = [
        c
        for c in a.getLanes()[lane].getOutgoing()
        if c.getDirection() in _STRAIGHT and c.getToLane().allows(VCLASS)
    ]
    if not throughs:
        raise InputError(
            f"network.approach_edge: lane {approach}_{lane} turns left but carries no "
            "through movement; the study needs a shared left + through lane"
        )
    through = throughs[0]
    exit_edge = _straight_exit(o)
    if exit_edge is None:
        raise InputError(f"network.opposing_edge: {opposing!r} has no through movement")
    opp = [
        (ln.getIndex(), c)
        for ln in o.getLanes()
        if ln.allows(VCLASS)
        for c in ln.getOutgoing()
        if c.getTo().getID() == exit_edge
        and c.getDirection() in _STRAIGHT
        and c.getToLane().allows(VCLASS)
    ]
    opp_lanes = tuple(i for i, _ in opp)
    if not opp_lanes:
        raise InputError(
            f"network.opposing_edge: no lane of {opposing!r} carries {VCLASS} through traffic"
        )
    tls = left.getTLSID() or None
    return Roads(
        junction=node.getID(),
        approach_edge=approach,
        turn_edge=turn,
        through_edge=through.getTo().getID(),
        opposing_edge=opposing,
        opposing_exit_edge=exit_edge,
        approach_lane=lane,
        opposing_lanes=opp_lanes,
        tls=tls,
        leader_link=int(left.getTLLinkIndex()) if tls else -1,
        follower_link=int(through.getTLLinkIndex()) if through.getTLSID() else -1,
        opposing_links=tuple(int(c.getTLLinkIndex()) if c.getTLSID() else -1 for _, c in opp),
    )
