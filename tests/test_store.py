"""The results store and the network cache: provenance, claims, read-only opening,
refusals. The sweep logic runs here with a stand-in episode runner (pure logic, no SUMO);
the SUMO-marked tests run real sweeps."""

from __future__ import annotations

import io
import json
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest
from tests.conftest import LEFTTURN, cli, digest

from leftturn.config import ScenarioSpec, SweepSpec
from leftturn.errors import InputError
from leftturn.experiment import sweep as sweep_mod
from leftturn.experiment.sweep import Task, run_sweep
from leftturn.store.sqlite import APPLICATION_ID, EpisodeRecord, ResultsStore, set_aside

SPEC = SweepSpec(volumes_vphpl=(600.0, 800.0), seeds=(1, 2, 3), strategies=("base1", "base2"))


class CountingRunner:
    """Stands in for the episode runner: records which episodes ran, reports the versions
    it was given (or ``versions``, a mismatched worker)."""

    def __init__(self, delay_s: float = 0.0, versions: tuple[str, str] | None = None):
        self.ran: list[str] = []
        self.delay_s = delay_s
        self.versions = versions
        self._lock = threading.Lock()

    def __call__(self, task: Task) -> EpisodeRecord:
        time.sleep(self.delay_s)
        with self._lock:
            self.ran.append(task.key)
        lt, sv = self.versions or (task.leftturn_version, task.sumo_version)
        summary = {"leftturn_version": lt, "sumo_version": sv, "backend": "libsumo", "x": 1.0}
        return sweep_mod._record(task, "ok", None, summary)


# -- provenance --------------------------------------------------------------------------
def test_every_episode_records_which_code_made_it(tmp_path: Path) -> None:
    runner = CountingRunner()
    with ResultsStore(tmp_path / "r.sqlite") as store:
        run_sweep(SPEC, store, workers=1, runner=runner)
        df = store.episodes()
    lt, sv = sweep_mod.code_versions()
    assert len(df) == SPEC.n_episodes()
    assert set(df["leftturn_version"]) == {lt} and set(df["sumo_version"]) == {sv}
    assert df["scenario_hash"].nunique() == 2  # one scenario per volume
    assert df["study_id"].nunique() == 1  # one study: same scenario up to volume, same code
    assert df["sweep_id"].notna().all()


def test_episodes_of_another_version_are_recomputed_not_reused(tmp_path: Path, monkeypatch) -> None:
    db = tmp_path / "r.sqlite"
    ours = sweep_mod.code_versions()[0]
    first = CountingRunner()
    with ResultsStore(db) as store:
        run_sweep(SPEC, store, workers=1, runner=first)
    assert len(first.ran) == SPEC.n_episodes()
    with ResultsStore(db) as store:  # same code: everything is done
        rep = run_sweep(SPEC, store, workers=1, runner=CountingRunner())
    assert rep.skipped == SPEC.n_episodes() and rep.ok == 0
    monkeypatch.setattr(sweep_mod, "code_versions", lambda: ("0.0.0+src.other", "1.0.0"))
    again = CountingRunner()
    with ResultsStore(db) as store:
        rep = run_sweep(SPEC, store, workers=1, runner=again)
        df = store.episodes()
    assert rep.skipped == 0 and len(again.ran) == SPEC.n_episodes()
    assert df["study_id"].nunique() == 2  # both kept, never pooled
    assert set(df["leftturn_version"]) == {"0.0.0+src.other", ours}


def test_a_sweep_says_when_the_database_holds_its_episodes_from_other_code(
    tmp_path: Path, monkeypatch
) -> None:
    """Before running, one line: how many of the sweep's episodes are stored from other
    code, which it will not reuse (a user resuming with a newer checkout learns it before
    the hours, not after)."""
    from leftturn.experiment.sweep import other_code_note

    db = tmp_path / "r.sqlite"
    with ResultsStore(db) as store:
        run_sweep(SPEC, store, workers=1, runner=CountingRunner())
        assert other_code_note(SPEC, store) is None  # the same code: all reused
    monkeypatch.setattr(sweep_mod, "code_versions", lambda: ("0.0.0+src.other", "1.0.0"))
    with ResultsStore(db) as store:
        note = other_code_note(SPEC, store)
        more = SPEC.model_copy(update={"seeds": (1, 2, 3, 4)})
        assert f"holds {SPEC.n_episodes()} of these" in other_code_note(more, store)
    ours = sweep_mod.leftturn_version()
    assert note is not None and f"holds {SPEC.n_episodes()} of these episodes" in note
    assert f"{ours} ({SPEC.n_episodes()})" in note


