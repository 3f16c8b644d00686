"""People on the crosswalks (``[pedestrians]``): the network's crosswalks and walk signals,
the demand, the envelope's prediction of a person (known answers and a property), the truth
metrics on hand-made traces, and real SUMO episodes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.config import PedestrianSpec, load_scenario, validate_scenario
from leftturn.metrics import bodies
from leftturn.metrics import pedestrians as pm
from leftturn.planning.crosswalk import PERSON_RADIUS_M, PersonEnvelope, occupations
from leftturn.scenario.geometry import CrosswalkArea
from leftturn.state import CrosswalkSignal, PersonSighting

PEOPLE = {"pedestrians": {"volume_pph": 600.0}}

# A crosswalk along +x from the origin, 8 m long and 4 m wide; the turn's body covers 2-4 m.
CW = CrosswalkArea(-1, ":C_c0", 10.0, 14.0, (0.0, 0.0), (1.0, 0.0), 8.0, 4.0, (2.0, 4.0))
SPEC = PedestrianSpec(volume_pph=600.0)
ENV = PersonEnvelope(SPEC, vehicle_margin_s=1.0)


def _person(u: float, w: float = 0.0, speed: float = 1.0, east: bool = True, on: bool = True):
    # Heading in navigational degrees: 90 east (+x), 270 west.
    return PersonSighting("p", u, w, speed, 90.0 if east else 270.0, ":C_c0" if on else None)


def test_a_walking_person_occupies_the_band_from_near_to_far_side_widened() -> None:
    """Known answer: at u = 0 walking east at 1 m/s, the band 2-4 m (plus 0.35 m of body):
    in from 1.65 m at 1.3 m/s (its speed plus 0.3), out past 4.35 m at 0.7 m/s; each side
    widened by the pedestrians' margin over the vehicles' (2 - 1 s)."""
    (iv,) = occupations([_person(0.0)], (CW,), 100.0, ENV, unseen=False)[-1]
    r = PERSON_RADIUS_M
    assert iv.start_s == pytest.approx(100.0 + (2.0 - r) / 1.3 - 1.0)
    assert iv.end_s == pytest.approx(100.0 + (4.0 + r) / 0.7 + 1.0)


def test_one_walking_away_past_the_band_is_not_in_the_way() -> None:
    assert occupations([_person(6.0)], (CW,), 0.0, ENV, unseen=False)[-1] == []
    # Walking west from 6 m it comes back over the band.
    assert occupations([_person(6.0, east=False)], (CW,), 0.0, ENV, unseen=False)[-1]


def test_one_heading_away_counts_only_off_the_band() -> None:
    """Beside the crosswalk, heading away from the band's centre: dropped only where it is
    off the band, body and position error included. A base AV's noisy camera placed a
    person stepping onto the crosswalk just off its centre line, heading "away", and the
    car went into it."""
    noisy = PersonEnvelope(SPEC, 1.0, position_std_m=1.0, sigmas=3.0)
    # 1 m off the crosswalk's side, walking south-west, away from the centre (3, 0):
    off = PersonSighting("p", 4.5, -3.0, 1.3, 200.0, None)
    assert occupations([off], (CW,), 0.0, ENV, unseen=False)[-1] == []
    # Within the position error of the band it is in the way, whatever its heading says.
    (iv,) = occupations([off], (CW,), 0.0, noisy, unseen=False)[-1]
    assert math.isinf(iv.end_s)


def test_one_walking_across_the_way_to_the_band_may_turn_onto_it() -> None:
    """Beside the crosswalk, 1 m before its start, walking south across the way to the
    band's centre (92 degrees off it, as a person rounding a walking area's corner): it may
    turn onto the crossing, so it is in the way; heading 146 degrees off it, it is not."""
    across = PersonSighting("p", -1.0, 0.3, 1.2, 186.0, None)
    (iv,) = occupations([across], (CW,), 0.0, ENV, unseen=False)[-1]
    assert math.isinf(iv.end_s)
    away = PersonSighting("p", -1.0, 0.3, 1.2, 240.0, None)
    assert occupations([away], (CW,), 0.0, ENV, unseen=False)[-1] == []


def test_one_read_walking_within_the_speed_error_may_be_standing() -> None:
    """A camera 0.5 m/s off (3 sigmas): a person read at 1.0 m/s on the crosswalk may be
    standing on it, in the way until seen clearly walking; read at 2.0 m/s it walks."""
    camera = PersonEnvelope(SPEC, 1.0, speed_std_mps=0.5, sigmas=3.0)
    (iv,) = occupations([_person(3.0, speed=1.0)], (CW,), 0.0, camera, unseen=False)[-1]
    assert math.isinf(iv.end_s)
    (iv,) = occupations([_person(3.0, speed=2.0)], (CW,), 0.0, camera, unseen=False)[-1]
    assert not math.isinf(iv.end_s)


def test_a_person_at_the_kerb_may_step_off_at_any_moment() -> None:
    """Standing beside the crosswalk (at its start, 2 m from the band's body-widened side):
    in from the fastest walk over that, and in the way until seen walking."""
    (iv,) = occupations([_person(-0.5, speed=0.0, on=False)], (CW,), 0.0, ENV, unseen=False)[-1]
    to_band = 2.0 - PERSON_RADIUS_M + 0.5
    assert iv.start_s == pytest.approx(to_band / SPEC.walk_speed_max_mps - 1.0)
    assert math.isinf(iv.end_s)


def test_at_its_red_a_person_waits_for_the_green() -> None:
    red = {":C_c0": CrosswalkSignal(False, 12.0)}
    (iv,) = occupations([_person(-0.5, speed=0.0, on=False)], (CW,), 0.0, ENV, red, False)[-1]
    assert iv.start_s == pytest.approx(12.0 + (2.0 - PERSON_RADIUS_M + 0.5) / 2.0 - 1.0)
    # One already on the crosswalk walks on whatever the signal.
    (iv,) = occupations([_person(0.0)], (CW,), 0.0, ENV, red, False)[-1]
    assert iv.start_s < 12.0


def test_late_starters_may_step_off_on_a_walk_just_ended() -> None:
    """With late starters (``late_share``), a person at the kerb whose walk ended less than
    ``late_window_s`` ago may step off at once; after the window it waits for the green;
    without late starters it always does."""
    late = PersonEnvelope(PedestrianSpec(volume_pph=600.0, late_share=0.1), 1.0)
    kerb = [_person(-0.5, speed=0.0, on=False)]
    to_band = (2.0 - PERSON_RADIUS_M + 0.5) / SPEC.walk_speed_max_mps
    just = {":C_c0": CrosswalkSignal(False, 30.0, 2.0)}
    (iv,) = occupations(kerb, (CW,), 0.0, late, just, False)[-1]
    assert iv.start_s == pytest.approx(to_band - 1.0)
    (iv,) = occupations(kerb, (CW,), 0.0, ENV, just, False)[-1]
    assert iv.start_s == pytest.approx(30.0 + to_band - 1.0)
    long_ago = {":C_c0": CrosswalkSignal(False, 30.0, 6.0)}
    (iv,) = occupations(kerb, (CW,), 0.0, late, long_ago, False)[-1]
    assert iv.start_s == pytest.approx(30.0 + to_band - 1.0)


def test_late_starters_are_drawn_after_everybody_else() -> None:
    """The late coins come last from the people's generator: a seed's people (times,
    directions, speeds) are the same whatever ``late_share``; about that share of them
    starts late (seed 3, 1200 people/h over the warm-up and time limit: 289 people)."""
    from leftturn.scenario.pedestrians import LATE_TYPE, Crosswalk, pedestrian_stream, person_lines

    walked = (Crosswalk(":C_c0", ("C2N", "N2C"), True),)
    spec = validate_scenario({"pedestrians": {"volume_pph": 1200.0}})
    late_spec = validate_scenario({"pedestrians": {"volume_pph": 1200.0, "late_share": 0.3}})
    on_time = pedestrian_stream(spec, np.random.default_rng(3), walked)
    late = pedestrian_stream(late_spec, np.random.default_rng(3), walked)
    assert len(on_time) > 250
    assert [replace(p, late=False) for p in late] == on_time
    share = np.mean([p.late for p in late])
    assert 0.2 < share < 0.4  # 3 sigmas of a share of 0.3 over 289 people: 0.08
    assert not any(p.late for p in on_time)
    # Without late starters the scenario's identity is the one it had before they existed.
    assert "late_share" not in spec.model_dump()["pedestrians"]
    assert late_spec.model_dump()["pedestrians"]["late_share"] == 0.3

    class _Net:  # the two side roads' sidewalk ends, as sumolib gives them
        def getEdge(self, _):
            class _E:
                def getLength(self):
                    return 50.0

                def getToNode(self):
                    class _N:
                        def getID(self):
                            return "C"

                    return _N()

            return _E()

    lines = person_lines(_Net(), "C", walked, late[:20], 5.0)  # type: ignore[arg-type]
    assert lines[0][1].strip() == (
        f'<vType id="{LATE_TYPE}" vClass="pedestrian" jmDriveAfterRedTime="5.00"/>'
    )
    typed = [xml for _, xml in lines[1:] if f'type="{LATE_TYPE}"' in xml]
    assert len(typed) == sum(p.late for p in late[:20])


def test_a_person_standing_on_a_swept_walking_area_is_in_the_way() -> None:
    """A walking area the turn sweeps (a corner, a refuge island): a person standing on it
    is in the way at once, until it leaves, and one walking over it is not read as
    walking along the area's axis (it is no crosswalk). On a Bad Hersfeld import a person
    waited at its red on the island between two crossings, in the turn's path: the
    envelope had them waiting out of the way, and the CAV hit them. (A walking area has
    no walk signal of its own: nobody waits for one there.)"""
    island = CrosswalkArea(-3, ":J_w6", 25.0, 28.0, (0.0, 0.0), (1.0, 0.0), 3.0, 1.0,
                           (0.0, 3.0), walking_area=True)  # fmt: skip
    standing = PersonSighting("p", 1.5, 0.0, 0.0, 0.0, ":J_w6")
    (iv,) = occupations([standing], (island,), 10.0, ENV, None, False)[-3]
    assert iv.start_s == pytest.approx(10.0 - 1.0) and math.isinf(iv.end_s)
    walking = standing._replace(speed_mps=1.3, angle_deg=90.0)
    (iv,) = occupations([walking], (island,), 10.0, ENV, None, False)[-3]
    assert math.isinf(iv.end_s)


def test_someone_may_come_from_beyond_the_sensing_range() -> None:
    (iv,) = occupations([], (CW,), 5.0, ENV, unseen=True)[-1]
    assert iv.start_s == pytest.approx(5.0 + SPEC.sensing_range_m / SPEC.walk_speed_max_mps - 1.0)
    assert math.isinf(iv.end_s)
    assert occupations([], (CW,), 5.0, ENV, unseen=False)[-1] == []


@settings(max_examples=200, deadline=None)
@given(
    u0=st.floats(-3.0, 1.5),
    seen=st.floats(0.7, 2.0),
    change=st.floats(-0.3, 0.3),
)
def test_the_true_crossing_lies_inside_the_prediction(u0, seen, change) -> None:
    """A person seen walking east at ``seen`` m/s that then walks on at any speed within
    ``speed_change_mps`` of it (at least the slowest walk) is on the band, body and all,
    only within the predicted occupation less its widening."""
    v = max(seen + change, SPEC.walk_speed_min_mps)
    on = u0 >= 0.0
    (iv,) = occupations([_person(u0, speed=seen, on=on)], (CW,), 0.0, ENV, unseen=False)[-1]
    r = PERSON_RADIUS_M
    enter = max((CW.band_m[0] - r - u0) / v, 0.0)
    leave = (CW.band_m[1] + r - u0) / v
    assert iv.start_s + ENV.widen_s <= enter + 1e-9
    assert leave <= iv.end_s - ENV.widen_s + 1e-9


def test_a_tracked_person_is_widened_by_its_own_error() -> None:
    """A camera 0.5 m/s off, 3 sigmas: read off one frame at 1.0 m/s a person may be
    standing; the same reading from a settled track 0.1 m/s off walks (its own error)."""
    camera = PersonEnvelope(SPEC, 1.0, position_std_m=1.0, speed_std_mps=0.5, sigmas=3.0)
    raw = _person(3.0, speed=1.0)
    (iv,) = occupations([raw], (CW,), 0.0, camera, unseen=False)[-1]
    assert math.isinf(iv.end_s)
    tracked = raw._replace(position_std_m=0.2, speed_std_mps=0.1)
    (iv,) = occupations([tracked], (CW,), 0.0, camera, unseen=False)[-1]
    # Out past the band's far side (4 m + body + 3 x 0.2 m) at 1.0 - 0.3 - 3 x 0.1 m/s.
    far = 4.0 + PERSON_RADIUS_M + 0.6
    assert iv.end_s == pytest.approx((far - 3.0) / max(1.0 - 0.6, SPEC.walk_speed_min_mps) + 1.0)


def test_a_tracked_walkers_entry_is_reckoned_at_the_fastest_walk() -> None:
    """A track lags a person who has just started: its entry is at the fastest walk (the
    spec's fastest plus the camera's error), not at its tracked speed."""
    camera = PersonEnvelope(SPEC, 1.0, position_std_m=1.0, speed_std_mps=0.5, sigmas=3.0)
    tracked = _person(0.0, speed=1.0)._replace(position_std_m=0.2, speed_std_mps=0.1)
    (iv,) = occupations([tracked], (CW,), 0.0, camera, unseen=False)[-1]
    near = 2.0 - PERSON_RADIUS_M - 0.6
    fastest = SPEC.walk_speed_max_mps + 3.0 * 0.5
    assert iv.start_s == pytest.approx(near / fastest - 1.0)


def test_the_people_tracker_narrows_the_cameras_error() -> None:
    """A person walking east at 1.3 m/s, seen every 0.1 s by a camera 1 m and 0.5 m/s off
    (seed 11): the first sighting carries the camera's error; over frames 50-300 the
    tracked speed is off by about the track's settled error (RMS), far below the
    camera's, and each sighting says that error."""
    from leftturn.sensing.tracking import PeopleTracker

    rng = np.random.default_rng(11)
    tracker = PeopleTracker(1.0, 0.5)
    pos_std, speed_std = tracker.steady_std(0.1)
    assert speed_std < 0.25 and pos_std < 0.3
    speed_errors, pos_errors = [], []
    for k in range(300):
        t = 0.1 * k
        x = 1.3 * t
        seen = PersonSighting("p", x + rng.normal(0, 1.0), rng.normal(0, 1.0),
                              max(1.3 + rng.normal(0, 0.5), 0.0), 90.0)  # fmt: skip
        (tr,) = tracker.update(t, (seen,))
        if k == 0:
            assert tr.position_std_m == pytest.approx(1.0)
            assert tr.speed_std_mps == pytest.approx(0.5)
        if k >= 50:
            speed_errors.append(tr.speed_mps - 1.3)
            pos_errors.append(tr.x_m - x)
            assert tr.speed_std_mps == pytest.approx(speed_std, rel=1e-3)
    assert 0.5 * speed_std < np.sqrt(np.mean(np.square(speed_errors))) < 1.5 * speed_std
    assert 0.5 * pos_std < np.sqrt(np.mean(np.square(pos_errors))) < 1.5 * pos_std
    # A person out of view ends its track: back in view, it starts from the raw error.
    assert tracker.update(31.0, ()) == ()
    (tr,) = tracker.update(31.1, (seen,))
    assert tr.speed_std_mps == pytest.approx(0.5)


def test_an_exact_camera_passes_people_through_its_tracker() -> None:
    from leftturn.sensing.tracking import PeopleTracker

    seen = (_person(1.0),)
    assert PeopleTracker(0.0, 0.0).update(0.0, seen) is seen


def _walk(pid: str, t0: float, x0: float, speed: np.ndarray, edge: str = ":C_c0") -> pd.DataFrame:
    t = t0 + 0.1 * np.arange(len(speed))
    x = x0 + np.concatenate([[0.0], np.cumsum(speed[:-1] * 0.1)])
    return pd.DataFrame(
        {"time_s": t, "vid": pid, "edge": edge, "x_m": x, "y_m": 0.0,
         "speed_mps": speed, "angle_deg": 90.0}
    )  # fmt: skip


def _car(t0: float, n: int, x: float = 5.0) -> bodies.Track:
    """A car driving north over x = ``x`` at 5 m/s, its front at y = -10 at ``t0``."""
    t = t0 + 0.1 * np.arange(n)
    return bodies.Track(t, np.full(n, x), -10.0 + 5.0 * (t - t0), np.zeros(n), 5.0, 1.8)


def test_a_person_who_stops_for_the_car_is_a_forced_yield() -> None:
    """Walking east at 1.4 m/s towards the car's path; the car passes x = 5 m at about
    2-3.4 s; the person stops at 3.5 m from 1.0 s to 4.0 s, then goes on."""
    v = np.full(100, 1.4)
    v[10:40] = 0.0
    people = _walk("p", 0.0, 2.1, v)
    car = {"leader": _car(0.0, 80)}
    out = pm.summary(people, car, "leader", {"p": 1.4}, 0.1)
    assert out["pedestrian_forced_yields"] == 1
    assert out["pedestrian_collisions"] == 0
    # Walking on at its pace it would have met the car: the same walk without the stop.
    out = pm.summary(_walk("p", 0.0, 2.1, np.full(100, 1.4)), car, "leader", {"p": 1.4}, 0.1)
    assert out["pedestrian_collisions"] == 1


def test_one_who_crossed_first_and_slowed_after_did_not_yield() -> None:
    v = np.full(100, 1.4)
    v[60:80] = 0.5  # slowing on the far side, after the car had passed behind it
    people = _walk("p", 0.0, 3.5, v)
    car = {"leader": _car(3.0, 60)}
    out = pm.summary(people, car, "leader", {"p": 1.4}, 0.1)
    assert out["pedestrian_forced_yields"] == 0
    assert out["leader_min_pet_pedestrian_s"] > 0.0


class _Edge:
    """A sumolib edge's and its one lane's few methods (``_end_sidewalks``'s graph)."""

    def __init__(self, eid: str, function: str = "", walkable: bool = True) -> None:
        self.eid, self.function, self.walkable = eid, function, walkable
        self.incoming: list[_Edge] = []
        self.outgoing: list[_Edge] = []
        self.crossing: list[_Edge] = []

    def getID(self):  # noqa: N802 (sumolib's names)
        return self.eid

    def getFunction(self):  # noqa: N802
        return self.function

    def getLanes(self):  # noqa: N802
        return [self]

    def getEdge(self):  # noqa: N802
        return self

    def getIncoming(self):  # noqa: N802
        return self.incoming

    def getOutgoingLanes(self):  # noqa: N802
        return self.outgoing

    def getCrossingEdges(self):  # noqa: N802
        return self.crossing

    def allows(self, _vclass):
        return self.walkable


def test_a_crosswalk_over_one_carriageway_joins_the_sidewalks_past_its_island() -> None:
    """A divided road's carriageway X crossed by c5, from the corner w2 (X's sidewalk and
    another road's A) to the island w6, whence c4 over the other carriageway reaches the
    corner w7 (road B's sidewalk): a person walks from X's sidewalk to B's."""
    from leftturn.scenario.pedestrians import _end_sidewalks

    x, a, b = _Edge("X"), _Edge("A"), _Edge("B")
    w2, w6, w7 = (_Edge(f":J_w{k}", "walkingarea") for k in (2, 6, 7))
    c5, c4 = _Edge(":J_c5", "crossing"), _Edge(":J_c4", "crossing")
    c5.crossing, c4.crossing = [x], [_Edge("Y", walkable=False)]
    w2.incoming, w2.outgoing = [a], [c5, x]
    c5.incoming, c5.outgoing = [w2], [w6]
    w6.incoming, w6.outgoing = [c5], [c4]
    c4.incoming, c4.outgoing = [w6], [w7]
    w7.incoming, w7.outgoing = [c4], [b]
    assert _end_sidewalks(c5) == ("X", "B")
    # An end that reaches no sidewalk (an island with nothing beyond): no crosswalk.
    w6.outgoing = []
    assert _end_sidewalks(c5) is None


def test_one_slowed_in_a_crowd_long_after_the_car_did_not_yield() -> None:
    """The person who stopped for the car (above), had the car passed 10 s earlier: the
    same slowing is no forced yield (it came to the path long after the car had gone)."""
    v = np.full(100, 1.4)
    v[10:40] = 0.0
    people = _walk("p", 0.0, 2.1, v)
    out = pm.summary(people, {"leader": _car(-10.0, 80)}, "leader", {"p": 1.4}, 0.1)
    assert out["pedestrian_forced_yields"] == 0
    assert out["leader_min_pet_pedestrian_s"] > 3.0


def test_delay_is_the_time_lost_against_its_own_pace() -> None:
    v = np.full(50, 1.0)
    v[:20] = 0.0  # 2 s standing
    people = _walk("p", 0.0, -10.0, v)
    assert pm.delay_s(people, {"p": 1.0}, 0.1) == pytest.approx(2.0)


def test_people_are_off_by_default_and_out_of_the_scenario_identity() -> None:
    spec = load_scenario(None)
    assert not spec.pedestrians.enabled
    assert "pedestrians" not in spec.model_dump()
    on = validate_scenario(PEOPLE)
    assert on.model_dump()["pedestrians"]["volume_pph"] == 600.0


def test_people_and_traffic_together_are_refused_in_one_line() -> None:
    from leftturn.errors import InputError

    with pytest.raises((InputError, ValueError), match="pedestrians.volume_pph"):
        validate_scenario({**PEOPLE, "traffic": {"approach_volume_vphpl": 300.0}})


@pytest.mark.sumo
def test_the_generated_network_has_crosswalks_walking_with_the_parallel_green(tmp_path) -> None:
    from leftturn.scenario.network import build_network, write_plain_files
    from leftturn.scenario.roads import load_net

    spec = validate_scenario(PEOPLE)
    files = build_network(spec, tmp_path / "on")
    net = load_net(files.net)
    crossings = [e for e in net.getEdges(withInternal=True) if e.getFunction() == "crossing"]
    assert len(crossings) == 4
    # Every road has its sidewalk (lane 0), the vehicles' lanes above it.
    assert all(e.getLanes()[0].allows("pedestrian") for e in net.getEdges() if e.getID()[0] != ":")
    tls = net.getTLS("C")
    (program,) = tls.getPrograms().values()
    (phase,) = program.getPhases()
    # The permissive program: the major road green, so the crosswalks over the minor arms
    # (north, south) walk and those over the major arms do not.
    assert phase.state[-4:] == "GGrr"
    # Without people: no sidewalk anywhere, the paper's network as before.
    plain = write_plain_files(load_scenario(None), tmp_path / "off")
    assert "sidewalk" not in plain.edges.read_text()
    assert "crossing" not in plain.connections.read_text()


@pytest.mark.sumo
def test_the_map_finds_the_crosswalks_the_turn_drives_over(tmp_path) -> None:
    from leftturn.scenario.build import ensure_network
    from leftturn.scenario.geometry import read_junction_map

    spec = validate_scenario(PEOPLE)
    files = ensure_network(spec, tmp_path)
    j = read_junction_map(files.net, spec)
    crossings = [c for c in j.crosswalks if not c.walking_area]
    assert len(crossings) == 2  # the approach arm's and the turn road's
    target = crossings[-1]
    # The turn road's crosswalk comes after every opposing lane's area along the turn.
    assert target.leader_in_m > max(c.leader_in_m for c in j.conflicts)
    assert target.tls == "C" and target.link_index >= 0
    lo, hi = target.band_m
    assert 0.0 <= lo < hi <= target.length_m
    # Nobody waits inside the junction on a crosswalk: the approach arm's begins at the
    # stop line, so there is no room to enter to wait (with crosswalks = "all" under a
    # fixed program, a CAV waiting on it into the next phase met 83 people).
    from leftturn.planning.gaps import hold_point_m

    assert j.crosswalks[0].leader_in_m < 0.5
    assert hold_point_m(j, 0.5, 1.0) == 0.0
    bare = read_junction_map(ensure_network(load_scenario(None), tmp_path).net, load_scenario(None))
    assert hold_point_m(bare, 0.5, 1.0) > 0.5
    # Without people it would stand on that crosswalk short of the first area: no room
    # here either.
    assert hold_point_m(j, 0.5, 1.0, people=False) == 0.0
    # The turn's body sweeps over the corner beyond the turn road's crosswalk too, where
    # people stand: a walking area in the map, unsignalled, its covered part inside it.
    import shapely

    from leftturn.scenario.roads import load_net

    (corner,) = [c for c in j.crosswalks if c.walking_area]
    assert corner.edge == ":C_w1" and corner.tls is None
    assert corner.leader_in_m > target.leader_in_m
    shape = load_net(files.net).getEdge(corner.edge).getLanes()[0].getShape()
    ox, oy = corner.origin_xy
    ux, uy = corner.axis
    mid = 0.5 * (corner.band_m[0] + corner.band_m[1])
    centre = shapely.Point(ox + ux * mid, oy + uy * mid)
    assert shapely.polygons([p[:2] for p in shape]).buffer(0.5).contains(centre)


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base2", "situation-aware"])
def test_controllers_keep_the_pedestrians_margin(strategy, network_dir, tmp_path) -> None:
    """600 veh/h/lane, 600 people/h on the turn road's crosswalk, seeds 2 and 5: no
    collision, no forced yield of a person or a car, PET to people at or above 2 s, by the
    recorded bodies; the people are in ``pedestrians.csv``."""
    from leftturn.experiment.episode import run_episode

    spec = validate_scenario(PEOPLE).with_volume(600.0)
    for seed in (2, 5):
        out = tmp_path / f"{strategy}-{seed}"
        s = run_episode(
            spec, strategy=strategy, seed=seed, out_dir=out, network_dir=network_dir
        ).summary
        assert s["safety_ok"], (seed, s["safety_violation"])
        assert s["pedestrians_seen"] > 0
        assert s["pedestrian_collisions"] == 0 and s["pedestrian_forced_yields"] == 0
        assert not s["leader_min_pet_pedestrian_s"] < spec.pedestrians.pet_margin_s
        people = pd.read_csv(out / "pedestrians.csv")
        assert set(people.columns) == set(pm.PED_COLUMNS)
        assert people["vid"].str.startswith("ped").all()


@pytest.mark.sumo
def test_one_seed_gives_every_strategy_the_same_people(network_dir) -> None:
    from leftturn.experiment.episode import run_episode

    spec = validate_scenario(PEOPLE).with_volume(600.0)
    a = run_episode(spec, strategy="base1", seed=3, network_dir=network_dir)
    b = run_episode(spec, strategy="sumo", seed=3, network_dir=network_dir)
    first = lambda r: r.pedestrians.groupby("vid")["time_s"].min()  # noqa: E731
    common = first(a).index.intersection(first(b).index)
    assert len(common) > 5
    # Who they are and when they come does not depend on the strategy.
    early = [pid for pid in common if first(a)[pid] < 95.0]
    assert (first(a)[early] == first(b)[early]).all()
    again = run_episode(spec, strategy="base1", seed=3, network_dir=network_dir)
    pd.testing.assert_frame_equal(a.pedestrians, again.pedestrians)
    assert a.summary["leader_travel_time_s"] == again.summary["leader_travel_time_s"]


def test_the_crosswalk_frame() -> None:
    c = CrosswalkArea(-1, "x", 0, 0, (1.0, 1.0), (0.0, -1.0), 5.0, 4.0, (0.0, 1.0))
    assert c.along(1.0, -2.0) == pytest.approx((3.0, 0.0))
    assert c.along(2.0, 1.0) == pytest.approx((0.0, 1.0))  # left of the axis: positive


def test_sighted_keeps_the_crossing_only_on_one() -> None:
    from leftturn.sensing.pedestrians import sighted
    from leftturn.state import PersonState

    s = PersonState("p", ":C_c0", 1.0, 2.0, 1.2, 90.0)
    assert sighted(s, frozenset({":C_c0"})).on_crossing == ":C_c0"
    assert sighted(s._replace(edge=":C_w0"), frozenset({":C_c0"})).on_crossing is None


@pytest.mark.sumo
@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["base1", "base2", "situation-aware"])
def test_every_controller_keeps_people_safe_over_seeds(strategy, network_dir) -> None:
    """Seeds 2301-2304 at 600 veh/h/lane, 600 people/h, perfect sensors and the realistic
    preset (8 episodes per strategy, none used while building): no person or car hit or
    forced to yield, PET to people at or above 2 s, by the recorded bodies. (The study's
    sweep, docs/pedestrians.md, covers 1000 veh/h/lane and 1200 people/h.)"""
    from leftturn.config import with_noise
    from leftturn.experiment.episode import run_episode

    base = validate_scenario(PEOPLE)
    for noisy in (False, True):
        for volume in (600.0,):
            spec = base.with_volume(volume)
            spec = with_noise(spec, "realistic") if noisy else spec
            for seed in range(2301, 2305):
                s = run_episode(spec, strategy=strategy, seed=seed, network_dir=network_dir).summary
                assert s["safety_ok"], (noisy, volume, seed, s["safety_violation"])
                assert not s["leader_min_pet_pedestrian_s"] < 2.0


