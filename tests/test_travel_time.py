"""Base AV #2's optimisation, eqs. (18)-(19): SciPy against the closed form."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.planning.travel_time import TravelTimeProblem, phase_times_s, stopping_distance_m


def test_eq18_known_answer() -> None:
    # 0.5 s * 13.4 m/s + 13.4^2 / (2 * 1.5) = 6.7 + 59.853
    assert stopping_distance_m(13.4, 0.5, -1.5) == pytest.approx(66.5533, abs=1e-4)
    assert stopping_distance_m(13.4, 0.5, 1.5) == stopping_distance_m(13.4, 0.5, -1.5)


def test_eq19_phase_times_known_answer() -> None:
    dt1, dt2 = phase_times_s(270.0, 13.4, 12.5, 1.5)
    assert dt1 == pytest.approx(0.6)
    # d_in / v_max - (v_max^2 - v_in^2) / (2 a_in v_max)
    assert dt2 == pytest.approx(270.0 / 13.4 - (13.4**2 - 12.5**2) / (2 * 1.5 * 13.4))


def test_paper_case_solves_to_the_upper_corner() -> None:
    p = TravelTimeProblem(d_in_m=337.0 - stopping_distance_m(13.4, 0.5, 1.5), v_max_mps=13.4)
    res = p.solve()
    assert res.success
    assert res.v_in_mps == pytest.approx(12.5, abs=1e-6)
    assert res.a_in_mps2 == pytest.approx(1.5, abs=1e-6)
    assert res.t_stop_s == pytest.approx(p.solve_closed_form().t_stop_s, abs=1e-6)
    assert res.dt1_s + res.dt2_s == pytest.approx(res.t_stop_s)


@settings(max_examples=50, deadline=None)
@given(
    d_in=st.floats(60.0, 600.0),
    v_max=st.floats(12.6, 20.0),
    v_lo=st.floats(5.0, 11.0),
    a_hi=st.floats(0.6, 3.0),
)
def test_scipy_matches_closed_form(d_in, v_max, v_lo, a_hi) -> None:
    p = TravelTimeProblem(
        d_in_m=d_in,
        v_max_mps=v_max,
        v_in_bounds_mps=(v_lo, 12.5),
        a_in_bounds_mps2=(0.5, a_hi),
        t_max_s=600.0,
    )
    num, exact = p.solve(), p.solve_closed_form()
    assert num.success == exact.success
    if exact.success:
        assert num.t_stop_s == pytest.approx(exact.t_stop_s, abs=1e-5)
        assert p.v_in_bounds_mps[0] - 1e-9 <= num.v_in_mps <= p.v_in_bounds_mps[1] + 1e-9
        assert 0.5 - 1e-9 <= num.a_in_mps2 <= a_hi + 1e-9


def test_infeasible_when_t_max_is_too_short() -> None:
    res = TravelTimeProblem(d_in_m=1000.0, v_max_mps=13.4, t_max_s=30.0).solve()
    assert not res.success
