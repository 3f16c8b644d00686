"""``leftturn bench``: what the whole stack costs, measured as ratios in one run.

1. The sweep machinery (one worker) over a set of episodes, against bare ``sumo`` simulating
   the very same scenario files for the same simulated time.
2. libsumo against TraCI on the same episodes.
3. The controller's decision time (median and 99th percentile) over every step.
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from leftturn.config import ScenarioSpec, SweepSpec
from leftturn.experiment.episode import run_episode
from leftturn.experiment.rng import EpisodeRandom
from leftturn.experiment.sweep import run_sweep, tasks_of
from leftturn.scenario.build import build_scenario
from leftturn.scenario.tools import sumo_binary
from leftturn.store.sqlite import ResultsStore


@dataclass(frozen=True)
class BenchRow:
    what: str
    wall_s: float
    ratio: float
    note: str


def run_bench(spec: SweepSpec, backend_seeds: int = 2) -> list[BenchRow]:
    rows: list[BenchRow] = []
    with tempfile.TemporaryDirectory(prefix="leftturn-bench-") as tmp:
        tmpdir = Path(tmp)
        with ResultsStore(tmpdir / "bench.sqlite") as store:
            t0 = time.perf_counter()
            run_sweep(spec, store, workers=1)
            stack = time.perf_counter() - t0
            episodes = store.episodes()
        # Bare sumo: the same scenario files, the same simulated span, no Python per step.
        t_bare = 0.0
        for task in tasks_of(spec):
            ep = episodes[episodes["key"] == task.key].iloc[0]
            scen = ScenarioSpec.model_validate_json(task.scenario_json)
            d = tmpdir / task.key
            files = build_scenario(
                scen,
                d,
                task.seed,
                EpisodeRandom.from_seed(task.seed).traffic,
                network_dir=tmpdir / "nets",
            )
            t0 = time.perf_counter()
            subprocess.run(
                [sumo_binary("sumo"), "-c", str(files.sumocfg), "--end", f"{ep['sim_end_s']}"],
                check=True,
                capture_output=True,
            )
            t_bare += time.perf_counter() - t0
        n = spec.n_episodes()
        rows.append(BenchRow("bare sumo, same files", t_bare, 1.0, f"{n} episodes"))
        rows.append(
            BenchRow(
                "leftturn sweep (1 worker)",
                stack,
                stack / t_bare,
                "whole stack: files, libsumo, sensors, controllers, store",
            )
        )
        # libsumo vs TraCI, same episodes.
        scen = spec.scenario.with_volume(spec.volumes_vphpl[-1])
        times = {}
        decisions: list[float] = []
        for backend in ("libsumo", "traci"):
            t0 = time.perf_counter()
            for strategy in spec.strategies:
                for seed in spec.seeds[:backend_seeds]:
                    res = run_episode(
                        scen,
                        strategy=strategy,
                        seed=seed,
                        backend=backend,
                        network_dir=tmpdir / "nets",
                    )
                    if backend == "libsumo" and strategy == "situation-aware":
                        decisions.extend(res.decision_times_s)
            times[backend] = time.perf_counter() - t0
        k = len(spec.strategies) * min(backend_seeds, len(spec.seeds))
        rows.append(BenchRow("episodes on libsumo", times["libsumo"], 1.0, f"{k} episodes"))
        rows.append(
            BenchRow(
                "episodes on TraCI",
                times["traci"],
                times["traci"] / times["libsumo"],
                "same episodes",
            )
        )
        if decisions:
            d = np.array(decisions)
            rows.append(
                BenchRow(
                    "SA decision, median", float(np.median(d)), float("nan"), f"{d.size} decisions"
                )
            )
            rows.append(
                BenchRow(
                    "SA decision, p99",
                    float(np.quantile(d, 0.99)),
                    float(np.quantile(d, 0.99) / np.median(d)),
                    "x median",
                )
            )
    return rows


def format_rows(rows: list[BenchRow]) -> str:
    out = [f"{'measure':<28}{'wall s':>12}{'ratio':>10}  note"]
    for r in rows:
        ratio = "" if np.isnan(r.ratio) else f"{r.ratio:.2f}"
        out.append(f"{r.what:<28}{r.wall_s:>12.4f}{ratio:>10}  {r.note}")
    return "\n".join(out)
