"""Known answers for the episode metrics."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from leftturn.metrics.episode import (
    abrupt_braking_events,
    hardest_decel_mps2,
    stops,
    travel_time_s,
    waiting_time_s,
)


def test_abrupt_braking_counts_contiguous_intervals() -> None:
    a = np.array([0, -1, -3.0, -4, -2.9, -3.5, 0, -3, 1])
    assert abrupt_braking_events(a, 3.0) == 3
    assert abrupt_braking_events(a, 5.0) == 0
    assert abrupt_braking_events(np.array([]), 3.0) == 0
    assert abrupt_braking_events(np.array([-6.0]), 3.0) == 1


def test_hardest_decel() -> None:
    assert hardest_decel_mps2(np.array([1.0, -2.5, -0.5])) == 2.5
    assert hardest_decel_mps2(np.array([1.0, 2.0])) == 0.0


def test_stops_and_waiting() -> None:
    v = np.array([5, 0.05, 0.0, 3, 0.0, 4])
    assert stops(v) == 2
    assert waiting_time_s(v, 0.1) == pytest.approx(0.3)
    # Standing still from the first step is not a stop "from above".
    assert stops(np.array([0.0, 0.0, 2.0])) == 0


def test_travel_time_interpolates_the_crossing() -> None:
    traj = pd.DataFrame(
        {
            "time_s": [10.0, 10.1, 10.2],
            "edge": ["A", "A", "B"],
            "lane_pos_m": [0.0, 5.0, 0.5],
            "speed_mps": [10.0, 10.0, 10.0],
        }
    )
    # Seen 0.5 m into B at 10.2 s at 10 m/s: it entered at 10.15 s.
    assert travel_time_s(traj, "B") == pytest.approx(0.15)
    assert np.isnan(travel_time_s(traj, "C"))