@pytest.mark.sumo
@pytest.mark.slow
def test_late_starters_step_off_on_red_only_within_the_window(network_dir) -> None:
    """Under the fixed program (major green 40 s, walk with it, cycle 66 s) at 1200
    people/h, seed 2401, 200 s: with every person a late starter some step onto the turn
    road's crosswalk in the 5 s after its walk ended and none later in the red; with none,
    nobody steps off on red. The CAV and base #2 keep people safe among them (bodies)."""
    from leftturn.experiment.episode import run_episode

    def red_entries(share: float, strategy: str) -> tuple[int, int]:
        spec = validate_scenario(
            {
                "pedestrians": {"volume_pph": 1200.0, "late_share": share},
                "signal": {"mode": "fixed"},
                "simulation": {"time_limit_s": 200.0},
            }
        ).with_volume(600.0)
        r = run_episode(spec, strategy=strategy, seed=2401, network_dir=network_dir)
        assert r.summary["safety_ok"], r.summary["safety_violation"]
        assert not r.summary["leader_min_pet_pedestrian_s"] < 2.0
        ped = r.pedestrians
        first = ped[ped.edge.map(pm.on_crossing)].groupby("vid").time_s.min() % 66.0
        # Stepping off is decided on the walking area: on the crossing a step or so later.
        return int(((first > 40.0) & (first <= 46.0)).sum()), int((first > 46.0).sum())

    in_window, after = red_entries(1.0, "situation-aware")
    assert in_window > 0 and after == 0
    assert red_entries(0.0, "base2") == (0, 0)
    in_window, after = red_entries(1.0, "base2")
    assert in_window > 0 and after == 0


