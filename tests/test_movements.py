"""``leftturn scenario movements``: every left turn at a network's signalized junctions,
runnable or not and why, on the generated Table I network and on a real network shipped in
SUMO's own package (the RiLSA guideline junction: every left turn has a bay)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tests.conftest import cli

from leftturn.config import load_scenario
from leftturn.scenario.build import ensure_network
from leftturn.scenario.tools import sumo_home

RILSA = Path("tools/sumolib/scenario/scenarios/RiLSA1/rilsa1.net.xml")


@pytest.mark.sumo
def test_the_table_i_left_turns_are_listed_and_written(spec, network_dir, tmp_path) -> None:
    net = ensure_network(spec, network_dir).net
    proc = cli("scenario", "movements", str(net), "--json", "--out", str(tmp_path / "s"))
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    keys = {"approach_edge", "turn_edge", "opposing_edge", "lane", "approach_length_m",
            "signalized", "runnable", "reason"}  # fmt: skip
    assert all(keys <= set(r) for r in rows)
    study = next(r for r in rows if (r["approach_edge"], r["turn_edge"]) == ("W2C", "C2N"))
    assert study["opposing_edge"] == "E2C" and study["lane"] == "shared"
    assert study["runnable"] and study["reason"] is None and study["approach_length_m"] > 300
    # The minor approaches' left turns share one lane too, but have no room (or no
    # through movement on the opposing side): each says why in one line.
    for r in rows:
        assert r["runnable"] == (r["reason"] is None)
        assert r["reason"] is None or "\n" not in r["reason"]
    written = sorted((tmp_path / "s").glob("*.toml"))
    assert len(written) == sum(r["runnable"] for r in rows)
    loaded = [load_scenario(p).network for p in written]
    assert ("W2C", "C2N", "E2C") in {
        (n.approach_edge, n.turn_edge, n.opposing_edge) for n in loaded
    }


@pytest.mark.sumo
def test_a_turn_bay_is_listed_as_runnable() -> None:
    """SUMO's guideline junction (RiLSA): every left turn has a bay of its own."""
    proc = cli("scenario", "movements", str(sumo_home() / RILSA), "--json")
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(rows) == 4
    for r in rows:
        assert r["lane"] == "bay" and r["signalized"] and r["runnable"], r["reason"]


def test_a_file_that_is_not_a_network_is_refused_in_one_line(tmp_path) -> None:
    bad = tmp_path / "x.net.xml"
    bad.write_text("not xml")
    for path in (bad, tmp_path / "missing.net.xml"):
        proc = cli("scenario", "movements", str(path))
        assert proc.returncode == 2
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


INGOLSTADT = Path("tools/game/fkk_in/ingolstadt.net.xml.gz")


@pytest.mark.sumo
def test_a_left_turn_green_beside_the_opposing_green_is_refused_for_a_turning_follower():
    """SUMO's Ingolstadt game network gives the left turn of junction gneJ21 the signal
    index of its through movement, green beside the opposing through's green. SUMO's
    drivers then take the turn as priority, and a follower turning behind the leader was
    hit on 1 of 16 re-run episodes: the movement is listed, not runnable, with why."""
    from leftturn.scenario.movements import movements, read_net

    found = movements(read_net(sumo_home() / INGOLSTADT))
    m = next(m for m in found if m.approach_edge == "737320747#4.146")
    assert m.lane == "bay" and not m.runnable
    assert "protected green while the opposing through is green" in m.reason


BRAUNSCHWEIG = Path("tools/game/fokr_bs_demo/fokr_bs.net.xml.gz")


