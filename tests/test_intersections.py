"""Any intersection: the study movement read from a network, the network's own signal
program, the OSM import. Real SUMO on real network files (the generated Table I network,
an OSM crossroads imported by netconvert, a protected-permissive program)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import sumolib
from tests.conftest import cli

from leftturn.config import load_scenario, validate_scenario, with_noise
from leftturn.errors import InputError
from leftturn.experiment.episode import nearby_range_m, run_episode
from leftturn.scenario.build import ensure_network
from leftturn.scenario.roads import find_roads

OSM = Path(__file__).parent / "data" / "crossing.osm"
GREEN = set("gGoO")


@pytest.fixture(scope="module")
def osm_scenario(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("osm")
    proc = cli("scenario", "import-osm", str(OSM), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return out / "scenario.toml"


# -- the movement, from the network ----------------------------------------------------------
@pytest.mark.sumo
def test_roads_of_the_generated_network(spec, network_dir) -> None:
    net = sumolib.net.readNet(str(ensure_network(spec, network_dir).net))
    r = find_roads(net, "W2C", "C2N", "E2C")
    assert (r.junction, r.follower_edge, r.opposing_exit_edge) == ("C", "C2E", "C2W")
    assert r.approach_lane == spec.network.major_lanes - 1  # the inner, shared lane
    assert r.opposing_lanes == (0, 1) and r.tls == "C"
    assert len({r.leader_link, r.follower_link, *r.opposing_links}) == 4


@pytest.mark.sumo
@pytest.mark.parametrize(
    ("edges", "needle"),
    [
        (("nowhere", "C2N", "E2C"), "network.approach_edge"),
        (("W2C", "N2C", "E2C"), "network.turn_edge"),  # does not leave the junction
        (("W2C", "C2S", "E2C"), "network.turn_edge"),  # a right turn, not a left
        (("W2C", "C2N", "C2E"), "network.opposing_edge"),  # leaves, does not arrive
        (("W2C", "C2N", "N2C"), "network.opposing_edge"),  # a side street, not head-on
    ],
)
def test_a_movement_the_study_cannot_run_is_refused(spec, network_dir, edges, needle) -> None:
    net = sumolib.net.readNet(str(ensure_network(spec, network_dir).net))
    with pytest.raises(InputError, match=needle):
        find_roads(net, *edges)


def test_a_net_file_takes_no_generation_fields(tmp_path: Path) -> None:
    net = tmp_path / "my.net.xml"
    net.write_text("<net/>")
    toml = tmp_path / "s.toml"
    toml.write_text('[network]\nnet_file = "my.net.xml"\nlane_width_m = 3.2\n')
    with pytest.raises(InputError, match="lane_width_m is read from net_file"):
        load_scenario(toml)
    toml.write_text('[network]\nnet_file = "my.net.xml"\n')
    spec = load_scenario(toml)
    assert spec.network.net_file == str(net.resolve())  # relative to the TOML
    assert spec.signal.mode == "network" and len(spec.network.net_file_sha256) == 64
    with pytest.raises(InputError, match='signal.mode "network"'):
        validate_scenario({"signal": {"mode": "network"}})
    toml.write_text('[network]\nnet_file = "missing.net.xml"\n')
    with pytest.raises(InputError, match=r"network\.net_file: .*missing\.net\.xml: no such file"):
        load_scenario(toml)


def test_every_range_takes_effect() -> None:
    far = validate_scenario(
        {"sensors": {"front_camera_range_m": 450.0}, "v2i": {"coverage_m": 900.0}}
    )
    assert nearby_range_m(far) >= 900.0
    cam = validate_scenario({"sensors": {"front_camera_range_m": 450.0}})
    assert nearby_range_m(cam) >= cam.network.approach_length_m + 450.0


# -- an OpenStreetMap crossroads -------------------------------------------------------------
@pytest.mark.sumo
def test_import_osm_writes_a_network_and_its_movements(osm_scenario: Path) -> None:
    text = osm_scenario.read_text()
    assert 'net_file = "net.net.xml"' in text and "approach_edge" in text
    assert text.count("left from") == 4  # each arm of the crossroads turns left
    spec = load_scenario(osm_scenario)
    assert spec.network.net_file is not None and spec.signal.mode == "network"


def _safe_on_imported(osm_scenario: Path, strategy: str, seeds: tuple[int, ...]) -> None:
    spec = load_scenario(osm_scenario).with_volume(800)
    for seed in seeds:
        res = run_episode(spec, strategy=strategy, seed=seed)
        s = res.summary
        # Safe whether or not it finds its gap in time (base AVs waiting for 5 s gaps at
        # 800 veh/h/lane on two opposing lanes may not, within the 900 s limit).
        assert s["safety_ok"], (seed, s["safety_violation"])
        assert s["leader_red_entries"] == 0 and s["follower_red_entries"] == 0
        lead = res.trajectories[res.trajectories["vid"] == "leader"]
        assert (lead["speed_mps"] >= 0).all()
        assert lead["route_pos_m"].max() > s["stop_line_route_m"] - 2.0  # it got there
        if strategy == "situation-aware":
            assert s["completed"]


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base1", "base2", "situation-aware"])
def test_the_study_runs_safely_on_an_imported_network(osm_scenario: Path, strategy) -> None:
    """Seed 31 at 800 veh/h/lane: the network's own program (a real cycle, queues at red),
    its geometry, its lane widths and limits."""
    _safe_on_imported(osm_scenario, strategy, (31,))


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["base1", "base2", "situation-aware"])
def test_the_study_runs_safely_on_an_imported_network_over_seeds(
    osm_scenario: Path, strategy
) -> None:
    """The same over 10 seeds (32-41) per strategy."""
    _safe_on_imported(osm_scenario, strategy, tuple(range(32, 42)))


@pytest.mark.sumo
def test_an_edited_network_file_is_refused(tmp_path: Path) -> None:
    proc = cli("scenario", "import-osm", str(OSM), "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    spec = load_scenario(tmp_path / "scenario.toml")
    net = tmp_path / "net.net.xml"
    net.write_text(net.read_text() + "<!-- edited -->\n")
    with pytest.raises(InputError, match="changed since the scenario was loaded"):
        run_episode(spec, strategy="base1", seed=1)


# -- the signal program ----------------------------------------------------------------------
def _crossing_signal(traj: pd.DataFrame, vid: str, stop_line_m: float) -> str:
    rows = traj[traj["vid"] == vid]
    before = rows[rows["route_pos_m"] < stop_line_m]
    return str(before["signal"].iloc[-1])


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base1", "base2", "situation-aware"])
def test_protected_permissive_program_is_obeyed(strategy) -> None:
    """The 64 s cycle brings the leader to the line in the minor road's green (red for
    it): every controller stops at the line on red and crosses on green."""
    spec = load_scenario("protected-permissive").with_volume(800)
    for seed in (41,):
        res = run_episode(spec, strategy=strategy, seed=seed)
        s, traj = res.summary, res.trajectories
        assert s["completed"] and s["safety_ok"], (seed, s["safety_violation"])
        line = s["stop_line_route_m"]
        assert _crossing_signal(traj, "leader", line) in GREEN
        assert _crossing_signal(traj, "follower", line) in GREEN
        lead = traj[traj["vid"] == "leader"]
        red = lead[lead["signal"].isin(["r", "u"])]
        assert not red.empty, "the test meant the leader to meet a red"
        assert (red["route_pos_m"] < line).all()
        # It waited: standing at the line during some of the red.
        assert (red["speed_mps"] < 0.1).any()


def _protected_starts(lead: pd.DataFrame, line: float) -> list[tuple[float, float]]:
    """(start, end) of each protected phase the leader began standing at its stop line."""
    lead = lead.reset_index(drop=True)
    prot = lead["signal"].isin(["G"]).to_numpy()
    out = []
    k = 0
    while k < len(lead):
        if prot[k] and (k == 0 or not prot[k - 1]):
            j = k
            while j + 1 < len(lead) and prot[j + 1]:
                j += 1
            first = lead.iloc[k]
            if first["speed_mps"] < 0.1 and line - first["route_pos_m"] < 3.0:
                out.append((float(first["time_s"]), float(lead.iloc[j]["time_s"])))
            k = j + 1
        else:
            k += 1
    return out


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base1", "base2", "situation-aware"])
def test_a_leader_waiting_at_its_line_takes_the_protected_arrow(strategy) -> None:
    """Opposing traffic faces red through the protected phase: a moving opposing vehicle
    that can still stop for it is predicted to wait at its line (safety.red_stop_decel_mps2),
    so a leader standing at its stop line when the arrow comes on crosses during it, and
    safely. Seeds 1201-1212 at 600 veh/h/lane; with constant-speed predictions through the
    red (red_stop_decel_mps2 = 0) the CAV lets the arrow pass in some of them."""
    _takes_the_arrow(load_scenario("protected-permissive").with_volume(600), strategy)


@pytest.mark.sumo
@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["base1", "base2", "situation-aware"])
def test_the_arrow_is_taken_with_noisy_sensors_too(strategy) -> None:
    """The same under the realistic noise preset: the queue held by its red is predicted
    from observations moved by their error, not widened by the error over a standing
    car's speed (which kept every leader from every arrow), and a car seen a little past
    its line while its track still lags its braking stands at it (the CAV let the arrow
    pass on seed 1208 without that). Seeds 1201-1212, 600 veh/h/lane."""
    spec = with_noise(load_scenario("protected-permissive"), "realistic").with_volume(600)
    _takes_the_arrow(spec, strategy)


def _takes_the_arrow(spec, strategy: str) -> None:
    waited = 0
    for seed in range(1201, 1213):
        res = run_episode(spec, strategy=strategy, seed=seed)
        s, traj = res.summary, res.trajectories
        assert s["completed"] and s["safety_ok"], (seed, s["safety_violation"])
        line = s["stop_line_route_m"]
        lead = traj[traj["vid"] == "leader"]
        for start, end in _protected_starts(lead, line):
            waited += 1
            during = lead[(lead["time_s"] >= start) & (lead["time_s"] <= end)]
            assert (during["route_pos_m"] > line).any(), (seed, start)
    assert waited > 0, "the test meant some leader to wait at its line for the arrow"


@pytest.mark.sumo
def test_run_json_reports_signal_metrics() -> None:
    proc = cli("run", "--spec", "protected-permissive", "--volume", "600", "--seed", "3",
               "--strategy", "situation-aware", "--json")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s["leader_red_entries"] == 0 and s["stop_line_route_m"] == 337.0


@pytest.mark.sumo
def test_a_refused_import_leaves_an_earlier_one_as_it_was(tmp_path: Path) -> None:
    """An extract with no left turn the study can run, imported over an earlier import:
    refused, and the earlier network and template are byte-identical (it used to
    overwrite net.net.xml and keep the old template, which then named missing edges)."""
    out = tmp_path / "city"
    assert cli("scenario", "import-osm", str(OSM), "--out", str(out)).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    bare = tmp_path / "road.osm"
    bare.write_text(
        '<?xml version="1.0"?><osm version="0.6">'
        '<node id="1" lat="52.0" lon="13.0"/><node id="2" lat="52.0" lon="13.01"/>'
        '<way id="10"><nd ref="1"/><nd ref="2"/><tag k="highway" v="primary"/></way></osm>'
    )
    proc = cli("scenario", "import-osm", str(bare), "--out", str(out))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