@pytest.mark.sumo
def test_an_osm_import_keeps_its_crosswalks_and_runs_with_people(tmp_path, network_dir) -> None:
    """``import-osm --pedestrians`` (sidewalks and crosswalks guessed by netconvert): the
    template's movement runs with people, safe by the bodies."""
    from pathlib import Path

    from tests.conftest import cli

    from leftturn.experiment.episode import run_episode

    osm = Path(__file__).parent / "data" / "crossing.osm"
    done = cli("scenario", "import-osm", str(osm), "--out", str(tmp_path), "--pedestrians")
    assert done.returncode == 0, done.stderr
    assert 'function="crossing"' in (tmp_path / "net.net.xml").read_text()
    toml = tmp_path / "scenario.toml"
    toml.write_text(toml.read_text() + "\n[pedestrians]\nvolume_pph = 600.0\n")
    spec = load_scenario(toml).with_volume(600.0)
    s = run_episode(spec, strategy="situation-aware", seed=3, network_dir=network_dir).summary
    assert s["safety_ok"] and s["completed"], s["safety_violation"]
    assert s["pedestrians_seen"] > 0
    # Without the flag, no sidewalks: a scenario with people is refused in one line.
    plain = tmp_path / "plain"
    assert cli("scenario", "import-osm", str(osm), "--out", str(plain)).returncode == 0
    (plain / "scenario.toml").write_text(
        (plain / "scenario.toml").read_text() + "\n[pedestrians]\nvolume_pph = 600.0\n"
    )
    refused = cli("run", "--spec", str(plain / "scenario.toml"), "--seed", "1")
    assert refused.returncode == 2
    assert "no crosswalk over the turn road" in refused.stderr
    assert "Traceback" not in refused.stderr


