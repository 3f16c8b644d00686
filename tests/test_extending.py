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
    from leftturn import ScenarioSpec, run_episode
    from leftturn.config import validate_scenario
    from leftturn.registry import sweep_dimensions

    try:
        exec(blocks[1], scope)  # a strategy's own parameters
        spec = validate_scenario({"strategy": {"cautious": {"clear_m": 200.0}}})
        assert spec.strategy_params("cautious").clear_m == 200.0
        assert ScenarioSpec().strategy_params("cautious").clear_m == 150.0
        with pytest.raises(InputError, match=r"strategy\.cautious\.clear_m: .*greater than 0"):
            validate_scenario({"strategy": {"cautious": {"clear_m": -1.0}}})
        cautious = run_episode(spec.with_volume(600), strategy="cautious", seed=1).summary
        assert cautious["completed"] and cautious["strategy"] == "cautious"
        exec(blocks[2], scope)  # a sweep dimension over it
        sweep_dimensions.register("clear_distances_m", scope["CLEAR"])
        at = ScenarioSpec().with_dimensions({"clear_distances_m": 100.0})
        assert scope["CLEAR"].read(at) == 100.0
        exec(blocks[3], scope)  # the metric
        again = run_episode(ScenarioSpec().with_volume(600), strategy="base1", seed=1)
        assert again.summary["leader_peak_speed_mps"] > 5.0
    finally:
        episode_metrics._loaded.pop("leader_peak_speed", None)
        sweep_dimensions._loaded.pop("clear_distances_m", None)
        for name in ("empty-road", "cautious"):
            strategies._loaded.pop(name, None)


@pytest.mark.sumo
def test_the_readme_example_runs(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    blocks = [b for b in _python_blocks(ROOT / "README.md") if "run_sweep" in b]
    scope: dict = {}
    exec(blocks[0], scope)
    runs = scope["runs"]
    assert len(runs) == 8 and (runs["status"] == "ok").all()
    assert set(runs["strategy"]) == {"base2", "situation-aware"}


def test_the_reports_draw_a_plug_in_strategy_in_its_own_colour_and_label_or_a_spare() -> None:
    """A plug-in strategy may bring its colour; one that brings none gets a spare colour,
    the same for the same name, never a built-in's (the reports drew an unknown name in
    black, or failed on it)."""
    from leftturn.report.study import COLORS, strategy_color, strategy_label

    try:
        strategies.register("toy-coloured", lambda ctx: None, color="#123456", label="Toy")
        strategies.register("toy-plain", lambda ctx: None)
        assert strategy_color("toy-coloured") == "#123456"
        assert (
            strategy_label("toy-coloured") == "Toy" and strategy_label("toy-plain") == "toy-plain"
        )
        assert strategy_label("base1") == "base #1"
        spare = strategy_color("toy-plain")
        assert spare == strategy_color("toy-plain") and spare not in COLORS.values()
        assert strategy_color("base2") == COLORS["base2"]
    finally:
        strategies._loaded.pop("toy-coloured", None)
        strategies._loaded.pop("toy-plain", None)


# -- a plug-in package: its strategy's own [strategy.toy] parameters and its sweep dimension
_TOY_PACKAGE = '''
"""A plug-in: a strategy with its own parameters and a sweep dimension over one of them."""
from pydantic import BaseModel, ConfigDict, Field

from leftturn.config import SweepDimension
from leftturn.registry import Strategy


class ToyParams(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    crossing_mps: float = Field(5.0, gt=0.0, le=8.0)
    """Speed it turns at, m/s."""
    clear_m: float = Field(150.0, gt=0.0)
    """No opposing car this far before the opposing stop line, m."""


class Toy:
    """Stops at the line, turns at ``crossing_mps`` onto a road empty for ``clear_m``."""

    def __init__(self, ctx) -> None:
        self.p = ctx.params
        self.stop_line_m = ctx.junction.stop_line_route_m
        self.limit_mps = ctx.junction.major_speed_mps
        self.going = False

    def act(self, obs) -> float:
        ego, dt = obs.ego, obs.dt_s
        to_line = self.stop_line_m - ego.route_pos_m
        empty = not any(-15.0 < d.to_stop_line_m < self.p.clear_m for d in obs.front.detections)
        if self.going or (empty and obs.signal.green and to_line < 1.0):
            self.going = True
            return min(ego.speed_mps + 2.0 * dt, self.p.crossing_mps)
        room = max(to_line - 0.5, 0.0)
        return min(self.limit_mps, ego.speed_mps + 1.5 * dt, (2.0 * 1.5 * room) ** 0.5)

    def summary(self) -> dict:
        return {"crossing_mps": self.p.crossing_mps, "clear_m": self.p.clear_m}


TOY = Strategy(Toy, "av", params=ToyParams)


def _set_crossing(data, value) -> None:
    data.setdefault("strategy", {}).setdefault("toy", {})["crossing_mps"] = value


CROSSING = SweepDimension(
    "--toy-crossing",
    "toy_crossing_mps",
    _set_crossing,
    read=lambda spec: spec.strategy_params("toy").crossing_mps,
    help="The toy strategy's turning speeds, m/s.",
)
'''


@pytest.fixture
def toy_plugin(tmp_path: Path) -> dict[str, str]:
    """The toy package installed the way pip installs one (a module and its dist-info with
    entry points) on a path of its own: the environment that sees it."""
    site = tmp_path / "site"
    (site / "toyplug").mkdir(parents=True)
    (site / "toyplug" / "__init__.py").write_text(_TOY_PACKAGE)
    info = site / "toyplug-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toyplug\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[leftturn.strategies]\ntoy = toyplug:TOY\n\n"
        "[leftturn.sweep_dimensions]\ntoy_crossings_mps = toyplug:CROSSING\n"
    )
    import os

    return {**os.environ, "PYTHONPATH": str(site)}


