"""Intent of the follower: eqs. (1)-(6), the filter and the recogniser (pure logic)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leftturn.config import IntentSpec
from leftturn.intent import (
    KalmanEstimator,
    RawEstimator,
    Recogniser,
    posterior_aggressive,
    posterior_not_aggressive,
)
from leftturn.intent.estimation import (
    finite_accel_mps2,
    finite_speed_mps,
    follower_position_m,
    time_headway_s,
)


def test_eq1_to_eq4_known_answers() -> None:
    assert follower_position_m(100.0, -20.0) == 80.0  # (1)
    assert finite_speed_mps(80.0, 81.2, 1.0, 1.1) == pytest.approx(12.0)  # (2)
    assert finite_accel_mps2(12.0, 12.2, 1.0, 1.1) == pytest.approx(2.0)  # (3)
    assert time_headway_s(-24.0, 12.0) == pytest.approx(2.0)  # (4)
    assert time_headway_s(-24.0, 0.0) is None


def test_raw_estimator_on_exact_motion() -> None:
    est = RawEstimator()
    out = None
    for k in range(5):
        t = 0.1 * k
        own = 100.0 + 10.0 * t
        follower = 50.0 + 8.0 * t + 0.5 * 1.0 * t * t  # a = 1 m/s^2
        out = est.update(t, own, follower - own)
    assert out.position_m == pytest.approx(50.0 + 8.0 * 0.4 + 0.08)
    assert out.accel_mps2 == pytest.approx(1.0)
    assert out.headway_s == pytest.approx((own - follower) / out.speed_mps)


def _noisy_run(estimator, std: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    accels = []
    for k in range(200):
        t = 0.1 * k
        own = 100.0 + 12.0 * t
        follower = 40.0 + 12.0 * t
        out = estimator.update(t, own, follower - own + rng.normal(0, std))
        if k > 50 and out.accel_mps2 is not None:
            accels.append(out.accel_mps2)
    return np.array(accels)


def test_filter_keeps_estimates_sane_where_raw_explodes() -> None:
    """0.3 m of camera noise at 10 Hz: raw second differences swing by tens of m/s^2."""
    raw = _noisy_run(RawEstimator(), 0.3)
    kal = _noisy_run(KalmanEstimator(jerk_psd=4.0, position_std_m=0.3), 0.3)
    assert np.abs(raw).mean() > 10.0
    assert np.abs(kal).mean() < 1.0


def test_bayes_known_answers() -> None:
    # Headway alone: equal spreads, means 1 and 2 s: at 1.5 s, no evidence.
    assert posterior_aggressive(None, 1.5) == pytest.approx(0.5)
    # At 1 s: likelihood ratio exp(((1-2)^2 - 0) / (2 * 0.25)) = e^2.
    assert posterior_aggressive(None, 1.0) == pytest.approx(math.exp(2) / (1 + math.exp(2)))
    # Acceleration alone: log-LR = ((a+2)^2 - (a-2)^2) / (2 sigma^2) = 8a / (2 * 16/9).
    a = 0.5
    lr = math.exp(8 * a / (2 * (4 / 3) ** 2))
    assert posterior_aggressive(a, None) == pytest.approx(lr / (1 + lr))
    # Certainty beyond the class means, whatever the headway.
    assert posterior_aggressive(2.0, 3.0) == 1.0
    assert posterior_aggressive(-2.5, 0.5) == 0.0
    # The prior enters as in eq. (5).
    p = posterior_aggressive(None, 1.5, prior=0.2)
    assert p == pytest.approx(0.2)
    assert posterior_not_aggressive(0.3, 1.2) == pytest.approx(1 - posterior_aggressive(0.3, 1.2))


@given(
    a=st.one_of(st.none(), st.floats(-10, 10)),
    h=st.one_of(st.none(), st.floats(0.01, 500)),
    prior=st.floats(0.01, 0.99),
)
def test_posterior_is_a_probability(a, h, prior) -> None:
    p = posterior_aggressive(a, h, prior)
    assert 0.0 <= p <= 1.0
    assert not math.isnan(p)


def test_recogniser_latches_a_certainty_held() -> None:
    rec = Recogniser(IntentSpec(latch_s=0.5))
    for k in range(4):
        rec.update(0.1 * k, 2.5, None)
    assert rec.latched is None  # 0.3 s of certainty is not enough
    for k in range(4, 8):
        rec.update(0.1 * k, 2.5, None)
    assert rec.latched is True
    rec.update(1.0, -1.0, 3.0)  # later evidence does not undo a settled class
    assert rec.aggressive is True
    other = Recogniser(IntentSpec())
    other.update(0.0, 0.0, 2.5)
    assert other.aggressive is False and other.latched is None


def test_kalman_equals_its_matrix_form() -> None:
    """The filter's float arithmetic is the textbook constant-acceleration Kalman filter
    (x <- F x, P <- F P F^T + Q, update with H = [1, 0, 0]) written with matrices."""
    kal = KalmanEstimator(jerk_psd=4.0, position_std_m=0.3)
    rng = np.random.default_rng(7)
    r = 0.3**2
    x = P = None
    for k in range(60):
        t = 0.1 * k
        own, rel = 12.0 * t, -20.0 + rng.normal(0.0, 0.3)
        est = kal.update(t, own, rel)
        z = own + rel
        if x is None:
            x, P = np.array([z, 0.0, 0.0]), np.diag([r, 25.0, 9.0])
            continue
        dt = 0.1
        F = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        Q = 4.0 * np.array(
            [
                [dt**5 / 20, dt**4 / 8, dt**3 / 6],
                [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                [dt**3 / 6, dt**2 / 2, dt],
            ]
        )
        x, P = F @ x, F @ P @ F.T + Q
        H = np.array([1.0, 0.0, 0.0])
        gain = P @ H / (H @ P @ H + r)
        x = x + gain * (z - H @ x)
        P = (np.eye(3) - np.outer(gain, H)) @ P
        assert (est.position_m, est.speed_mps, est.accel_mps2) == pytest.approx(
            tuple(x), rel=1e-9, abs=1e-9
        )
