"""The vectorised planner (issue 12): the batch jerk-profile solver, the plan grid and the
refinement toward a target arrival, each against its scalar reference. Pure logic: no
SUMO, no netconvert."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.config import CAVSpec
from leftturn.planning import inflow_problem, outflow_problem
from leftturn.planning.approach import (
    cruise_grid,
    plan_approach,
    plan_for_arrival_grid,
    plan_grid,
)
from leftturn.planning.profiles import PAPER_BOUNDS, ProfileBounds, _poly_roots


def _bounds_strategy():
    """Inflow bounds around the paper's: positive j' range, J0, T_max, final speeds."""
    return st.builds(
        lambda jlo, jspan, j0, tmax, vlo, vspan: ProfileBounds.from_spec(
            CAVSpec(
                inflow_jerk_slope_min_mps4=jlo,
                inflow_jerk_slope_max_mps4=jlo + jspan,
                initial_jerk_max_mps3=j0,
                inflow_max_duration_s=tmax,
                inflow_speed_min_mps=vlo,
                inflow_speed_max_mps=vlo + vspan,
            )
        ),
        jlo=st.floats(0.05, 1.0),
        jspan=st.floats(0.05, 2.0),
        j0=st.floats(0.3, 4.0),
        tmax=st.floats(3.0, 60.0),
        vlo=st.floats(0.0, 2.0),
        vspan=st.floats(0.2, 3.0),
    )


@settings(max_examples=60, deadline=None)
@given(
    bounds=_bounds_strategy(),
    v0=st.lists(st.floats(0.5, 20.0), min_size=1, max_size=12),
    dist=st.lists(st.floats(0.5, 300.0), min_size=1, max_size=12),
)
def test_batch_equals_each_row_alone(bounds, v0, dist) -> None:
    """Property: solving rows together gives, row by row, what solving each alone gives
    (the one-row path and the array path are the same arithmetic)."""
    n = min(len(v0), len(dist))
    problem = inflow_problem(1.0, 1.0, bounds)
    batch = problem.batch(v0[:n], dist[:n]).solve_analytic()
    for i in range(n):
        one = inflow_problem(v0[i], dist[i], bounds)
        alone = one.solve_analytic()
        assert bool(batch.success[i]) == alone.success
        if one._free_scalar() is not None:
            # The float path for one row is the array path's arithmetic, but for the cube
            # root: math.cbrt and numpy's cbrt differ by an ulp on about half of all inputs
            # (Hypothesis found 12 x 0.03125 / 1.0: 0.721124785153704 against ...042), and
            # the durations built on it by up to a few (8.436702627459756 against ...760,
            # 2.3 ulp): the same to 1e-14.
            row = batch.result(i)
            assert row.duration_s == pytest.approx(alone.duration_s, rel=1e-14, abs=0.0)
            assert row.jerk_slope_mps4 == pytest.approx(alone.jerk_slope_mps4, rel=1e-14, abs=0.0)
        if alone.success:
            assert batch.final_speed_mps[i] == pytest.approx(alone.final_speed_mps, abs=1e-12)
            assert batch.duration_s[i] == pytest.approx(alone.duration_s, rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(bounds=_bounds_strategy(), v0=st.floats(3.0, 20.0), dist=st.floats(2.0, 300.0))
def test_analytic_is_never_worse_than_slsqp(bounds, v0, dist) -> None:
    """Property: the closed-form optimum meets every bound and its |J_T| is no larger than
    what SLSQP finds from its starting points (the four-variable problem of eq. 15). The
    inflow slows the vehicle: v0 above the final-speed bounds (at the bound, the infimum
    is the degenerate T -> 0, which SLSQP approaches and no profile attains)."""
    v0 = max(v0, bounds.inflow_final_speed_mps[1] + 0.5)
    problem = inflow_problem(v0, dist, bounds)
    a = problem.solve_analytic()
    s = problem.solve()
    if s.success:
        assert a.success
    if a.success:
        lo, hi = problem.final_speed_bounds_mps
        assert lo - 1e-9 <= a.final_speed_mps <= hi + 1e-9
        j_lo, j_hi = problem.jerk_slope_bounds_mps4
        assert j_lo - 1e-9 <= a.jerk_slope_mps4 <= j_hi + 1e-9
        j0_max = min(abs(b) for b in problem.initial_jerk_bounds_mps3)
        assert abs(a.initial_jerk_mps3) <= j0_max + 1e-9
        assert a.duration_s <= problem.duration_bounds_s[1] + 1e-9
        assert a.distance_m <= dist + 1e-6
        assert a.acceleration(a.duration_s) == pytest.approx(0.0, abs=1e-9)
    if a.success and s.success:
        assert abs(a.final_jerk_mps3) <= abs(s.final_jerk_mps3) + 1e-6


def test_outflow_batch_known_answer() -> None:
    """Outflows from 0 to 2.5 m/s: the final speed is the outflow's lower bound, j' its
    least negative value unless T would exceed its bound."""
    p = outflow_problem(0.0).batch(np.linspace(0.0, 2.5, 6), np.full(6, np.inf))
    res = p.solve_analytic()
    assert res.success.all()
    np.testing.assert_allclose(res.final_speed_mps, 6.0)
    assert np.all(res.duration_s <= 10.0 + 1e-12) and np.all(res.duration_s >= 5.0 - 1e-12)


@settings(max_examples=100, deadline=None)
@given(
    v0=st.lists(st.floats(1.0, 20.0), min_size=1, max_size=8),
    c=st.floats(1e-3, 1e4),
    p=st.sampled_from([2.0, 3.0]),
)
def test_poly_roots_are_roots(v0, c, p) -> None:
    """Property: every root returned solves |v0 - x| (v0 + x)^p = c within [lo, hi] on
    its side of v0, and no sign change of the polynomial between two roots is missed."""
    v = np.array(v0)
    lo, hi = 0.0, 20.0
    for side in (1.0, -1.0):
        roots = _poly_roots(v, np.array([p]), np.full((1, v.size), c), lo, hi, side)
        for row in roots:
            for x, v_i in zip(row, v, strict=True):
                if math.isnan(x):
                    continue
                assert lo <= x <= hi
                assert side * (v_i - x) >= -1e-12
                assert abs(v_i - x) * (v_i + x) ** p == pytest.approx(c, rel=1e-9, abs=1e-9)
        # Dense sampling finds no sign change on a side where no root was returned.
        for k, v_i in enumerate(v):
            xs = np.linspace(lo, min(hi, v_i), 2001) if side > 0 else np.linspace(v_i, hi, 2001)
            f = np.abs(v_i - xs) * (v_i + xs) ** p - c
            changes = np.count_nonzero(np.diff(np.sign(f)) != 0)
            found = np.count_nonzero(~np.isnan(roots[:, k]))
            assert found >= min(changes, 1)


def test_plan_grid_equals_plan_approach() -> None:
    """Row by row, the vectorised trapezoids are :func:`plan_approach`'s."""
    cruise = cruise_grid((3.0, 15.64))
    for t0, v0, d in [(10.0, 11.0, 250.0), (10.0, 9.0, 80.0), (10.0, 4.0, 35.0)]:
        grid = plan_grid(t0, v0, d, cruise, 1.5, PAPER_BOUNDS)
        for i, c in enumerate(cruise):
            ref = plan_approach(t0, v0, d, float(c), 1.5, PAPER_BOUNDS)
            assert (ref is not None) == bool(grid.fits[i]), (v0, d, c)
            if ref is not None:
                assert grid.arrival_s[i] == pytest.approx(ref.arrival_s, abs=1e-6)
                plan = grid.plan(i)
                for t in np.linspace(t0, ref.arrival_s + 5.0, 7):
                    assert plan.position(t) == pytest.approx(ref.position(t), abs=1e-6)


