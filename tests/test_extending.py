"""The registries and the public API, as docs/extending.md and the README use them: the
documented examples are run as they are written."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from leftturn import InputError, episode_metrics, followers, strategies
from leftturn.registry import Registry

ROOT = Path(__file__).resolve().parent.parent


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def test_importing_leftturn_does_nothing() -> None:
    code = (
        "import sys, leftturn; print(sorted(m for m in sys.modules "
        "if m.startswith(('leftturn.', 'libsumo', 'traci'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_unknown_names_are_refused_with_the_known_ones() -> None:
    for registry, field in ((strategies, "strategy"), (followers, "follower")):
        with pytest.raises(InputError, match=f"{field}: unknown 'warp'; allowed: .*sumo"):
            registry.get("warp")


def test_entry_points_are_found(monkeypatch) -> None:
    import leftturn.registry as reg

    class EP:
        name, value = "plugged", "math:sqrt"

    monkeypatch.setattr(reg, "entry_points", lambda group: [EP] if group == "x.y" else [])
    r: Registry = Registry("thing", "x.y", {"builtin": "math:floor"})
    assert r.names() == ("builtin", "plugged")
    assert r.get("plugged")(9.0) == 3.0


@pytest.mark.sumo
def test_the_toy_strategy_of_docs_extending_runs(capsys) -> None:
    blocks = _python_blocks(ROOT / "docs" / "extending.md")
    scope: dict = {}
    exec(blocks[0], scope)  # the toy strategy, registered and run
    res = scope["result"]
    s = res.summary
    assert s["strategy"] == "empty-road" and s["leader_went"] is True
    assert s["completed"] and s["safety_ok"], s["safety_violation"]
    from leftturn.config import SweepSpec

    assert "empty-road" in SweepSpec(strategies=("empty-road",)).strategies
    exec(blocks[1], scope)  # the metric
    try:
        from leftturn import ScenarioSpec, run_episode

        again = run_episode(ScenarioSpec().with_volume(600), strategy="base1", seed=1)
        assert again.summary["leader_peak_speed_mps"] > 5.0
    finally:
        episode_metrics._loaded.pop("leader_peak_speed", None)
        strategies._loaded.pop("empty-road", None)


@pytest.mark.sumo
def test_the_readme_example_runs(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    blocks = [b for b in _python_blocks(ROOT / "README.md") if "run_sweep" in b]
    scope: dict = {}
    exec(blocks[0], scope)
    runs = scope["runs"]
    assert len(runs) == 8 and (runs["status"] == "ok").all()
    assert set(runs["strategy"]) == {"base2", "situation-aware"}


def test_the_reports_draw_a_plug_in_strategy_in_its_own_colour_or_a_spare_one() -> None:
    """A plug-in strategy may bring its colour; one that brings none gets a spare colour,
    the same for the same name, never a built-in's (the reports drew an unknown name in
    black, or failed on it)."""
    from leftturn.report.study import COLORS, strategy_color

    try:
        strategies.register("toy-coloured", lambda ctx: None, color="#123456")
        strategies.register("toy-plain", lambda ctx: None)
        assert strategy_color("toy-coloured") == "#123456"
        spare = strategy_color("toy-plain")
        assert spare == strategy_color("toy-plain") and spare not in COLORS.values()
        assert strategy_color("base2") == COLORS["base2"]
    finally:
        strategies._loaded.pop("toy-coloured", None)
        strategies._loaded.pop("toy-plain", None)
