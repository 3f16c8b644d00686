"""Wall time of one episode: libsumo vs TraCI vs bare `sumo` on the same files.

Run: .venv/bin/python benchmarks/episode.py [--volume 1000] [--repeats 3]
Prints a table; ratios are measured in this one run, on this machine.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from leftturn.config import ScenarioSpec
from leftturn.experiment.episode import run_episode
from leftturn.scenario.tools import sumo_binary


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--volume", type=float, default=1000.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--strategy", default="sumo")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    spec = ScenarioSpec().with_volume(args.volume)
    times: dict[str, list[float]] = {"libsumo": [], "traci": [], "bare sumo": []}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ep"
        res = run_episode(spec, strategy=args.strategy, seed=args.seed, out_dir=out)
        end = res.summary["sim_end_s"]
        for _ in range(args.repeats):
            for backend in ("libsumo", "traci"):
                t0 = time.perf_counter()
                run_episode(spec, strategy=args.strategy, seed=args.seed, backend=backend)
                times[backend].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            # Same files, same simulated span, no Python in the loop.
            subprocess.run(
                [sumo_binary("sumo"), "-c", str(out / "scenario.sumocfg"), "--end", f"{end}"],
                check=True,
                capture_output=True,
            )
            times["bare sumo"].append(time.perf_counter() - t0)
    bare = statistics.median(times["bare sumo"])
    print(
        f"one episode, strategy {args.strategy}, {args.volume:g} veh/h/lane, seed {args.seed}, "
        f"{end:g} simulated s, median of {args.repeats}"
    )
    print(f"{'runner':<12}{'wall s':>10}{'x bare sumo':>14}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:<12}{med:>10.3f}{med / bare:>14.2f}")


if __name__ == "__main__":
    main()
