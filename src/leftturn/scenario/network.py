"""The study intersection as plain SUMO files, and its network built with netconvert.

Layout (x east, y north, the intersection ``C`` at the origin)::

                 N
                 |  minor road, 1 lane per direction
    W --W2C-->   C   <--E2C-- E     major road, 2 lanes per direction
      <--C2W--   |   --C2E-->
                 S

The leader drives W2C on the inner lane (shared left + through) and turns left into C2N;
the follower drives W2C -> C2E straight through on the same lane; opposing through traffic
drives E2C -> C2W. Every connection is written explicitly, so the shared lane is exactly
what the spec says and netconvert guesses nothing.
"""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from leftturn.config import ScenarioSpec
from leftturn.errors import InputError
from leftturn.scenario.tools import sumo_binary

JUNCTION = "C"
APPROACH_EDGE = "W2C"
LEADER_TARGET_EDGE = "C2N"
FOLLOWER_TARGET_EDGE = "C2E"
OPPOSING_EDGE = "E2C"
OPPOSING_EXIT_EDGE = "C2W"

# (from, to) pairs that are left turns; the rest are through or right turns.
_LEFT_TURNS = {("W2C", "C2N"), ("E2C", "C2S"), ("N2C", "C2E"), ("S2C", "C2W")}
_RIGHT_TURNS = {("W2C", "C2S"), ("E2C", "C2N"), ("N2C", "C2W"), ("S2C", "C2E")}
_MAJOR_IN = ("W2C", "E2C")


@dataclass(frozen=True)
class Connection:
    from_edge: str
    to_edge: str
    from_lane: int
    to_lane: int
    link_index: int

    @property
    def direction(self) -> str:
        pair = (self.from_edge, self.to_edge)
        return "l" if pair in _LEFT_TURNS else "r" if pair in _RIGHT_TURNS else "s"

    @property
    def major(self) -> bool:
        return self.from_edge in _MAJOR_IN


@dataclass(frozen=True)
class NetworkFiles:
    """Paths of one built network."""

    directory: Path
    nodes: Path
    edges: Path
    connections: Path
    tllogic: Path
    net: Path

    @classmethod
    def in_dir(cls, directory: Path, net_name: str = "net.net.xml") -> NetworkFiles:
        """The file names of a network in ``directory`` (built there or cached; a user's
        network file has only ``net``)."""
        return cls(
            directory=directory,
            nodes=directory / "net.nod.xml",
            edges=directory / "net.edg.xml",
            connections=directory / "net.con.xml",
            tllogic=directory / "net.tll.xml",
            net=directory / net_name,
        )


def _node_positions(spec: ScenarioSpec) -> dict[str, tuple[float, float]]:
    n = spec.network
    # Room for the junction itself: half the cross road's width plus the corner radius.
    half_major = n.major_lanes * n.lane_width_m + 6.0
    half_minor = n.minor_lanes * n.lane_width_m + 6.0
    west = n.approach_length_m + n.upstream_margin_m + half_minor
    east = n.opposing_approach_m + half_minor
    return {
        "C": (0.0, 0.0),
        "W": (-west, 0.0),
        "E": (east, 0.0),
        "N": (0.0, n.minor_length_m + half_major),
        "S": (0.0, -(n.minor_length_m + half_major)),
    }


def _edges(spec: ScenarioSpec) -> list[tuple[str, str, str, int, float]]:
    n = spec.network
    major = (n.major_lanes, n.major_speed_mps)
    minor = (n.minor_lanes, n.minor_speed_mps)
    return [
        ("W2C", "W", "C", *major),
        ("C2W", "C", "W", *major),
        ("E2C", "E", "C", *major),
        ("C2E", "C", "E", *major),
        ("N2C", "N", "C", *minor),
        ("C2N", "C", "N", *minor),
        ("S2C", "S", "C", *minor),
        ("C2S", "C", "S", *minor),
    ]


def connections(spec: ScenarioSpec) -> list[Connection]:
    """Every lane-to-lane connection at the intersection, with its signal link index.

    Major approaches: the innermost lane is shared left + through, the outermost
    through + right, lanes between through only. Minor approaches: the single lane
    serves all three movements.
    """
    n = spec.network
    # (approach, through, left, right, its lanes, lanes of the road a left turn enters)
    approaches = (
        ("W2C", "C2E", "C2N", "C2S", n.major_lanes, n.minor_lanes),
        ("E2C", "C2W", "C2S", "C2N", n.major_lanes, n.minor_lanes),
        ("N2C", "C2S", "C2E", "C2W", n.minor_lanes, n.major_lanes),
        ("S2C", "C2N", "C2W", "C2E", n.minor_lanes, n.major_lanes),
    )
    out: list[tuple[str, str, int, int]] = []
    for src, through, left, right, lanes, left_lanes in approaches:
        for lane in range(lanes):
            if lane == 0:
                out.append((src, right, lane, 0))
            out.append((src, through, lane, lane))
            if lane == lanes - 1:
                out.append((src, left, lane, left_lanes - 1))
    return [Connection(f, t, fl, tl, i) for i, (f, t, fl, tl) in enumerate(out)]


CROSSINGS = (("C2N", "N2C"), ("C2S", "S2C"), ("C2W", "W2C"), ("C2E", "E2C"))
"""The crosswalks of a network with pedestrians, one per arm (its two edges), in the order
of their signal link indices after the vehicles' (``[pedestrians]``)."""
_MINOR_ARMS = {"C2N", "C2S"}


