"""Speed profiles, eqs. (12)-(17), and the parabolic path, eq. (7)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.planning import (
    inflow_problem,
    outflow_problem,
    plan_inflow,
    plan_outflow,
)
from leftturn.planning.profiles import JerkProfile
from leftturn.scenario.geometry import parabolic_arc_length


def test_eq12_to_eq14_and_eq17_known_answers() -> None:
    p = JerkProfile(v0_mps=10.0, initial_jerk_mps3=-1.0, jerk_slope_mps4=0.2, duration_s=5.0)
    t = 2.0
    assert p.jerk(t) == pytest.approx(-1.0 + 0.2 * 2)  # (12)
    assert p.acceleration(t) == pytest.approx(-1.0 * 2 + 0.5 * 0.2 * 4)  # (13)
    assert p.speed(t) == pytest.approx(10 + 0.5 * -1 * 4 + 0.2 * 8 / 6)  # (14)
    assert p.position(t) == pytest.approx(10 * 2 + -1 * 8 / 6 + 0.2 * 16 / 24)  # (17)


def test_eq7_known_answer() -> None:
    w = 3.6
    a, b = 2.5 * w, 3.0 * w
    root = math.sqrt(b * b + 16 * a * a)
    expected = root / 2 + b * b / (8 * a) * math.log((4 * a + root) / b)
    assert parabolic_arc_length(a, b) == pytest.approx(expected)
    # Against the arc length of y = 4 a x (b - x) / b^2 summed numerically.
    x = np.linspace(0.0, b, 100001)
    y = 4 * a * x * (b - x) / b**2
    assert parabolic_arc_length(a, b) == pytest.approx(np.hypot(np.diff(x), np.diff(y)).sum())
    # A flat parabola tends to its chord.
    assert parabolic_arc_length(1e-4, 10.0) == pytest.approx(10.0, rel=1e-6)


def test_inflow_paper_case() -> None:
    res = plan_inflow(13.4, 200.0)
    assert res.success
    # Not distance-bound: v_T at its top bound, j' at its lowest, J_T = j' T / 2.
    assert res.final_speed_mps == pytest.approx(2.5)
    assert res.jerk_slope_mps4 == pytest.approx(0.1)
    assert res.duration_s == pytest.approx((12 * (13.4 - 2.5) / 0.1) ** (1 / 3))
    assert res.final_jerk_mps3 == pytest.approx(0.1 * res.duration_s / 2)
    assert res.distance_m == pytest.approx(res.duration_s * (13.4 + 2.5) / 2)


def test_outflow_paper_case() -> None:
    res = plan_outflow(2.5)
    assert res.success
    assert res.final_speed_mps == pytest.approx(6.0)
    assert res.jerk_slope_mps4 == pytest.approx(-0.2)
    assert 5.0 <= res.duration_s <= 10.0
    assert res.acceleration(res.duration_s) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(
    "v0,dist", [(13.4, 200.0), (13.4, 60.0), (15.64, 300.0), (8.0, 30.0), (3.0, 10.0)]
)
def test_inflow_scipy_equals_analytic(v0: float, dist: float) -> None:
    p = inflow_problem(v0, dist)
    a, s = p.solve_analytic(), p.solve()
    assert a.success and s.success
    assert s.final_jerk_mps3 == pytest.approx(a.final_jerk_mps3, abs=1e-5)
    assert s.duration_s == pytest.approx(a.duration_s, abs=1e-3)


@pytest.mark.parametrize("v0", [0.0, 0.1, 1.0, 2.5, 4.0])
def test_outflow_scipy_equals_analytic(v0: float) -> None:
    p = outflow_problem(v0)
    a, s = p.solve_analytic(), p.solve()
    assert a.success and s.success
    assert s.final_jerk_mps3 == pytest.approx(a.final_jerk_mps3, abs=1e-5)


def test_infeasible_inflow_says_so() -> None:
    # 13.4 m/s down to 2.5 m/s in 5 m is beyond every jerk bound.
    assert not plan_inflow(13.4, 5.0).success
    assert not inflow_problem(13.4, 5.0).solve().success


def _check_bounds(res, problem, distance: float | None) -> None:
    tol = 1e-7
    lo, hi = problem.final_speed_bounds_mps
    assert lo - tol <= res.final_speed_mps <= hi + tol
    jlo, jhi = problem.jerk_slope_bounds_mps4
    assert jlo - tol <= res.jerk_slope_mps4 <= jhi + tol
    j0lo, j0hi = problem.initial_jerk_bounds_mps3
    assert j0lo - tol <= res.initial_jerk_mps3 <= j0hi + tol
    tlo, thi = problem.duration_bounds_s
    assert tlo - tol <= res.duration_s <= thi + tol
    assert res.acceleration(res.duration_s) == pytest.approx(0.0, abs=1e-9)  # a(T) = 0
    ts = np.linspace(0.0, res.duration_s, 200)
    assert min(res.speed(t) for t in ts) >= -tol  # v >= 0
    p = res.profile
    T = res.duration_s
    eq17 = p.v0_mps * T + p.initial_jerk_mps3 * T**3 / 6 + p.jerk_slope_mps4 * T**4 / 24
    assert res.distance_m == pytest.approx(eq17)
    if distance is not None:
        assert res.distance_m <= distance + 1e-6


@settings(max_examples=150, deadline=None)
@given(v0=st.floats(2.6, 20.0), dist=st.floats(1.0, 400.0))
def test_inflow_properties(v0: float, dist: float) -> None:
    problem = inflow_problem(v0, dist)
    res = problem.solve_analytic()
    if res.success:
        _check_bounds(res, problem, dist)


@settings(max_examples=100, deadline=None)
@given(v0=st.floats(0.0, 4.9))
def test_outflow_properties(v0: float) -> None:
    problem = outflow_problem(v0)
    res = problem.solve_analytic()
    assert res.success
    _check_bounds(res, problem, None)


def test_the_outflow_reaches_the_networks_minor_road_speed_with_the_printed_width():
    """cav.outflow_speed_from = network: eq. (16)'s "up to the minor road's speed" on a
    faster road moves the bounds up, their width kept; never below the printed ones, and
    the paper's own 7 m/s leaves them as printed."""
    from leftturn.config import CAVSpec
    from leftturn.planning.approach import outflow_for
    from leftturn.planning.profiles import ProfileBounds

    spec = CAVSpec()
    printed = ProfileBounds.from_spec(spec)
    assert ProfileBounds.from_spec(spec, outflow_top_mps=7.0) == printed
    assert ProfileBounds.from_spec(spec, outflow_top_mps=5.0) == printed
    fast = ProfileBounds.from_spec(spec, outflow_top_mps=11.0)
    assert fast.outflow_final_speed_mps == (10.0, 11.0)
    assert fast.inflow_final_speed_mps == printed.inflow_final_speed_mps
    for v0 in (0.0, spec.inflow_speed_max_mps):
        out = outflow_for(v0, fast)
        assert out.success and 10.0 - 1e-9 <= out.speed(out.duration_s) <= 11.0 + 1e-9


