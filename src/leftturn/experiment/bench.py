"""``leftturn bench``: what the whole stack costs, measured as ratios in one run.

1. A sweep through the whole stack (files, SUMO, sensors, controllers, metrics, store) on
   one worker, against bare ``sumo`` simulating the very same scenario files for the same
   simulated time (its own start-up included): the ratio of wall times, and episodes per
   second per core.
2. The CAV's decisions: median, 99th percentile (the median over episodes of each
   episode's p99) and the worst step, at the sweep's highest volume.
3. libsumo against TraCI on the same episodes.
4. Peak memory (resident set) of the process running the stack and of the bare ``sumo``
   runs.
5. Optionally the same sweep on N worker processes and on a local Dask cluster of N
   workers: their speed-up over one worker.

Each measurement starts from empty caches (networks, warm-up states) in a private
temporary folder, so a run measures a first sweep, not a re-run. This module uses only the
parts of leftturn that every version has (``run_sweep``, ``run_episode``, the scenario
builder), so ``leftturn bench --against DIR`` can run this very file against another
checkout's code, in a subprocess, for a before/after table from one run on one machine.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as dt
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class BenchRow:
    measure: str
    value: float
    unit: str
    ratio: float = float("nan")
    """Against the row's reference (bare sumo, libsumo, one worker), where it has one."""
    note: str = ""


@contextlib.contextmanager
def _fresh_cache(tmp: Path, name: str = "cache"):
    """This process's temporary folder (where sweeps cache networks and warm-up states)
    pointed at an empty one, for the duration (worker processes started meanwhile
    inherit it)."""
    cache = tmp / name
    cache.mkdir()
    saved = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"] = str(cache)
    tempfile.tempdir = str(cache)
    try:
        yield
    finally:
        if saved[0] is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = saved[0]
        tempfile.tempdir = saved[1]


def _maxrss_mb(who: int) -> float:
    # Linux reports kilobytes.
    return resource.getrusage(who).ru_maxrss / 1024.0