def _sidewalks(spec: ScenarioSpec) -> bool:
    return spec.pedestrians.walkable


def signal_phases(spec: ScenarioSpec) -> list[tuple[float, str]]:
    """The signal program as (duration_s, state) phases, one character per link index.

    Permissive: one phase, major through and right ``G``, major left ``g`` (yield to
    opposing through traffic), minor approaches red. Fixed: major then minor road green,
    each followed by yellow. Protected-permissive: the study approach's protected arrow
    first, then as fixed.
    """
    conns = connections(spec)

    walks = CROSSINGS if _sidewalks(spec) else ()

    def state(major_green: bool, yellow: bool) -> str:
        chars = []
        for c in conns:
            green = c.major == major_green
            if not green:
                chars.append("r")
            elif yellow:
                chars.append("y")
            else:
                chars.append("g" if c.direction == "l" else "G")
        # A crosswalk walks with the vehicle green parallel to it (across the minor
        # road's arms with the major road's green), and stops for the yellow.
        for arm, _ in walks:
            parallel = (arm in _MINOR_ARMS) == major_green
            chars.append("G" if parallel and not yellow else "r")
        return "".join(chars)

    s = spec.signal
    if s.mode == "permissive":
        # One very long phase: the state never changes within any episode.
        return [(100000.0, state(True, False))]
    phases = []
    if s.mode == "protected-permissive":
        # The study approach alone goes, its left turn protected ("G"); the opposing
        # approach then joins it (from red straight to green: no yellow is needed).
        arrow = "".join("G" if c.from_edge == APPROACH_EDGE else "r" for c in conns)
        arrow += "r" * len(walks)  # every crosswalk is on one of the arrow's paths
        phases.append((s.protected_left_s, arrow))
    phases.append((s.major_green_s, state(True, False)))
    if s.yellow_s > 0:
        phases.append((s.yellow_s, state(True, True)))
    phases.append((s.minor_green_s, state(False, False)))
    if s.yellow_s > 0:
        phases.append((s.yellow_s, state(False, True)))
    return phases


def write_plain_files(spec: ScenarioSpec, directory: Path) -> NetworkFiles:
    directory.mkdir(parents=True, exist_ok=True)
    files = NetworkFiles.in_dir(directory)
    nodes = ["<nodes>"]
    for node, (x, y) in _node_positions(spec).items():
        kind = "traffic_light" if node == JUNCTION else "dead_end"
        nodes.append(f'    <node id="{node}" x="{x:.2f}" y="{y:.2f}" type="{kind}"/>')
    nodes.append("</nodes>")
    files.nodes.write_text("\n".join(nodes) + "\n")

    w = spec.network.lane_width_m
    # With pedestrians every road has a sidewalk, its lane 0: the vehicles' lanes move up.
    walk = _sidewalks(spec)
    side = f'sidewalkWidth="{spec.pedestrians.sidewalk_width_m:.2f}" ' if walk else ""
    up = 1 if walk else 0
    edges = ["<edges>"]
    for eid, src, dst, lanes, speed in _edges(spec):
        edges.append(
            f'    <edge id="{eid}" from="{src}" to="{dst}" numLanes="{lanes}" '
            f'speed="{speed:.2f}" width="{w:.2f}" {side}priority="{2 if lanes > 1 else 1}"/>'
        )
    edges.append("</edges>")
    files.edges.write_text("\n".join(edges) + "\n")

    conns = connections(spec)
    con = ["<connections>"]
    for c in conns:
        con.append(
            f'    <connection from="{c.from_edge}" to="{c.to_edge}" '
            f'fromLane="{c.from_lane + up}" toLane="{c.to_lane + up}"/>'
        )
    if walk:
        for k, (a, b) in enumerate(CROSSINGS):
            con.append(
                f'    <crossing node="{JUNCTION}" edges="{a} {b}" priority="true" '
                f'linkIndex="{len(conns) + k}"/>'
            )
    con.append("</connections>")
    files.connections.write_text("\n".join(con) + "\n")

    tll = ["<tlLogics>"]
    tll.append(f'    <tlLogic id="{JUNCTION}" type="static" programID="0" offset="0">')
    for duration, state in signal_phases(spec):
        tll.append(f'        <phase duration="{duration:g}" state={quoteattr(state)}/>')
    tll.append("    </tlLogic>")
    for c in conns:
        tll.append(
            f'    <connection from="{c.from_edge}" to="{c.to_edge}" fromLane="{c.from_lane + up}" '
            f'toLane="{c.to_lane + up}" tl="{JUNCTION}" linkIndex="{c.link_index}"/>'
        )
    tll.append("</tlLogics>")
    files.tllogic.write_text("\n".join(tll) + "\n")
    return files


def build_network(spec: ScenarioSpec, directory: Path) -> NetworkFiles:
    """Write the plain files and build ``net.net.xml`` with netconvert."""
    files = write_plain_files(spec, directory)
    cmd = [
        sumo_binary("netconvert"),
        "--node-files",
        str(files.nodes),
        "--edge-files",
        str(files.edges),
        "--connection-files",
        str(files.connections),
        "--tllogic-files",
        str(files.tllogic),
        "--output-file",
        str(files.net),
        "--no-turnarounds",
        "true",
        "--offset.disable-normalization",
        "true",
        "--no-warnings",
        "true",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0 or not files.net.is_file():
        detail = (proc.stderr or proc.stdout).strip().splitlines()
        raise InputError(
            "netconvert failed: " + (detail[-1] if detail else f"exit {proc.returncode}")
        )
    return files
