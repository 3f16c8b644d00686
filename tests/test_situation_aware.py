"""The situation-aware CAV on real SUMO, over 30 seeds per volume (perfect sensors, strict
opposing drivers: they do not give way inside the junction, so a bad gap would collide)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.config import ScenarioSpec, SweepSpec
from leftturn.control.situation_aware import CAVObservation, Mode, SituationAwareCAV
from leftturn.experiment.sweep import run_sweep
from leftturn.sensing.sensors import Detection, EgoReading, FrontReading, RearReading
from leftturn.sensing.v2i import OpposingReport, V2IMessage
from leftturn.store.sqlite import ResultsStore

SEEDS = range(201, 231)  # 30 seeds per (volume, follower), away from the study's 1-30
VOLUMES = (600.0, 800.0, 1000.0)


@pytest.fixture(scope="module")
def runs(spec, tmp_path_factory) -> pd.DataFrame:
    """Through the sweep machinery, on both cores."""
    sweep = SweepSpec(
        volumes_vphpl=VOLUMES,
        seeds=tuple(SEEDS),
        strategies=("situation-aware",),
        followers=("aggressive", "normal"),
        scenario=spec.model_copy(
            update={"safety": spec.safety.model_copy(update={"strict_opposing": True})}
        ),
    )
    with ResultsStore(tmp_path_factory.mktemp("sa") / "sa.sqlite") as store:
        run_sweep(sweep, store, workers=2)
        return store.episodes()


@pytest.mark.slow
@pytest.mark.sumo
def test_zero_collisions_and_completion(runs) -> None:
    assert len(runs) == 3 * 2 * 30
    assert (runs["collisions"] == 0).all()
    assert runs["completed"].astype(bool).all()
    assert (runs["status"] == "ok").all()


@pytest.mark.slow
@pytest.mark.parametrize("volume", VOLUMES)
@pytest.mark.sumo
def test_recogniser_classifies_both_followers(runs, volume) -> None:
    at = runs[runs["volume_vphpl"] == volume]
    aggressive = at[at["follower"] == "aggressive"]["leader_intent_aggressive"]
    normal = at[at["follower"] == "normal"]["leader_intent_aggressive"]
    assert (aggressive == True).sum() >= 28  # noqa: E712 (None is neither)
    assert (normal == False).sum() >= 28  # noqa: E712


@pytest.mark.slow
@pytest.mark.sumo
def test_zero_safety_violations(runs) -> None:
    """From the recorded truth: no forced yield, PET at or above the margin, everywhere."""
    assert (runs["opposing_forced_yields"] == 0).all()
    assert (runs["leader_min_pet_s"] >= ScenarioSpec().safety.pet_margin_s).all()


@pytest.mark.slow
@pytest.mark.sumo
def test_it_hurries_only_behind_a_follower_it_judged_aggressive(runs) -> None:
    """The cruise above the limit is the aggressive follower's: never behind one it
    classified careful (a mechanism, not a study result)."""
    hurried = runs[runs["leader_hurried"].astype(bool)]
    assert (hurried["leader_intent_aggressive"] == True).all()  # noqa: E712
    assert len(hurried) > 0


def one_step_spikes(follower: pd.DataFrame) -> list[float]:
    """Times of one-step decelerations of 3 m/s^2 or more with both neighbouring steps
    braking less than 1 m/s^2 (a driver does not slam the brakes for one step)."""
    a = follower["accel_mps2"].to_numpy()
    t = follower["time_s"].to_numpy()
    return [
        float(t[i])
        for i in range(1, len(a) - 1)
        if a[i] <= -3.0 and a[i - 1] > -1.0 and a[i + 1] > -1.0
    ]


@pytest.mark.slow
@pytest.mark.sumo
def test_the_follower_never_makes_a_one_step_spike(spec, tmp_path) -> None:
    """Over 200 held-out seeds at 1000 veh/h/lane behind the situation-aware CAV (one of
    200 had a -7.5 m/s^2 step 89 m behind a CAV braking hard: the driver mirrored the
    leader's deceleration although it would have stopped long before the gap closed)."""
    sweep = SweepSpec(
        volumes_vphpl=(1000.0,),
        seeds=tuple(range(5001, 5201)),
        strategies=("situation-aware",),
        scenario=spec,
    )
    with ResultsStore(tmp_path / "spikes.sqlite") as store:
        report = run_sweep(sweep, store, workers=2)
        assert len(report.keys) == 200
        traj = store.trajectories()
    follower = traj[traj["vid"] == "follower"]
    spikes = {k: one_step_spikes(g.sort_values("time_s")) for k, g in follower.groupby("key")}
    assert len(spikes) == 200
    assert not {k: v for k, v in spikes.items() if v}


@settings(max_examples=120, deadline=None)
@given(
    pos=st.floats(0.0, 380.0),
    v=st.floats(0.0, 15.6),
    rel=st.one_of(st.none(), st.floats(-200.0, -5.0)),
    opp=st.lists(
        st.tuples(st.integers(0, 1), st.floats(-30.0, 300.0), st.floats(0.0, 16.0)), max_size=10
    ),
    steps=st.integers(1, 6),
    with_v2i=st.booleans(),
)
def test_cav_contract(hand_junction, pos, v, rel, opp, steps, with_v2i) -> None:
    """Any observation gives a speed command within the vehicle's limits."""
    spec = ScenarioSpec()
    cav = SituationAwareCAV.from_scenario(spec, hand_junction)
    dt = 0.1
    veh = spec.vehicle
    for k in range(steps):
        t = 100.0 + k * dt
        reports = tuple(OpposingReport(lane, d, s) for lane, d, s in opp)
        dets = tuple(Detection(lane, abs(d) + 10, d, s) for lane, d, s in opp if d < 190)
        obs = CAVObservation(
            ego=EgoReading(t, pos, 0.0, 0.0, v, 0.0),
            rear=None if rel is None else RearReading(t, rel),
            front=FrontReading(t, dets),
            v2i=V2IMessage(t, reports) if with_v2i else None,
            dt_s=dt,
        )
        cmd = cav.act(obs)
        assert np.isfinite(cmd) and cmd >= 0.0
        assert (cmd - v) / dt <= veh.max_accel_mps2 + 1e-6
        assert (v - cmd) / dt <= veh.emergency_decel_mps2 + 1e-6
        pos += cmd * dt
        v = cmd


@pytest.mark.slow
@pytest.mark.sumo
def test_noisy_sensors_and_a_lossy_delayed_channel(tmp_path) -> None:
    """10 seeds at 800 veh/h/lane, 0.5 m GPS and rear-camera noise, 1 m / 0.3 m/s front
    camera noise, 0.2 s V2I delay and 10% loss: still safe, and the aggressive follower
    still recognised."""
    from leftturn.config import validate_scenario

    noisy = validate_scenario(
        {
            "sensors": {
                "gps_std_m": 0.5,
                "rear_camera_std_m": 0.5,
                "front_camera_distance_std_m": 1.0,
                "front_camera_speed_std_mps": 0.3,
            },
            "v2i": {"delay_s": 0.2, "loss": 0.1},
        }
    )
    sweep = SweepSpec(
        volumes_vphpl=(800.0,),
        seeds=tuple(range(1, 11)),
        strategies=("situation-aware",),
        followers=("aggressive", "normal"),
        scenario=noisy,
    )
    with ResultsStore(tmp_path / "noisy.sqlite") as store:
        run_sweep(sweep, store, workers=2)
        e = store.episodes()
    assert len(e) == 20 and (e["collisions"] == 0).all() and (e["status"] == "ok").all()
    assert (e["leader_v2i_lost"] > 0).all()
    assert (e["opposing_forced_yields"] == 0).all()
    assert (e["leader_min_pet_s"] >= ScenarioSpec().safety.pet_margin_s).all()
    agg = e[e["follower"] == "aggressive"]["leader_intent_aggressive"]
    assert (agg == True).sum() >= 9  # noqa: E712
    # Not asserted: with this noise the careful follower is misread as aggressive in
    # about half the seeds (9 of 20 at seeds 1-20); the recogniser's known weakness.


def test_the_plan_reaches_the_stop_line_when_its_gap_opens(hand_junction) -> None:
    """A mechanism, not a result: one opposing car will occupy the first conflict area
    soon; the CAV's plan arrives at the stop line at the first arrival time that keeps the
    margin to it (no earlier gap among its reachable plans), and driving the plan step by
    step crosses the line when the plan says (within one step)."""
    from leftturn.planning.gaps import earliest_gap_s, is_gap

    spec = ScenarioSpec()
    cav = SituationAwareCAV.from_scenario(spec, hand_junction)
    c1 = hand_junction.conflict(1)
    t, pos, v, dt = 100.0, hand_junction.stop_line_route_m - 120.0, 11.0, 0.1
    opp_d, opp_v = 95.0, 12.0  # reaches its conflict area about 8 s from now

    def obs_at(t: float, pos: float, v: float) -> CAVObservation:
        d_opp = opp_d - opp_v * (t - 100.0)
        rep = (OpposingReport(c1.opposing_lane, d_opp, opp_v),)
        det = (Detection(c1.opposing_lane, abs(d_opp) + 10.0, d_opp, opp_v),)
        return CAVObservation(
            ego=EgoReading(t, pos, 0.0, 0.0, v, 0.0),
            rear=None,
            front=FrontReading(t, det if d_opp < 190.0 else ()),
            v2i=V2IMessage(t, rep),
            dt_s=dt,
        )

    cmd = cav.act(obs_at(t, pos, v))
    plan = cav.plan
    assert plan is not None
    occ = cav._v2i_occupations(obs_at(t, pos, v).v2i)
    offsets = cav._offsets(plan.outflow)
    earliest = earliest_gap_s(occ, offsets, t, plan.arrival_s + 1.0, cav._margin)
    assert earliest is not None and plan.arrival_s >= earliest - 0.1
    assert plan.position(plan.arrival_s) == pytest.approx(0.0, abs=1e-6)
    # Drive it: the crossing happens when the plan in force says, in a gap.
    crossed, last = None, plan
    for _ in range(600):
        pos += cmd * dt
        v, t = cmd, t + dt
        if pos >= hand_junction.stop_line_route_m:
            crossed = t - (pos - hand_junction.stop_line_route_m) / max(v, 1e-6)
            break
        cmd = cav.act(obs_at(t, pos, v))
        last = cav.plan or last
    assert crossed is not None
    assert abs(crossed - last.arrival_s) <= dt + 1e-6
    occ = cav._v2i_occupations(obs_at(t, pos, v).v2i)
    assert is_gap(occ, cav._offsets(last.outflow), last.arrival_s, cav._margin)


def test_past_every_conflict_area_it_speeds_up_to_the_road_s_limit(hand_junction) -> None:
    """A mechanism: turning on its outflow it holds the outflow's speed while an area is
    ahead or under it; once its rear has left the last one it speeds up at its own
    acceleration to the minor road's limit (on a joined junction's 40-60 m turn path it
    held 6 m/s all the way, 8.5 s behind base #2 on a Hamburg movement)."""
    spec = ScenarioSpec()
    cav = SituationAwareCAV.from_scenario(spec, hand_junction)
    dt, t, v = 0.1, 100.0, 11.0
    pos = hand_junction.stop_line_route_m - 30.0

    def obs(t: float, pos: float, v: float) -> CAVObservation:
        return CAVObservation(
            ego=EgoReading(t, pos, 0.0, 0.0, v, 0.0),
            rear=None,
            front=FrontReading(t, ()),
            v2i=V2IMessage(t, ()),
            dt_s=dt,
        )

    clear = hand_junction.stop_line_route_m + cav._clear_m
    speeds_before, speeds_after = [], []
    for _ in range(400):
        cmd = cav.act(obs(t, pos, v))
        pos, v, t = pos + cmd * dt, cmd, t + dt
        if cav.mode is Mode.TURN:
            (speeds_after if pos - cmd * dt >= clear else speeds_before).append(cmd)
        if pos > clear + 60.0:
            break
    assert speeds_before and speeds_after
    final = cav.outflow.final_speed_mps
    assert max(speeds_before) <= max(final, hand_junction.minor_speed_mps) + 1e-9
    assert hand_junction.minor_speed_mps > final + 0.5  # the map leaves room to speed up
    assert max(speeds_after) == pytest.approx(hand_junction.minor_speed_mps)
    steps = np.diff(speeds_after)
    assert (steps <= spec.cav.accel_mps2 * dt + 1e-9).all()


@pytest.mark.parametrize("launch", ["briskest", "gentlest"])
def test_from_standing_it_pulls_away_on_the_launch_its_spec_names(hand_junction, launch):
    """A mechanism: standing at its line with the way clear it pulls away on eq. (16)'s
    outflow, with T_max as short as the printed jerk bounds allow (``briskest``: its
    initial jerk at the 1.5 m/s^3 bound) or the longest (``gentlest``); the briskest is
    never behind the gentlest."""
    from leftturn.planning.profiles import ProfileBounds

    def pull(launch: str) -> tuple[SituationAwareCAV, list[float]]:
        spec = ScenarioSpec().model_copy(
            update={"cav": ScenarioSpec().cav.model_copy(update={"launch": launch})}
        )
        cav = SituationAwareCAV.from_scenario(spec, hand_junction)
        dt, t, v = 0.1, 100.0, 0.0
        pos = hand_junction.stop_line_route_m - spec.cav.stop_margin_m
        cmds = []
        for _ in range(60):
            obs = CAVObservation(
                ego=EgoReading(t, pos, 0.0, 0.0, v, 0.0),
                rear=None,
                front=FrontReading(t, ()),
                v2i=V2IMessage(t, ()),
                dt_s=dt,
            )
            cmd = cav.act(obs)
            cmds.append(cmd)
            pos, v, t = pos + cmd * dt, cmd, t + dt
        return cav, cmds

    cav, cmds = pull(launch)
    other_launch = "gentlest" if launch == "briskest" else "briskest"
    _, other = pull(other_launch)
    assert cav.outflow is not None and cav.outflow.success
    bounds = ProfileBounds.from_spec(ScenarioSpec().cav)
    j0 = max(abs(b) for b in bounds.outflow_initial_jerk_mps3)
    js = max(abs(b) for b in bounds.outflow_jerk_slope_mps4)
    t_min = bounds.outflow_duration_s[0]
    out = cav.outflow
    at_a_bound = (
        out.initial_jerk_mps3 == pytest.approx(j0)
        or abs(out.jerk_slope_mps4) == pytest.approx(js)
        or out.duration_s == pytest.approx(t_min)
    )
    brisk, gentle = (cmds, other) if launch == "briskest" else (other, cmds)
    assert all(b >= g - 1e-9 for b, g in zip(brisk, gentle, strict=True))
    if launch == "briskest":
        assert at_a_bound  # no shorter outflow keeps the printed bounds
        assert brisk[30] > gentle[30] + 0.5  # 3 s on: well ahead
    else:
        assert not at_a_bound and out.duration_s > t_min + 1.0


def test_past_its_stop_line_for_sure_only_beyond_its_own_position_error(hand_junction):
    """The signal stops counting for the CAV only once it is past its stop line whatever
    its position error, or waiting inside the junction: a noisy estimate that creeps over
    the line while it stands at a red is not past it (a Hamburg CAV under the realistic
    preset pulled away on red that way)."""
    spec = ScenarioSpec()
    cav = SituationAwareCAV.from_scenario(spec, hand_junction, own_position_std_m=0.4)
    err = spec.safety.noise_sigmas * 0.4
    assert not cav.surely_past(0.3)
    assert not cav.surely_past(-0.5 * err)
    assert cav.surely_past(-err - 0.01)
    exact = SituationAwareCAV.from_scenario(spec, hand_junction)
    assert exact.surely_past(-1e-9) and not exact.surely_past(0.0)
    cav.course.waiting_inside = True
    assert cav.surely_past(0.3)


def test_cavs_sharing_predictions_predict_each_message_once(hand_junction, monkeypatch) -> None:
    """CAVs built alike that hear one roadside unit (``share_predictions``) predict each V2I
    message once between them, and command what each would alone. (An empty shared memo
    has no length; it was once passed over for each CAV's own, so nothing was shared.)"""
    import leftturn.control.situation_aware as sa

    calls = []
    real = sa.predicted_occupations

    def counted(*args, **kwargs):
        calls.append(args[1])
        return real(*args, **kwargs)

    monkeypatch.setattr(sa, "predicted_occupations", counted)
    spec = ScenarioSpec()
    reports = (OpposingReport(0, 120.0, 12.0), OpposingReport(1, 60.0, 13.0))

    def drive(cavs, steps=5):
        out = []
        for k in range(steps):
            t = 100.0 + 0.1 * k
            msg = V2IMessage(t, tuple(r._replace(to_stop_line_m=r.to_stop_line_m - 1.2 * k)
                                      for r in reports))  # fmt: skip
            for i, cav in enumerate(cavs):
                ego = EgoReading(t, 200.0 + 40.0 * i, 0.0, 0.0, 10.0, 0.0)
                out.append(cav.act(CAVObservation(ego, None, FrontReading(t, ()), msg, 0.1)))
        return out

    alone = [SituationAwareCAV.from_scenario(spec, hand_junction) for _ in range(3)]
    commands_alone = drive(alone)
    per_message_alone = len(calls) / 5
    calls.clear()
    shared = [SituationAwareCAV.from_scenario(spec, hand_junction) for _ in range(3)]
    for cav in shared[1:]:
        cav.share_predictions(shared[0])
    assert drive(shared) == commands_alone
    assert per_message_alone >= 3  # each CAV its own
    assert len(calls) / 5 <= per_message_alone / 3  # one CAV's worth for all three


@pytest.mark.parametrize("go_rolling", [True, False])
def test_coming_to_its_line_slowly_it_turns_without_stopping_where_a_gap_is_open(
    hand_junction, go_rolling
):
    """A mechanism (``cav.go_rolling``, off by default): braking to its line with no
    plan (its last metre, at 1.2 m/s), the way clear, it pulls away from its rolling speed
    and never slows before it is over its line; read off, it first comes down to standing
    (0.5 m/s, the pull-away's threshold). With an opposing car about to be in its area it
    stops either way."""
    spec = ScenarioSpec()
    spec = spec.model_copy(update={"cav": spec.cav.model_copy(update={"go_rolling": go_rolling})})
    c1 = hand_junction.conflicts[0]
    line = hand_junction.stop_line_route_m

    def drive(opposing: tuple[float, float] | None) -> tuple[float, Mode]:
        """The slowest it goes before its front is over the line (or in 3 s), and the
        mode it is in on the first step."""
        cav = SituationAwareCAV.from_scenario(spec, hand_junction)
        cav.course.mode = Mode.STOPLINE
        t, v, dt = 100.0, 1.2, 0.1
        pos = line - spec.cav.stop_margin_m - 0.7
        slowest, first = v, None
        for _ in range(30):
            seen = ()
            if opposing is not None:
                d = opposing[0] - opposing[1] * (t - 100.0)
                seen = ((d, opposing[1]),)
            obs = CAVObservation(
                ego=EgoReading(t, pos, 0.0, 0.0, v, 0.0),
                rear=None,
                front=FrontReading(
                    t, tuple(Detection(c1.opposing_lane, abs(d) + 10.0, d, s) for d, s in seen)
                ),
                v2i=V2IMessage(t, tuple(OpposingReport(c1.opposing_lane, d, s) for d, s in seen)),
                dt_s=dt,
            )
            v = cav.act(obs)
            first = first or cav.mode
            pos, t = pos + v * dt, t + dt
            if pos >= line:
                break
            slowest = min(slowest, v)
        return slowest, first

    slowest, first = drive(None)
    if go_rolling:
        assert first is Mode.PULLING and slowest >= 1.2 - 1e-9
    else:
        assert first is Mode.STOPLINE and slowest <= 0.5
    # A car 40 m from its stop line at 12 m/s: in the way within 3-4 s.
    slowest, first = drive((40.0, 12.0))
    assert first is Mode.STOPLINE and slowest == 0.0
