"""The results store: one SQLite file per study.

Tables: ``meta`` (what this file is: ``schema_version``), ``sweeps`` (each resolved sweep
spec run into it), ``episodes`` (one row per episode: parameters, status, error, the
summary as JSON, and which leftturn, SUMO and backend computed it), ``trajectories`` (the
leader's and follower's recorded steps, Parquet bytes), ``intent`` and ``claims`` (the
episodes running sweeps have taken, so that concurrent sweeps share the work). Every
finished episode is committed on its own, so a sweep killed at any moment loses nothing
finished. A file that is not SQLite, or is SQLite but not ours, is refused and left
untouched; read-only commands open it read-only.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import socket
import sqlite3
import time
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd

from leftturn.errors import InputError, require_regular
from leftturn.provenance import json_hash, scenario_hash, study_hash

APPLICATION_ID = 0x4C54524E  # "LTRN"
SCHEMA_VERSION = 3
READABLE_SCHEMAS = (1, 2, 3)
"""Read-only commands also read files of these schemas (older ones lack provenance)."""
_SQLITE_MAGIC = b"SQLite format 3\x00"
STALE_CLAIM_S = 600.0
"""A claim whose sweep has written nothing for this long is taken over (its sweep died)."""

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
    finished TEXT NOT NULL,
    leftturn_version TEXT NOT NULL,
    sumo_version TEXT NOT NULL,
    backend TEXT NOT NULL,
    scenario_hash TEXT NOT NULL,
    checksum TEXT,
    traj_sha256 TEXT,
    intent_sha256 TEXT
);
CREATE TABLE IF NOT EXISTS trajectories (
    key TEXT PRIMARY KEY REFERENCES episodes(key), data BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS intent (
    key TEXT PRIMARY KEY REFERENCES episodes(key), data BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS claims (
    key TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    host TEXT NOT NULL,
    pid INTEGER NOT NULL,
    heartbeat REAL NOT NULL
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
    leftturn_version: str = ""
    sumo_version: str = ""
    backend: str = "libsumo"


def _inspect(path: Path, flag: str) -> tuple[int, int, bool]:
    """(application id, schema version, has tables) of an existing SQLite file, read-only;
    refuses what is not SQLite."""
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a folder, not a results database")
    require_regular(path, flag, "a results database")
    with path.open("rb") as fh:
        head = fh.read(16)
    if head != _SQLITE_MAGIC:
        raise InputError(f"{flag} {path}: not a SQLite database (left untouched)")
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            app = con.execute("PRAGMA application_id").fetchone()[0]
            user_version = con.execute("PRAGMA user_version").fetchone()[0]
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
            version = 0
            if "meta" in tables:
                row = con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
                version = int(row[0]) if row and str(row[0]).isdigit() else 0
        finally:
            con.close()
    except sqlite3.DatabaseError as err:
        raise InputError(
            f"{flag} {path}: corrupt SQLite database ({err}; left untouched)"
        ) from None
    if app != APPLICATION_ID and (tables or app != 0 or user_version != 0):
        # Another program's file, even with no tables yet (it set its own ids).
        raise InputError(
            f"{flag} {path}: a SQLite database of something else, not leftturn results "
            f"(application_id {app}, user_version {user_version}; left untouched)"
        )
    return app, version, bool(tables)


def set_aside(path: Path) -> Path | None:
    """Move an existing results database out of the way (``NAME.<UTC time>.sqlite``) so
    that a new one starts at ``path``; nothing in it is lost. Returns where it went."""
    path = Path(path)
    if not path.exists():
        return None
    _inspect(path, "--db")  # never move a file that is not ours
    con = sqlite3.connect(path)
    try:  # fold the write-ahead log into the file before moving it
        con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    finally:
        con.close()
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    target = path.with_name(f"{path.stem}.{stamp}{path.suffix}")
    path.rename(target)
    for ext in ("-wal", "-shm"):
        side = path.with_name(path.name + ext)
        if side.exists():
            side.unlink()
    return target


class ResultsStore:
    """A leftturn results database.

    Parameters
    ----------
    path
        The SQLite file.
    create
        Create it if missing (sweeps); otherwise it must exist.
    read_only
        Open it read-only (export, report): never created, migrated or altered; a 0-byte
        or foreign file is refused.
    """

    def __init__(self, path: Path, create: bool = True, read_only: bool = False) -> None:
        self.path = Path(path)
        self.read_only = read_only
        self.damaged: dict[str, str] = {}
        """Episode records found damaged by the reads so far: key -> what is wrong."""
        self._blob_sha: dict[str, tuple[str | None, str | None]] = {}
        if read_only:
            self._open_read_only()
        else:
            self._open_writable(create)

    def _open_read_only(self) -> None:
        if not self.path.exists():
            raise InputError(f"--db {self.path}: no such file")
        require_regular(self.path, "--db", "a results database")
        if self.path.is_file() and self.path.stat().st_size == 0:
            raise InputError(f"--db {self.path}: an empty file, not a results database")
        app, version, _ = _inspect(self.path, "--db")
        if app != APPLICATION_ID:
            raise InputError(f"--db {self.path}: an empty SQLite file, not leftturn results")
        if version not in READABLE_SCHEMAS:
            raise InputError(
                f"--db {self.path}: schema version {version}; this leftturn reads "
                f"{', '.join(map(str, READABLE_SCHEMAS))}"
            )
        self.schema_version = version
        uri = f"{self.path.resolve().as_uri()}?mode=ro"
        self._con = sqlite3.connect(uri, uri=True, timeout=30.0)

    def _open_writable(self, create: bool) -> None:
        existed = self.path.exists()
        if not create and not existed:
            raise InputError(f"--db {self.path}: no such file")
        if existed:
            require_regular(self.path, "--db", "a results database")
        fresh = not existed or (self.path.is_file() and self.path.stat().st_size == 0)
        if not fresh:
            app, version, has_tables = _inspect(self.path, "--db")
            if app == APPLICATION_ID and version != SCHEMA_VERSION:
                raise InputError(
                    f"--db {self.path}: schema version {version}, written by another "
                    f"leftturn (this one writes {SCHEMA_VERSION}); its episodes cannot be "
                    "reused: pass --new-db to keep it under a dated name and start a new one"
                )
            fresh = not has_tables
        if not self.path.parent.is_dir():
            raise InputError(f"--db {self.path}: folder {self.path.parent} does not exist")
        deadline = time.monotonic() + 60.0
        while True:
            try:
                self._connect_writable(fresh)
                break
            except sqlite3.OperationalError as err:
                with contextlib.suppress(Exception):
                    self._con.close()
                # Another sweep is creating or switching the same file: wait for it.
                if "locked" in str(err) and time.monotonic() < deadline:
                    time.sleep(0.2)
                    continue
                self._cleanup_failed_create(existed)
                raise InputError(f"--db {self.path}: cannot open the database ({err})") from None
            except sqlite3.DatabaseError as err:
                with contextlib.suppress(Exception):
                    self._con.close()
                self._cleanup_failed_create(existed)
                raise InputError(f"--db {self.path}: cannot create the database ({err})") from None
        self.schema_version = SCHEMA_VERSION

    def _connect_writable(self, fresh: bool) -> None:
        self._con = sqlite3.connect(self.path, timeout=30.0)
        mode = self._con.execute("PRAGMA journal_mode").fetchone()[0]
        if mode != "wal":  # concurrent sweeps need the write-ahead log
            self._con.execute("PRAGMA journal_mode=WAL")
        self._con.execute("PRAGMA synchronous=NORMAL")
        if fresh:
            with self._con:
                self._con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                self._con.executescript(_SCHEMA)
                self._con.execute(
                    "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)",
                    (str(SCHEMA_VERSION),),
                )

    def _cleanup_failed_create(self, existed: bool) -> None:
        """Leave no 0-byte file behind after a failed creation (a full disk). A file with
        content is never removed: it may be another sweep's."""
        if existed:
            return
        with contextlib.suppress(OSError):
            if self.path.stat().st_size == 0:
                for ext in ("", "-wal", "-shm"):
                    Path(str(self.path) + ext).unlink(missing_ok=True)

    def close(self) -> None:
        if not self.read_only:
            # At rest the file is one file: readers then open it without creating the
            # write-ahead log's side files. Fails harmlessly while another sweep has it open.
            with contextlib.suppress(sqlite3.Error):
                self._con.execute("PRAGMA journal_mode=DELETE")
        self._con.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _write(self, sql: str, params: tuple = ()) -> sqlite3.Cursor:
        try:
            with self._con:
                return self._con.execute(sql, params)
        except sqlite3.OperationalError as err:
            raise InputError(
                f"--db {self.path}: {err} (the episodes finished before are kept)"
            ) from None

    # -- writing --------------------------------------------------------------------------
    def add_sweep(self, spec_json: str) -> int:
        cur = self._write(
            "INSERT INTO sweeps (created, spec) VALUES (?, ?)",
            (datetime.now(UTC).isoformat(timespec="seconds"), spec_json),
        )
        return int(cur.lastrowid)

    def put(self, sweep_id: int, rec: EpisodeRecord, owner: str | None = None) -> None:
        """Record one finished episode, in one transaction of its own (its claim, if any,
        ends with it), with its checksum, and the file's running count and digest of its
        episode records updated with it."""
        summary = None if rec.summary is None else json.dumps(rec.summary, default=_json)
        traj_sha = _sha(rec.trajectories)
        intent_sha = _sha(rec.intent)
        fields = (
            rec.key,
            sweep_id,
            rec.strategy,
            rec.follower,
            float(rec.volume_vphpl),
            int(rec.seed),
            rec.scenario,
            rec.status,
            rec.error,
            summary,
            rec.leftturn_version,
            rec.sumo_version,
            rec.backend,
            scenario_hash(rec.scenario),
            traj_sha,
            intent_sha,
        )
        checksum = record_checksum(fields)
        try:
            with self._con:
                # The write lock first: the running digest is read and written in one go.
                self._con.execute("BEGIN IMMEDIATE")
                old = self._con.execute(
                    "SELECT checksum FROM episodes WHERE key = ?", (rec.key,)
                ).fetchone()
                self._con.execute(
                    "INSERT OR REPLACE INTO episodes VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                    (
                        *fields[:10],
                        datetime.now(UTC).isoformat(timespec="seconds"),
                        *fields[10:14],
                        checksum,
                        traj_sha,
                        intent_sha,
                    ),
                )
                count, digest = self._ledger()
                if old is None:
                    count += 1
                elif old[0]:
                    digest ^= int(old[0], 16)
                digest ^= int(checksum, 16)
                self._con.executemany(
                    "INSERT OR REPLACE INTO meta VALUES (?, ?)",
                    [("episode_count", str(count)), ("episode_digest", f"{digest:064x}")],
                )
                for table in ("trajectories", "intent"):
                    self._con.execute(f"DELETE FROM {table} WHERE key = ?", (rec.key,))
                for table, blob in (("trajectories", rec.trajectories), ("intent", rec.intent)):
                    if blob is not None:
                        self._con.execute(
                            f"INSERT OR REPLACE INTO {table} VALUES (?, ?)", (rec.key, blob)
                        )
                self._con.execute("DELETE FROM claims WHERE key = ?", (rec.key,))
                if owner is not None:
                    self._con.execute(
                        "UPDATE claims SET heartbeat = ? WHERE owner = ?", (time.time(), owner)
                    )
        except sqlite3.OperationalError as err:
            raise InputError(
                f"--db {self.path}: {err} (the episodes finished before are kept)"
            ) from None

    # -- claims: concurrent sweeps share the work ------------------------------------------
    def claim(self, key: str, owner: str) -> bool:
        """Claim an episode for ``owner`` before running it. False if it is done, or if a
        live sweep holds it (a claim of a dead one is taken over)."""
        try:
            self._con.execute("BEGIN IMMEDIATE")
            try:
                done = self._con.execute(
                    "SELECT 1 FROM episodes WHERE key = ? AND status != 'error'", (key,)
                ).fetchone()
                held = self._con.execute(
                    "SELECT owner, host, pid, heartbeat FROM claims WHERE key = ?", (key,)
                ).fetchone()
                free = not done and (held is None or held[0] == owner or _stale(*held[1:]))
                if free:
                    self._con.execute(
                        "INSERT OR REPLACE INTO claims VALUES (?, ?, ?, ?, ?)",
                        (key, owner, socket.gethostname(), os.getpid(), time.time()),
                    )
                self._con.execute("COMMIT")
            except BaseException:
                self._con.execute("ROLLBACK")
                raise
        except sqlite3.OperationalError as err:
            raise InputError(f"--db {self.path}: {err}") from None
        return bool(free)

    def claimed_elsewhere(self, key: str, owner: str) -> bool:
        """A live sweep other than ``owner`` holds this episode."""
        held = self._con.execute(
            "SELECT owner, host, pid, heartbeat FROM claims WHERE key = ?", (key,)
        ).fetchone()
        return held is not None and held[0] != owner and not _stale(*held[1:])

    def release(self, owner: str) -> None:
        """Drop the claims ``owner`` still holds (episodes it did not finish)."""
        with contextlib.suppress(sqlite3.Error):
            with self._con:
                self._con.execute("DELETE FROM claims WHERE owner = ?", (owner,))

    # -- reading --------------------------------------------------------------------------
    def done_keys(self) -> set[str]:
        """Episodes that need no re-run (finished, safely or not; errors are retried)."""
        rows = self._con.execute("SELECT key FROM episodes WHERE status != 'error'")
        return {r[0] for r in rows}

    def other_code(
        self, cells: Iterable[tuple[str, str, str, int]], keys: Iterable[str]
    ) -> dict[str, int]:
        """Stored episodes (not errors) of ``cells`` (scenario hash, strategy, follower,
        seed) whose key is none of ``keys``: the same episodes run by other code (a key
        carries the code's hash). Counted by the version that ran them."""
        wanted, mine = set(cells), set(keys)
        out: dict[str, int] = {}
        rows = self._con.execute(
            "SELECT key, scenario_hash, strategy, follower, seed, leftturn_version "
            "FROM episodes WHERE status != 'error'"
        )
        for key, scen, strategy, follower, seed, version in rows:
            if key not in mine and (scen, strategy, follower, int(seed)) in wanted:
                out[version] = out.get(version, 0) + 1
        return out

    def failures(self, keys: Iterable[str]) -> dict[str, str]:
        """The error line of each of ``keys`` stored as ``failed``."""
        wanted = set(keys)
        rows = self._con.execute("SELECT key, error FROM episodes WHERE status = 'failed'")
        return {k: str(e or "") for k, e in rows if k in wanted}

    def _ledger(self) -> tuple[int, int]:
        """(episode records, XOR of their checksums) as the file says it holds."""
        got = dict(
            self._con.execute(
                "SELECT key, value FROM meta WHERE key IN ('episode_count', 'episode_digest')"
            ).fetchall()
        )
        return int(got.get("episode_count", 0)), int(got.get("episode_digest", "0"), 16)

    def _damage(self, key: str, why: str) -> None:
        self.damaged.setdefault(key, why)

    def episodes(self) -> pd.DataFrame:
        """One row per episode: the ``run --json`` summary fields plus status, error and
        provenance (``leftturn_version``, ``sumo_version``, ``backend``, ``scenario_hash``,
        ``sweep_id``, ``study_id``) and the movement (:data:`MOVEMENT_FIELDS`). A record
        that fails its checksum, or whose summary is not JSON, is left out and named in
        :attr:`damaged`; so is the file's ledger when
        the records it holds are not the ones it recorded (lost or added)."""
        try:
            return self._episodes()
        except sqlite3.DatabaseError as err:
            raise InputError(f"--db {self.path}: damaged database ({err})") from None

    def _episodes(self) -> pd.DataFrame:
        v3 = self.schema_version >= 3
        prov = (
            "leftturn_version, sumo_version, backend, scenario_hash"
            if self.schema_version >= 2
            else "'unknown', 'unknown', 'libsumo', ''"
        )
        check = "checksum, traj_sha256, intent_sha256" if v3 else "NULL, NULL, NULL"
        rows = self._con.execute(
            "SELECT key, strategy, follower, volume_vphpl, seed, status, error, summary, "
            f"sweep_id, scenario, {prov}, {check} "
            "FROM episodes ORDER BY volume_vphpl, strategy, follower, seed"
        ).fetchall()
        out = []
        count, digest = 0, 0
        for (
            key, strategy, follower, volume, seed, status, error, summary,
            sweep_id, scenario, lt_version, sumo_v, backend, scen_hash,
            checksum, traj_sha, intent_sha,
        ) in rows:  # fmt: skip
            if v3:
                count += 1
                digest ^= int(checksum, 16) if _is_hex(checksum) else 0
                fields = (
                    key, sweep_id, strategy, follower, volume, seed, scenario, status, error,
                    summary, lt_version, sumo_v, backend, scen_hash, traj_sha, intent_sha,
                )  # fmt: skip
                if checksum != record_checksum(fields):
                    self._damage(str(key), "fails its checksum")
                    continue
                self._blob_sha[str(key)] = (traj_sha, intent_sha)
            try:
                row: dict[str, Any] = json.loads(summary) if summary else {}
                if not isinstance(row, dict):
                    raise ValueError("not an object")
            except (ValueError, TypeError):
                self._damage(str(key), "its summary is not JSON")
                continue
            row.update(
                key=key,
                strategy=strategy,
                follower=follower,
                volume_vphpl=volume,
                seed=seed,
                status=status,
                error=error,
                leftturn_version=lt_version,
                sumo_version=sumo_v,
                backend=backend,
                scenario_hash=scen_hash or scenario_hash(scenario),
                sweep_id=sweep_id,
                study_id=study_id(scenario, lt_version, sumo_v),
            )
            row.update(_movement(scenario))
            out.append(row)
        if v3 and (count, digest) != self._ledger():
            self._damage(
                "(ledger)",
                f"the file holds {count} episode records, its ledger says {self._ledger()[0]}, "
                "or their digest differs: records were lost, added or altered",
            )
        return pd.DataFrame(out)

    def trajectories(self, keys: Iterable[str] | None = None) -> pd.DataFrame:
        """The recorded leader and follower steps (``key`` column added)."""
        return self._blobs("trajectories", keys)

    def intent(self, keys: Iterable[str] | None = None) -> pd.DataFrame:
        """P(aggressive) over time of the situation-aware episodes."""
        return self._blobs("intent", keys)

    def _blobs(self, table: str, keys: Iterable[str] | None) -> pd.DataFrame:
        try:
            return self._read_blobs(table, keys)
        except sqlite3.DatabaseError as err:
            raise InputError(f"--db {self.path}: damaged database ({err})") from None

    def _read_blobs(self, table: str, keys: Iterable[str] | None) -> pd.DataFrame:
        if self.schema_version >= 3 and not self._blob_sha and not self.damaged:
            self._episodes()  # the blobs' digests come from their verified records
        if keys is None:
            rows = self._con.execute(f"SELECT key, data FROM {table}").fetchall()
        else:
            rows = []
            keys = list(keys)
            for i in range(0, len(keys), 500):  # SQLite caps the number of parameters
                chunk = keys[i : i + 500]
                marks = ",".join("?" * len(chunk))
                rows += self._con.execute(
                    f"SELECT key, data FROM {table} WHERE key IN ({marks})", chunk
                ).fetchall()
        frames = []
        which = 0 if table == "trajectories" else 1
        seen = set()
        for key, blob in rows:
            seen.add(key)
            want = self._blob_sha.get(key, (None, None))[which]
            if self.schema_version >= 3 and key in self._blob_sha and _sha(blob) != want:
                self._damage(key, f"its {table} fail their checksum")
                continue
            try:
                df = pd.read_parquet(io.BytesIO(blob))
            except Exception:  # noqa: BLE001 - any decoding failure is damage
                self._damage(key, f"its {table} are not readable")
                continue
            df.insert(0, "key", key)
            frames.append(df)
        if keys is not None and self.schema_version >= 3:
            for key in keys:
                want = self._blob_sha.get(key, (None, None))[which]
                if want is not None and key not in seen:
                    self._damage(key, f"its {table} are missing")
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()

    def sweeps(self) -> list[dict[str, Any]]:
        return [
            {"id": i, "created": c, "spec": json.loads(s)}
            for i, c, s in self._con.execute("SELECT id, created, spec FROM sweeps")
        ]