@pytest.mark.sumo
def test_the_cav_turns_at_the_speed_of_the_roads_it_turns_between(network_dir):
    """Eq. (16)'s bounds come from the minor road (the default, ``network``): on a junction
    whose minor road runs at 13.4 m/s the CAV crosses the junction faster (up to the turn
    path's own limit) than read as printed (``spec``: 6-7 m/s on any junction). Safe either
    way (the bodies' PET), on seeds 3 and 5 at a light opposing flow."""
    from leftturn.config import ScenarioSpec
    from leftturn.experiment.episode import run_episode

    top: dict[str, list[float]] = {}
    for reading in ("network", "spec"):
        spec = ScenarioSpec.model_validate(
            {"network": {"minor_speed_mps": 13.4}, "cav": {"outflow_speed_from": reading}}
        ).with_volume(300)
        for seed in (3, 5):
            r = run_episode(spec, "situation-aware", "aggressive", seed, network_dir=network_dir)
            assert r.summary["completed"] and r.summary["safety_ok"], r.summary
            tr = r.trajectories
            inside = tr[(tr.vid == "leader") & tr.edge.str.startswith(":")]
            assert len(inside) > 0
            top.setdefault(reading, []).append(float(inside.speed_mps.max()))
    assert ScenarioSpec().cav.outflow_speed_from == "network"
    assert all(v <= 7.0 + 1e-6 for v in top["spec"]), top
    assert all(n > s + 0.5 for n, s in zip(top["network"], top["spec"], strict=True)), top


_finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(
    v0=st.floats(0.0, 30.0),
    j0=_finite,
    js=_finite,
    duration=st.floats(0.0, 20.0),
    lead=st.one_of(st.just(0.0), st.just(-0.0), st.floats(-20.0, 20.0)),
    times=st.lists(st.floats(-10.0, 60.0), min_size=1, max_size=20),
)
def test_position_fn_is_position_to_the_bit(v0, j0, js, duration, lead, times) -> None:
    """The root finding's fast path gives the very float Eq. (17) gives, before 0, inside
    [0, T] and past T, so the CAV's plans (and Table I's episodes) do not move."""
    profile = JerkProfile(v0, j0, js, duration)
    fn = profile.position_fn(lead)
    for t in [*times, 0.0, -0.0, duration]:
        expected = profile.position(t) - lead if lead else profile.position(t)
        got = fn(t)
        assert got == expected and math.copysign(1.0, got) == math.copysign(1.0, expected), (
            t,
            got,
            expected,
        )


@settings(max_examples=300, deadline=None)
@given(
    v0=st.floats(0.0, 30.0),
    j0=st.floats(0.0, 20.0),
    js=st.floats(-5.0, 0.0),
    duration=st.floats(0.0, 20.0),
    lead=st.one_of(st.just(0.0), st.floats(-20.0, 20.0)),
    targets=st.lists(st.floats(-30.0, 400.0), min_size=1, max_size=10),
    t_end=st.sampled_from([60.0, 7.5]),
)
def test_reach_fn_is_the_bisection_to_the_bit(v0, j0, js, duration, lead, targets, t_end) -> None:
    """The planner's inline root finding gives the very time ``first_time_at_s`` gives on
    the same profile: before the start (0), beyond the horizon (inf) and between."""
    from leftturn.planning.gaps import first_time_at_s

    profile = JerkProfile(v0, j0, js, duration)
    reach = profile.reach_fn(lead, t_end)
    for target in [*targets, profile.position(t_end / 3.0) - lead]:
        assert reach(target) == first_time_at_s(profile.position_fn(lead), target, t_end)


def test_the_briskest_launch_known_answer() -> None:
    """From standstill to the network's 9-10 m/s: the least T with |J0| = 6 dv / T^2 <= 1.5
    and |j'| = 12 dv / T^3 <= 0.6 is sqrt(6 * 9 / 1.5) = 6.0 s (the slope bound alone
    would allow 5.65 s); the gentlest eq. (16) takes cbrt(12 * 9 / 0.2) = 8.14 s."""
    from leftturn.config import CAVSpec
    from leftturn.planning.approach import outflow_for
    from leftturn.planning.profiles import ProfileBounds, briskest_launch

    fast = ProfileBounds.from_spec(CAVSpec(), outflow_top_mps=10.0)
    brisk = outflow_for(0.0, briskest_launch(0.0, fast))
    gentle = outflow_for(0.0, fast)
    assert brisk.success and gentle.success
    assert brisk.duration_s == pytest.approx(6.0)
    assert brisk.final_speed_mps == pytest.approx(9.0)
    assert brisk.initial_jerk_mps3 == pytest.approx(1.5)
    assert gentle.duration_s == pytest.approx(math.cbrt(540.0))
    # Already at the lower final speed: nothing to shorten.
    assert briskest_launch(9.0, fast) is fast


@settings(max_examples=100, deadline=None)
@given(v0=st.floats(0.0, 2.5), top=st.floats(7.0, 16.0))
def test_the_briskest_launch_holds_every_printed_bound_and_is_never_behind(
    v0: float, top: float
) -> None:
    """From standing or rolling in (up to the inflow's top speed): the briskest launch
    keeps eq. (16)'s bounds (its T_max only shorter), and is at or ahead of the gentlest
    at every moment until the gentlest ends."""
    from leftturn.config import CAVSpec
    from leftturn.planning.approach import outflow_for
    from leftturn.planning.profiles import ProfileBounds, briskest_launch

    bounds = ProfileBounds.from_spec(CAVSpec(), outflow_top_mps=top)
    brisk_bounds = briskest_launch(v0, bounds)
    brisk, gentle = outflow_for(v0, brisk_bounds), outflow_for(v0, bounds)
    assert brisk.success and gentle.success
    _check_bounds(brisk, outflow_problem(v0, bounds), None)
    assert brisk.duration_s <= gentle.duration_s + 1e-9
    for t in np.linspace(0.0, gentle.duration_s, 60):
        assert brisk.position(t) >= gentle.position(t) - 1e-9
