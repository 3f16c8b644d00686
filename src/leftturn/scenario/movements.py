"""Every left-turn movement at a network's signalized junctions, and whether the study can
run it (``leftturn scenario movements``; the OSM import's template uses the same list)."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import sumolib

from leftturn.config import NetworkSpec, ScenarioSpec, VehicleSpec
from leftturn.errors import InputError, require_regular
from leftturn.scenario.geometry import (
    crossing_before_waiting_m,
    opposing_need_m,
    path_problem,
    waiting_setback_m,
)
from leftturn.scenario.roads import (
    _LEFT,
    _STRAIGHT,
    HEAD_ON_DEG,
    VCLASS,
    Roads,
    arrival_angle_deg,
    find_roads,
    load_net,
    upstream_chain,
)

APPROACH_MARGIN_M = 10.0
"""The study approach stops this short of the upstream end of the approach's lanes, m."""
LONGEST_LISTED_M = 1000.0
"""The approach's lanes are followed upstream this far at most, m."""
OPPOSING_NEED_M = opposing_need_m(ScenarioSpec())
"""How far upstream the default scenario inserts the opposing stream, m."""
MIN_APPROACH_M = 50.0
"""The study needs more room than this to approach, m."""
_CAR = VehicleSpec()
"""The car a movement's waiting point is checked for (the study's default vehicle)."""
PAPER_APPROACH_M = NetworkSpec.model_fields["approach_length_m"].default
"""The paper's study approach; a template takes it where the network has room, m."""


@dataclass(frozen=True)
class Movement:
    """One left turn at a signalized junction."""

    junction: str
    approach_edge: str
    turn_edge: str
    opposing_edge: str | None
    """The head-on approach (None: the junction has none)."""
    lane: Literal["shared", "bay"]
    """``shared``: the turn's innermost lane also carries the through movement; ``bay``: the
    left turn has a lane of its own."""
    approach_length_m: float
    """The longest study approach the lanes up to the stop line have room for (across
    split edges and unsignalized priority nodes, up to 1000 m), m."""
    signalized: bool
    upstream_signals: int
    """Signals the listed approach runs through before the junction: 0 where the road to
    the first signal upstream has more than ``MIN_APPROACH_M`` of room (the controllers
    drive it all); else the approach goes on through them, and SUMO's own driver takes
    the studied vehicles through them before their controllers take over."""
    runnable: bool
    reason: str | None
    """Why the study cannot run it (one line), or None."""
    name: str
    roads: Roads | None = None
    waiting_setback_m: float = 0.0
    """How far short of SUMO's waiting point inside the junction a SUMO-driven turner of a
    runnable movement waits, so that it stands clear of the opposing stream, m (0: it is
    clear there; :func:`~leftturn.scenario.geometry.waiting_setback_m`)."""
    crossing_before_waiting_m: float = 0.0
    """How far before SUMO's waiting point a turner's body on its way there first touches
    an opposing body, m (0: nowhere). Beyond the set-back, a SUMO-driven turner (SUMO's
    leader, a follower from a bay) crosses an opposing lane before it waits, by SUMO's
    crossing logic, and can stop in it
    (:func:`~leftturn.scenario.geometry.crossing_before_waiting_m`)."""

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out.pop("roads")
        out["approach_length_m"] = round(self.approach_length_m, 2)
        return out


def read_net(path: Path) -> sumolib.net.Net:
    """A SUMO network, or a one-line refusal naming the file."""
    require_regular(path, "", "a SUMO network (.net.xml)")
    return load_net(path)


def _head_on(a, o) -> bool:
    return arrival_angle_deg(a, o) >= 180.0 - HEAD_ON_DEG


