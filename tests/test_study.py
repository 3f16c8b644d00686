"""Sweeps, the results store, export and report, as a user runs them."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest
from tests.conftest import LEFTTURN, cli, digest

from leftturn.config import SweepSpec, load_sweep
from leftturn.experiment.sweep import Task, error_record, run_sweep, run_task, tasks_of
from leftturn.store.sqlite import EpisodeRecord, ResultsStore

# Fields that measure this machine or this run, not the episode.
MACHINE = {
    "sweep_id",
    "wall_time_s",
    "leader_decision_median_s",
    "leader_decision_p99_s",
    "leader_plan_solve_median_s",
    "leader_plan_solve_p99_s",
}


def _metrics(db: Path) -> pd.DataFrame:
    with ResultsStore(db, create=False) as s:
        df = s.episodes()
    return df.drop(columns=[c for c in df.columns if c in MACHINE]).set_index("key").sort_index()


# -- sweep specs -----------------------------------------------------------------------
def test_default_sweep_is_the_papers() -> None:
    s = SweepSpec()
    assert s.volumes_vphpl == (600.0, 800.0, 1000.0)
    assert s.seeds == tuple(range(1, 31))
    assert s.strategies == ("base1", "base2", "situation-aware")
    assert s.n_episodes() == 270
    # Paired seeds: the scenario of one (volume, seed) is the same for every strategy.
    tasks = tasks_of(SweepSpec(seeds=(1,), volumes_vphpl=(800.0,)))
    assert len({t.scenario_json for t in tasks}) == 1


def test_sweep_toml_and_flags(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text("volumes_vphpl = [700.0]\nseeds = [1, 2]\n[scenario.demand]\nwarmup_s = 60.0\n")
    s = load_sweep(p, {"strategies": ("base1",)})
    assert s.volumes_vphpl == (700.0,) and s.seeds == (1, 2) and s.strategies == ("base1",)
    assert s.scenario.demand.warmup_s == 60.0


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--seeds", "5-1"), "--seeds"),
        (("--strategies", "warp"), "strategies"),
        (("--volumes", "600,lots"), "--volumes"),
        (("--volumes", "5000"), "volumes_vphpl"),
        (("--workers", "0"), "--workers"),
    ],
)
def test_bad_sweep_flags(tmp_path: Path, args, needle) -> None:
    proc = cli("sweep", "--db", str(tmp_path / "x.sqlite"), *args)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert needle in proc.stderr.strip().splitlines()[-1]


# -- the store refuses what is not its own ---------------------------------------------------
@pytest.mark.parametrize("kind", ["garbage", "foreign", "truncated", "foreign-empty"])
@pytest.mark.parametrize("command", ["sweep", "export", "report"])
def test_corrupt_or_foreign_db_is_refused_and_untouched(tmp_path: Path, kind, command) -> None:
    db = tmp_path / "results.sqlite"
    if kind == "garbage":
        db.write_bytes(os.urandom(4096))
    elif kind == "foreign-empty":
        # Another program's file with no tables yet: its own user_version says whose.
        con = sqlite3.connect(db)
        con.execute("PRAGMA user_version = 5")
        con.commit()
        con.close()
    else:
        con = sqlite3.connect(db)
        con.execute("CREATE TABLE invoices (id INTEGER, amount REAL)")
        con.execute("INSERT INTO invoices VALUES (1, 9.5)")
        con.commit()
        con.close()
        if kind == "truncated":
            data = db.read_bytes()
            db.write_bytes(data[:100] + os.urandom(len(data) - 100))
    before = digest(db)
    args = {
        "sweep": (
            "sweep",
            "--db",
            str(db),
            "--seeds",
            "1",
            "--volumes",
            "600",
            "--strategies",
            "base1",
        ),
        "export": ("export", "--db", str(db), "--to", str(tmp_path / "o.csv")),
        "report": ("report", "--db", str(db), "--out", str(tmp_path / "r")),
    }[command]
    proc = cli(*args)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert str(db) in lines[0]
    assert digest(db) == before


def test_missing_db_for_export(tmp_path: Path) -> None:
    proc = cli("export", "--db", str(tmp_path / "none.sqlite"), "--to", str(tmp_path / "a.csv"))
    assert proc.returncode == 2 and "no such file" in proc.stderr


# -- crash isolation -------------------------------------------------------------------------
def _raises_on_seed_2(task: Task) -> EpisodeRecord:
    if task.seed == 2:
        raise RuntimeError("boom")
    return run_task(task)


def _dies_on_seed_3(task: Task) -> EpisodeRecord:
    if task.seed == 3:
        os._exit(13)  # the worker process dies, as a segfaulting SUMO would
    return run_task(task)


def _isolating(task: Task) -> EpisodeRecord:
    try:
        return _raises_on_seed_2(task)
    except RuntimeError as err:
        return error_record(task, str(err))


@pytest.mark.sumo
def test_a_crashing_episode_is_isolated_and_recorded(tmp_path: Path) -> None:
    spec = SweepSpec(volumes_vphpl=(600.0,), seeds=(1, 2, 3, 4), strategies=("base1",))
    with ResultsStore(tmp_path / "a.sqlite") as store:
        rep = run_sweep(spec, store, workers=2, runner=_dies_on_seed_3)
        df = store.episodes().set_index("seed")
    assert (rep.ok, rep.errors) == (3, 1)
    assert df.loc[3, "status"] == "error" and "died" in df.loc[3, "error"]
    assert (df.drop(index=3)["status"] == "ok").all()
    with ResultsStore(tmp_path / "b.sqlite") as store:
        rep = run_sweep(spec, store, workers=1, runner=_isolating)
        df = store.episodes().set_index("seed")
    assert (rep.ok, rep.errors) == (3, 1)
    assert df.loc[2, "error"] == "boom"


@pytest.mark.sumo
def test_run_task_turns_an_exception_into_a_record() -> None:
    task = tasks_of(SweepSpec(volumes_vphpl=(600.0,), seeds=(1,), strategies=("base1",)))[0]
    bad = Task(task.key, "{not json", "base1", "aggressive", 600.0, 1)
    rec = run_task(bad)
    assert rec.status == "error" and "ValidationError" in rec.error


# -- resume after a real SIGKILL -------------------------------------------------------------
SMALL = ("--volumes", "800", "--seeds", "1-6", "--strategies", "base1,situation-aware")


@pytest.mark.sumo
@pytest.mark.slow  # 20 s: the default suite keeps under 5 minutes on 2 cores
def test_resume_after_sigkill(tmp_path: Path) -> None:
    killed = tmp_path / "killed.sqlite"
    proc = subprocess.Popen(
        [*LEFTTURN, "sweep", "--db", str(killed), *SMALL, "--workers", "2"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.time() + 300
    n = 0
    while time.time() < deadline:
        if killed.exists():
            try:
                con = sqlite3.connect(f"file:{killed}?mode=ro", uri=True, timeout=1)
                n = con.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
                con.close()
            except sqlite3.Error:
                n = 0
        if n >= 3:
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 3 <= n < 12, "the sweep should have been killed mid-way"
    again = cli("sweep", "--db", str(killed), *SMALL, "--workers", "2")
    assert again.returncode == 0, again.stderr
    assert "already done" in again.stdout
    whole = tmp_path / "whole.sqlite"
    assert cli("sweep", "--db", str(whole), *SMALL, "--workers", "2").returncode == 0
    a, b = _metrics(killed), _metrics(whole)
    assert len(a) == 12 and a.index.is_unique
    pd.testing.assert_frame_equal(a.drop(columns=["error"]), b.drop(columns=["error"]))


# -- Dask ------------------------------------------------------------------------------------
@pytest.mark.sumo
def test_sweep_on_a_local_dask_cluster(tmp_path: Path) -> None:
    from distributed import LocalCluster

    spec = SweepSpec(volumes_vphpl=(600.0,), seeds=(1, 2), strategies=("base1", "base2"))
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with ResultsStore(tmp_path / "dask.sqlite") as store:
            rep = run_sweep(spec, store, scheduler=cluster.scheduler_address)
    assert rep.ok == 4
    with ResultsStore(tmp_path / "local.sqlite") as store:
        run_sweep(spec, store, workers=1)
    pd.testing.assert_frame_equal(
        _metrics(tmp_path / "dask.sqlite"), _metrics(tmp_path / "local.sqlite")
    )


# -- export and report -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_db(tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("study") / "small.sqlite"
    proc = cli("sweep", "--db", str(db), "--volumes", "600,800", "--seeds", "1-3", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    return db


@pytest.mark.sumo
def test_export_has_the_run_json_fields(small_db: Path, tmp_path: Path) -> None:
    run = cli("run", "--volume", "600", "--seed", "1", "--strategy", "base1", "--json")
    fields = set(json.loads(run.stdout))
    for suffix in (".csv", ".parquet"):
        out = tmp_path / f"runs{suffix}"
        assert cli("export", "--db", str(small_db), "--to", str(out)).returncode == 0
        df = pd.read_csv(out) if suffix == ".csv" else pd.read_parquet(out)
        assert len(df) == 18
        assert fields <= set(df.columns)


@pytest.mark.sumo
def test_report_has_every_figure_and_the_table(small_db: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    proc = cli("report", "--db", str(small_db), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    page = (out / "index.html").read_text()
    for fig in (
        "fig7_abrupt_braking.png",
        "fig8ab_leader_travel_time.png",
        "fig8cd_follower_travel_time.png",
        "fig9_follower_progression.png",
    ):
        assert (out / fig).stat().st_size > 10_000
        assert f'src="{fig}"' in page
    assert "Headline figures" in page and "95% CI" in page
    # A row per (metric, volume, base): 2 volumes x (2 + 1 + 1).
    assert page.count("<tr><td>") >= 8
    assert "why they differ" in page


@pytest.mark.sumo
def test_the_savings_bars_carry_the_headline_intervals(small_db: Path) -> None:
    """Figs. 8 (b) and (d) draw :func:`savings`: every bar has a 95% interval around it,
    and against base #2 it is the headline table's own interval (3 seeds, 2 volumes)."""
    from leftturn.report.study import headline_rows, savings

    with ResultsStore(small_db, read_only=True) as store:
        episodes = store.episodes()
    rows = {(r.column, r.volume, r.versus): r for r in headline_rows(episodes)}
    for col in ("leader_travel_time_s", "follower_travel_time_s"):
        bars = savings(episodes, col)
        assert set(bars["baseline"]) == {"base1", "base2"}
        assert set(bars["volume_vphpl"]) == {600.0, 800.0}
        assert (bars["seeds"] == 3).all()
        assert (bars["ci_low_pct"] <= bars["ours_pct"]).all()
        assert (bars["ours_pct"] <= bars["ci_high_pct"]).all()
        assert (bars["ci_high_pct"] > bars["ci_low_pct"]).all()  # travel times vary by seed
        for b in bars[bars["baseline"] == "base2"].itertuples():
            row = rows[(col, b.volume_vphpl, "base2")]
            assert (b.ours_pct, b.ci_low_pct, b.ci_high_pct) == (row.ours_pct, *row.ci)


