"""Follower driver models: known behaviour behind a stopping leader (pure kinematics)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.config import AggressiveDriverSpec, NormalDriverSpec
from leftturn.control.follower import (
    AggressiveDriver,
    DriverObservation,
    NormalDriver,
    next_speed,
    required_decel_mps2,
)
from leftturn.sensing.perception import LeadPerception

DT = 0.1
LENGTH = 4.8


def follow_a_stopping_leader(driver, headway_s: float, leader_decel: float = 1.5, v0: float = 13.4):
    """Both at 13.4 m/s, the follower at its own time headway; the leader brakes to a stop."""
    xl, vl = 30.0, v0
    xf, vf = 30.0 - LENGTH - v0 * headway_s - 2.0, v0
    decels, min_gap = [], np.inf
    for _ in range(int(60 / DT)):
        al = -leader_decel if vl > 0 else 0.0
        gap = xl - LENGTH - xf
        lead = LeadPerception(gap_m=gap, speed_mps=vl, accel_mps2=al)
        a = driver.accel(DriverObservation(0.0, vf, 13.4, lead, DT))
        vf_new = next_speed(vf, a, DT)
        decels.append((vf - vf_new) / DT)
        vf = vf_new
        xf += vf * DT
        vl = max(0.0, vl + al * DT)
        xl += vl * DT
        min_gap = min(min_gap, xl - LENGTH - xf)
    return max(decels), min_gap, vf


def test_aggressive_follows_a_gently_stopping_leader_without_a_blip() -> None:
    """Behind a leader braking at 1.5 m/s^2 to a stop it keeps up without a hard brake and
    without the old one-step -7.5 m/s^2 blip at its standstill gap."""
    hardest, min_gap, v_end = follow_a_stopping_leader(
        AggressiveDriver(AggressiveDriverSpec()), 1.0
    )
    assert hardest < 3.0
    assert min_gap > 0.0 and v_end == pytest.approx(0.0, abs=1e-6)


def drive_behind(driver, gap_m: float, leader_mps: float, leader_accel, duration_s: float):
    """The follower at the limit, ``gap_m`` behind a leader at ``leader_mps`` whose
    acceleration at time t is ``leader_accel(t)``: (follower accel, speed, smallest gap)."""
    xl, vl, xf, vf = gap_m + LENGTH, leader_mps, 0.0, 13.4
    acc, speed, min_gap = [], [], np.inf
    for k in range(int(duration_s / DT)):
        al = leader_accel(k * DT) if vl > 0.0 else 0.0
        lead = LeadPerception(gap_m=xl - LENGTH - xf, speed_mps=vl, accel_mps2=al)
        a = driver.accel(DriverObservation(0.0, vf, 13.4, lead, DT))
        v_new = next_speed(vf, a, DT)
        acc.append((v_new - vf) / DT)
        speed.append(v_new)
        vf = v_new
        xf += vf * DT
        vl = max(0.0, vl + al * DT)
        xl += vl * DT
        min_gap = min(min_gap, xl - LENGTH - xf)
    return np.array(acc), np.array(speed), min_gap


def close_on_a_crawling_leader(driver, gap_m: float = 70.0, leader_mps: float = 1.0):
    """The follower at the limit, ``gap_m`` behind a leader crawling towards its stop line."""
    return drive_behind(driver, gap_m, leader_mps, lambda t: 0.0, 60.0)


def test_aggressive_brakes_hard_once_when_it_closes_on_a_crawling_leader() -> None:
    """The paper's encounter: "hard brake only when it is very close to the leading CAV".
    One sudden reduction of speed (>= 3 m/s^2 for >= 0.3 s from >= 3 m/s), no contact;
    the careful driver, from the same 70 m, brakes gently."""
    from leftturn.metrics.episode import abrupt_braking_events

    acc, speed, min_gap = close_on_a_crawling_leader(AggressiveDriver(AggressiveDriverSpec()))
    assert -acc.min() >= 3.0 and min_gap > 0.0
    assert abrupt_braking_events(acc, 3.0, speed, DT, 0.3, 3.0) == 1
    acc, speed, min_gap = close_on_a_crawling_leader(NormalDriver(NormalDriverSpec()))
    assert -acc.min() < 3.0 and min_gap > 0.0
    assert abrupt_braking_events(acc, 3.0, speed, DT, 0.3, 3.0) == 0


def test_normal_stays_under_abrupt_behind_a_stopping_leader() -> None:
    hardest, min_gap, v_end = follow_a_stopping_leader(NormalDriver(NormalDriverSpec()), 2.0)
    assert hardest < 3.0
    assert min_gap > 0.0 and v_end == pytest.approx(0.0, abs=1e-6)


def test_aggressive_never_hits_an_emergency_braking_leader() -> None:
    _, min_gap, _ = follow_a_stopping_leader(
        AggressiveDriver(AggressiveDriverSpec()), 1.0, leader_decel=6.0
    )
    assert min_gap > 0.0


def test_required_decel_known_answers() -> None:
    # 10 m/s onto a standing car 27 m ahead with 2 m standstill gap: 100 / (2 * 25) = 2.
    lead = LeadPerception(gap_m=27.0, speed_mps=0.0, accel_mps2=0.0)
    assert required_decel_mps2(10.0, lead, 2.0) == pytest.approx(2.0)
    # Leader braking at 2 from 10 m/s stops in 25 m: the follower has 25 + 25 = 50 m.
    lead = LeadPerception(gap_m=27.0, speed_mps=10.0, accel_mps2=-2.0)
    assert required_decel_mps2(10.0, lead, 2.0) == pytest.approx(1.0)
    assert required_decel_mps2(5.0, LeadPerception(27.0, 10.0, 0.0), 2.0) == 0.0


def test_a_braking_leader_is_mirrored_only_where_the_closing_in_ends_before_it_stops() -> None:
    """Known answers of the third reading (the leader's deceleration plus the closing-in's):
    it binds only if the gap would close before the leader has stopped; from further back
    the leader's stopping point binds (v^2 / 2 (space + its stopping distance))."""
    # 20 m/s, 18.5 m of space behind a leader at 15 m/s braking at 1 (stops in 15 s):
    # closing 5 m/s takes 2 x 18.5 / 5 = 7.4 s < 15 s: 1 + 25 / 37 = 1.676.
    lead = LeadPerception(gap_m=20.0, speed_mps=15.0, accel_mps2=-1.0)
    assert required_decel_mps2(20.0, lead, 1.5) == pytest.approx(1.0 + 25.0 / 37.0)
    # 89.5 m behind a leader braking at 7.5 from 13.14 m/s (stops in 1.75 s, 11.5 m) while
    # closing at 0.26 m/s: its stop binds, 13.4^2 / 2 (88 + 11.5) = 0.90, not 7.5 (the
    # one-step -7.5 m/s^2 spike of a held-out 1000 veh/h/lane episode, seed 5178).
    far = LeadPerception(gap_m=89.5, speed_mps=13.14, accel_mps2=-7.5)
    stop_m = 13.14**2 / 15.0
    assert required_decel_mps2(13.4, far, 1.5) == pytest.approx(13.4**2 / (2 * (88.0 + stop_m)))
    driver = AggressiveDriver(AggressiveDriverSpec())
    accel = driver.accel(DriverObservation(0.0, 13.4, 13.4, far, DT))
    assert accel > -1.0 and driver.state == "cruise"


