"""Sweeps: many episodes in parallel worker processes or on a Dask cluster, into the store.

Each worker process runs one SUMO at a time. The parent alone writes the results database,
one transaction per finished episode, so killing the sweep at any moment loses nothing that
finished and a re-run skips it (resume). An episode that raises, or whose worker process
dies, is recorded with its error and the sweep goes on.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from typing import Any

from leftturn.config import ScenarioSpec, SweepSpec
from leftturn.errors import InputError
from leftturn.experiment.cache import cache_dir
from leftturn.provenance import leftturn_version, scenario_hash
from leftturn.store.sqlite import EpisodeRecord, ResultsStore, frame_to_parquet


@dataclass(frozen=True)
class Task:
    key: str
    scenario_json: str
    strategy: str
    follower: str
    volume_vphpl: float
    seed: int
    leftturn_version: str = ""
    sumo_version: str = ""


def code_versions() -> tuple[str, str]:
    """(leftturn, SUMO) versions of this process: part of every episode's identity."""
    from leftturn.sim.backend import sumo_version

    return leftturn_version(), sumo_version()


def episode_key(
    scenario_json: str,
    strategy: str,
    follower: str,
    seed: int,
    versions: tuple[str, str] = ("", ""),
) -> str:
    """The identity of an episode: everything that determines its result, the code that
    computes it included (another leftturn or SUMO never counts as done)."""
    blob = json.dumps(
        [json.loads(scenario_json), strategy, follower, seed, *versions], sort_keys=True
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def tasks_of(spec: SweepSpec) -> list[Task]:
    versions = code_versions()
    out = []
    for volume in spec.volumes_vphpl:
        at = spec.scenario.with_volume(volume)
        for point in spec.dimension_points():
            scen = at.with_dimensions(point).model_dump_json()
            for strategy in spec.strategies:
                for follower in spec.followers:
                    for seed in spec.seeds:
                        key = episode_key(scen, strategy, follower, seed, versions)
                        out.append(Task(key, scen, strategy, follower, volume, seed, *versions))
    return out


def other_code_note(spec: SweepSpec, store: ResultsStore) -> str | None:
    """One line, or None: how many of the sweep's episodes the store holds from other code,
    which this code does not reuse (it runs them again, and keeps theirs)."""
    tasks = tasks_of(spec)
    hashes: dict[str, str] = {}
    cells = []
    for t in tasks:
        h = hashes.get(t.scenario_json)
        if h is None:
            h = hashes[t.scenario_json] = scenario_hash(t.scenario_json)
        cells.append((h, t.strategy, t.follower, t.seed))
    found = store.other_code(cells, (t.key for t in tasks))
    if not found:
        return None
    n = sum(found.values())
    versions = ", ".join(f"{v} ({k})" for v, k in sorted(found.items()))
    return (
        f"the database holds {n} of these episodes from other code ({versions}); an "
        "episode's key carries the code's hash, so they are kept but not reused, and run "
        "again here (to resume them, run the sweep from a checkout of that code)"
    )


def preflight(spec: SweepSpec) -> None:
    """Refuse a sweep whose scenario cannot run at all, in one line, before anything is
    stored (its episodes would each fail the same way: "0 ok, 0 failed, 9 errors")."""
    from leftturn.scenario.build import check_scenario

    check_scenario(spec.scenario, cache_dir())


def run_task(task: Task) -> EpisodeRecord:
    """Run one episode in this process; never raises (errors become records)."""
    from leftturn.experiment.episode import run_episode

    try:
        spec = ScenarioSpec.model_validate_json(task.scenario_json)
        net_dir = cache_dir()
        res = run_episode(
            spec,
            strategy=task.strategy,
            follower=task.follower,
            seed=task.seed,
            network_dir=net_dir,
        )
        s = res.summary
        status, error = episode_status(s)
        traj = res.trajectories
        if spec.traffic.enabled:
            # Traffic records every approach vehicle (a few MB an episode): the store keeps
            # the controlled turners' paths, what the safety table is measured on.
            traj = traj[traj["vid"].str.startswith("cav")]
        return _record(
            task,
            status,
            error,
            s,
            frame_to_parquet(traj),
            frame_to_parquet(res.intent) if not res.intent.empty else None,
        )
    except Exception as err:  # isolation: one broken episode must not stop the sweep
        msg = f"{type(err).__name__}: {err}"
        return error_record(task, msg + "\n" + traceback.format_exc(limit=5))


SAFETY_FAILURE = "SAFETY FAILURE"
"""How a stored episode's error line starts when it broke the safety invariant."""


def episode_status(summary: dict[str, Any]) -> tuple[str, str | None]:
    """(status, error) of a finished episode: ``failed`` if it broke the safety invariant
    or ran out of time, else ``ok``."""
    if not summary["safety_ok"]:
        return "failed", f"{SAFETY_FAILURE}: {summary['safety_violation']}"
    if not summary["completed"]:
        if "controlled_turns" in summary:
            # [traffic]: a fixed traffic period; vehicles still on their way at its end
            # (an approach over capacity) are measured, not a failure.
            return "ok", None
        return "failed", "time limit reached before both vehicles reached their target roads"
    return "ok", None


@dataclass
class SweepReport:
    total: int
    skipped: int
    ok: int
    failed: int
    errors: int
    elsewhere: int = 0
    """Episodes a concurrent sweep on the same database computed meanwhile."""
    keys: tuple[str, ...] = ()
    """Every episode of the sweep (done before, now, or elsewhere)."""
    unsafe: int = 0
    """Episodes of the sweep (done before or now) that broke the safety invariant."""
    timed_out: int = 0
    """Episodes of the sweep (done before or now) that reached the time limit, safely."""


Runner = Callable[[Task], EpisodeRecord]


def run_sweep(
    spec: SweepSpec,
    store: ResultsStore,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    runner: Runner = run_task,
) -> SweepReport:
    """Run every episode of ``spec`` not already in ``store``.

    Parameters
    ----------
    workers
        Worker processes (default: all cores); 1 runs in this process.
    scheduler
        Address of a Dask distributed scheduler; the episodes run on its workers.
    progress
        Called with (done, of the sweep's episodes) at the start and after each finished
        episode (those already in the store count as done).
    """
    tasks = tasks_of(spec)
    preflight(spec)
    # Connect before touching the store: a bad address leaves it as it was.
    client = connect_scheduler(scheduler) if scheduler is not None else None
    done = store.done_keys()
    todo = [t for t in tasks if t.key not in done]
    sweep_id = store.add_sweep(spec.model_dump_json())
    owner = uuid.uuid4().hex
    counts = {"ok": 0, "failed": 0, "error": 0, "elsewhere": 0}
    by_key = {t.key: t for t in todo}

    def tick() -> None:
        if progress is not None:
            # Of the whole sweep: the episodes already done count as done.
            progress(len(tasks) - len(todo) + sum(counts.values()), len(tasks))

    def record(rec: EpisodeRecord) -> None:
        rec = _checked(rec, by_key[rec.key])
        store.put(sweep_id, rec, owner)
        counts[rec.status] += 1
        tick()

    def claimed(batch: list[Task], others: list[Task]) -> Iterator[Task]:
        for t in batch:
            if store.claim(t.key, owner):
                yield t
            else:
                others.append(t)

    tick()  # the bar knows the count before the first episode ends (it showed "0/?")
    try:
        batch = todo
        while batch:
            others: list[Task] = []
            stream = claimed(batch, others)
            if client is not None:
                results = _dask(list(stream), client, runner)
            elif (workers or os.cpu_count() or 1) <= 1:
                results = (runner(t) for t in stream)
            else:
                results = _processes(stream, workers or os.cpu_count() or 1, runner)
            for rec in results:
                record(rec)
            batch = _wait_for_others(store, owner, others, counts, tick)
    finally:
        store.release(owner)
        if client is not None:
            client.close()
    keys = tuple(t.key for t in tasks)
    failures = store.failures(keys).values()
    unsafe = sum(1 for e in failures if e.startswith(SAFETY_FAILURE))
    return SweepReport(
        len(tasks),
        len(tasks) - len(todo),
        counts["ok"],
        counts["failed"],
        counts["error"],
        counts["elsewhere"],
        keys,
        unsafe=unsafe,
        timed_out=len(failures) - unsafe,
    )


def _wait_for_others(
    store: ResultsStore,
    owner: str,
    others: list[Task],
    counts: dict[str, int],
    tick: Callable[[], None],
    poll_s: float = 0.5,
) -> list[Task]:
    """Wait for the episodes a concurrent sweep claimed; return those it left unfinished
    (its claims went stale or were released), for this sweep to run."""
    waiting = list(others)
    while waiting:
        done = store.done_keys()
        finished = [t for t in waiting if t.key in done]
        counts["elsewhere"] += len(finished)
        if finished:
            tick()
        waiting = [t for t in waiting if t.key not in done]
        orphans = [t for t in waiting if not store.claimed_elsewhere(t.key, owner)]
        if orphans:
            return orphans
        if waiting:
            time.sleep(poll_s)
    return []


def _checked(rec: EpisodeRecord, task: Task) -> EpisodeRecord:
    """Provenance on the record; an episode computed by another leftturn or SUMO (a
    mismatched cluster worker) is an error, never a result of this sweep."""
    s = rec.summary or {}
    got = (
        s.get("leftturn_version", task.leftturn_version),
        s.get("sumo_version", task.sumo_version),
    )
    rec = replace(
        rec,
        leftturn_version=got[0],
        sumo_version=got[1],
        backend=str(s.get("backend", "libsumo")),
    )
    want = (task.leftturn_version, task.sumo_version)
    if rec.status != "error" and got != want:
        return replace(
            rec,
            status="error",
            error=f"computed by leftturn {got[0]} / SUMO {got[1]}, the sweep runs {want[0]} / "
            f"SUMO {want[1]}",
            summary=None,
            trajectories=None,
            intent=None,
        )
    return rec


def _processes(todo: Iterable[Task], workers: int, runner: Runner) -> Iterator[EpisodeRecord]:
    """A process pool that survives its workers dying. When the pool breaks, the episodes
    that were in flight are run again one by one, each in a process of its own, so that the
    one that kills its process is recorded as an error and the others complete. Tasks are
    drawn from ``todo`` only as workers free up (each is claimed as it is drawn)."""
    source = iter(todo)
    pending: list[Task] = []

    def refill() -> None:
        if not pending:
            nxt = next(source, None)
            if nxt is not None:
                pending.append(nxt)

    refill()
    while pending:
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_signals)
        running: dict[Future, Task] = {}
        suspects: list[Task] = []
        try:
            while (pending or running) and not suspects:
                while pending and len(running) < 2 * workers:
                    t = pending.pop()
                    running[pool.submit(runner, t)] = t
                    refill()
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    task = running.pop(fut)
                    try:
                        yield fut.result()
                    except BrokenProcessPool:
                        suspects.append(task)
                if suspects:
                    suspects.extend(running.values())
                    running.clear()
        finally:
            pool.shutdown(wait=not suspects, cancel_futures=True)
        for task in suspects:
            yield _isolated(task, runner)
        refill()