@pytest.mark.sumo
def test_an_episode_with_people_is_the_same_whatever_ran_before_it() -> None:
    """Seed 109 at 600 veh/h/lane, 600 people/h: the same episode before and after another
    one in the process (the people's walk included, to the bit). (Started from SUMO's saved warm-up
    state, the people's walk came out otherwise after seed 108 had run, here and under
    the realistic preset, where the leader's 249.88 s became 249.98 s; and in a sweep a
    base AV met a person at 0.00 s of PET where, run alone, it kept 9 s. With people each
    episode simulates its own warm-up.)"""
    from leftturn.experiment.episode import run_episode

    walk = {"pedestrians": {"volume_pph": 600.0, "sidewalks": True}}
    spec = validate_scenario(walk).with_volume(600.0)
    a = run_episode(spec, strategy="base2", seed=109)
    run_episode(spec, strategy="base2", seed=108)
    b = run_episode(spec, strategy="base2", seed=109)
    for key in (
        "completed",
        "sim_end_s",
        "leader_travel_time_s",
        "leader_min_pet_pedestrian_s",
        "pedestrian_delay_s",
    ):
        x, y = a.summary[key], b.summary[key]
        assert x == y or (x != x and y != y), key  # NaN: both timed out alike
    pd.testing.assert_frame_equal(a.pedestrians, b.pedestrians)
    pd.testing.assert_frame_equal(a.trajectories, b.trajectories)


