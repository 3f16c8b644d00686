"""Left turns from a bay of their own, on approaches of several edges (``tests/data/bay.*``,
built with netconvert: each arterial is two edges joined at a priority node, the last 90 m
widen to a left-turn lane, netconvert's own protected-permissive program). Known answers
for the chains of lanes and the corridor along them, and real SUMO runs: the corridor
starts on the upstream edge, the opposing stream is inserted upstream of its own split,
the follower turns left behind the leader and yields at the junction, every controller
keeps the envelope by the bodies and finishes."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import pytest
import sumolib
from tests.conftest import scenario_on

from leftturn.errors import InputError
from leftturn.experiment.episode import run_episode
from leftturn.planning.gaps import red_hold_s
from leftturn.scenario.roads import Chain, Corridor, Roads, corridor, find_roads
from leftturn.scenario.tools import sumo_binary
from leftturn.state import LinkSignal

DATA = Path(__file__).parent / "data"
CHAIN = Chain(("A_1", ":n_0_0", "B_2"), (100.0, 8.0, 50.0))


def _roads(chain: Chain | None) -> Roads:
    return Roads("C", "B", "T", "T", "O", "X", 2, (0,), None, -1, -1, approach_chain=chain)


def test_a_chain_s_distances_to_its_stop_line() -> None:
    assert CHAIN.to_stop_line_m() == {"B_2": 50.0, ":n_0_0": 58.0, "A_1": 158.0}
    assert CHAIN.edges == ("A", "B") and CHAIN.first_lane_index == 1
    assert CHAIN.length_m == 158.0


@pytest.mark.parametrize(
    ("approach_m", "lanes", "pos_m", "to_line_m"),
    [
        (40.0, ("B_2",), 10.0, 40.0),  # on the approach lane: the paper's arithmetic
        (120.0, ("A_1", ":n_0_0", "B_2"), 38.0, 120.0),  # upstream of the node
        (55.0, ("A_1", ":n_0_0", "B_2"), 99.9, 58.1),  # inside the node: from the lane before
    ],
)
def test_the_corridor_starts_its_approach_before_the_stop_line(
    approach_m, lanes, pos_m, to_line_m
) -> None:
    c = corridor(_roads(CHAIN), 50.0, approach_m)
    assert isinstance(c, Corridor)
    assert c.lanes.lanes == lanes
    assert c.depart_pos_m == pytest.approx(pos_m)
    assert c.to_stop_line_m == pytest.approx(to_line_m)


def test_a_corridor_longer_than_the_chain_is_refused_naming_the_field() -> None:
    with pytest.raises(InputError, match=r"network\.approach_length_m: 200 m.*A B.*158\.0 m"):
        corridor(_roads(CHAIN), 50.0, 200.0)
    # Without a chain (a hand-made map) the approach lane alone.
    with pytest.raises(InputError, match="approach_length_m"):
        corridor(_roads(None), 50.0, 60.0)


def test_an_opposing_red_holds_until_the_spat_says_it_ends() -> None:
    # Through the leader's arrow and the next phases: the red's own end, not the change.
    assert red_hold_s([LinkSignal("r", 5.0, "r", (), 48.0)]) == 48.0
    assert (
        red_hold_s([LinkSignal("r", 5.0, "r", (), 48.0), LinkSignal("r", 5.0, "r", (), 9.0)]) == 9.0
    )
    assert red_hold_s([LinkSignal("r", 5.0, "r")]) == 5.0  # no end known: the change
    assert red_hold_s([LinkSignal("u", 1.0, "G", (), 1.0)]) == 1.0


@pytest.fixture(scope="module")
def bay_net(tmp_path_factory) -> Path:
    net = tmp_path_factory.mktemp("bay") / "bay.net.xml"
    cmd = [sumo_binary("netconvert"), "-n", str(DATA / "bay.nod.xml"),
           "-e", str(DATA / "bay.edg.xml"), "-x", str(DATA / "bay.con.xml"),
           "-o", str(net), "--no-turnarounds", "true", "--no-warnings", "true"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return net


def _net(path: Path):
    return sumolib.net.readNet(str(path), withInternal=True)


def test_a_bay_s_roads_and_chains(bay_net) -> None:
    net = _net(bay_net)
    r = find_roads(net, "W1C", "C2N", "E1C", approach_need_m=300.0, opposing_need_m=300.0)
    assert (r.lane_kind, r.follower_turns, r.follower_edge) == ("bay", True, "C2N")
    assert r.follower_link == r.leader_link
    assert r.approach_chain is not None and r.approach_chain.edges == ("W0W1", "W1C")
    assert r.approach_chain.lanes[0] == "W0W1_1"  # the lane that feeds the bay
    assert [c.edges for c in r.opposing_chains] == [("E0E1", "E1C")] * 2
    # Each opposing lane starts on a lane of its own.
    assert len({c.lanes[0] for c in r.opposing_chains}) == len(r.opposing_lanes)
    with pytest.raises(InputError, match=r"network\.follower_movement: .*bay"):
        find_roads(net, "W1C", "C2N", "E1C", "through")
    # Without the needs, no chains (the approach edge alone).
    assert find_roads(net, "W1C", "C2N", "E1C").approach_chain is None


def test_a_shared_lane_follower_may_turn_left_too(junction_net) -> None:
    r = find_roads(_net(junction_net), "W2C", "C2N", "E2C", "left")
    assert (r.lane_kind, r.follower_turns, r.follower_edge) == ("shared", True, "C2N")
    assert find_roads(_net(junction_net), "W2C", "C2N", "E2C").follower_edge == "C2E"


@pytest.fixture(scope="module")
def junction_net(tmp_path_factory) -> Path:
    from leftturn.config import ScenarioSpec
    from leftturn.scenario.network import build_network

    return build_network(ScenarioSpec(), tmp_path_factory.mktemp("t1")).net


@pytest.mark.sumo
def test_the_opposing_red_lasts_through_the_arrow_on_real_sumo(bay_net) -> None:
    """During the leader's protected arrow the opposing through lanes face red until
    their own green: the arrow's rest, its yellow (3 s), the minor road's green (37 s)
    and yellow (3 s). A phase change is not the red's end."""
    from leftturn.experiment.rng import EpisodeRandom
    from leftturn.scenario.build import build_scenario
    from leftturn.sim.backend import SumoBackend

    spec = scenario_on(bay_net, "W1C", "C2N", "E1C")
    files = build_scenario(spec, bay_net.parent / "run", 1, EpisodeRandom.from_seed(1).traffic)
    r = files.roads
    links = (r.leader_link, *r.opposing_links)
    seen = []
    with SumoBackend(files.sumocfg, r.junction, 50.0) as sim:
        while sim.time_s() < 200.0:
            sim.step()
            lead, *opp = sim.signal(r.tls, links)
            if lead.state == "G":
                seen.append((lead.time_to_change_s, [o.state_left_s for o in opp]))
    assert seen
    for left, opp in seen:
        assert opp == pytest.approx([left + 3.0 + 37.0 + 3.0] * 2)