def test_a_worker_of_another_version_gives_an_error_not_a_result(tmp_path: Path) -> None:
    with ResultsStore(tmp_path / "r.sqlite") as store:
        rep = run_sweep(SPEC, store, workers=1, runner=CountingRunner(versions=("9.9", "9.9")))
        df = store.episodes()
    assert rep.errors == SPEC.n_episodes() and rep.ok == 0
    assert df["error"].str.contains("computed by leftturn 9.9").all()


# -- concurrent sweeps ---------------------------------------------------------------------
def test_concurrent_sweeps_never_compute_an_episode_twice(tmp_path: Path) -> None:
    db = tmp_path / "r.sqlite"
    ResultsStore(db).close()
    runners = [CountingRunner(delay_s=0.02), CountingRunner(delay_s=0.02)]
    reports = []

    def go(runner: CountingRunner) -> None:
        with ResultsStore(db) as store:
            reports.append(run_sweep(SPEC, store, workers=1, runner=runner))

    threads = [threading.Thread(target=go, args=(r,)) for r in runners]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    ran = runners[0].ran + runners[1].ran
    assert len(ran) == len(set(ran)) == SPEC.n_episodes()
    assert all(r.ran for r in runners), "both sweeps should have shared the work"
    assert sorted(r.ok + r.elsewhere + r.skipped for r in reports) == [SPEC.n_episodes()] * 2


def test_a_dead_sweeps_claims_are_taken_over(tmp_path: Path) -> None:
    db = tmp_path / "r.sqlite"
    with ResultsStore(db) as store:
        key = sweep_mod.tasks_of(SPEC)[0].key
        assert store.claim(key, "live-owner")
        assert not store.claim(key, "another")  # a live claim holds
        # A claim of a process that no longer exists on this host is stale.
        dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True).stdout.strip()  # fmt: skip
        store._con.execute("UPDATE claims SET pid = ? WHERE key = ?", (int(dead), key))
        store._con.commit()
        assert store.claim(key, "another")

        # A sweep waits for a live claim and runs the episode once the claim is released.
        def release() -> None:
            with ResultsStore(db) as elsewhere:
                elsewhere.release("another")

        threading.Timer(0.5, release).start()
        with ResultsStore(db) as other:
            rep = run_sweep(SPEC, other, workers=1, runner=CountingRunner())
    assert rep.ok == SPEC.n_episodes()


