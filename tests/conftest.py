from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

from leftturn.config import ScenarioSpec

LEFTTURN = [sys.executable, "-m", "leftturn.cli"]
"""The command line, as a user runs it (in this interpreter)."""


def cli(*args: str, timeout: float = 900, **kw) -> subprocess.CompletedProcess:
    """``leftturn ARGS`` in a subprocess, its output captured as text."""
    return subprocess.run([*LEFTTURN, *args], capture_output=True, text=True, timeout=timeout, **kw)


def digest(path: Path) -> str:
    """A file's SHA-256 (to show that nothing stored was touched)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="session")
def spec() -> ScenarioSpec:
    return ScenarioSpec()


@pytest.fixture(scope="session")
def network_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Networks are cached here across the session's episodes."""
    return tmp_path_factory.mktemp("networks")


@pytest.fixture(scope="session")
def junction(spec: ScenarioSpec, network_dir: Path):
    """The default network's map (built once with netconvert)."""
    from leftturn.scenario.build import ensure_network
    from leftturn.scenario.geometry import read_junction_map

    return read_junction_map(ensure_network(spec, network_dir).net, spec)


def hand_built_junction():
    """The Table I junction's map, written out by hand (the values netconvert gives it):
    pure-logic tests of sensors, gaps and controllers run on it without building a network
    (``tests/test_geometry.py`` checks the real map against the same numbers)."""
    from leftturn.scenario.geometry import ConflictPoint, JunctionMap
    from leftturn.scenario.roads import Chain, Roads

    half = 1.3710735157997513
    return JunctionMap(
        stop_line_route_m=337.0,
        center_xy=(0.0, 0.0),
        turn_path=((-7.6, -1.8), (-3.49, -0.99), (-0.55, 1.45), (1.21, 5.51), (1.8, 11.2)),
        turn_length_m=18.15,
        turn_speed_mps=9.01,
        through_length_m=15.2,
        conflicts=(
            # The areas where the bodies swept along the lane shapes meet (body_extents).
            ConflictPoint(
                1,
                1,
                8.391156511967019,
                7.998275862068966,
                half,
                5.8326732399873435,
                9.697811727924272,
                6.628744316985831,
                10.738508483208715,
            ),
            ConflictPoint(
                0,
                2,
                12.314859442161097,
                6.43768472906404,
                half,
                10.775320805143565,
                13.321852180222049,
                5.403714394429699,
                8.013513395609333,
            ),
        ),
        clear_s_m=6.3,
        opposing_approach_m=402.0,
        opposing_via=((0, ":C_4_0"), (1, ":C_4_1")),
        leader_via=(":C_13_0", ":C_15_0"),
        follower_via=(":C_11_1",),
        approach_lane_index=1,
        minor_speed_mps=7.0,
        major_speed_mps=13.4,
        vehicle_length_m=4.8,
        vehicle_width_m=1.8,
        roads=Roads(
            "C",
            "W2C",
            "C2N",
            "C2E",
            "E2C",
            "C2W",
            1,
            (0, 1),
            "C",
            3,
            2,
            (5, 6),
            approach_chain=Chain(("W2C_1",), (369.0,)),
            opposing_chains=(Chain(("E2C_0",), (402.0,)), Chain(("E2C_1",), (402.0,))),
            turn_lane=0,
            follower_exit_lane=1,
            opposing_exit_lanes=(0, 1),
            opposing_turns=(("right", 0, "C2N", ":C_3_0"), ("left", 1, "C2S", ":C_6_0")),
        ),  # fmt: skip
        lane_width_m=3.6,
        opposing_stop_line_m=9.323089616645332,
        opposing_speed_mps=13.4,
        opposing_road_speed_mps=13.4,
        opposing_edge_m=402.0,
        opposing_places=(("exit:0", 0, 2, 15.2), ("exit:1", 1, 2, 15.2)),
        opposing_limits=tuple((k, ((402.0, 0.0, 13.4), (-0.0, -15.2, 13.4))) for k in (0, 1)),
        opposing_accel_mps2=2.6,
        opposing_exit_limits=tuple((k, -15.2, 13.4) for k in (0, 1)),
        opposing_decel_mps2=1.5,
        approach_lanes=frozenset({"W2C_1"}),
        opposing_heads_xy=((409.6, 5.4), (409.6, 1.8)),
    )


@pytest.fixture(scope="session")
def hand_junction():
    return hand_built_junction()


def plain_net(directory: Path, stem: str) -> Path:
    """``tests/data/<stem>.nod.xml`` and ``.edg.xml`` built with netconvert into
    ``directory`` (no turnarounds, as the study's networks)."""
    from leftturn.scenario.tools import sumo_binary

    data = Path(__file__).parent / "data"
    net = directory / f"{stem}.net.xml"
    cmd = [sumo_binary("netconvert"), "-n", str(data / f"{stem}.nod.xml"),
           "-e", str(data / f"{stem}.edg.xml"), "-o", str(net), "--no-turnarounds", "true",
           "--no-warnings", "true"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return net


def scenario_on(net, approach="W2C", turn="C2N", opposing="E2C", approach_m=300.0, **sections):
    """A scenario running one movement of the network file ``net`` (the Table I edge
    names by default), with more ``sections`` of the spec."""
    from leftturn.config import validate_scenario

    network = {
        "net_file": str(net),
        "approach_edge": approach,
        "turn_edge": turn,
        "opposing_edge": opposing,
        "approach_length_m": approach_m,
    }
    return validate_scenario({"network": network, **sections})


def assert_envelope_kept(spec, strategy: str, volumes, seeds, network_dir: Path) -> None:
    """Run ``strategy`` on ``spec`` at each of ``volumes`` and ``seeds``: every episode
    safe by the recorded bodies, its PET at or above the margin (NaN: no encounter), and a
    completed one with a travel time."""
    import math

    from leftturn.experiment.episode import run_episode

    for volume in volumes:
        for seed in seeds:
            s = run_episode(
                spec.with_volume(volume), strategy=strategy, seed=seed, network_dir=network_dir
            ).summary
            assert s["safety_ok"], (volume, seed, s["safety_violation"])
            assert not s["leader_min_pet_s"] < spec.safety.pet_margin_s, (volume, seed)
            assert not math.isnan(s["leader_travel_time_s"]) or not s["completed"], (volume, seed)