def movements(net: sumolib.net.Net, signalized_only: bool = True) -> list[Movement]:
    """Every left turn (passenger cars, from a passenger lane into one) at a junction whose
    left-turn connection a traffic light controls (any junction: ``signalized_only``
    false), with whether the study can run it; runnable ones first, longest approach
    first."""
    out = []
    for node in net.getNodes():
        # Normal edges that carry cars (the network is read with its internal lanes, and a
        # footway or a cycle track is no approach).
        incoming = [
            e
            for e in node.getIncoming()
            if not e.getID().startswith(":") and any(ln.allows(VCLASS) for ln in e.getLanes())
        ]
        for a in incoming:
            lefts: dict[str, list] = {}
            for ln in a.getLanes():
                if not ln.allows(VCLASS):
                    continue
                for c in ln.getOutgoing():
                    if c.getDirection() in _LEFT and c.getToLane().allows(VCLASS):
                        lefts.setdefault(c.getTo().getID(), []).append((ln, c))
            for turn, conns in sorted(lefts.items()):
                signalized = any(c.getTLSID() for _, c in conns)
                if signalized_only and not signalized:
                    continue
                lane, _ = max(conns, key=lambda lc: lc[0].getIndex())
                shared = any(
                    c.getDirection() in _STRAIGHT and c.getToLane().allows(VCLASS)
                    for c in lane.getOutgoing()
                )
                chain = upstream_chain(net, lane.getID(), LONGEST_LISTED_M, node.getID())
                length = max(chain.length_m - APPROACH_MARGIN_M, 0.0)
                signals = 0
                if length <= MIN_APPROACH_M:
                    # A signal close upstream (or the road begins): on through the signals.
                    chain = upstream_chain(net, lane.getID(), LONGEST_LISTED_M, node.getID(), True)
                    length = max(chain.length_m - APPROACH_MARGIN_M, 0.0)
                    # Those on the template's approach: a lane that ends within it has
                    # its next signal within it too.
                    use_m, to_end = min(PAPER_APPROACH_M, length), chain.to_stop_line_m()
                    signals = len(
                        {
                            sig
                            for ln, n, sig in zip(
                                chain.lanes, chain.lengths_m, chain.signals_ahead, strict=False
                            )
                            if sig and to_end[ln] - n < use_m
                        }
                    )
                street = a.getName() or a.getID()
                name = f"{street}: left from {a.getID()} into {turn} at {node.getID()}"
                common = dict(
                    junction=node.getID(),
                    approach_edge=a.getID(),
                    turn_edge=turn,
                    lane="shared" if shared else "bay",
                    approach_length_m=length,
                    signalized=signalized,
                    upstream_signals=signals,
                    name=name,
                )
                opposing = [o for o in incoming if o.getID() != a.getID() and _head_on(a, o)]
                if not opposing:
                    out.append(
                        Movement(
                            opposing_edge=None,
                            runnable=False,
                            reason="no head-on opposing approach at the junction",
                            **common,
                        )
                    )
                    continue
                for o in opposing:
                    roads, reason = None, None
                    try:
                        roads = find_roads(
                            net,
                            a.getID(),
                            turn,
                            o.getID(),
                            approach_need_m=LONGEST_LISTED_M,
                            opposing_need_m=OPPOSING_NEED_M,
                        )
                    except InputError as err:
                        reason = str(err)
                    if roads is not None and reason is None:
                        reason = path_problem(net, roads)
                    if reason is None and length <= MIN_APPROACH_M:
                        reason = (
                            f"network.approach_length_m: the lanes up to {a.getID()!r} leave "
                            f"{length:.1f} m of approach, the study needs more than "
                            f"{MIN_APPROACH_M:g} m"
                        )
                    # Where SUMO's drivers wait inside the junction (runnable ones only).
                    setback = crossing = 0.0
                    if reason is None and roads is not None:
                        car = (_CAR.length_m, _CAR.width_m)
                        setback = round(waiting_setback_m(net, roads, *car), 2)
                        crossing = round(crossing_before_waiting_m(net, roads, *car), 2)
                    out.append(
                        Movement(
                            opposing_edge=o.getID(),
                            runnable=reason is None,
                            reason=reason,
                            roads=roads if reason is None else None,
                            waiting_setback_m=setback,
                            crossing_before_waiting_m=crossing,
                            **common,
                        )
                    )
    out.sort(key=lambda m: (not m.runnable, -m.approach_length_m, m.name, m.opposing_edge or ""))
    return out


def movement_toml(net_file: str, m: Movement) -> str:
    """A scenario TOML that runs one movement (``net_file`` as the TOML should name it)."""
    return "\n".join(
        [
            f"# {m.name} (opposing {m.opposing_edge})",
            "[network]",
            f'net_file = "{net_file}"',
            f'approach_edge = "{m.approach_edge}"',
            f'turn_edge = "{m.turn_edge}"',
            f'opposing_edge = "{m.opposing_edge}"',
            f"approach_length_m = {min(PAPER_APPROACH_M, m.approach_length_m):.1f}",
            "",
        ]
    )


def write_movement_tomls(net_path: Path, found: list[Movement], out_dir: Path) -> list[Path]:
    """One scenario TOML per runnable movement in ``out_dir``, each naming the network
    relative to itself."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(net_path.resolve(), out_dir.resolve())
    paths = []
    for m in found:
        if not m.runnable:
            continue
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in m.approach_edge)
        turn = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in m.turn_edge)
        path = out_dir / f"{safe}__{turn}__{len(paths) + 1:03d}.toml"
        path.write_text(movement_toml(rel, m))
        paths.append(path)
    return paths