def record_checksum(fields: tuple) -> str:
    """SHA-256 of an episode record's stored fields (its blobs by their own digests)."""
    blob = json.dumps(list(fields), separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def _sha(blob: bytes | None) -> str | None:
    return None if blob is None else hashlib.sha256(blob).hexdigest()


def _is_hex(text: Any) -> bool:
    try:
        int(text, 16)
    except (TypeError, ValueError):
        return False
    return True


MOVEMENT_FIELDS = ("net_file", "net_file_sha256", "approach_edge", "turn_edge", "opposing_edge")
"""The ``[network]`` fields that name an episode's movement on a network file: each row of
:meth:`ResultsStore.episodes` carries them (None on the generated intersection), so that
the rows of ``study junctions`` can be told apart by movement."""


def _movement(scenario_json: str | None) -> dict[str, Any]:
    try:
        net = json.loads(scenario_json or "{}").get("network", {})
    except (ValueError, AttributeError):
        net = {}
    if not isinstance(net, dict):
        net = {}
    return {f: net.get(f) for f in MOVEMENT_FIELDS}


def study_id(scenario_json: str, leftturn_version: str, sumo_version: str) -> str:
    """The episodes that may be pooled: one scenario up to its opposing volume, run by one
    leftturn and one SUMO."""
    return json_hash([study_hash(scenario_json), leftturn_version, sumo_version], 10)


def _stale(host: str, pid: int, heartbeat: float) -> bool:
    if time.time() - heartbeat > STALE_CLAIM_S:
        return True
    if host == socket.gethostname():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
    return False


def frame_to_parquet(df: pd.DataFrame) -> bytes:
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    return buf.getvalue()


def _json(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)