@pytest.mark.sumo
def test_two_sweep_processes_share_one_database(tmp_path: Path) -> None:
    db = tmp_path / "shared.sqlite"
    args = ["sweep", "--db", str(db), "--volumes", "600", "--seeds", "1-4", "--workers", "1",
            "--strategies", "base1,situation-aware"]  # fmt: skip
    procs = [subprocess.Popen([*LEFTTURN, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]  # fmt: skip
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err[-2000:] for _, err in outs]
    ok = [int(o.split(" ok")[0].rsplit(" ", 1)[-1]) for o, _ in outs]
    assert sum(ok) == 8, outs  # each episode computed by exactly one of them
    with ResultsStore(db, read_only=True) as store:
        df = store.episodes()
    assert len(df) == 8 and (df["status"] == "ok").all()


# -- read-only commands ------------------------------------------------------------------
def test_read_only_open_changes_nothing_and_creates_nothing(tmp_path: Path) -> None:
    db = tmp_path / "r.sqlite"
    with ResultsStore(db) as store:
        run_sweep(SPEC, store, workers=1, runner=CountingRunner())
    before, files = digest(db), sorted(tmp_path.iterdir())
    with ResultsStore(db, read_only=True) as store:
        assert len(store.episodes()) == SPEC.n_episodes()
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            store._con.execute("DELETE FROM episodes")
    assert digest(db) == before and sorted(tmp_path.iterdir()) == files


@pytest.mark.parametrize("kind", ["zero-bytes", "empty-sqlite", "missing"])
def test_read_only_refuses_what_is_not_a_results_database(tmp_path: Path, kind) -> None:
    db = tmp_path / "x.sqlite"
    if kind == "zero-bytes":
        db.write_bytes(b"")
    elif kind == "empty-sqlite":
        con = sqlite3.connect(db)
        con.execute("PRAGMA user_version = 7")
        con.execute("VACUUM")
        con.close()
    before = db.read_bytes() if db.exists() else None
    for command in (("export", "--to", str(tmp_path / "o.csv")), ("report",)):
        proc = cli(command[0], "--db", str(db), *command[1:])
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and str(db) in proc.stderr
    assert (db.read_bytes() if db.exists() else None) == before
    assert not (tmp_path / "o.csv").exists()


# -- schema versions ---------------------------------------------------------------------
def _old_schema_db(path: Path) -> None:
    con = sqlite3.connect(path)
    con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
    con.execute("INSERT INTO meta VALUES ('schema_version', '1')")
    con.execute("CREATE TABLE episodes (key TEXT PRIMARY KEY)")
    con.commit()
    con.close()


def test_an_older_schema_is_refused_for_writing_and_new_db_keeps_it(tmp_path: Path) -> None:
    db = tmp_path / "results.sqlite"
    _old_schema_db(db)
    before = digest(db)
    with pytest.raises(InputError, match="schema version 1.*--new-db"):
        ResultsStore(db)
    assert digest(db) == before
    kept = set_aside(db)
    assert kept is not None and kept.parent == tmp_path and digest(kept) == before
    assert not db.exists()
    ResultsStore(db).close()  # a new one starts where the old one was


def test_set_aside_never_moves_a_foreign_file(tmp_path: Path) -> None:
    db = tmp_path / "results.sqlite"
    db.write_text("not a database")
    with pytest.raises(InputError, match="not a SQLite database"):
        set_aside(db)
    assert db.read_text() == "not a database"


def test_a_full_database_is_a_clean_error_and_keeps_what_was_stored(tmp_path: Path) -> None:
    db = tmp_path / "r.sqlite"
    runner = CountingRunner()
    with ResultsStore(db) as store:
        run_sweep(SweepSpec(volumes_vphpl=(600.0,), seeds=(1,)), store, workers=1, runner=runner)
        pages = store._con.execute("PRAGMA page_count").fetchone()[0]
        store._con.execute(f"PRAGMA max_page_count = {pages}")  # the disk is now "full"
        big = EpisodeRecord("k", "base1", "aggressive", 600.0, 9, "{}", "ok", None,
                            {"pad": "x" * 200_000})  # fmt: skip
        with pytest.raises(InputError, match="full.*kept"):
            store.put(1, big)
    with ResultsStore(db, read_only=True) as store:
        assert len(store.episodes()) == 3


# -- the network cache -------------------------------------------------------------------
@pytest.mark.sumo
def test_network_cache_verifies_entries_and_leaks_nothing(tmp_path: Path, monkeypatch) -> None:
    from leftturn.scenario import build

    spec = ScenarioSpec()
    net = build.ensure_network(spec, tmp_path).net
    built = net.stat().st_mtime_ns
    assert build.ensure_network(spec, tmp_path).net == net  # a hit: not rebuilt
    assert build.ensure_network(spec, str(tmp_path)).net == net  # a caller's string path
    assert net.stat().st_mtime_ns == built
    net.write_text(net.read_text().replace("</net>", "<!-- edited --></net>"))  # tampered
    assert build.ensure_network(spec, tmp_path).net == net
    assert "edited" not in net.read_text()  # detected and rebuilt
    (net.parent / "manifest.json").unlink()
    assert build.ensure_network(spec, tmp_path).net == net and net.stat().st_mtime_ns != built
    # Another netconvert is another entry.
    monkeypatch.setattr(build, "netconvert_version", lambda: "Eclipse SUMO netconvert 0.0.1")
    other = build.ensure_network(spec, tmp_path).net
    assert other.parent != net.parent
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("net-")) == []
    assert json.loads((other.parent / "manifest.json").read_text())["net.net.xml"]