def _leader_signal(spec, folder: Path, until_s: float) -> list:
    """(time, the leader's LinkSignal) every step of ``spec``'s scenario on real SUMO."""
    from leftturn.experiment.rng import EpisodeRandom
    from leftturn.scenario.build import build_scenario
    from leftturn.sim.backend import SumoBackend

    files = build_scenario(spec, folder, 1, EpisodeRandom.from_seed(1).traffic)
    r = files.roads
    readings = []
    with SumoBackend(files.sumocfg, r.junction, 50.0) as sim:
        while sim.time_s() < until_s:
            sim.step()
            (sig,) = sim.signal(r.tls, (r.leader_link,))
            readings.append((sim.time_s(), sig))
    return readings


@pytest.mark.sumo
def test_the_spat_says_when_the_state_the_vehicles_move_by_changes(bay_net) -> None:
    """A fixed program read every step on real SUMO: each reading's time to change is how
    long until the state read (the one the vehicles move by) is the next one, to the step.
    (SUMO's next switch is one step earlier: a red read 0.0 s from its switch still held
    the following move.)"""
    spec = scenario_on(bay_net, "W1C", "C2N", "E1C")
    readings = [
        (t, sig.state, sig.time_to_change_s, sig.next_state)
        for t, sig in _leader_signal(spec, bay_net.parent / "spat", 150.0)
    ]
    changes = [k for k in range(1, len(readings)) if readings[k][1] != readings[k - 1][1]]
    assert len(changes) >= 3
    dt = spec.simulation.step_length_s
    for k in changes:
        t_change = readings[k][0]
        assert readings[k][1] == readings[k - 1][3]  # the next state, as said
        for j in range(k - 5, k):
            t, _, left, _ = readings[j]
            assert t + left == pytest.approx(t_change, abs=1e-6), (t, left, t_change)
        assert readings[k - 1][2] == pytest.approx(dt)