@pytest.mark.sumo
def test_fig9_overlays_the_shared_seeds(small_db: Path) -> None:
    """Fig. 9 draws every strategy on the first seeds all of them ran, up to its count."""
    from leftturn.report.study import overlay_keys

    with ResultsStore(small_db, read_only=True) as store:
        episodes = store.episodes()
    for count, seeds in ((10, [1, 2, 3]), (2, [1, 2])):
        overlay = overlay_keys(episodes, count)
        assert set(overlay) == {600.0, 800.0}
        for v, (chosen, keys) in overlay.items():
            assert chosen == seeds
            assert set(keys) == {"base1", "base2", "situation-aware"}
            for s, ks in keys.items():
                mine = episodes[(episodes["strategy"] == s) & (episodes["volume_vphpl"] == v)]
                assert ks == list(mine.set_index("seed").loc[seeds, "key"])
    fewer = episodes[~((episodes["strategy"] == "base1") & (episodes["seed"] == 1))]
    assert overlay_keys(fewer)[600.0][0] == [2, 3]  # a seed one strategy lacks is left out


# -- one study at a time -----------------------------------------------------------------
@pytest.mark.sumo
def test_report_never_pools_two_studies(small_db: Path, tmp_path: Path) -> None:
    db = tmp_path / "two.sqlite"
    db.write_bytes(small_db.read_bytes())
    other = tmp_path / "other.toml"
    other.write_text("[scenario.metrics]\nabrupt_decel_mps2 = 3.5\n")
    args = ("--db", str(db), "--seeds", "1", "--volumes", "600", "--strategies", "base1")
    assert cli("sweep", str(other), *args).returncode == 0
    proc = cli("report", "--db", str(db), "--out", str(tmp_path / "r"))
    assert proc.returncode == 2 and "holds 2 studies" in proc.stderr and "--study" in proc.stderr
    assert not (tmp_path / "r").exists()
    out = tmp_path / "runs.csv"
    assert cli("export", "--db", str(db), "--to", str(out)).returncode == 0
    runs = pd.read_csv(out)
    for col in ("leftturn_version", "sumo_version", "scenario_hash", "sweep_id", "study_id"):
        assert runs[col].notna().all(), col
    sizes = runs.groupby("study_id").size().sort_values()
    assert list(sizes) == [1, 18]
    proc = cli("report", "--db", str(db), "--out", str(tmp_path / "r"), "--study", sizes.index[1])
    assert proc.returncode == 0, proc.stderr
    assert "18 episodes in the database" in (tmp_path / "r" / "index.html").read_text()


