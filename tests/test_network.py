"""The built network is what the spec says: read back from net.net.xml with sumolib."""

from __future__ import annotations

from pathlib import Path

import pytest
import sumolib

from leftturn.config import ScenarioSpec, validate_scenario
from leftturn.scenario.build import corridor_start_m
from leftturn.scenario.network import build_network

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[ScenarioSpec, Path]:
    spec = ScenarioSpec()
    files = build_network(spec, tmp_path_factory.mktemp("net"))
    return spec, files.net


def _net(path: Path) -> sumolib.net.Net:
    return sumolib.net.readNet(str(path), withInternal=True, withPrograms=True)


def test_lanes_widths_and_speeds(built) -> None:
    spec, path = built
    net = _net(path)
    for eid in ("W2C", "C2W", "E2C", "C2E"):
        edge = net.getEdge(eid)
        assert edge.getLaneNumber() == 2
        for lane in edge.getLanes():
            assert lane.getSpeed() == pytest.approx(13.4)
            assert lane.getWidth() == pytest.approx(3.6)
    for eid in ("N2C", "C2N", "S2C", "C2S"):
        edge = net.getEdge(eid)
        assert edge.getLaneNumber() == 1
        assert edge.getLanes()[0].getSpeed() == pytest.approx(7.0)
        assert edge.getLanes()[0].getWidth() == pytest.approx(3.6)


def _start(path, spec) -> float:
    from leftturn.scenario.roads import find_roads

    net = sumolib.net.readNet(str(path), withInternal=False)
    return corridor_start_m(net, spec, find_roads(net, "W2C", "C2N", "E2C"))


def test_study_approach_is_337_m_to_the_stop_line(built) -> None:
    spec, path = built
    net = _net(path)
    length = net.getLane("W2C_1").getLength()
    start = _start(path, spec)
    assert start > 0
    assert length - start == pytest.approx(337.0)


def test_inner_lane_is_shared_left_and_through(built) -> None:
    _, path = built
    net = _net(path)

    def targets(lane_id: str) -> set[str]:
        return {c.getTo().getID() for c in net.getLane(lane_id).getOutgoing()}

    assert targets("W2C_1") == {"C2N", "C2E"}  # inner: left + through
    assert targets("W2C_0") == {"C2E", "C2S"}  # outer: through + right
    assert targets("E2C_0") == {"C2W", "C2N"}
    assert targets("E2C_1") == {"C2W", "C2S"}


def test_permissive_left_for_the_whole_episode(built) -> None:
    _, path = built
    net = _net(path)
    tls = net.getTLS("C")
    programs = tls.getPrograms()
    assert list(programs) == ["0"]
    phases = programs["0"].getPhases()
    assert len(phases) == 1
    assert phases[0].duration >= 10000
    state = phases[0].state
    for in_lane, out_lane, link in tls.getConnections():
        pair = (in_lane.getEdge().getID(), out_lane.getEdge().getID())
        if pair == ("W2C", "C2N"):
            assert state[link] == "g"  # left turn yields to opposing through
        elif pair in {("W2C", "C2E"), ("E2C", "C2W")}:
            assert state[link] == "G"
        elif pair[0] in {"N2C", "S2C"}:
            assert state[link] == "r"


def test_fixed_time_cycle_option(tmp_path: Path) -> None:
    spec = validate_scenario({"signal": {"mode": "fixed", "major_green_s": 30}})
    net = _net(build_network(spec, tmp_path).net)
    phases = net.getTLS("C").getPrograms()["0"].getPhases()
    assert [p.duration for p in phases] == [30, 3, 20, 3]
    assert any("r" in p.state and "G" in p.state for p in phases)


def test_lane_width_is_configurable(tmp_path: Path) -> None:
    spec = validate_scenario({"network": {"lane_width_m": 3.2, "approach_length_m": 200}})
    path = build_network(spec, tmp_path).net
    net = _net(path)
    assert net.getLane("W2C_0").getWidth() == pytest.approx(3.2)
    assert net.getLane("W2C_1").getLength() - _start(path, spec) == pytest.approx(200)