def test_free_road_holds_the_limit() -> None:
    for driver in (AggressiveDriver(AggressiveDriverSpec()), NormalDriver(NormalDriverSpec())):
        v = 0.0
        for _ in range(600):
            v = next_speed(v, driver.accel(DriverObservation(0.0, v, 13.4, None, DT)), DT)
        assert v == pytest.approx(13.4, abs=0.05)


@settings(max_examples=300, deadline=None)
@given(
    v=st.floats(0.0, 20.0),
    gap=st.floats(-2.0, 250.0),
    vl=st.floats(0.0, 20.0),
    al=st.floats(-8.0, 3.0),
    aggressive=st.booleans(),
)
def test_driver_contract(v, gap, vl, al, aggressive) -> None:
    """Any perception gives an acceleration within the driver's limits and speed >= 0."""
    if aggressive:
        spec = AggressiveDriverSpec()
        driver = AggressiveDriver(spec)
        lo, hi = -spec.emergency_decel_mps2, spec.accel_mps2
    else:
        nspec = NormalDriverSpec()
        driver = NormalDriver(nspec)
        lo, hi = -nspec.emergency_decel_mps2, nspec.accel_mps2
    lead = None if gap > 200 else LeadPerception(gap, vl, al)
    a = driver.accel(DriverObservation(0.0, v, 13.4, lead, DT))
    assert np.isfinite(a)
    assert lo - 1e-9 <= a <= hi + 1e-9
    assert next_speed(v, a, DT) >= 0.0


@settings(max_examples=150, deadline=None)
@given(
    gap=st.floats(0.8, 3.0),
    v_lead=st.floats(2.0, 5.0),
    dv=st.floats(0.0, 1.0),
    decel=st.floats(1.0, 2.5),
    final_decel=st.floats(1.0, 4.0),
)
def test_aggressive_inside_its_standstill_gap_never_touches(
    gap, v_lead, dv, decel, final_decel
) -> None:
    """Property: already inside its standstill gap, a little faster than a leader that
    brakes to a stop (harder at the very end, as SUMO stops), it never touches it, and
    brakes no harder than its emergency limit (the old law needed an infinite one)."""
    drv = AggressiveDriver(AggressiveDriverSpec())
    drv.state = "matched"
    xl, vl, xf, vf = gap + LENGTH, v_lead, 0.0, v_lead + dv
    min_gap = np.inf
    for _ in range(int(20 / DT)):
        al = -(final_decel if vl < 1.0 else decel) if vl > 0 else 0.0
        lead = LeadPerception(gap_m=xl - LENGTH - xf, speed_mps=vl, accel_mps2=al)
        a = drv.accel(DriverObservation(0.0, vf, 13.4, lead, DT))
        assert a >= -AggressiveDriverSpec().emergency_decel_mps2 - 1e-9
        vf = next_speed(vf, a, DT)
        xf += vf * DT
        vl = max(0.0, vl + al * DT)
        xl += vl * DT
        min_gap = min(min_gap, xl - LENGTH - xf)
    assert min_gap > 0.0


def test_aggressive_brakes_hard_once_behind_a_leader_that_keeps_slowing() -> None:
    """Behind a CAV on a long, gentle inflow (13.4 to 1 m/s over 25 s, as the paper's
    60 s T_max allows), the aggressive driver brakes hard at most once, not in a cycle of
    hard brakes and naive closing-in; and it never touches."""
    from leftturn.metrics.episode import abrupt_braking_events

    acc, speed, min_gap = drive_behind(
        AggressiveDriver(AggressiveDriverSpec()),
        60.0 - LENGTH,
        13.4,
        lambda t: -(13.4 - 1.0) / 25.0 if t < 25.0 else 0.0,
        40.0,
    )
    assert abrupt_braking_events(acc, 3.0, speed, DT, 0.3, 3.0) <= 1
    assert min_gap > 0.0