@pytest.mark.sumo
def test_report_handles_unequal_cells(small_db: Path, tmp_path: Path) -> None:
    db = tmp_path / "holes.sqlite"
    db.write_bytes(small_db.read_bytes())
    con = sqlite3.connect(db)  # an unfinished study: cells of unequal size, one empty
    con.execute("DELETE FROM episodes WHERE strategy = 'situation-aware' AND seed = 1")
    con.execute("DELETE FROM episodes WHERE strategy = 'base1' AND volume_vphpl = 800")
    con.commit()
    con.close()
    proc = cli("report", "--db", str(db), "--out", str(tmp_path / "r"))
    assert proc.returncode == 0, proc.stderr
    head = pd.read_csv(tmp_path / "r" / "headline.csv")
    assert set(head["seeds"]) == {2}  # paired on the seeds both strategies have
    assert not ((head["volume_vphpl"] == 800) & (head["baseline"] == "base1")).any()


def test_sweep_removes_and_reports_duplicates(tmp_path: Path) -> None:
    p = tmp_path / "dup.toml"
    p.write_text('seeds = [1, 1, 2]\nvolumes_vphpl = [600, 600.0]\nstrategies = ["a", "a"]\n')
    notes: list[str] = []
    with pytest.raises(Exception, match="strategies"):  # the names are checked after dedup
        load_sweep(p, {}, notes=notes.append)
    s = load_sweep(p, {"strategies": ("base1", "base1")}, notes=notes.append)
    assert s.seeds == (1, 2) and s.volumes_vphpl == (600.0,) and s.strategies == ("base1",)
    assert any(n.startswith("seeds: removed 1") for n in notes)
    assert any(n.startswith("volumes_vphpl: removed 1") for n in notes)