@pytest.mark.sumo
def test_a_chain_over_a_lane_split_keeps_the_studied_vehicles_on_their_chain(tmp_path):
    """SUMO's Braunschweig game network: the approach to junction 38 (edge -2.10) has two
    left-turn lanes, and the one lane upstream (-2_6) splits into both. With lane changes
    off, SUMO's driver took the right-hand one (6) while the envelope was built on the
    innermost (7): its areas lay 6 m off the truth, and the CAV kept 0.84 s of PET. Each
    studied and opposing vehicle is now told the lane it ends on: the recorded leader
    drives the lane the junction map was built for, and every opposing vehicle in the
    junction is on one of the mapped opposing lanes' paths."""
    from tests.conftest import scenario_on

    from leftturn.experiment.episode import run_episode
    from leftturn.scenario.geometry import read_junction_map

    net = sumo_home() / BRAUNSCHWEIG
    spec = scenario_on(net, "-2.10", "1", "-3.22", approach_m=196.7).with_volume(300.0)
    junction = read_junction_map(net, spec)
    assert junction.approach_lane_index == 7  # the innermost of the two left lanes
    r = run_episode(spec, strategy="sumo", seed=5, network_dir=tmp_path)
    lead = r.trajectories[r.trajectories["vid"] == "leader"]
    assert set(lead.loc[lead["edge"] == "-2.10", "lane"]) == {7}
    assert set(lead.loc[lead["edge"] == "1", "lane"]) == {4}
    on_exit = r.opposing[r.opposing["edge"] == "2"]
    assert not on_exit.empty and set(on_exit["lane"]) <= {3, 4}


@pytest.mark.sumo
def test_an_opposing_row_records_the_signal_of_the_lane_whose_path_it_is_on(tmp_path):
    """Lane indices change along a chain: on the Braunschweig approach -1.23 the opposing
    through lanes are 5 and 6, and the node upstream (J4, unsignalized) has internal
    lanes 3 and 4. A row there recorded the signal of the opposing lane with its own index
    (none: green by default), so a car braking for its red through that node counted as
    forced to yield. Every opposing row on the chains now records its own lane's signal:
    the same as on the opposing edge itself at that moment."""
    from tests.conftest import scenario_on

    from leftturn.experiment.episode import run_episode
    from leftturn.scenario.geometry import read_junction_map

    net = sumo_home() / BRAUNSCHWEIG
    spec = scenario_on(net, "-5.5", "2", "-1.23", approach_m=146.6).with_volume(600.0)
    junction = read_junction_map(net, spec)
    assert junction.roads.opposing_lanes == (5, 6)
    assert junction.opposing_lane_at(":J4_0", 4) == 6
    assert junction.opposing_lane_at(":J4_0", 3) == 5
    assert junction.opposing_lane_at("-1.23", 5) == 5
    assert junction.opposing_lane_at("-5.5", 0) is None
    r = run_episode(spec, strategy="sumo", seed=3, network_dir=tmp_path)
    o = r.opposing
    on_edge = o[o["edge"] == "-1.23"].groupby(["time_s", "lane"])["signal"].first()
    upstream = o[o["edge"] == ":J4_0"]
    assert not upstream.empty
    checked = 0
    for t, lane, sig in upstream[["time_s", "lane", "signal"]].itertuples(index=False):
        key = (t, junction.opposing_lane_at(":J4_0", int(lane)))
        if key in on_edge.index:
            assert sig == on_edge[key]
            checked += 1
    assert checked > 0


HIKING = Path("tools/game/hiking/hiking.net.xml")