@pytest.mark.sumo
def test_without_people_a_turner_waits_beyond_the_crosswalk_at_its_line() -> None:
    """SUMO's Berlin-Rudow network (``game/DRT``), the bay 318210363#0: its approach arm's
    crosswalk begins at the stop line and the first conflict area 24 m on. With people on
    foot a turner waits short of the crosswalk (at its line: no entering to wait); without
    them it drives over it to wait short of the first area, its front on no crosswalk.
    (Waiting at its line, the CAV timed out on the saturated bay where SUMO's driver
    turns.)"""
    from tests.conftest import scenario_on

    from leftturn.planning.gaps import hold_point_m
    from leftturn.scenario.geometry import read_junction_map
    from leftturn.scenario.tools import sumo_home

    net = sumo_home() / "tools/game/DRT/osm.net.xml"
    spec = scenario_on(net, "318210363#0", "-190083618#2", "320741895#0", approach_m=337.0)
    j = read_junction_map(net, spec)
    assert j.crosswalks and min(c.leader_in_m for c in j.crosswalks) < 0.5
    first = min(c.leader_in_m for c in j.conflicts)
    assert first > 20.0
    assert hold_point_m(j, 0.5, 1.0, people=True) == 0.0
    alone = hold_point_m(j, 0.5, 1.0, people=False)
    assert alone == pytest.approx(first - 1.5)
    assert not any(c.leader_in_m - 0.5 <= alone <= c.leader_out_m + 0.5 for c in j.crosswalks)