def test_plan_for_arrival_aims_just_after_the_target() -> None:
    """Between a coarse entry arriving before the target and one after it, the chosen
    trapezoid arrives in [target + 0.05, target + 0.07) s, as the bisection it replaced
    did (or, if the later one arrives before target + 0.05, is that one); the plan it
    returns is the grid's own trapezoid at that cruise speed."""
    cruise = cruise_grid((3.0, 13.4))
    grid = plan_grid(0.0, 11.0, 200.0, cruise, 1.5, PAPER_BOUNDS)
    arr = grid.arrival_s[grid.fits]
    for target in np.linspace(arr.min() + 0.3, arr.max() - 0.3, 9):
        plan = plan_for_arrival_grid(grid, float(target))
        assert plan is not None
        late = arr[arr >= target].min()
        if late < target + 0.05:
            # No cruise speed in the bracket reaches the aim: the late end is the plan.
            assert plan.arrival_s == pytest.approx(late)
        else:
            assert target + 0.05 <= plan.arrival_s < target + 0.07
        ref = plan_approach(0.0, 11.0, 200.0, plan.cruise_mps, 1.5, PAPER_BOUNDS)
        assert ref is not None and ref.arrival_s == pytest.approx(plan.arrival_s, abs=1e-9)
        assert plan.position(plan.arrival_s) == pytest.approx(0.0, abs=1e-6)
    assert plan_for_arrival_grid(grid, float(arr.max()) + 1.0) is None
