"""The study movement on a SUMO network: which roads the leader, the follower and the
opposing stream use, read from the network itself (generated or the user's own).

The user names three edges: the leader's and follower's incoming edge, the edge the
leader turns left onto, and the opposing through stream's incoming edge. The junction,
the turn's lane (shared with the through movement, or a bay of its own), the follower's
exit, the opposing stream's exit and lanes, the signal links, and the chains of lanes
upstream of both approaches (across split edges and unsignalized priority nodes) follow
from the network's connections.
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal
from xml.sax import SAXException

import sumolib

from leftturn.errors import InputError

# The vehicle class of every studied vehicle (scenario.demand's vTypes): lanes and
# connections that do not allow it (sidewalks, bicycle and bus lanes) are not the study's.
VCLASS = "passenger"

# SUMO link directions (sumolib Connection.getDirection()).
_LEFT = ("l", "L")
_STRAIGHT = ("s",)
_RIGHT = ("r", "R")


@dataclass(frozen=True)
class Chain:
    """Lanes a vehicle drives one after another up to a stop line: normal lanes and the
    internal lanes of the unsignalized nodes between them, in driving order, the last one
    ending at the stop line."""

    lanes: tuple[str, ...]
    lengths_m: tuple[float, ...]
    signals_ahead: tuple[tuple[str, int] | None, ...] = ()
    """For each lane, the (traffic light, link index) of the next signal on the way when
    it is one upstream of the study junction, else None (empty: None for all)."""

    @property
    def length_m(self) -> float:
        """From the start of the first lane to the stop line, m."""
        return float(sum(self.lengths_m))

    @property
    def edges(self) -> tuple[str, ...]:
        """The normal edges of the chain, in driving order (a route's first edges)."""
        return tuple(lane.rsplit("_", 1)[0] for lane in self.lanes if not lane.startswith(":"))

    def tail(self, k: int) -> Chain:
        """The chain from its ``k``-th lane on."""
        return Chain(self.lanes[k:], self.lengths_m[k:], self.signals_ahead[k:])

    @property
    def first_lane_index(self) -> int:
        return int(self.lanes[0].rsplit("_", 1)[1])

    def to_stop_line_m(self) -> dict[str, float]:
        """For each lane, the distance from its start to the stop line, m: a vehicle on it
        at lane position ``p`` is that less ``p`` from the line."""
        out, rest = {}, 0.0
        for lane, length in zip(reversed(self.lanes), reversed(self.lengths_m), strict=True):
            rest += length
            out[lane] = rest
        return out


@dataclass(frozen=True)
class Roads:
    """Edge and lane ids of the study movement."""

    junction: str
    approach_edge: str
    turn_edge: str
    follower_edge: str
    """Where the follower leaves the junction: straight on from a shared lane, or the turn
    edge when it turns left too (``follower_turns``)."""
    opposing_edge: str
    opposing_exit_edge: str
    approach_lane: int
    """Index of the leader's lane (the innermost left-turn lane) on the approach edge."""
    opposing_lanes: tuple[int, ...]
    """Lanes of the opposing edge that carry through traffic."""
    tls: str | None
    """The traffic light controlling the junction (None: unsignalised)."""
    leader_link: int
    """Signal link index of the leader's left turn (-1 without a signal)."""
    follower_link: int
    """Signal link index of the follower's movement."""
    opposing_links: tuple[int, ...] = ()
    """Signal link index of each opposing lane's through movement (as ``opposing_lanes``)."""
    lane_kind: Literal["shared", "bay"] = "shared"
    """``shared``: the leader's lane also carries the through movement; ``bay``: the left
    turn has a lane of its own."""
    follower_turns: bool = False
    """The follower turns left behind the leader (from a bay it must)."""
    approach_chain: Chain | None = None
    """The leader's lanes up to its stop line, the approach lane last (None: that lane
    alone, as on a hand-made map)."""
    opposing_chains: tuple[Chain, ...] = ()
    """Each opposing through lane's chain (as ``opposing_lanes``; all over the same edges,
    each starting on a lane of its own); empty: the opposing edge alone."""
    turn_lane: int = 0
    """Index of the lane of ``turn_edge`` the leader's turn ends on."""
    follower_exit_lane: int = 0
    """Index of the lane of ``follower_edge`` the follower's movement ends on."""
    opposing_exit_lanes: tuple[int, ...] = ()
    """Index of the exit lane each opposing through lane leads to (as ``opposing_lanes``)."""
    pin_lanes: bool = False
    """Does a vehicle need telling which lane it ends on? Where a chain runs over several
    edges (a lane may split into two on the next one) or a lane has two ways into the
    same edge, SUMO's driver, lane changes off, takes whichever its route finds best; the
    lane it must end on holds it to the lanes the junction map was built for."""
    opposing_turns: tuple[tuple[str, int, str, str], ...] = ()
    """Turns the opposing stream's lanes have: (``right`` or ``left``, lane index, exit
    edge, via lane), the first connection of each lane and direction
    (``traffic.opposing_right_share``, ``opposing_left_share``)."""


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


def junction_edges(net: sumolib.net.Net, junction: str, function: str) -> list:
    """The edges of ``junction`` of one SUMO ``function`` (``crossing``, ``walkingarea``),
    by id: from the junction's own edges, not a search of every edge of a city's network
    (SUMO lists its crossings and walking areas among its incoming lanes)."""
    node = net.getNode(junction)
    edges = {e.getID(): e for e in (*node.getIncoming(), *node.getOutgoing())}
    return [e for _, e in sorted(edges.items()) if e.getFunction() == function]


def junction_crossings(net: sumolib.net.Net, junction: str) -> list:
    """The crossing edges (crosswalks) of ``junction``."""
    return junction_edges(net, junction, "crossing")


def load_net(path: Path) -> sumolib.net.Net:
    """The network file at ``path``, read with its internal lanes and signal programs,
    once per content: the episodes of a sweep read one network again and again (an
    episode on a 5 MB city import took 3.0 s parsing it twice, 1.0 s with it parsed once,
    its warm state cached). The parsed network is shared: read it, never change it."""
    data = path.read_bytes()
    try:
        return _parsed(str(path.resolve()), hashlib.sha256(data).hexdigest())
    except (
        SAXException,
        ValueError,
        KeyError,
        IndexError,
        AttributeError,
        EOFError,
        OSError,
    ) as err:
        kind = type(err).__name__
        raise InputError(f"{path}: not a SUMO network ({kind}: {_first_line(err)})") from None


def _first_line(err: Exception) -> str:
    text = str(err).splitlines()[0] if str(err) else ""
    return text[:80]


@functools.lru_cache(maxsize=2)
def _parsed(path: str, sha256: str) -> sumolib.net.Net:
    return sumolib.net.readNet(path, withInternal=True, withPrograms=True)


FollowerMovement = Literal["auto", "left", "through"]
"""``auto``: through from a shared lane, left from a bay."""

_TLS_NODE_TYPES = ("traffic_light", "traffic_light_right_on_red", "traffic_light_unregulated")


def via_lanes(net: sumolib.net.Net, conn) -> list[str]:
    """The internal lanes of a connection, in driving order (an internal junction splits
    one in two)."""
    via = conn.getViaLaneID()
    if not via:
        return []
    chain = [via]
    while True:
        nxt = [c.getViaLaneID() for c in net.getLane(chain[-1]).getOutgoing() if c.getViaLaneID()]
        if not nxt:
            return chain
        chain.append(nxt[0])


def _upstream_step(lane, through_signals: bool = False):
    """The connection by which traffic continues into ``lane`` along its road (None where
    the road begins, or at a junction where it is not the major road, or a turn from
    another road, or at a signal unless ``through_signals``: SUMO's own drivers, the
    opposing stream, keep to a signal upstream; the studied vehicles' controllers know only
    the study junction's)."""
    node = lane.getEdge().getFromNode()
    signal = node.getType() in _TLS_NODE_TYPES
    if signal and not through_signals:
        return None
    into = [
        c
        for c in lane.getIncomingConnections()
        if not c.getFromLane().getID().startswith(":")
        and c.getFromLane().allows(VCLASS)
        and c.getDirection() != "t"
    ]
    from_edges = {c.getFrom().getID() for c in into}
    if signal:
        # Through a signal: straight on along the road, whatever the signal shows now.
        keep = [c for c in into if c.getTLSID() and c.getDirection() in _STRAIGHT]
    else:
        keep = [
            c
            for c in into
            if c.getState() == "M"
            and not c.getTLSID()
            and (c.getDirection() in _STRAIGHT or len(from_edges) == 1)
        ]
    if not keep:
        return None
    return max(keep, key=lambda c: c.getFromLane().getIndex())


def upstream_chain(
    net: sumolib.net.Net,
    lane_id: str,
    need_m: float,
    stop_node: str,
    through_signals: bool = False,
) -> Chain:
    """The chain of lanes leading into ``lane_id`` (a lane ending at a stop line), walked
    upstream along its road until it is ``need_m`` long or the road begins, meets a
    signal (unless ``through_signals``) or a junction where it is not the major road, or
    comes back to ``stop_node``. Needs a network read with its internal lanes."""
    lane = net.getLane(lane_id)
    lanes, lengths = [lane_id], [float(lane.getLength())]
    ahead: list[tuple[str, int] | None] = [None]
    seen = {lane.getEdge().getID()}
    while sum(lengths) < need_m:
        c = _upstream_step(lane, through_signals)
        if c is None:
            break
        prev = c.getFromLane()
        if prev.getEdge().getID() in seen or prev.getEdge().getFromNode().getID() == stop_node:
            break
        seen.add(prev.getEdge().getID())
        via = via_lanes(net, c)
        lanes[:0] = [prev.getID(), *via]
        lengths[:0] = [float(prev.getLength()), *(float(net.getLane(v).getLength()) for v in via)]
        signal = (c.getTLSID(), int(c.getTLLinkIndex())) if c.getTLSID() else ahead[0]
        ahead[:0] = [signal, *([ahead[0]] * len(via))]
        lane = prev
    signals = tuple(ahead) if any(x is not None for x in ahead) else ()
    return Chain(tuple(lanes), tuple(lengths), signals)


def _common_chains(chains: list[Chain]) -> tuple[Chain, ...]:
    """The chains cut to the edges they all share, counted back from the stop line, and to
    where each still starts on a lane of its own."""
    edges = [c.edges for c in chains]
    depth = min(len(e) for e in edges)
    while depth > 1:
        tails = {e[-depth:] for e in edges}
        heads = [_first_lane_at_depth(c, depth) for c in chains]
        if len(tails) == 1 and len(set(heads)) == len(heads):
            break
        depth -= 1
    return tuple(_cut(c, depth) for c in chains)


def _first_lane_at_depth(chain: Chain, depth: int) -> str:
    normal = [lane for lane in chain.lanes if not lane.startswith(":")]
    return normal[-depth]


def _cut(chain: Chain, depth: int) -> Chain:
    """The chain from its ``depth``-th normal lane counted back from the stop line."""
    return chain.tail(chain.lanes.index(_first_lane_at_depth(chain, depth)))


def _conflicting_arrow(net: sumolib.net.Net, tls_id: str, link: int, opposing) -> int | None:
    """The first phase (of any program the network holds) in which link ``link`` shows a
    protected ``G`` while one of the ``opposing`` connections shows green, or None."""
    try:
        tls = net.getTLS(tls_id)
    except KeyError:
        return None
    links = [int(c.getTLLinkIndex()) for c in opposing if c.getTLSID() == tls_id]
    for program in tls.getPrograms().values():
        for k, phase in enumerate(program.getPhases()):
            state = phase.state
            if link < len(state) and state[link] == "G":
                if any(i < len(state) and state[i] in "Gg" for i in links):
                    return k
    return None


def _straight_exit(edge) -> str | None:
    for lane in reversed(edge.getLanes()):
        if not lane.allows(VCLASS):
            continue
        for c in lane.getOutgoing():
            if c.getDirection() in _STRAIGHT and c.getToLane().allows(VCLASS):
                return c.getTo().getID()
    return None


def find_roads(
    net: sumolib.net.Net,
    approach: str,
    turn: str,
    opposing: str,
    follower_movement: FollowerMovement = "auto",
    approach_need_m: float = 0.0,
    opposing_need_m: float = 0.0,
) -> Roads:
    """The study movement on ``net``; refuses (naming the field) a movement the study
    cannot run: no left turn, an opposing edge from elsewhere, a follower movement the
    lane does not have.

    With ``approach_need_m`` or ``opposing_need_m`` above zero, the chains of lanes
    upstream of the approaches are walked until that long (or the road upstream stops
    being one road); that needs ``net`` read with its internal lanes."""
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
    kind: Literal["shared", "bay"] = "shared" if throughs else "bay"
    if follower_movement == "through" and not throughs:
        raise InputError(
            f"network.follower_movement: lane {approach}_{lane} is a left-turn bay (no "
            "through movement); allowed here: auto or left"
        )
    follower_turns = follower_movement == "left" or not throughs
    follower = left if follower_turns else throughs[0]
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
    # One connection per lane (a lane may lead straight on into two exit lanes): the
    # first, as the junction map's via path takes it; the vehicles are held to it
    # (``Roads.pin_lanes``).
    firsts: dict[int, Any] = {}
    for i, c in opp:
        firsts.setdefault(i, c)
    several = len(firsts) < len(opp)
    opp = list(firsts.items())
    opp_lanes = tuple(i for i, _ in opp)
    if not opp_lanes:
        raise InputError(
            f"network.opposing_edge: no lane of {opposing!r} carries {VCLASS} through traffic"
        )
    tls = left.getTLSID() or None
    if follower_turns and tls:
        clash = _conflicting_arrow(net, tls, int(left.getTLLinkIndex()), [c for _, c in opp])
        if clash is not None:
            raise InputError(
                f"network.turn_edge: the signal program of {tls!r} shows the left turn "
                f"from {approach!r} a protected green while the opposing through is green "
                f"(phase {clash}): a human follower turning behind the leader would not "
                "yield; allowed: a program whose left-turn G runs beside an opposing red"
            )
    chain = None
    if approach_need_m > 0.0:
        # Through signals upstream too, where the approach must be that long: SUMO's own
        # driver takes the studied vehicles through them (``JunctionMap.handover_lanes``).
        chain = upstream_chain(net, f"{approach}_{lane}", approach_need_m, node.getID(), True)
    chains: tuple[Chain, ...] = ()
    if opposing_need_m > 0.0:
        chains = _common_chains(
            [
                # SUMO's drivers keep to signals upstream: the stream comes through them.
                upstream_chain(net, f"{opposing}_{k}", opposing_need_m, node.getID(), True)
                for k in opp_lanes
            ]
        )

    def ways(lane_id: str, to_edge: str) -> int:
        return sum(1 for c in net.getLane(lane_id).getOutgoing() if c.getTo().getID() == to_edge)

    pin = (
        several
        or ways(f"{approach}_{lane}", turn) > 1
        or ways(f"{approach}_{lane}", follower.getTo().getID()) > 1
        or (chain is not None and len(chain.edges) > 1)
        or any(len(c.edges) > 1 for c in chains)
    )
    return Roads(
        junction=node.getID(),
        approach_edge=approach,
        turn_edge=turn,
        follower_edge=follower.getTo().getID(),
        opposing_edge=opposing,
        opposing_exit_edge=exit_edge,
        approach_lane=lane,
        opposing_lanes=opp_lanes,
        tls=tls,
        leader_link=int(left.getTLLinkIndex()) if tls else -1,
        follower_link=int(follower.getTLLinkIndex()) if follower.getTLSID() else -1,
        opposing_links=tuple(int(c.getTLLinkIndex()) if c.getTLSID() else -1 for _, c in opp),
        lane_kind=kind,
        follower_turns=follower_turns,
        approach_chain=chain,
        opposing_chains=chains,
        turn_lane=left.getToLane().getIndex(),
        follower_exit_lane=follower.getToLane().getIndex(),
        opposing_exit_lanes=tuple(c.getToLane().getIndex() for _, c in opp),
        pin_lanes=pin,
        opposing_turns=_opposing_turns(o, opp_lanes),
    )


def _opposing_turns(edge, lanes: tuple[int, ...]) -> tuple[tuple[str, int, str, str], ...]:
    """(movement, lane, exit edge, via lane) of each right and left turn of the opposing
    stream's ``lanes``: the first connection of each lane and direction."""
    out = []
    for movement, directions in (("right", _RIGHT), ("left", _LEFT)):
        for k in lanes:
            for c in edge.getLanes()[k].getOutgoing():
                if c.getDirection() in directions and c.getToLane().allows(VCLASS):
                    out.append((movement, k, c.getTo().getID(), c.getViaLaneID()))
                    break
    return tuple(out)


@dataclass(frozen=True)
class Corridor:
    """Where the studied vehicles enter: the first lane of their chain, their position on
    it, and how far that is from the stop line along the chain."""

    lanes: Chain
    """The chain from the entry lane to the stop line."""
    depart_pos_m: float
    """Front position on the entry lane, m."""
    to_stop_line_m: float
    """Route distance from the entry to the stop line, m (``approach_length_m``, or a
    little more where that would start inside an unsignalized node)."""

    @property
    def edges(self) -> tuple[str, ...]:
        return self.lanes.edges

    @property
    def depart_lane(self) -> int:
        return self.lanes.first_lane_index


def corridor(roads: Roads, approach_lane_length_m: float, approach_m: float) -> Corridor:
    """The corridor that starts ``approach_m`` before the leader's stop line, along the
    approach chain; refuses one the network has no room for."""
    chain = roads.approach_chain or Chain(
        (f"{roads.approach_edge}_{roads.approach_lane}",), (approach_lane_length_m,)
    )
    if approach_lane_length_m >= approach_m:
        # On the approach lane itself (the paper's case): its own arithmetic.
        last = Chain(chain.lanes[-1:], (approach_lane_length_m,))
        return Corridor(last, approach_lane_length_m - approach_m, approach_m)
    if chain.length_m < approach_m:
        edges = " ".join(chain.edges)
        raise InputError(
            f"network.approach_length_m: {approach_m:g} m does not fit on the approach to "
            f"junction {roads.junction!r} (its lanes upstream of the stop line, over edges "
            f"{edges}, give {chain.length_m:.1f} m)"
        )
    to_end = chain.to_stop_line_m()
    for k, lane in enumerate(chain.lanes):
        start = to_end[lane]
        if start < approach_m:
            continue
        nxt = to_end[chain.lanes[k + 1]] if k + 1 < len(chain.lanes) else 0.0
        if nxt >= approach_m:
            continue
        # The corridor starts on this lane.
        if not lane.startswith(":"):
            pos = start - approach_m
            return Corridor(chain.tail(k), pos, approach_m)
        # Inside a node: from the end of the normal lane before it (a vehicle enters on a
        # normal lane), a little more than asked.
        j = max(i for i in range(k) if not chain.lanes[i].startswith(":"))
        pos = max(chain.lengths_m[j] - 0.1, 0.0)
        return Corridor(chain.tail(j), pos, to_end[chain.lanes[j]] - pos)
    raise AssertionError("unreachable: the chain is long enough")
