"""The results store: one SQLite file per study.

Tables: ``meta`` (what this file is), ``sweeps`` (each resolved sweep spec run into it),
``episodes`` (one row per episode: parameters, status, error, the summary as JSON) and
``trajectories`` (the leader's and follower's recorded steps, Parquet bytes). Every finished
episode is committed on its own, so a sweep killed at any moment loses nothing finished.
A file that is not SQLite, or is SQLite but not ours, is refused and left untouched.
"""

from __future__ import annotations

import io
import json
import sqlite3
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd

from leftturn.errors import InputError

APPLICATION_ID = 0x4C54524E  # "LTRN"
SCHEMA_VERSION = 1
_SQLITE_MAGIC = b"SQLite format 3\x00"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sweeps (
    id INTEGER PRIMARY KEY AUTOINCREMENT, created TEXT NOT NULL, spec TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS episodes (
    key TEXT PRIMARY KEY,
    sweep_id INTEGER NOT NULL REFERENCES sweeps(id),
    strategy TEXT NOT NULL,
    follower TEXT NOT NULL,
    volume_vphpl REAL NOT NULL,
    seed INTEGER NOT NULL,
    scenario TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed', 'error')),
    error TEXT,
    summary TEXT,
    finished TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS trajectories (
    key TEXT PRIMARY KEY REFERENCES episodes(key), data BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS intent (
    key TEXT PRIMARY KEY REFERENCES episodes(key), data BLOB NOT NULL
);
"""


@dataclass(frozen=True)
class EpisodeRecord:
    key: str
    strategy: str
    follower: str
    volume_vphpl: float
    seed: int
    scenario: str
    status: str
    error: str | None
    summary: dict[str, Any] | None
    trajectories: bytes | None = None
    intent: bytes | None = None


def _check_file(path: Path) -> None:
    if not path.exists():
        return
    if path.is_dir():
        raise InputError(f"--db {path}: is a folder, not a results database")
    with path.open("rb") as fh:
        head = fh.read(16)
    if path.stat().st_size == 0:
        return
    if head != _SQLITE_MAGIC:
        raise InputError(f"--db {path}: not a SQLite database (left untouched)")
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            app = con.execute("PRAGMA application_id").fetchone()[0]
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
        finally:
            con.close()
    except sqlite3.DatabaseError as err:
        raise InputError(f"--db {path}: corrupt SQLite database ({err}; left untouched)") from None
    if app != APPLICATION_ID and tables:
        raise InputError(
            f"--db {path}: a SQLite database of something else, not leftturn results "
            "(left untouched)"
        )


class ResultsStore:
    """A leftturn results database (created if missing)."""

    def __init__(self, path: Path, create: bool = True) -> None:
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise InputError(f"--db {self.path}: no such file")
        _check_file(self.path)
        try:
            self._con = sqlite3.connect(self.path, timeout=30.0)
            self._con.execute("PRAGMA journal_mode=WAL")
            self._con.execute("PRAGMA synchronous=NORMAL")
            with self._con:
                self._con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                self._con.executescript(_SCHEMA)
                self._con.execute(
                    "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)",
                    (str(SCHEMA_VERSION),),
                )
        except sqlite3.DatabaseError as err:
            raise InputError(f"--db {self.path}: corrupt SQLite database ({err})") from None

    def close(self) -> None:
        self._con.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writing --------------------------------------------------------------------------
    def add_sweep(self, spec_json: str) -> int:
        with self._con:
            cur = self._con.execute(
                "INSERT INTO sweeps (created, spec) VALUES (?, ?)",
                (datetime.now(UTC).isoformat(timespec="seconds"), spec_json),
            )
        return int(cur.lastrowid)

    def put(self, sweep_id: int, rec: EpisodeRecord) -> None:
        """Record one finished episode, in one transaction of its own."""
        with self._con:
            self._con.execute(
                "INSERT OR REPLACE INTO episodes VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (
                    rec.key,
                    sweep_id,
                    rec.strategy,
                    rec.follower,
                    rec.volume_vphpl,
                    rec.seed,
                    rec.scenario,
                    rec.status,
                    rec.error,
                    None if rec.summary is None else json.dumps(rec.summary, default=_json),
                    datetime.now(UTC).isoformat(timespec="seconds"),
                ),
            )
            for table, blob in (("trajectories", rec.trajectories), ("intent", rec.intent)):
                if blob is not None:
                    self._con.execute(
                        f"INSERT OR REPLACE INTO {table} VALUES (?, ?)", (rec.key, blob)
                    )

    # -- reading --------------------------------------------------------------------------
    def done_keys(self) -> set[str]:
        """Episodes that need no re-run (finished, safely or not; errors are retried)."""
        rows = self._con.execute("SELECT key FROM episodes WHERE status != 'error'")
        return {r[0] for r in rows}

    def episodes(self) -> pd.DataFrame:
        """One row per episode: the ``run --json`` summary fields plus status and error."""
        rows = self._con.execute(
            "SELECT key, strategy, follower, volume_vphpl, seed, status, error, summary "
            "FROM episodes ORDER BY volume_vphpl, strategy, follower, seed"
        ).fetchall()
        out = []
        for key, strategy, follower, volume, seed, status, error, summary in rows:
            row: dict[str, Any] = json.loads(summary) if summary else {}
            row.update(
                key=key,
                strategy=strategy,
                follower=follower,
                volume_vphpl=volume,
                seed=seed,
                status=status,
                error=error,
            )
            out.append(row)
        return pd.DataFrame(out)

    def trajectories(self, keys: Iterable[str] | None = None) -> pd.DataFrame:
        """The recorded leader and follower steps (``key`` column added)."""
        return self._blobs("trajectories", keys)

    def intent(self, keys: Iterable[str] | None = None) -> pd.DataFrame:
        """P(aggressive) over time of the situation-aware episodes."""
        return self._blobs("intent", keys)

    def _blobs(self, table: str, keys: Iterable[str] | None) -> pd.DataFrame:
        if keys is None:
            rows = self._con.execute(f"SELECT key, data FROM {table}").fetchall()
        else:
            keys = list(keys)
            marks = ",".join("?" * len(keys))
            rows = self._con.execute(
                f"SELECT key, data FROM {table} WHERE key IN ({marks})", keys
            ).fetchall()
        frames = []
        for key, blob in rows:
            df = pd.read_parquet(io.BytesIO(blob))
            df.insert(0, "key", key)
            frames.append(df)
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()

    def sweeps(self) -> list[dict[str, Any]]:
        return [
            {"id": i, "created": c, "spec": json.loads(s)}
            for i, c, s in self._con.execute("SELECT id, created, spec FROM sweeps")
        ]


def frame_to_parquet(df: pd.DataFrame) -> bytes:
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    return buf.getvalue()


def _json(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)