@pytest.mark.sumo
def test_a_sumo_driver_waits_clear_of_the_opposing_lane_where_its_waiting_point_is_not(
    tmp_path, spec, network_dir
):
    """SUMO's hiking game network: the left turn WC -> CN waits for the opposing stream at
    the end of its first internal lane, where a waiting car's corner lies in the opposing
    lane's path; SUMO's drivers do not see it there, and with SUMO's own driver leading 3
    to 9 collisions an episode followed. A SUMO-driven turner now waits the set-back short
    of it (jmStoplineGapMinor; the follower too where it turns from a bay): its recorded
    body where it stands is clear of every opposing body. On the paper's right-angle
    junction there is nothing to set back."""
    import numpy as np
    import shapely
    from tests.conftest import scenario_on

    from leftturn.experiment.episode import run_episode
    from leftturn.metrics.bodies import corners
    from leftturn.scenario import geometry as G
    from leftturn.scenario.build import ensure_network
    from leftturn.scenario.roads import load_net

    car = (spec.vehicle.length_m, spec.vehicle.width_m)
    paper = ensure_network(spec, network_dir)
    junction = G.read_junction_map(paper.net, spec)
    assert G.waiting_setback_m(load_net(paper.net), junction.roads, *car) == 0.0

    net_file = sumo_home() / HIKING
    case = scenario_on(net_file, "WC", "CN", "EC", approach_m=76.1).with_volume(600.0)
    net = load_net(net_file)
    roads = G.read_junction_map(net_file, case).roads
    setback = G.waiting_setback_m(net, roads, *car)
    assert setback > G.WAITING_CLEARANCE_M  # its waiting point overlaps
    r = run_episode(case, strategy="sumo", seed=8101, out_dir=tmp_path / "run")
    routes = (tmp_path / "run" / "routes.rou.xml").read_text()
    types = {line.split('"')[1]: line for line in routes.splitlines() if "<vType" in line}
    assert f'jmStoplineGapMinor="{setback:.2f}"' in types["leader"]
    assert "jmStoplineGapMinor" not in types["follower"]  # it goes straight on
    via = G._via_chain(net, f"{roads.approach_edge}_{roads.approach_lane}", roads.turn_edge)
    lead = r.trajectories[r.trajectories["vid"] == "leader"]
    standing = lead[(lead["edge"] == via[0].rsplit("_", 1)[0]) & (lead["speed_mps"] < 0.01)]
    assert not standing.empty  # it did wait inside the junction
    assert standing["lane_pos_m"].max() <= net.getLane(via[0]).getLength() - setback + 0.05
    x, y, a = (standing[c].to_numpy() for c in ("x_m", "y_m", "angle_deg"))
    bodies = shapely.polygons(corners(x, y, a, *car))
    for lane in roads.opposing_lanes:
        start = f"{roads.opposing_edge}_{lane}"
        path = G._shape(net, [start, *G._via_chain(net, start, roads.opposing_exit_edge)])
        s = np.arange(net.getLane(start).getLength(), G.polyline_length(path), 0.25)
        foes = shapely.union_all(G._bodies_along(path, s, *car))
        assert shapely.area(shapely.intersection(bodies, foes)).max() < 1e-6


def test_where_a_turn_crosses_an_opposing_lane_before_sumos_waiting_point(spec, network_dir):
    """The distance before SUMO's waiting point at which a turner's body first touches an
    opposing body: none on the paper's right-angle junction; on SUMO's hiking network,
    whose waiting point itself touches, it is where the set-back starts from (the set-back
    less its clearance, to the 5 cm grid)."""
    from tests.conftest import scenario_on

    from leftturn.scenario import geometry as G
    from leftturn.scenario.build import ensure_network
    from leftturn.scenario.roads import load_net

    car = (spec.vehicle.length_m, spec.vehicle.width_m)
    paper = ensure_network(spec, network_dir)
    roads = G.read_junction_map(paper.net, spec).roads
    assert G.crossing_before_waiting_m(load_net(paper.net), roads, *car) == 0.0
    net_file = sumo_home() / HIKING
    case = scenario_on(net_file, "WC", "CN", "EC", approach_m=76.1)
    net = load_net(net_file)
    roads = G.read_junction_map(net_file, case).roads
    crossing = G.crossing_before_waiting_m(net, roads, *car)
    setback = G.waiting_setback_m(net, roads, *car)
    assert crossing > 0.0
    assert crossing == pytest.approx(setback - G.WAITING_CLEARANCE_M, abs=0.05 + 1e-9)
