"""The opposing movements' SPaT: a standing opposing queue facing red is held until its
change. Known answers, and, on real SUMO, a split-phase program (each major approach in
its own phase, the left turn a permissive ``g`` while the opposing approach faces red),
where a leader predicting the standing queue to pull away at any moment never turns."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path
from xml.sax.saxutils import quoteattr

import pytest
from tests.conftest import scenario_on

from leftturn.config import ScenarioSpec
from leftturn.experiment.episode import run_episode
from leftturn.planning.conflicts import QueueStart
from leftturn.planning.gaps import queue_under, red_hold_s
from leftturn.scenario.network import connections, write_plain_files
from leftturn.scenario.tools import sumo_binary
from leftturn.state import LinkSignal

QUEUE = QueueStart(5.0, 2.6, 15.0, stop_decel_mps2=3.0)


def test_red_hold_known_answers() -> None:
    red = [LinkSignal("r", 12.0, "G"), LinkSignal("r", 7.5, "G")]
    assert red_hold_s(red) == 7.5  # until the first of them changes
    assert red_hold_s([LinkSignal("u", 1.0, "G")]) == 1.0  # red-yellow: still waiting
    assert red_hold_s([LinkSignal("r", 12.0, "G"), LinkSignal("g", 5.0, "y")]) == 0.0
    assert red_hold_s([LinkSignal("y", 2.0, "r")]) == 0.0  # yellow: they may still go
    assert red_hold_s([]) == 0.0


def test_queue_under_takes_the_longer_of_the_arrow_and_the_opposing_red() -> None:
    assert queue_under(QUEUE, "g", 30.0) is QUEUE  # permissive, no SPaT: may go any time
    held = queue_under(QUEUE, "g", 30.0, [LinkSignal("r", 9.0, "G")])
    assert held.not_before_s == 9.0 and held.holds_moving
    arrow = queue_under(QUEUE, "G", 6.0, [LinkSignal("r", 9.0, "G")])
    assert arrow.not_before_s == 9.0
    assert queue_under(QUEUE, "G", 6.0).not_before_s == 6.0
    assert queue_under(None, "G", 6.0) is None
    assert queue_under(QUEUE, "g", 30.0, [LinkSignal("G", 9.0, "y")]) is QUEUE
    # A "G" beside an opposing green (a left turn on its through movement's signal index)
    # is no protected arrow: the opposing queue may go at any moment.
    assert queue_under(QUEUE, "G", 6.0, [LinkSignal("G", 30.0, "y")]) is QUEUE
    assert (
        queue_under(QUEUE, "G", 6.0, [LinkSignal("r", 9.0, "G"), LinkSignal("g", 5.0, "y")])
        is QUEUE
    )


def _split_phase_net(directory: Path) -> Path:
    """The Table I network under a split-phase program: the study approach alone (its
    left a permissive ``g``: netconvert's guess where a foe is ever green), then the
    opposing approach alone, then the minor road, each 20 s with 3 s of yellow."""
    spec = ScenarioSpec()
    files = write_plain_files(spec, directory)
    conns = connections(spec)

    def state(green_from: set[str], yellow: bool = False) -> str:
        out = []
        for c in conns:
            if c.from_edge not in green_from:
                out.append("r")
            elif yellow:
                out.append("y")
            else:
                out.append("g" if c.direction == "l" else "G")
        return "".join(out)

    phases = []
    for group in ({"W2C"}, {"E2C"}, {"N2C", "S2C"}):
        phases += [(20, state(group)), (3, state(group, yellow=True))]
    tll = ["<tlLogics>", '    <tlLogic id="C" type="static" programID="0" offset="0">']
    tll += [f'        <phase duration="{d}" state={quoteattr(s)}/>' for d, s in phases]
    tll += ["    </tlLogic>", "</tlLogics>"]
    files.tllogic.write_text("\n".join(tll) + "\n")
    net = directory / "split.net.xml"
    cmd = [sumo_binary("netconvert"), "--node-files", str(files.nodes), "--edge-files",
           str(files.edges), "--connection-files", str(files.connections),
           "--tllogic-files", str(files.tllogic), "--output-file", str(net),
           "--no-turnarounds", "true", "--offset.disable-normalization", "true",
           "--no-warnings", "true"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return net


@pytest.fixture(scope="module")
def split_spec(tmp_path_factory) -> ScenarioSpec:
    net = _split_phase_net(tmp_path_factory.mktemp("split"))
    return scenario_on(net, simulation={"time_limit_s": 300.0})


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base1", "base2", "situation-aware"])
def test_a_permissive_left_facing_an_opposing_red_turns(split_spec, network_dir, strategy):
    """Seeds 1101-1103 at 800 veh/h/lane: the opposing queue stands at its red through
    the leader's whole green, so the leader turns in that green, within one cycle of
    69 s, safely. Predicting the queue to pull away at any moment (no SPaT), it never
    turns: every episode reaches the time limit."""
    for seed in (1101, 1102, 1103):
        s = run_episode(
            split_spec.with_volume(800.0), strategy=strategy, seed=seed, network_dir=network_dir
        ).summary
        assert s["completed"], (strategy, seed)
        assert s["safety_ok"], (strategy, seed, s["safety_violation"])
        assert s["leader_waiting_time_s"] < 69.0, (strategy, seed)
        assert not math.isnan(s["leader_travel_time_s"])


def test_an_unseen_vehicle_at_a_held_red_crosses_its_line_at_the_change(hand_junction):
    """Beyond what is seen (here 95 m out, where the approach begins) a vehicle may come at
    the top speed; facing a red it can still stop for, it crosses its line at the change."""
    from leftturn.planning.gaps import predicted_occupations

    buf = (1.8, 0.6)
    c = hand_junction.conflict(1)
    free = predicted_occupations(
        [], 10.0, hand_junction, *buf, coverage_m=95.0, max_speed_mps=16.0, queue=QUEUE
    )
    assert min(free[c.opposing_lane]).start_s == pytest.approx(
        10.0 + (95.0 + c.opposing_in_m - 1.8) / 16.0
    )
    held = predicted_occupations(
        [], 10.0, hand_junction, *buf, coverage_m=95.0, max_speed_mps=16.0, queue=QUEUE.held(20.0)
    )
    assert min(held[c.opposing_lane]).start_s == pytest.approx(
        10.0 + 20.0 + (c.opposing_in_m - 1.8) / 16.0
    )
    # 40 m out at 16 m/s it cannot stop at 3 m/s^2 (needs 42.7 m): the red does not hold it.
    near = predicted_occupations(
        [], 10.0, hand_junction, *buf, coverage_m=40.0, max_speed_mps=16.0, queue=QUEUE.held(20.0)
    )
    assert min(near[c.opposing_lane]).start_s == pytest.approx(
        10.0 + (40.0 + c.opposing_in_m - 1.8) / 16.0
    )


# -- entering the junction to wait for the end of a permissive green -----------------------


def test_may_enter_to_wait_known_answers() -> None:
    from leftturn.state import ALWAYS_PERMISSIVE, may_enter_to_wait

    ends = LinkSignal("g", 8.0, "y", foes=(LinkSignal("G", 8.0, "y"),))
    assert may_enter_to_wait(ends)
    assert not may_enter_to_wait(ALWAYS_PERMISSIVE)  # the paper's endless green
    assert not may_enter_to_wait(ends._replace(state="G"))  # protected: no waiting inside
    assert not may_enter_to_wait(ends._replace(state="r"))
    longer = ends._replace(foes=(LinkSignal("G", 20.0, "y"),))
    assert not may_enter_to_wait(longer)  # the opposing stream would still run after it
    assert may_enter_to_wait(ends._replace(foes=(LinkSignal("r", 30.0, "G"),)))
    # An actuated green past its minimum reads "now" every step: a yellow still follows.
    assert may_enter_to_wait(LinkSignal("g", 0.0, "y", foes=(LinkSignal("G", 0.0, "y"),)))
    assert not may_enter_to_wait(LinkSignal("g", 0.5, "r"))


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base2", "situation-aware"])
def test_entering_to_wait_turns_at_the_end_of_a_saturated_green(strategy, network_dir):
    """A two-phase cycle of 20 s greens at 1000 veh/h/lane: the opposing queue runs through
    every green and no gap opens. Waiting inside the junction, the turner goes when the
    opposing stream stops at its red (safe by the bodies, no red entry); waiting at its
    stop line, it never goes."""
    out = {}
    for etw in (True, False):
        spec = ScenarioSpec.model_validate(
            {
                "signal": {"mode": "fixed", "major_green_s": 20.0, "minor_green_s": 20.0},
                "cav": {"enter_to_wait": etw},
                "base_av": {"enter_to_wait": etw},
                "simulation": {"time_limit_s": 200.0},
                "demand": {"duration_s": 400.0},
            }
        ).with_volume(1000)
        out[etw] = run_episode(spec, strategy, "aggressive", 3, network_dir=network_dir).summary
    inside, outside = out[True], out[False]
    assert inside["completed"] and inside["safety_ok"], inside["safety_violation"]
    assert inside["leader_entered_to_wait"] >= 1 and inside["leader_red_entries"] == 0
    assert inside["leader_min_pet_s"] >= ScenarioSpec().safety.pet_margin_s
    assert not outside["completed"] and outside["leader_entered_to_wait"] == 0


def test_the_green_runs_through_a_program_known_answers() -> None:
    """Which phases a movement's green end is reckoned through (pure logic on a program
    of four phases): a ``g`` into its arrow, a red into the next green, a movement that
    is never green (NaN), and a green without end."""
    from leftturn.sim.backend import SumoBackend

    b = object.__new__(SumoBackend)  # the program's arithmetic alone, no SUMO
    b._programs = {"J": ["gr", "Gr", "yr", "rr"], "K": ["G", "g"]}
    b._durations = {"J": [10.0, 5.0, 3.0, 20.0], "K": [1.0, 2.0]}
    b._green_runs = {}
    assert b._green_run("J", 0, 0, "g") == (5.0,)  # the g, then the 5 s arrow
    assert b._green_run("J", 3, 0, "r") == (10.0, 5.0)  # at its red: the next g and G
    assert b._green_run("J", 2, 0, "y") == (20.0, 10.0, 5.0)
    assert b._through(4.0, b._green_run("J", 0, 0, "g")) == 9.0
    assert math.isnan(b._through(4.0, b._green_run("J", 0, 1, "r")))  # never green
    assert b._through(4.0, b._green_run("K", 0, 0, "G")) == math.inf  # never ends
