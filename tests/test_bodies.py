"""The truth metric on the recorded bodies (``metrics.bodies``): known answers on hand-made
traces at several crossing angles, on a curved path against a dense brute force, and its
invariants (symmetry, parallel lanes never meet, a PET of 0 when both are in at once)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.metrics import bodies

L, W = 4.8, 1.8


def straight(
    heading_deg: float, speed_mps: float, t_at_origin_s: float, dt_s: float = 0.1, span_s=6.0
) -> bodies.Track:
    """A body driving straight through the origin (its front there at ``t_at_origin_s``)."""
    t = np.round(np.arange(t_at_origin_s - span_s, t_at_origin_s + span_s, dt_s), 9)
    a = math.radians(heading_deg)
    d = speed_mps * (t - t_at_origin_s)
    return bodies.Track(t, d * math.sin(a), d * math.cos(a), np.full(t.shape, heading_deg), L, W)


def test_corners_known_answer() -> None:
    # Heading east (90 degrees), front at (10, 0): the body lies west of the front.
    c = bodies.corners(np.array([10.0]), np.array([0.0]), np.array([90.0]), 5.0, 2.0)[0]
    np.testing.assert_allclose(c, [[10, 1], [10, -1], [5, -1], [5, 1]], atol=1e-12)
    # Heading north: front left is west.
    c = bodies.corners(np.array([0.0]), np.array([0.0]), np.array([0.0]), 5.0, 2.0)[0]
    np.testing.assert_allclose(c, [[-1, 0], [1, 0], [1, -5], [-1, -5]], atol=1e-12)


@pytest.mark.parametrize("angle_deg", [90.0, 60.0, 30.0, 120.0, 150.0])
@pytest.mark.parametrize("offset_s", [0.37, 1.21, -0.83, 2.5])
def test_pet_of_two_straight_crossings_at_any_angle(angle_deg: float, offset_s: float) -> None:
    """Two bodies of width W crossing at ``angle_deg``: the area where their strips
    overlap is a parallelogram that reaches h = W / (2 sin) + W |cot| / 2 either side of
    the crossing along each path; each occupies it from its front at -h to its rear at
    +h. The PET follows in closed form."""
    va, vb = 12.0, 9.0
    a = straight(90.0, va, 10.0)
    b = straight(90.0 - angle_deg, vb, 10.0 + offset_s)
    s = math.sin(math.radians(angle_deg))
    h = W / (2 * s) + W * abs(math.cos(math.radians(angle_deg))) / (2 * s)
    a_in, a_out = 10.0 - h / va, 10.0 + (h + L) / va
    b_in, b_out = 10.0 + offset_s - h / vb, 10.0 + offset_s + (h + L) / vb
    want = max(0.0, b_in - a_out, a_in - b_out)
    (e,) = bodies.encounters(a, {"b": b})
    assert e.pet_s == pytest.approx(want, abs=2e-3)
    if want > 0:
        assert e.subject == pytest.approx((a_in, a_out), abs=2e-3)
        assert e.foe == pytest.approx((b_in, b_out), abs=2e-3)
    # The parallelogram's area: W^2 / sin.
    assert e.area_m2 == pytest.approx(W * W / s, rel=1e-6)


def test_both_in_the_area_at_once_is_a_pet_of_zero() -> None:
    a = straight(90.0, 10.0, 5.0)
    b = straight(0.0, 10.0, 5.2)
    (e,) = bodies.encounters(a, {"b": b})
    assert e.pet_s == 0.0


def test_vehicles_in_parallel_lanes_never_meet() -> None:
    a = straight(90.0, 10.0, 5.0)
    b = bodies.Track(a.t_s, a.x_m, a.y_m + 2.5, a.angle_deg, L, W)  # the next lane, 2.5 m
    assert bodies.encounters(a, {"b": b}) == []
    c = bodies.Track(a.t_s, a.x_m[::-1], a.y_m + 3.2, a.angle_deg + 180.0, L, W)  # oncoming
    assert bodies.encounters(a, {"c": c}) == []


def arc(t_s: np.ndarray, radius_m: float, speed_mps: float, t0_s: float) -> bodies.Track:
    """A left turn: the front drives east along y = 0, then on the quarter circle
    x^2 + (y - R)^2 = R^2 from (0, 0) to (R, R), then north; at (0, 0) at ``t0_s``."""
    s = speed_mps * (t_s - t0_s)  # arc length past (0, 0)
    quarter = 0.5 * math.pi * radius_m
    x, y, hd = np.empty_like(s), np.empty_like(s), np.empty_like(s)
    before, after = s < 0, s > quarter
    on = ~(before | after)
    x[before], y[before], hd[before] = s[before], 0.0, 90.0
    phi = s[on] / radius_m
    x[on], y[on] = radius_m * np.sin(phi), radius_m * (1 - np.cos(phi))
    # The heading of a body on a curve, as SUMO reports it: from its back to its front.
    hd[on] = 90.0 - np.degrees(phi)
    x[after], y[after], hd[after] = radius_m, radius_m + (s[after] - quarter), 0.0
    return bodies.Track(t_s, x, y, hd, L, W)


def brute_force_pet(a: bodies.Track, b: bodies.Track) -> float:
    """The PET from bodies sampled every millisecond, without sweeps or bisection (the
    area from every tenth of them: scallops of (v dt)^2 / 8 between bodies 10 ms apart
    are below a millimetre)."""
    pa, pb = bodies.bodies(a), bodies.bodies(b)
    area = shapely.intersection(shapely.union_all(pa[::10]), shapely.union_all(pb[::10]))
    ia = np.flatnonzero(shapely.area(shapely.intersection(pa, area)) > bodies.OVERLAP_M2)
    ib = np.flatnonzero(shapely.area(shapely.intersection(pb, area)) > bodies.OVERLAP_M2)
    ta, tb = a.t_s[ia], b.t_s[ib]
    return max(0.0, tb.min() - ta.max(), ta.min() - tb.max())


@pytest.mark.parametrize("offset_s", [-1.7, -0.9, 0.6, 1.4])
def test_pet_on_a_curved_path_matches_a_dense_brute_force(offset_s: float) -> None:
    """A body turning on a 12 m arc against one driving straight south across it at x =
    6 m: the 0.1 s record gives the PET the 1 ms one gives, within a few milliseconds."""
    t = np.round(np.arange(0.0, 12.0, 0.1), 9)
    fine = np.round(np.arange(2.0, 10.0, 0.001), 9)
    turner, turner_fine = arc(t, 12.0, 6.0, 4.0), arc(fine, 12.0, 6.0, 4.0)

    def south(ts: np.ndarray) -> bodies.Track:
        y = 12.0 * (1 - math.cos(0.5)) - 11.0 * (ts - (6.0 + offset_s))
        return bodies.Track(ts, np.full(ts.shape, 6.0), y, np.full(ts.shape, 180.0), L, W)

    (e,) = bodies.encounters(turner, {"s": south(t)})
    assert e.pet_s == pytest.approx(brute_force_pet(turner_fine, south(fine)), abs=5e-3)


@settings(max_examples=40, deadline=None)
@given(
    angle=st.floats(20.0, 160.0),
    offset=st.floats(-3.0, 3.0),
    va=st.floats(2.0, 16.0),
    vb=st.floats(2.0, 16.0),
)
def test_the_pet_is_symmetric_and_not_negative(angle, offset, va, vb) -> None:
    a = straight(90.0, va, 10.0, span_s=25.0 / va)
    b = straight(90.0 - angle, vb, 10.0 + offset, span_s=25.0 / vb)
    (ab,) = bodies.encounters(a, {"b": b})
    (ba,) = bodies.encounters(b, {"a": a})
    assert ab.pet_s >= 0.0
    assert ab.pet_s == pytest.approx(ba.pet_s, abs=1e-9)


def test_tracks_split_a_recording_by_vehicle_in_time_order() -> None:
    import pandas as pd

    frame = pd.DataFrame(
        {
            "vid": ["b", "a", "b", "a"],
            "time_s": [0.2, 0.1, 0.1, 0.0],
            "x_m": [2.0, 1.0, 1.5, 0.0],
            "y_m": [0.0] * 4,
            "angle_deg": [90.0] * 4,
        }
    )
    t = bodies.tracks(frame, L, W)
    assert list(t) == ["a", "b"]
    np.testing.assert_array_equal(t["b"].t_s, [0.1, 0.2])
    np.testing.assert_array_equal(t["b"].x_m, [1.5, 2.0])
    pet, worst = bodies.min_pet([])
    assert math.isnan(pet) and worst is None