@pytest.mark.sumo
def test_the_spat_says_when_the_greens_end_through_the_phases(bay_net) -> None:
    """The bay's left shows ``g`` for 38 s and 3 s (beside the opposing green, then its
    yellow), then a 6 s arrow ``G``, then yellow: every reading's ``green_ends_s`` is how
    long until the state read is no green at all, to the step (not the next phase change,
    which is still green); at a red, until the next green's end."""
    from leftturn.state import is_green

    spec = scenario_on(bay_net, "W1C", "C2N", "E1C")
    readings = _leader_signal(spec, bay_net.parent / "greens", 200.0)
    ends = [k for k in range(1, len(readings)) if is_green(readings[k - 1][1].state)
            and not is_green(readings[k][1].state)]  # fmt: skip
    assert len(ends) >= 2
    into_green = reds = 0
    for t, sig in readings:
        # The end of the green it shows, or, at a red, of the next one.
        t_end = next((readings[k][0] for k in ends if readings[k][0] > t), None)
        if t_end is None:
            continue  # the green the run ended in
        assert t + sig.green_ends_s == pytest.approx(t_end, abs=1e-6), (t, sig)
        into_green += is_green(sig.state) and is_green(sig.next_state)
        reds += not is_green(sig.state)
    assert into_green > 100 and reds > 100  # the g into g into G stretch, and reds, read


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base2", "situation-aware", "sumo"])
def test_a_left_turn_from_a_bay_on_split_approaches_runs_safe(bay_net, strategy) -> None:
    """Seeds 2 and 3 at 600 veh/h/lane: the corridor starts 300 m before the line, on the
    edge upstream of the split; opposing cars enter upstream of theirs; the follower turns
    left behind the leader; both finish, no collision, PET by the bodies at the margin."""
    spec = scenario_on(bay_net, "W1C", "C2N", "E1C", approach_m=300.0).with_volume(600.0)
    for seed in (2, 3):
        res = run_episode(spec, strategy=strategy, seed=seed)
        s = res.summary
        assert s["completed"] and s["safety_ok"], (seed, s["safety_violation"])
        assert s["collisions"] == 0
        assert s["leader_min_pet_s"] >= spec.safety.pet_margin_s
        traj = res.trajectories
        lead, fol = traj[traj.vid == "leader"], traj[traj.vid == "follower"]
        assert lead["edge"].iloc[0] == "W0W1" and fol["edge"].iloc[0] == "W0W1"
        assert "C2N" in set(fol["edge"])  # the follower turned left too
        assert math.isfinite(s["follower_travel_time_s"])
        assert s["stop_line_route_m"] == pytest.approx(300.0)
        assert set(res.opposing.drop_duplicates("vid")["edge"]) >= {"E0E1"}


