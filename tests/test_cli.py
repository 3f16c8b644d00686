"""The command line, as a user runs it: real processes, exit codes, one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from tests.conftest import LEFTTURN


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*LEFTTURN, *args], capture_output=True, text=True, timeout=300)


def _one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    for n in needles:
        assert n in lines[0]


@pytest.mark.parametrize(
    ("toml", "needles"),
    [
        ("[network]\nwidth = 3\n", ("network.width", "unknown key")),
        ("[network]\nlane_width_m = 'wide'\n", ("network.lane_width_m",)),
        ("[network]\napproach_length_m = -5\n", ("network.approach_length_m", "greater than")),
        ("[demand]\nopposing_volume_vphpl = 2400\n", ("opposing_volume_vphpl", "1800")),
        ("[demand]\nspeed_factor_min = 0.95\n", ("speed_factor_min",)),
        ("[demand\n", ("not valid TOML",)),
        # Strict types: no string for a number, no bool for a count or a string for a bool.
        ('[network]\nlane_width_m = "3.6"\n', ("network.lane_width_m", "valid number")),
        ("[network]\nmajor_lanes = true\n", ("network.major_lanes", "valid integer")),
        ('[cav]\nplan_beyond_coverage = "yes"\n', ("cav.plan_beyond_coverage", "boolean")),
        ("[simulation]\nstep_length_s = 1e-9\n", ("step_length_s", "0.001")),
        # Beyond 0.5 s the envelope is not shown to hold (a 1.0 s step kept 0.96 s of PET).
        ("[simulation]\nstep_length_s = 1.0\n", ("step_length_s", "0.5")),
        ("[demand]\nwarmup_s = nan\n", ("demand.warmup_s",)),
    ],
)
def test_bad_scenario_file(tmp_path: Path, toml: str, needles: tuple[str, ...]) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(toml)
    _one_line_error(run("scenario", "show", str(p)), str(p), *needles)
    _one_line_error(run("run", "--spec", str(p)), *needles)


def test_non_utf8_file(tmp_path: Path) -> None:
    p = tmp_path / "latin1.toml"
    p.write_bytes("[network]\n# caf\u00e9\n".encode("latin-1"))
    _one_line_error(run("scenario", "show", str(p)), str(p), "UTF-8")


def test_version() -> None:
    proc = run("--version")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("leftturn 0.") and lines[1].startswith("SUMO 1.")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("study", "--help"), "every section but [network]"),
        (("scenario", "import-osm", "--help"), "(for [pedestrians])"),
    ],
)
def test_help_names_config_sections_as_written(args, needle) -> None:
    # Rich markup once swallowed "[network]" as a tag, leaving "every section but )."
    proc = run(*args)
    assert proc.returncode == 0, proc.stderr
    assert needle in " ".join(proc.stdout.split())


@pytest.mark.parametrize(
    "args",
    [
        ("run", "--out", "{file}"),
        ("scenario", "build", "--out", "{file}"),
        ("report", "--db", "{db}", "--out", "{file}"),
        ("export", "--db", "{db}", "--to", "{dir}/missing/runs.csv"),
        ("export", "--db", "{db}", "--to", "{dir}/folder.csv"),
        ("run", "--out", "/proc/leftturn-cannot-be-here/ep"),
    ],
)
def test_bad_output_paths_are_refused(tmp_path: Path, args) -> None:
    from leftturn.store.sqlite import ResultsStore

    afile = tmp_path / "afile"
    afile.write_text("keep me")
    (tmp_path / "folder.csv").mkdir()
    db = tmp_path / "r.sqlite"
    ResultsStore(db).close()  # an empty results database
    fill = {"file": str(afile), "db": str(db), "dir": str(tmp_path)}
    _one_line_error(run(*(a.format(**fill) for a in args)))
    assert afile.read_text() == "keep me"


def test_missing_file(tmp_path: Path) -> None:
    _one_line_error(run("run", "--spec", str(tmp_path / "no.toml")), "no such file")


def test_unknown_strategy_and_follower() -> None:
    _one_line_error(run("run", "--strategy", "warp"), "strategy", "warp", "allowed")
    _one_line_error(run("run", "--follower", "ghost"), "follower", "ghost", "allowed")


def test_volume_out_of_range() -> None:
    _one_line_error(run("run", "--volume", "5000"), "opposing_volume_vphpl")


def test_show_prints_the_resolved_spec() -> None:
    proc = run("scenario", "show")
    assert proc.returncode == 0
    assert "approach_length_m = 337.0" in proc.stdout
    assert "[demand]" in proc.stdout


@pytest.mark.sumo
def test_build_writes_sumo_files(tmp_path: Path) -> None:
    proc = run("scenario", "build", "--out", str(tmp_path / "s"))
    assert proc.returncode == 0, proc.stderr
    for name in (
        "net.nod.xml",
        "net.edg.xml",
        "net.con.xml",
        "net.net.xml",
        "routes.rou.xml",
        "scenario.sumocfg",
        "scenario.toml",
    ):
        assert (tmp_path / "s" / name).is_file()


@pytest.mark.sumo
def test_run_json() -> None:
    proc = run("run", "--volume", "800", "--seed", "3", "--json")
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    for key in (
        "strategy",
        "follower",
        "volume_vphpl",
        "seed",
        "leader_travel_time_s",
        "follower_travel_time_s",
        "follower_abrupt_brakes",
        "collisions",
        "completed",
    ):
        assert key in s
    assert s["volume_vphpl"] == 800 and s["seed"] == 3


@pytest.mark.sumo
def test_run_out_relative_path(tmp_path: Path) -> None:
    """SUMO resolves output paths against the sumocfg's folder; a relative --out works."""
    proc = subprocess.run(
        [*LEFTTURN, "run", "--volume", "600", "--seed", "1", "--out", "ep", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("ssm.xml", "tripinfo.xml", "summary.json", "scenario.sumocfg"):
        assert (tmp_path / "ep" / name).is_file()
    assert not (tmp_path / "ep" / "ep").exists()
    s = json.loads(proc.stdout)
    assert s["sumo_version"].startswith("1.") and s["backend"] == "libsumo"
    assert s["leftturn_version"].startswith("0.") and len(s["scenario_hash"]) == 16


@pytest.mark.sumo
def test_a_collision_of_a_controlled_vehicle_fails_loudly(tmp_path: Path) -> None:
    """A blind AV (its front camera sees 0.5 m) turns into strict opposing traffic: the
    truth metrics catch it (collision or PET below the margin; seeds 1-4 at 1000 veh/h/lane
    all fail). The run must say so and exit non-zero; a sweep records it as failed."""
    blind = "[sensors]\nfront_camera_range_m = 0.5\n"
    spec = tmp_path / "blind.toml"
    spec.write_text(blind)
    proc = run(
        "run",
        "--spec",
        str(spec),
        "--strategy",
        "base1",
        "--volume",
        "1000",
        "--seed",
        "4",
    )
    assert proc.returncode == 1
    assert "SAFETY FAILURE" in proc.stderr and "leader" in proc.stderr
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        'volumes_vphpl = [1000.0]\nseeds = [4]\nstrategies = ["base1"]\n'
        + blind.replace("[sensors]", "[scenario.sensors]")
    )
    db = tmp_path / "r.sqlite"
    proc = run("sweep", str(sweep), "--db", str(db), "--workers", "1")
    # A safety failure is a non-zero exit and a count of its own (it exited 0, its red
    # line lumping safety and time limit together).
    assert proc.returncode == 1 and "1 failed" in proc.stdout
    assert "1 episodes broke the safety invariant" in proc.stderr
    assert "time limit" not in proc.stderr
    from leftturn.store.sqlite import ResultsStore

    with ResultsStore(db, create=False) as store:
        row = store.episodes().iloc[0]
    assert row["status"] == "failed" and "SAFETY FAILURE" in row["error"]
    # Resumed, it is already done, and still counted.
    again = run("sweep", str(sweep), "--db", str(db), "--workers", "1")
    assert again.returncode == 1 and "1 already done" in again.stdout


def test_a_time_out_is_counted_apart_and_exits_zero(tmp_path: Path) -> None:
    """A 12 s time limit: the leader cannot reach its road; recorded failed, counted as a
    time-out, not a safety failure."""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        'volumes_vphpl = [600.0]\nseeds = [1]\nstrategies = ["base1"]\n'
        "[scenario.simulation]\ntime_limit_s = 12.0\n"
    )
    proc = run("sweep", str(sweep), "--db", str(tmp_path / "r.sqlite"), "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    assert "1 episodes reached the time limit" in proc.stderr
    assert "safety" not in proc.stderr.lower()


def test_bench_refuses_bad_input_at_once(tmp_path: Path) -> None:
    _one_line_error(run("bench", "--parallel", "1"), "--parallel")
    _one_line_error(
        run("bench", "--against", str(tmp_path)), "--against", "not a leftturn checkout"
    )
    _one_line_error(run("bench", "--volumes", "0"), "volume")


@pytest.mark.sumo
@pytest.mark.slow  # 13 s: the default suite keeps under 5 minutes on 2 cores
def test_bench_measures_every_row(tmp_path: Path) -> None:
    """One episode per strategy: every row is there, with a value (what they are worth is
    the bench's to say, not a test's)."""
    from leftturn.experiment.bench import append_history, measure

    said: list[str] = []
    rows = measure(
        (1000.0,),
        (3,),
        ("base1", "situation-aware"),
        backend_seeds=1,
        progress=said.append,
        traffic_duration_s=60.0,
    )
    # What it is measuring, as each part starts (the command line puts it on stderr and
    # only the table on stdout).
    assert said[0].startswith("the stack: a sweep of 2 episodes") and len(said) == 5
    names = [r.measure for r in rows]
    for want in (
        "bare sumo, same files",
        "leftturn sweep, 1 worker",
        "episodes per second per core",
        "episodes on TraCI",
        "CAV decision, p99",
        "CAV decision, worst",
        "peak memory, stack",
        "bare sumo steps per second",
        "env steps per second",
        "traffic episode, the stack",
        "traffic, one CAV decision p99",
    ):
        assert want in names
    assert all(r.value > 0 for r in rows)
    hist = tmp_path / "bench" / "history.csv"
    append_history(rows, hist)
    append_history(rows, hist, label="before", version="0.0.0")
    lines = hist.read_text().splitlines()
    assert len(lines) == 1 + 2 * len(rows) and lines[0].startswith("utc,leftturn,sumo")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("scenario", "build", "--seed=-5"), "--seed"),  # a ValueError traceback before
        (("scenario", "build", "--seed=2147483648"), "--seed"),  # a sumocfg SUMO rejects
        (("reproduce", "--workers=-5"), "--workers"),  # accepted before
    ],
)
def test_out_of_range_counts_are_refused_before_anything_is_written(tmp_path, args, needle):
    out = tmp_path / "out"
    _one_line_error(run(*args, "--out", str(out)), needle)
    assert not out.exists()