def measure(
    volumes: tuple[float, ...] = (600.0, 1000.0),
    seeds: tuple[int, ...] = (1, 2),
    strategies: tuple[str, ...] = ("base1", "base2", "situation-aware"),
    backend_seeds: int = 2,
    parallel: int = 0,
    progress: Callable[[str], None] | None = None,
    traffic_duration_s: float = 300.0,
) -> list[BenchRow]:
    """Every measurement of the module docstring, in this process. ``progress`` is told
    what is being measured as each part starts (the command line: on stderr)."""
    say = progress or (lambda _text: None)
    from leftturn.config import ScenarioSpec, SweepSpec
    from leftturn.experiment.episode import run_episode
    from leftturn.experiment.rng import EpisodeRandom
    from leftturn.experiment.sweep import run_sweep, tasks_of
    from leftturn.scenario.build import build_scenario
    from leftturn.scenario.tools import sumo_binary
    from leftturn.store.sqlite import ResultsStore

    spec = SweepSpec(volumes_vphpl=volumes, seeds=seeds, strategies=strategies)
    rows: list[BenchRow] = []
    with tempfile.TemporaryDirectory(prefix="leftturn-bench-") as tmp, _fresh_cache(Path(tmp)):
        tmpdir = Path(tmp)
        with ResultsStore(tmpdir / "bench.sqlite") as store:
            say(f"the stack: a sweep of {spec.n_episodes()} episodes on 1 worker")
            t0 = time.perf_counter()
            run_sweep(spec, store, workers=1)
            stack = time.perf_counter() - t0
            episodes = store.episodes()
        rss_stack = _maxrss_mb(resource.RUSAGE_SELF)
        n = len(episodes)
        # Bare sumo: the same scenario files, the same simulated span, no Python per step.
        say("bare sumo on the same files, and the stack's SUMO floor")
        t_bare = 0.0
        nets = tmpdir / "bare-nets"
        for task in tasks_of(spec):
            ep = episodes[episodes["key"] == task.key].iloc[0]
            scen = ScenarioSpec.model_validate_json(task.scenario_json)
            folder = tmpdir / "bare" / task.key
            files = build_scenario(
                scen, folder, task.seed, EpisodeRandom.from_seed(task.seed).traffic, nets
            )
            cmd = [sumo_binary("sumo"), "-c", str(files.sumocfg), "--end", f"{ep['sim_end_s']}"]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            t_bare += time.perf_counter() - t0
        rows.append(BenchRow("bare sumo, same files", t_bare, "s", 1.0, f"{n} episodes"))
        floor = _floor(spec, episodes, tmpdir)
        if floor is not None:
            rows.append(
                BenchRow(
                    "SUMO floor of the stack",
                    floor,
                    "s",
                    floor / t_bare,
                    "x bare sumo: the stack's SUMO side alone (networks, shared warm-ups, "
                    "subscriptions, SSM, the reads), no sensors, controllers or metrics",
                )
            )
        rows.append(
            BenchRow(
                "leftturn sweep, 1 worker",
                stack,
                "s",
                stack / t_bare,
                "x bare sumo: files, SUMO, sensors, controllers, metrics, store",
            )
        )
        rows.append(BenchRow("episodes per second per core", n / stack, "1/s", note="1 worker"))
        if parallel > 1:
            say(f"{parallel} worker processes and a local Dask cluster")
            rows += _parallel(spec, tmpdir, stack, parallel)
        say("libsumo against TraCI, and the CAV's decisions")
        # Decisions, and libsumo against TraCI, on the same episodes at the top volume.
        scen = spec.scenario.with_volume(max(volumes))
        times: dict[str, float] = {}
        p99s: list[float] = []
        pooled: list[float] = []
        for backend in ("libsumo", "traci"):
            # Each backend from empty caches: both build their network and warm-up states.
            own = tmpdir / f"{backend}-nets"
            t0 = time.perf_counter()
            for strategy in strategies:
                for seed in seeds[:backend_seeds]:
                    res = run_episode(
                        scen, strategy=strategy, seed=seed, backend=backend, network_dir=own
                    )
                    d = np.asarray(res.decision_times_s)
                    if backend == "libsumo" and strategy == "situation-aware" and d.size:
                        pooled.extend(d.tolist())
                        p99s.append(float(np.quantile(d, 0.99)))
            times[backend] = time.perf_counter() - t0
        k = len(strategies) * min(backend_seeds, len(seeds))
        rows.append(BenchRow("episodes on libsumo", times["libsumo"], "s", 1.0, f"{k} episodes"))
        rows.append(
            BenchRow(
                "episodes on TraCI",
                times["traci"],
                "s",
                times["traci"] / times["libsumo"],
                "x libsumo, same episodes",
            )
        )
        if pooled:
            d = np.array(pooled)
            at = f"at {max(volumes):g} veh/h/lane"
            rows.append(BenchRow("CAV decision, median", float(np.median(d)) * 1e3, "ms", note=at))
            rows.append(
                BenchRow(
                    "CAV decision, p99",
                    float(np.median(p99s)) * 1e3,
                    "ms",
                    note=f"median over {len(p99s)} episodes of each one's p99",
                )
            )
            rows.append(
                BenchRow(
                    "CAV decision, worst",
                    float(d.max()) * 1e3,
                    "ms",
                    note=f"of {d.size} decisions",
                )
            )
        say("traffic: a queue of controlled left-turners against bare sumo")
        rows += _traffic_rate(tmpdir, duration_s=traffic_duration_s)
        say("the Gymnasium environment against bare sumo, steps per second")
        rows += _env_rate(spec.scenario, volumes, seeds, tmpdir)
        rows.append(
            BenchRow(
                "peak memory, stack",
                rss_stack,
                "MB",
                rss_stack / max(_maxrss_mb(resource.RUSAGE_CHILDREN), 1e-9),
                "x bare sumo's (resident set)",
            )
        )
        rows.append(BenchRow("peak memory, bare sumo", _maxrss_mb(resource.RUSAGE_CHILDREN), "MB"))
    return rows


TRAFFIC_BENCH = {
    "approach_volume_vphpl": 500.0,
    "left_share": 0.6,
    "right_share": 0.1,
    "cav_share": 1.0,
    "duration_s": 300.0,
    "clearance_s": 60.0,
}
"""The traffic row's approach: most arrivals left-turning CAVs, more than the permitted
phase at 900 veh/h/lane serves, so that a queue of them is controlled at once."""