def test_huge_seed_ranges_are_refused_before_expansion(tmp_path: Path) -> None:
    proc = cli("sweep", "--db", str(tmp_path / "x.sqlite"), "--seeds", "0-2147483647")
    assert proc.returncode == 2 and "2147483648 seeds; at most" in proc.stderr
    assert not (tmp_path / "x.sqlite").exists()
    proc = cli("sweep", "--db", str(tmp_path / "x.sqlite"), "--seeds", "1-2147483648")
    assert proc.returncode == 2 and "0..2147483647" in proc.stderr


def test_a_bad_scheduler_address_is_refused_before_any_database(tmp_path: Path) -> None:
    proc = cli("sweep", "--db", str(tmp_path / "x.sqlite"), "--scheduler", "not-an-address")
    assert proc.returncode == 2 and "--scheduler" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.sqlite").exists()


@pytest.mark.parametrize("kind", ["fifo", "folder"])
@pytest.mark.parametrize("command", ["sweep", "export", "report"])
def test_a_db_that_is_no_regular_file_is_refused_without_hanging(tmp_path, kind, command):
    """A FIFO blocked sweep, export and report forever (issue 26 item 7)."""
    db = tmp_path / "results.sqlite"
    if kind == "fifo":
        os.mkfifo(db)
    else:
        db.mkdir()
    args = {
        "sweep": ("sweep", "--db", str(db), "--seeds", "1", "--strategies", "base1"),
        "export": ("export", "--db", str(db), "--to", str(tmp_path / "o.csv")),
        "report": ("report", "--db", str(db), "--out", str(tmp_path / "r")),
    }[command]
    proc = subprocess.run([*LEFTTURN, *args], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert ("a FIFO" if kind == "fifo" else "a folder") in line and "Traceback" not in proc.stderr


def test_export_where_nothing_may_be_written_is_one_line(tmp_path: Path) -> None:
    db = tmp_path / "r.sqlite"
    assert cli("sweep", "--db", str(db), "--seeds", "1", "--strategies", "base1").returncode == 0
    proc = cli("export", "--db", str(db), "--to", "/proc/x.csv")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "--to /proc/x.csv: cannot write" in proc.stderr


def test_the_junctions_page_compares_the_drivers_across_movements() -> None:
    """Known answers on hand-made episodes: per movement each driver's mean leader travel
    time over its completed episodes, the completed count, the time-outs where SUMO's
    driver completed the same volume and seed, and on how many movements the CAV is at or
    below base #2 (a tie counts)."""
    from types import SimpleNamespace

    from leftturn.report.named import part_comparison

    def part(title: str, rows: list[tuple[str, float, int, bool, float]]):
        df = pd.DataFrame(
            rows, columns=["strategy", "volume_vphpl", "seed", "completed", "leader_travel_time_s"]
        )
        df["status"] = ["ok" if c else "failed" for c in df["completed"]]
        strategies = ("base2", "situation-aware", "sumo")
        return SimpleNamespace(title=title, sweep=SimpleNamespace(strategies=strategies)), df

    nan = float("nan")
    a = part("A", [("base2", 300, 1, True, 30.0), ("base2", 300, 2, True, 34.0),
                   ("situation-aware", 300, 1, True, 31.0), ("situation-aware", 300, 2, True, 33.0),
                   ("sumo", 300, 1, True, 29.0), ("sumo", 300, 2, True, 29.0)])  # fmt: skip
    b = part("B", [("base2", 300, 1, False, nan), ("base2", 300, 2, True, 40.0),
                   ("situation-aware", 300, 1, True, 41.0), ("situation-aware", 300, 2, False, nan),
                   ("sumo", 300, 1, True, 35.0), ("sumo", 300, 2, False, nan)])  # fmt: skip
    table, sentence = part_comparison([a, b])
    assert table["base2 leader travel (s)"].tolist() == [32.0, 40.0]
    assert table["situation-aware leader travel (s)"].tolist() == [32.0, 41.0]
    assert table["situation-aware completed"].tolist() == ["2 / 2", "1 / 2"]
    assert table["base2 time-outs where sumo completes"].tolist() == [0, 1]
    assert table["situation-aware time-outs where sumo completes"].tolist() == [0, 0]
    assert "on 1 of 2 movements" in sentence  # A ties, B is behind