@pytest.mark.parametrize(
    ("toml", "needles"),
    [
        ("x = " + "[" * 5000 + "]" * 5000 + "\n", ("nested",)),
        ("[network]\napproach_edge = " + "[" * 40 + "]" * 40 + "\n", ("nested deeper than",)),
    ],
)
def test_a_deeply_nested_toml_is_refused_in_one_line(tmp_path: Path, toml, needles) -> None:
    p = tmp_path / "deep.toml"
    p.write_text(toml)
    _one_line_error(run("scenario", "show", str(p)), str(p), *needles)


def test_a_huge_bad_value_is_cut_in_the_error_line(tmp_path: Path) -> None:
    p = tmp_path / "big.toml"
    p.write_text(f'[network]\napproach_length_m = "{"y" * 1_000_000}"\n')
    proc = run("scenario", "show", str(p))
    _one_line_error(proc, "network.approach_length_m")
    assert len(proc.stderr) < 500


@pytest.mark.parametrize(
    ("toml", "needles"),
    [
        ("dimensions = 5\n", ("dimensions", "table of lists")),
        ("dimensions = {v2i_delays_s = 3}\n", ("v2i_delays_s", "must be a list")),
    ],
)
def test_a_sweep_dimension_that_is_no_list_is_refused(tmp_path: Path, toml, needles) -> None:
    p = tmp_path / "sweep.toml"
    p.write_text(toml)
    db = tmp_path / "r.sqlite"
    _one_line_error(run("sweep", str(p), "--db", str(db)), *needles)
    assert not db.exists()