def _traffic_rate(tmpdir: Path, seed: int = 1, duration_s: float = 300.0) -> list[BenchRow]:
    """One ``[traffic]`` episode (:data:`TRAFFIC_BENCH`, the situation-aware CAV) against
    bare ``sumo`` on the same files and simulated span, with how many controlled vehicles
    it drove at once and the p99 of one vehicle's decision."""
    from leftturn.config import ScenarioSpec, validate_scenario
    from leftturn.experiment.episode import run_episode
    from leftturn.experiment.rng import EpisodeRandom
    from leftturn.scenario.build import build_scenario
    from leftturn.scenario.tools import sumo_binary

    data = ScenarioSpec().model_dump()
    data["demand"]["opposing_volume_vphpl"] = 900.0
    data["traffic"] = {**TRAFFIC_BENCH, "duration_s": duration_s}
    spec = validate_scenario(data)
    nets = tmpdir / "traffic-nets"
    t0 = time.perf_counter()
    res = run_episode(spec, strategy="situation-aware", seed=seed, network_dir=nets)
    stack = time.perf_counter() - t0
    traj = res.trajectories
    mine = traj[traj["vid"].isin(res.controlled)]
    at_once = int(mine.groupby("time_s")["vid"].nunique().max()) if not mine.empty else 0
    rnd = EpisodeRandom.from_seed(seed)
    files = build_scenario(
        spec, tmpdir / "traffic-bare", seed, rnd.traffic, nets, approach_rng=rnd.approach
    )
    end = float(res.summary["sim_end_s"])
    cmd = [sumo_binary("sumo"), "-c", str(files.sumocfg), "--end", f"{end}"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    bare = time.perf_counter() - t0
    d = np.asarray(res.decision_times_s)
    return [
        BenchRow("traffic, bare sumo", bare, "s", 1.0, "same files and span"),
        BenchRow(
            "traffic episode, the stack",
            stack,
            "s",
            stack / bare,
            f"x bare sumo: {len(res.controlled)} controlled turners, up to {at_once} at once",
        ),
        BenchRow(
            "traffic, one CAV decision p99",
            float(np.quantile(d, 0.99)) * 1e3 if d.size else math.nan,
            "ms",
            note=f"of {d.size} decisions, every controlled vehicle's",
        ),
    ]


def _env_rate(scenario, volumes, seeds, tmpdir: Path) -> list[BenchRow]:
    """Agent steps per second of ``leftturn.env`` (a seeded uniform random policy, the
    shield on, every reset and the follower's finish included) against bare ``sumo``'s
    simulation steps per second on the very same scenario files and simulated span (its
    start-up included). None on a checkout without the environment."""
    try:
        from leftturn.env import LeftTurnEnv
    except ImportError:
        return []
    from leftturn.experiment.rng import EpisodeRandom
    from leftturn.scenario.build import build_scenario
    from leftturn.scenario.tools import sumo_binary

    dt_s = scenario.simulation.step_length_s
    env = LeftTurnEnv(scenario, network_dir=tmpdir / "env-nets")
    env_steps, env_s, bare_steps, bare_s = 0, 0.0, 0, 0.0
    try:
        for volume in volumes:
            for seed in seeds:
                rng = np.random.default_rng(seed)
                t0 = time.perf_counter()
                env.reset(seed=seed, options={"volume_vphpl": volume})
                while True:
                    a = rng.uniform(env.action_space.low, env.action_space.high)
                    *_, term, trunc, info = env.step(a)
                    env_steps += 1
                    if term or trunc:
                        break
                env_s += time.perf_counter() - t0
                end = float(info["summary"]["sim_end_s"])
                scen = env.scenario.with_volume(volume)
                folder = tmpdir / "env-bare" / f"{volume:g}-{seed}"
                files = build_scenario(
                    scen,
                    folder,
                    seed,
                    EpisodeRandom.from_seed(seed).traffic,
                    tmpdir / "env-bare-nets",
                )
                cmd = [sumo_binary("sumo"), "-c", str(files.sumocfg), "--end", f"{end}"]
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                bare_s += time.perf_counter() - t0
                bare_steps += int(round(end / dt_s))
    finally:
        env.close()
    env_rate, bare_rate = env_steps / env_s, bare_steps / bare_s
    n = len(volumes) * len(seeds)
    return [
        BenchRow("bare sumo steps per second", bare_rate, "1/s", 1.0, f"{n} episodes' files"),
        BenchRow(
            "env steps per second",
            env_rate,
            "1/s",
            env_rate / bare_rate,
            "x bare sumo's: leftturn.env, random policy, shield on, resets included",
        ),
    ]


def _floor(spec, episodes, tmpdir: Path) -> float | None:
    """Wall time of the stack's SUMO side alone over the sweep's episodes: each network
    built and each seed's warm-up saved once (as the sweep does), every episode stepped
    to where it ended with the stack's subscriptions, SSM device and per-step reads (within
    the radius the stack reads at each step, from the same agents' reach), and nothing
    else. None on a checkout without warm-up states (``--against`` old code)."""
    try:
        from leftturn.experiment.episode import nearby_range_m, warm_state
    except ImportError:
        return None
    try:  # the radius the stack reads within, step by step (older code: always the whole)
        from leftturn.experiment.agents import make_agents, make_fleet
        from leftturn.experiment.episode import nearby_reach_m
    except ImportError:
        nearby_reach_m = None
    from leftturn.config import ScenarioSpec
    from leftturn.experiment.rng import EpisodeRandom
    from leftturn.experiment.sweep import tasks_of
    from leftturn.scenario.build import build_scenario
    from leftturn.scenario.demand import FOLLOWER_ID, LEADER_ID
    from leftturn.scenario.geometry import read_junction_map
    from leftturn.sim.backend import SumoBackend

    nets = tmpdir / "floor-nets"
    total = 0.0
    for task in tasks_of(spec):
        ep = episodes[episodes["key"] == task.key].iloc[0]
        scen = ScenarioSpec.model_validate_json(task.scenario_json)
        folder = tmpdir / "floor" / task.key
        t0 = time.perf_counter()
        files = build_scenario(
            scen, folder, task.seed, EpisodeRandom.from_seed(task.seed).traffic, nets
        )
        junction = read_junction_map(files.network.net, scen)
        roads = junction.roads
        agents: dict = {}
        if nearby_reach_m is not None:
            rnd = EpisodeRandom.from_seed(task.seed)
            if make_fleet(scen, rnd, junction) is None:
                agents = make_agents(scen, task.strategy, task.follower, rnd, junction)
        waiting = set(agents)
        ssm = folder / "ssm.xml"
        extra = [
            "--device.ssm.explicit", f"{LEADER_ID},{FOLLOWER_ID}",
            "--device.ssm.measures", "TTC DRAC",
            "--device.ssm.thresholds", "1000 0",
            "--device.ssm.range", "100",
            "--device.ssm.file", str(ssm),
        ]  # fmt: skip
        links = (roads.leader_link, roads.follower_link, *roads.opposing_links)
        state = warm_state(scen, files, folder, "libsumo", nets)
        full = nearby_range_m(scen)
        with SumoBackend(files.sumocfg, roads.junction, full, extra_args=extra, state=state) as sim:
            end = float(ep["sim_end_s"])
            while True:
                sim.step()
                for vid in sim.departed():
                    if vid in (LEADER_ID, FOLLOWER_ID):
                        sim.track(vid)
                        waiting.discard(vid)
                states = sim.tracked()
                sim.nearby()
                sim.signal(roads.tls, links)
                sim.collisions()
                if agents:
                    sim.look_within(nearby_reach_m(scen, agents, states, full, waiting))
                if sim.time_s() >= end - 1e-9:
                    break
        total += time.perf_counter() - t0
    return total


def _parallel(spec, tmpdir: Path, one_worker_s: float, workers: int) -> list[BenchRow]:
    """The same sweep on ``workers`` processes and on a local Dask cluster."""
    from leftturn.experiment.sweep import run_sweep
    from leftturn.store.sqlite import ResultsStore

    out = []
    # Each from empty caches too, as the 1-worker sweep it is compared with.
    with _fresh_cache(tmpdir, "pool-cache"), ResultsStore(tmpdir / "pool.sqlite") as store:
        t0 = time.perf_counter()
        run_sweep(spec, store, workers=workers)
        pool = time.perf_counter() - t0
    out.append(
        BenchRow(
            f"leftturn sweep, {workers} workers",
            pool,
            "s",
            one_worker_s / pool,
            "speed-up over 1 worker (process pool)",
        )
    )
    from distributed import Client, LocalCluster

    with (
        _fresh_cache(tmpdir, "dask-cache"),
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
    ):
        with Client(cluster) as client, ResultsStore(tmpdir / "dask.sqlite") as store:
            client.wait_for_workers(workers)
            t0 = time.perf_counter()
            run_sweep(spec, store, scheduler=cluster.scheduler_address)
            dask_s = time.perf_counter() - t0
    out.append(
        BenchRow(
            f"leftturn sweep, Dask {workers} workers",
            dask_s,
            "s",
            one_worker_s / dask_s,
            "speed-up over 1 worker (local cluster, started beforehand)",
        )
    )
    return out


def format_rows(rows: list[BenchRow], before: list[BenchRow] | None = None) -> str:
    """A table; with ``before``, its values beside this run's."""
    old = {r.measure: r for r in before or []}
    head = f"{'measure':<36}{'value':>11} {'unit':<4}{'ratio':>8}"
    if before is not None:
        head += f"{'before':>11}{'ratio':>8}"
    out = [head + "  note"]
    for r in rows:
        line = f"{r.measure:<36}{r.value:>11.4g} {r.unit:<4}{_ratio(r.ratio):>8}"
        if before is not None:
            b = old.get(r.measure)
            line += f"{b.value:>11.4g}{_ratio(b.ratio):>8}" if b else f"{'-':>11}{'':>8}"
        out.append(line + f"  {r.note}")
    return "\n".join(out)


def _ratio(x: float) -> str:
    return "" if np.isnan(x) else f"{x:.2f}"


def append_history(
    rows: list[BenchRow], path: Path, label: str = "", version: str | None = None
) -> None:
    """Append this run to a CSV (one line per measure): when, which code (``version``:
    this process's leftturn unless given), which machine."""
    from leftturn.provenance import leftturn_version
    from leftturn.sim.backend import sumo_version

    code = version or leftturn_version()

    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists()
    stamp = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    with path.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(
                ["utc", "leftturn", "sumo", "machine", "cpus", "label"]
                + ["measure", "value", "unit", "ratio", "note"]
            )
        for r in rows:
            w.writerow(
                [stamp, code, sumo_version(), platform.node(), os.cpu_count()]
                + [label, r.measure, f"{r.value:.6g}", r.unit, f"{r.ratio:.4g}", r.note]
            )


def measure_elsewhere(
    source: Path, args: dict, progress: Callable[[str], None] | None = None
) -> tuple[list[BenchRow], str]:
    """:func:`measure` run by this very file in a subprocess on the leftturn of another
    checkout (``source``: its root, holding ``src/leftturn``): its rows and its version."""
    src = source / "src"
    if not (src / "leftturn").is_dir():
        from leftturn.errors import InputError

        raise InputError(f"--against: {source} is not a leftturn checkout (no src/leftturn)")
    if progress is not None:
        progress(f"the same measurements on {source}'s code")
    with tempfile.TemporaryDirectory(prefix="leftturn-against-") as tmp:
        # Its own registries, not the installed checkout's: a strategy or sweep dimension
        # this one registers and that one lacks would fail to load in every episode there.
        shadow = shadow_metadata(source, Path(tmp))
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shadow), str(src)])}
        # run_path, not ``python FILE``: that would put this package's folder on sys.path.
        code = "import runpy, sys; runpy.run_path(sys.argv[1], run_name='__main__')"
        proc = subprocess.run(
            [sys.executable, "-c", code, __file__, json.dumps(args)],
            env=env,
            capture_output=True,
            text=True,
            check=False,
        )
    if proc.returncode != 0:
        from leftturn.errors import InputError

        tail = proc.stderr.strip().splitlines()[-1:] or ["(no message)"]
        raise InputError(f"--against {source}: the bench failed there: {tail[0]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    return [BenchRow(**r) for r in out["rows"]], out["version"]


def shadow_metadata(source: Path, into: Path) -> Path:
    """A folder holding a ``leftturn`` distribution's metadata with the entry points of
    ``source``'s own ``pyproject.toml``. First on a process's path, it shadows the installed
    leftturn's (``importlib.metadata`` takes the first distribution of a name), so the
    registries of ``source``'s code list what ``source`` registers."""
    project = tomllib.loads((source / "pyproject.toml").read_text())["project"]
    info = into / f"leftturn-{project['version']}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: leftturn\nVersion: {project['version']}\n"
    )
    lines = []
    for group, entries in project.get("entry-points", {}).items():
        lines.append(f"[{group}]")
        lines += [f"{name} = {target}" for name, target in entries.items()]
        lines.append("")
    (info / "entry_points.txt").write_text("\n".join(lines))
    return into


if __name__ == "__main__":
    # Run by measure_elsewhere: measure with whatever leftturn is on the path.
    kwargs = json.loads(sys.argv[-1])
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()}
    from leftturn.provenance import leftturn_version

    rows = measure(**kwargs)
    print(json.dumps({"version": leftturn_version(), "rows": [asdict(r) for r in rows]}))