def _worker_signals() -> None:
    """A worker stopped with SIGTERM cleans up as after Ctrl-C (its episode's temporary
    folder and SUMO go with it)."""

    def raise_interrupt(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, raise_interrupt)


def _isolated(task: Task, runner: Runner) -> EpisodeRecord:
    with ProcessPoolExecutor(max_workers=1, initializer=_worker_signals) as pool:
        try:
            return pool.submit(runner, task).result()
        except BrokenProcessPool:
            return _crashed(task)


def _record(
    task: Task,
    status: str,
    error: str | None,
    summary: dict[str, Any] | None = None,
    trajectories: bytes | None = None,
    intent: bytes | None = None,
) -> EpisodeRecord:
    return EpisodeRecord(
        task.key,
        task.strategy,
        task.follower,
        task.volume_vphpl,
        task.seed,
        task.scenario_json,
        status,
        error,
        summary,
        trajectories,
        intent,
        task.leftturn_version,
        task.sumo_version,
    )


def error_record(task: Task, message: str) -> EpisodeRecord:
    """The record of an episode that did not run to its end."""
    return _record(task, "error", message)


def _crashed(task: Task) -> EpisodeRecord:
    return error_record(task, "worker process died while running this episode")


def connect_scheduler(scheduler: str) -> Any:
    try:
        from distributed import Client
    except ImportError as err:  # pragma: no cover - a declared dependency
        raise InputError(f"--scheduler needs dask distributed: {err}") from None
    try:
        return Client(scheduler, timeout="10s")
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        raise InputError(f"--scheduler {scheduler}: cannot connect ({err})") from None


def _dask(todo: list[Task], client: Any, runner: Runner) -> Iterator[EpisodeRecord]:
    from distributed import as_completed

    futures = {client.submit(runner, t, pure=False, key=f"episode-{t.key}"): t for t in todo}
    for fut in as_completed(futures):
        try:
            yield fut.result()
        except Exception as err:  # the worker died: record it, go on
            yield error_record(futures[fut], f"dask worker failed: {err}")


def describe(report: SweepReport) -> str:
    elsewhere = f", {report.elsewhere} by a concurrent sweep" if report.elsewhere else ""
    return (
        f"{report.total} episodes: {report.skipped} already done, {report.ok} ok, "
        f"{report.failed} failed, {report.errors} errors{elsewhere}"
    )


def failure_lines(report: SweepReport) -> list[str]:
    """What a sweep's user must see in red: safety failures and time-outs, apart (of all
    the sweep's episodes, done before or now)."""
    out = []
    if report.unsafe:
        out.append(
            f"{report.unsafe} episodes broke the safety invariant (SAFETY FAILURE): see the "
            "database"
        )
    if report.timed_out:
        out.append(f"{report.timed_out} episodes reached the time limit (recorded as failed)")
    return out