@pytest.mark.sumo
@pytest.mark.slow  # 21 s: the default suite keeps under 5 minutes on 2 cores
def test_a_plug_in_strategy_with_its_parameters_and_dimension_runs_end_to_end(
    toy_plugin, tmp_path: Path
) -> None:
    """From the command line, with nothing of the plug-in in leftturn: the dimension's flag
    is offered, ``[strategy.toy]`` reaches the controller validated, each flag value is its
    own episode with its column, and a bad value is one line naming the field."""
    import pandas as pd
    from tests.conftest import cli

    helped = cli("sweep", "--help", env=toy_plugin)
    assert "--toy-crossing" in helped.stdout and "turning speeds" in helped.stdout
    study = tmp_path / "toy.toml"
    study.write_text(
        'strategies = ["toy"]\nvolumes_vphpl = [600]\nseeds = [1, 2]\n'
        "[scenario.strategy.toy]\nclear_m = 180.0\n"
    )
    db = tmp_path / "toy.sqlite"
    ran = cli("sweep", str(study), "--db", str(db), "--toy-crossing", "4,6", env=toy_plugin)
    assert ran.returncode == 0, ran.stderr
    out = tmp_path / "runs.csv"
    assert cli("export", "--db", str(db), "--to", str(out), env=toy_plugin).returncode == 0
    runs = pd.read_csv(out)
    assert len(runs) == 4 and set(runs["strategy"]) == {"toy"}
    assert sorted(runs["toy_crossing_mps"]) == [4.0, 4.0, 6.0, 6.0]
    # What the controller was handed: the flag's value and the TOML's, the rest defaults.
    assert (runs["leader_crossing_mps"] == runs["toy_crossing_mps"]).all()
    assert (runs["leader_clear_m"] == 180.0).all()
    assert runs["completed"].all()

    before = db.read_bytes()
    bad = cli("sweep", str(study), "--db", str(db), "--toy-crossing", "20", env=toy_plugin)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
    assert "strategy.toy.crossing_mps" in bad.stderr and "8" in bad.stderr
    assert db.read_bytes() == before
    spec = tmp_path / "typo.toml"
    spec.write_text("[strategy.toy]\ncrosing_mps = 3.0\n")
    typo = cli("run", "--spec", str(spec), "--strategy", "toy", "--seed", "1", env=toy_plugin)
    assert typo.returncode == 2 and "strategy.toy.crosing_mps: unknown key" in typo.stderr
    # Without the package the section is refused by name, and so is the flag.
    plain = cli("run", "--spec", str(spec), "--strategy", "base1", "--seed", "1")
    assert plain.returncode == 2 and "strategy.toy: unknown strategy" in plain.stderr
    assert "--toy-crossing" not in cli("sweep", "--help").stdout


@pytest.mark.sumo
def test_the_readme_episode_example_runs() -> None:
    blocks = [b for b in _python_blocks(ROOT / "README.md") if "Episode(" in b]
    scope: dict = {}
    exec(blocks[0], scope)
    s = scope["result"].summary
    assert s["completed"] and s["seed"] == 3 and s["strategy"] == "situation-aware"


@pytest.mark.sumo
def test_a_plug_in_that_does_not_load_is_one_line_naming_it(toy_plugin, tmp_path: Path) -> None:
    """An installed plug-in whose module is missing: every command that needs it stops with
    one line naming the entry point and what to do, exit code 2, no traceback."""
    from tests.conftest import cli

    info = Path(toy_plugin["PYTHONPATH"]) / "toyplug-0.1.dist-info" / "entry_points.txt"
    info.write_text(info.read_text() + "broken_dimension = toyplug_not_there:WHATEVER\n")
    for args in (("sweep", "--help"), ("run", "--strategy", "base1", "--seed", "1")):
        proc = cli(*args, env=toy_plugin)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        line = proc.stderr.strip()
        assert len(line.splitlines()) == 1
        assert "sweep dimension 'broken_dimension': cannot be loaded from" in line
        assert "toyplug_not_there:WHATEVER" in line and "uninstall" in line