@pytest.mark.sumo
def test_a_follower_turning_from_the_bay_yields_to_cars_inside_the_junction(bay_net) -> None:
    """Base #2, 900 veh/h/lane, seed 10: with the right of way of foes already inside the
    junction disregarded (speed mode 41), opposing car opp1_17 hit the follower on its
    turn. Held (mode 25), it waits for them."""
    spec = scenario_on(bay_net, "W1C", "C2N", "E1C", approach_m=300.0).with_volume(900.0)
    s = run_episode(spec, strategy="base2", seed=10).summary
    assert s["completed"] and s["collisions"] == 0, s["safety_violation"]


@pytest.fixture(scope="module")
def signal_upstream_net(tmp_path_factory) -> Path:
    """The bay network with a signal of its own at the opposing approach's split (E1)."""
    d = tmp_path_factory.mktemp("bay_tls")
    nodes = (DATA / "bay.nod.xml").read_text()
    nodes = nodes.replace('<node id="E1" x="90" y="0" type="priority"/>',
                          '<node id="E1" x="90" y="0" type="traffic_light"/>')  # fmt: skip
    assert 'id="E1" x="90" y="0" type="traffic_light"' in nodes
    (d / "n.nod.xml").write_text(nodes)
    net = d / "n.net.xml"
    cmd = [sumo_binary("netconvert"), "-n", str(d / "n.nod.xml"),
           "-e", str(DATA / "bay.edg.xml"), "-x", str(DATA / "bay.con.xml"),
           "-o", str(net), "--no-turnarounds", "true", "--no-warnings", "true"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return net


def test_the_opposing_stream_comes_through_a_signal_upstream(signal_upstream_net) -> None:
    net = _net(signal_upstream_net)
    r = find_roads(net, "W1C", "C2N", "E1C", approach_need_m=300.0, opposing_need_m=300.0)
    for c in r.opposing_chains:
        assert c.edges == ("E0E1", "E1C")
        ahead = dict(zip(c.lanes, c.signals_ahead, strict=True))
        assert ahead[c.lanes[0]] is not None and ahead[c.lanes[0]][0] == "E1"
        assert ahead[c.lanes[-1]] is None  # past E1 the next signal is the study junction's


@pytest.mark.sumo
def test_braking_for_a_signal_upstream_is_no_forced_yield(signal_upstream_net) -> None:
    """Opposing cars stop at E1's red 90 m before the junction: their rows carry E1's
    state, so that braking is the signal's doing, not the leader's."""
    spec = scenario_on(signal_upstream_net, "W1C", "C2N", "E1C", approach_m=70.0)
    res = run_episode(spec.with_volume(600.0), strategy="situation-aware", seed=2)
    s = res.summary
    assert s["completed"] and s["safety_ok"], s["safety_violation"]
    o = res.opposing
    up = o[o["edge"] == "E0E1"].groupby("time_s")["signal"].first()
    past = o[o["edge"] == "E1C"].groupby("time_s")["signal"].first()
    both = up.to_frame("up").join(past.to_frame("past"), how="inner")
    # E1's own program (82 s green, 3 s yellow, 5 s red) is not the junction's.
    assert len(both) > 100 and (both["up"] != both["past"]).any()
    assert s["opposing_forced_yields"] == 0


@pytest.fixture(scope="module")
def close_signal_net(tmp_path_factory) -> Path:
    """The bay network with a signalized crossroads of its own 45 m before the study
    junction on the leader's approach (W1, its cycle shifted by half, so the studied
    vehicles meet its red): the road from it leaves too little room to study."""
    d = tmp_path_factory.mktemp("close_tls")
    nodes = (DATA / "bay.nod.xml").read_text()
    side_nodes = '<node id="W1N" x="-45" y="200"/><node id="W1S" x="-45" y="-200"/>'
    w1 = '<node id="W1" x="-45" y="0" type="traffic_light"/>'
    nodes = nodes.replace('<node id="W1" x="-90" y="0" type="priority"/>', w1 + side_nodes)
    assert 'id="W1" x="-45" y="0" type="traffic_light"' in nodes
    (d / "n.nod.xml").write_text(nodes)
    side = "".join(
        f'<edge id="{a}{b}" from="{a}" to="{b}" numLanes="1" speed="11.11"/>'
        for a, b in (("W1N", "W1"), ("W1", "W1N"), ("W1S", "W1"), ("W1", "W1S"))
    )
    (d / "side.edg.xml").write_text(f"<edges>{side}</edges>")
    net = d / "n.net.xml"
    cmd = [sumo_binary("netconvert"), "-n", str(d / "n.nod.xml"),
           "-e", f"{DATA / 'bay.edg.xml'},{d / 'side.edg.xml'}", "-x", str(DATA / "bay.con.xml"),
           "-o", str(net), "--no-turnarounds", "true", "--no-warnings", "true",
           "--tls.half-offset", "W1"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return net


def _state_at(net, tls_id: str, link: int, t_s: float) -> str:
    """A fixed-time program's state of one link at ``t_s`` (a half-cycle offset: the
    same whichever way SUMO counts it)."""
    (program,) = net.getTLS(tls_id).getPrograms().values()  # read withPrograms
    phases = program.getPhases()
    t = (t_s - float(program.getOffset())) % sum(p.duration for p in phases)
    for p in phases:
        if t < p.duration:
            return p.state[link]
        t -= p.duration
    return phases[-1].state[link]


@pytest.mark.sumo
def test_a_signal_close_upstream_is_driven_through_by_sumo_and_then_handed_over(
    close_signal_net,
) -> None:
    """The road from W1's signal to the stop line is 45 m: too short to study, so the
    approach goes on through W1 (``movements`` says how many signals), SUMO's own driver
    takes the studied vehicles through it, and their controllers take over past it. The
    leader never crosses W1's line on its red (a controller that knows only the study
    junction's signal would), and the turn keeps the envelope."""
    from leftturn.scenario.geometry import read_junction_map
    from leftturn.scenario.movements import movements

    net = sumolib.net.readNet(str(close_signal_net), withInternal=True, withPrograms=True)
    (m,) = [m for m in movements(net) if (m.approach_edge, m.turn_edge) == ("W1C", "C2N")]
    assert m.runnable and m.upstream_signals == 1 and m.approach_length_m > 300.0
    spec = scenario_on(close_signal_net, "W1C", "C2N", "E1C", approach_m=300.0)
    junction = read_junction_map(close_signal_net, spec)
    assert {"W0W1_1"} <= junction.handover_lanes
    assert not any(lane.startswith("W1C") for lane in junction.handover_lanes)
    link = next(
        c.getTLLinkIndex()
        for c in net.getLane("W0W1_1").getOutgoing()
        if c.getToLane().getID() == "W1C_2"
    )
    for strategy, seed in (("base2", 1), ("situation-aware", 2), ("situation-aware", 3)):
        res = run_episode(spec.with_volume(600.0), strategy=strategy, seed=seed)
        s = res.summary
        assert s["completed"] and s["safety_ok"], (strategy, seed, s["safety_violation"])
        lead = res.trajectories[res.trajectories["vid"] == "leader"]
        on = lead["edge"].to_numpy() == "W0W1"
        over = [i for i in range(1, len(lead)) if on[i - 1] and not on[i]]
        assert len(over) == 1
        t_before = float(lead["time_s"].iloc[over[0] - 1])
        assert _state_at(net, "W1", link, t_before) in "gGyY", (strategy, seed, t_before)
        # It met W1's red: it waited at W1's line (not just at its departure).
        w1 = net.getEdge("W0W1").getLength()
        waiting = lead[on & (lead["speed_mps"] < 0.1) & (lead["lane_pos_m"] > w1 - 10.0)]
        assert not waiting.empty, (strategy, seed)
