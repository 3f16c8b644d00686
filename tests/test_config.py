"""Scenario spec: paper defaults and validation (pure logic)."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from leftturn.config import ScenarioSpec, load_scenario, scenario_to_toml, validate_scenario
from leftturn.errors import InputError


def test_defaults_are_table_one() -> None:
    s = ScenarioSpec()
    assert s.network.major_lanes == 2
    assert s.network.major_speed_mps == 13.4
    assert s.network.minor_speed_mps == 7.0
    assert s.network.approach_length_m == 337.0
    assert s.network.lane_width_m == 3.6
    assert s.network.minor_lanes == 1
    assert (s.demand.speed_factor_mean, s.demand.speed_factor_std) == (0.9, 0.1)
    assert (s.demand.speed_factor_min, s.demand.speed_factor_max) == (0.7, 1.1)
    assert s.demand.follower_delay_s == 8.0
    assert s.simulation.step_length_s == 0.1
    assert s.signal.mode == "permissive"


def test_spec_is_frozen() -> None:
    s = ScenarioSpec()
    with pytest.raises(ValidationError):
        s.network.lane_width_m = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"network": {"approach_length_m": -1}}, "network.approach_length_m"),
        ({"network": {"bogus": 1}}, "network.bogus"),
        ({"demand": {"opposing_volume_vphpl": 2500}}, "demand.opposing_volume_vphpl"),
        ({"demand": {"speed_factor_min": 0.95}}, "speed_factor_min"),
        ({"demand": {"speed_factor_max": 0.85}}, "speed_factor_max"),
        ({"network": {"lane_width_m": "wide"}}, "network.lane_width_m"),
        ({"signal": {"mode": "flashing"}}, "signal.mode"),
        ({"demand": {"entry_speed_mps": 20.0}}, "entry_speed_mps"),
        ({"nonsense": {}}, "nonsense"),
    ],
)
def test_bad_values_name_the_field(data: dict, field: str) -> None:
    with pytest.raises(InputError) as err:
        validate_scenario(data, source="x.toml")
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("x.toml: ")
    assert field in msg


def test_toml_round_trip(tmp_path) -> None:
    s = ScenarioSpec().with_volume(650)
    p = tmp_path / "s.toml"
    p.write_text(scenario_to_toml(s))
    assert load_scenario(p) == s


def test_missing_file(tmp_path) -> None:
    with pytest.raises(InputError, match="no such file"):
        load_scenario(tmp_path / "nope.toml")


def test_repeated_sweep_values_are_counted_once_each() -> None:
    """1 and 1.0 are one value; the note names each repeated value (found by counting, not
    by a search per value: 40k seeds took 21.6 s that way)."""
    from leftturn.config import load_sweep

    notes: list[str] = []
    s = load_sweep(None, {"volumes_vphpl": [600, 600.0, 800, 800, 1000]}, notes.append)
    assert s.volumes_vphpl == (600.0, 800.0, 1000.0)
    assert notes == ["volumes_vphpl: removed 2 repeated (600, 600.0, 800)"]
    seeds = [*range(1, 50_001), 7]
    notes.clear()
    assert len(load_sweep(None, {"seeds": seeds}, notes.append).seeds) == 50_000
    assert notes == ["seeds: removed 1 repeated (7)"]