@pytest.mark.parametrize("content", ["", "hello", "<net><edge id='a'"])
def test_a_net_file_that_is_no_network_is_refused_everywhere(tmp_path: Path, content) -> None:
    """run, scenario build and sweep refuse it in one line naming the field; the sweep
    before it makes a database (it used to report 0 ok, 0 failed, 1 errors and exit 0)."""
    (tmp_path / "bad.net.xml").write_text(content)
    spec = tmp_path / "s.toml"
    spec.write_text('[network]\nnet_file = "bad.net.xml"\n')
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('seeds = [1]\n[scenario.network]\nnet_file = "bad.net.xml"\n')
    needles = ("network.net_file", "not a SUMO network")
    _one_line_error(run("run", "--spec", str(spec)), *needles)
    _one_line_error(run("scenario", "build", str(spec), "--out", str(tmp_path / "b")), *needles)
    db = tmp_path / "r.sqlite"
    _one_line_error(run("sweep", str(sweep), "--db", str(db)), *needles)
    assert not db.exists()


def test_a_sweep_over_edges_the_network_lacks_is_refused_first(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('seeds = [1]\n[scenario.network]\napproach_edge = "nope"\n')
    db = tmp_path / "r.sqlite"
    _one_line_error(run("sweep", str(sweep), "--db", str(db)), "network.approach_edge", "nope")
    assert not db.exists()


def test_a_type_error_on_a_flag_is_one_line_not_a_box() -> None:
    proc = run("run", "--seed", "abc")
    _one_line_error(proc, "--seed", "run --help")
    assert "╭" not in proc.stderr
    _one_line_error(run("nosuch"), "No such command")


def test_sigterm_cleans_up_like_ctrl_c(tmp_path: Path) -> None:
    """A sweep stopped with SIGTERM says so, exits 130 and leaves no episode folder (they
    were left behind); what finished is in the database."""
    import os
    import signal
    import time

    env = {**os.environ, "TMPDIR": str(tmp_path)}
    db = tmp_path / "r.sqlite"
    args = ["sweep", "--db", str(db), "--seeds", "1-80", "--strategies", "base1", "--workers", "2"]
    proc = subprocess.Popen([*LEFTTURN, *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob("leftturn-ep-*")) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert list(tmp_path.glob("leftturn-ep-*")), "no episode started"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not list(tmp_path.glob("leftturn-ep-*"))


def test_the_folders_of_killed_episodes_are_swept(tmp_path: Path) -> None:
    from leftturn.experiment.episode import TEMP_PREFIX, sweep_leftovers

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    dead = tmp_path / f"{TEMP_PREFIX}{gone.stdout.strip()}-abc"
    alive = tmp_path / f"{TEMP_PREFIX}{os.getpid()}-def"
    other = tmp_path / "leftturn-networks-0"
    for d in (dead, alive, other):
        d.mkdir()
    assert sweep_leftovers(tmp_path) == 1
    assert not dead.exists() and alive.exists() and other.exists()


def test_a_report_is_written_whole_or_not_at_all(tmp_path: Path) -> None:
    """A report that fails half-way (a full disk) leaves the earlier one as it was, and no
    staging folder; a folder with the user's own files keeps them."""
    from leftturn.cli import _written_whole
    from leftturn.errors import InputError

    out = tmp_path / "report"
    with _written_whole(out) as d:
        (d / "index.html").write_text("old page")
        (d / "fig7.png").write_bytes(b"old figure")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(InputError, match="--out .*report: cannot write the report"):
        with _written_whole(out) as d:
            (d / "fig7.png").write_bytes(b"new figure")
            raise OSError(28, "No space left on device")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    (out / "notes.txt").write_text("mine")
    with _written_whole(out) as d:
        (d / "index.html").write_text("new page")
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "index.html").read_text() == "new page"


def test_study_help_names_every_built_in_study() -> None:
    """The built-in studies are the package's entry points; ``leftturn study --help`` names
    each (it once listed five of seven)."""
    import tomllib

    pyproject = tomllib.loads((Path(__file__).parent.parent / "pyproject.toml").read_text())
    names = pyproject["project"]["entry-points"]["leftturn.studies"]
    proc = run("study", "--help")
    assert proc.returncode == 0
    text = " ".join(proc.stdout.split())
    for name in names:
        assert name in text, name


def test_against_another_checkout_its_own_registries_are_read(tmp_path: Path) -> None:
    """``bench --against``: the other checkout's code sees the entry points of its own
    pyproject, not the installed checkout's (a dimension this one added and that one
    lacks failed every episode there: "KeyError: 'sim_end_s'")."""
    from leftturn.experiment.bench import shadow_metadata

    other = tmp_path / "other"
    other.mkdir()
    (other / "pyproject.toml").write_text(
        '[project]\nname = "leftturn"\nversion = "0.0.9"\n'
        '[project.entry-points."leftturn.sweep_dimensions"]\n'
        'v2i_delays_s = "leftturn.config:V2I_DELAY"\n'
    )
    shadow = shadow_metadata(other, tmp_path / "meta")
    code = (
        "from importlib.metadata import entry_points, version; "
        "print(version('leftturn'), sorted(e.name for e in "
        "entry_points(group='leftturn.sweep_dimensions')))"
    )
    env = {**os.environ, "PYTHONPATH": str(shadow)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["0.0.9", "['v2i_delays_s']"], out.stderr


def test_the_junctions_study_takes_a_spec_s_settings_a_noise_preset_and_strategies(tmp_path):
    """``study junctions --net NET --spec S``: every section of S but [network] holds on
    each movement of NET (a CAV variant, a noise preset across a city); a spec that sets
    [network] is refused in one line; ``--strategies`` runs only those."""
    from tests.conftest import plain_net

    from leftturn.cli import _net_scenario
    from leftturn.config import load_scenario, with_noise
    from leftturn.experiment.studies import JUNCTIONS

    net = plain_net(tmp_path, "skew60")
    settings = tmp_path / "gentle.toml"
    settings.write_text('[cav]\nlaunch = "gentlest"\n\n[safety]\npet_margin_s = 1.5\n')
    base = with_noise(_net_scenario(net, load_scenario(settings)), "realistic")
    parts = JUNCTIONS.parts((1,), (300.0,), base)
    assert parts
    for part in parts:
        sc = part.sweep.scenario
        assert sc.cav.launch == "gentlest" and sc.safety.pet_margin_s == 1.5
        assert sc.network.net_file == str(net.resolve())
        assert sc.sensors == with_noise(load_scenario(None), "realistic").sensors
    assert _net_scenario(net).cav.launch == "briskest"
    from leftturn.cli import _only_strategies

    only = _only_strategies(parts, "situation-aware,base2")
    assert [p.sweep.strategies for p in only] == [("situation-aware", "base2")] * len(parts)
    assert [p.sweep.scenario for p in only] == [p.sweep.scenario for p in parts]
    for bad, needle in (("bogus", "allowed"), ("base2,base2", "once")):
        proc = run("study", "junctions", "--net", str(net), "--strategies", bad,
                   "--out", str(tmp_path / "out"))  # fmt: skip
        _one_line_error(proc, "--strategies", needle)

    with_net = tmp_path / "with-net.toml"
    with_net.write_text("[network]\napproach_length_m = 200.0\n")
    proc = run("study", "junctions", "--net", str(net), "--spec", str(with_net),
               "--out", str(tmp_path / "out"))  # fmt: skip
    _one_line_error(proc, "--spec", "[network]")
    assert not (tmp_path / "out" / "junctions.sqlite").exists()