# -- damage is detected and named, never a silently different number -----------------------
def _records(n: int):
    from leftturn.store.sqlite import EpisodeRecord

    traj = pd.DataFrame({"t_s": [0.0, 0.1], "x": [1.0, 2.0]})
    buf = io.BytesIO()
    traj.to_parquet(buf, index=False)
    return [
        EpisodeRecord(
            f"key{k:02d}",
            "base1",
            "aggressive",
            600.0,
            k,
            "{}",
            "ok",
            None,
            {"leader_travel_time_s": 87.53 + k},
            buf.getvalue(),
        )  # fmt: skip
        for k in range(n)
    ]


def _stored(tmp_path: Path, n: int = 4) -> Path:
    from leftturn.store.sqlite import ResultsStore

    db = tmp_path / "r.sqlite"
    with ResultsStore(db) as store:
        sid = store.add_sweep("{}")
        for rec in _records(n):
            store.put(sid, rec)
    return db


def test_each_row_names_its_movement_on_a_network_file(tmp_path: Path) -> None:
    """A junctions study's rows differ only by their scenario's [network]: the rows carry
    the movement (None on the generated intersection), so exports can be grouped by it."""
    import dataclasses

    net = {
        "net_file": "/nets/city.net.xml",
        "net_file_sha256": "ab" * 32,
        "approach_edge": "12#0",
        "turn_edge": "-7",
        "opposing_edge": "13#2",
    }
    on_net, plain = _records(2)
    on_net = dataclasses.replace(on_net, scenario=json.dumps({"network": net}))
    db = tmp_path / "r.sqlite"
    with ResultsStore(db) as store:
        sid = store.add_sweep("{}")
        store.put(sid, on_net)
        store.put(sid, plain)
    with ResultsStore(db, read_only=True) as store:
        df = store.episodes().set_index("key")
    assert df.loc[on_net.key, list(net)].to_dict() == net
    assert df.loc[plain.key, list(net)].isna().all()


def _patch(db: Path, sql: str, *params) -> None:
    con = sqlite3.connect(db)
    con.execute(sql, params)
    con.commit()
    con.close()


def test_a_changed_summary_is_named_and_left_out(tmp_path: Path) -> None:
    """One flipped digit: 87.53 became 97.53 and export and report said nothing."""
    from leftturn.store.sqlite import ResultsStore

    db = _stored(tmp_path)
    _patch(
        db, "UPDATE episodes SET summary = replace(summary, '88.53', '98.53') WHERE key = 'key01'"
    )
    with ResultsStore(db, read_only=True) as store:
        eps = store.episodes()
        assert "key01" in store.damaged and "checksum" in store.damaged["key01"]
    assert set(eps["key"]) == {"key00", "key02", "key03"}


def test_a_lost_record_and_a_changed_trajectory_are_named(tmp_path: Path) -> None:
    from leftturn.store.sqlite import ResultsStore

    db = _stored(tmp_path)
    _patch(db, "DELETE FROM episodes WHERE key = 'key02'")
    _patch(db, "UPDATE trajectories SET data = X'00' WHERE key = 'key03'")
    with ResultsStore(db, read_only=True) as store:
        eps = store.episodes()
        store.trajectories(eps["key"])
        assert "(ledger)" in store.damaged  # a record went missing
        assert "key03" in store.damaged and "trajectories" in store.damaged["key03"]


def test_export_names_damage_and_strict_refuses_it(tmp_path: Path) -> None:
    db = _stored(tmp_path)
    _patch(db, "UPDATE episodes SET summary = 'not json' WHERE key = 'key00'")
    out = tmp_path / "o.csv"
    proc = cli("export", "--db", str(db), "--to", str(out))
    assert proc.returncode == 0 and "1 damaged episode records: key00" in proc.stderr
    assert len(pd.read_csv(out)) == 3
    before = out.read_bytes()
    strict = cli("export", "--db", str(db), "--to", str(out), "--strict")
    assert strict.returncode == 2 and "Traceback" not in strict.stderr
    assert "damaged episode records" in strict.stderr.strip().splitlines()[-1]
    assert out.read_bytes() == before  # a refused export leaves the earlier file alone
