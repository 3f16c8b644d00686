"""The follower aggressiveness spectrum (issue 13, first piece): the driver model between
the careful and the aggressive driver. Pure logic."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.test_drivers import DT, follow_a_stopping_leader

from leftturn.config import AggressiveDriverSpec, NormalDriverSpec, ScenarioSpec
from leftturn.control.follower import (
    AggressiveDriver,
    DriverObservation,
    NormalDriver,
    SpectrumDriver,
)
from leftturn.registry import followers
from leftturn.sensing.perception import LeadPerception

N, A = NormalDriverSpec(), AggressiveDriverSpec()


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(
        st.tuples(
            st.floats(0.0, 16.0),
            st.one_of(st.none(), st.tuples(st.floats(0.1, 80.0), st.floats(0.0, 16.0))),
        ),
        min_size=1,
        max_size=40,
    )
)
def test_the_ends_are_the_two_drivers(steps) -> None:
    """Property: at level 0 every acceleration is the careful driver's, at level 1 the
    aggressive driver's (stateful: over the same sequence)."""
    pairs = [
        (SpectrumDriver(N, A, 0.0), NormalDriver(N)),
        (SpectrumDriver(N, A, 1.0), AggressiveDriver(A)),
    ]
    for v, lead in steps:
        seen = None if lead is None else LeadPerception(lead[0], lead[1], 0.0)
        obs = DriverObservation(0.0, v, 13.4, seen, DT)
        for mine, ref in pairs:
            assert mine.accel(obs) == ref.accel(obs)


def test_parameters_move_with_the_level() -> None:
    """Headway shortens, launch strengthens and braking comes later, linearly."""
    levels = np.linspace(0.0, 1.0, 5)
    drivers = [SpectrumDriver(N, A, float(x)) for x in levels]
    head = [d._careful.spec.headway_s for d in drivers]
    launch = [d._bold.spec.accel_mps2 for d in drivers]
    trigger = [d._bold.spec.trigger_decel_mps2 for d in drivers]
    assert head[0] == N.headway_s and head[-1] == A.headway_s
    assert np.all(np.diff(head) < 0) and np.all(np.diff(launch) > 0)
    assert trigger[0] == N.comfort_decel_mps2 and trigger[-1] == A.trigger_decel_mps2
    assert np.allclose(np.diff(trigger, 2), 0.0)


def test_more_aggressive_brakes_harder_behind_a_hard_stop() -> None:
    """A mechanism: behind a leader braking at 3 m/s^2 to a stop, each driver starting at
    its own headway, the hardest deceleration grows from the careful to the aggressive
    end, and none of them touches."""
    hardest = []
    for level in (0.0, 0.5, 1.0):
        d = SpectrumDriver(N, A, level)
        peak, min_gap, _ = follow_a_stopping_leader(d, d._careful.spec.headway_s, 3.0)
        assert min_gap > 0.0
        hardest.append(peak)
    assert hardest[0] < hardest[1] < hardest[2]


def test_registered_and_read_from_the_scenario() -> None:
    spec = ScenarioSpec.model_validate({"spectrum": {"level": 0.25}})
    driver = followers.get("spectrum")(spec)
    assert isinstance(driver, SpectrumDriver) and driver.level == 0.25
    with pytest.raises(ValueError, match="level"):
        ScenarioSpec.model_validate({"spectrum": {"level": 1.5}})
