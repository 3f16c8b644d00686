"""The realism anchor of [traffic] (docs/traffic.md): the left-turn throughput of a
permitted phase, with every vehicle SUMO's own driver and more left-turn demand than the
phase can serve, beside the Highway Capacity Manual's permitted-left capacity for the same
opposing flow, green and lanes.

    .venv/bin/python examples/hcm_anchor.py --seeds 10 [--out anchor.csv]

Per cell it prints the measured throughput (mean and 95% interval over seeds, counted on
the turn road from 60 s into the traffic period, when the queue stands, to its end) and
the HCM figures: s_p (the saturation flow of eq. s_p = v_o e^(-v_o t_cg/3600) /
(1 - e^(-v_o t_fh/3600)), t_cg = 4.5 s, t_fh = 2.5 s), the capacity s_p g_u / C, and with
two sneakers a cycle where the green ends.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd

from leftturn.config import ScenarioSpec, validate_scenario
from leftturn.experiment.episode import run_episode
from leftturn.metrics import traffic as tm

SETTLE_S = 60.0
"""Throughput is counted from this far into the traffic period (the queue stands by then)."""
SATURATION_VPHPL = 1800.0
"""The opposing lanes' queue discharge rate for g_q (HCM's base 1900 less SUMO's start-up
loss; its own measure on the Table I network is close to 1800), veh/h/lane."""


def anchor_spec(
    opposing_vphpl: float,
    mode: str,
    duration_s: float,
    approach_vphpl: float = 600.0,
    aggressive_share: float = 0.5,
) -> ScenarioSpec:
    data = ScenarioSpec().model_dump()
    data["demand"]["opposing_volume_vphpl"] = opposing_vphpl
    data["signal"]["mode"] = mode
    data["traffic"] = {
        # Every arrival turns left from the shared lane (both lanes' arrivals: 1200 veh/h
        # at 600 veh/h/lane), more than it can serve: its queue reaches back past the
        # corridor's start, and what turns is the capacity.
        "approach_volume_vphpl": approach_vphpl,
        "left_share": 1.0,
        "right_share": 0.0,
        "cav_share": 0.0,
        "human_model": "sumo",
        "aggressive_share": aggressive_share,
        "duration_s": duration_s,
        "clearance_s": 0.0,
    }
    return validate_scenario(data)


def measured_vph(spec: ScenarioSpec, seed: int, network_dir: Path) -> float:
    res = run_episode(spec, strategy="sumo", seed=seed, network_dir=network_dir)
    firsts = tm.first_on_edge_s(res.trajectories, spec.network.turn_edge)
    start = spec.demand.warmup_s + SETTLE_S
    return tm.throughput_vph(firsts, start, spec.traffic.duration_s - SETTLE_S)


def hcm_vph(spec: ScenarioSpec, lanes: int) -> dict[str, float]:
    s = spec.signal
    v_o = spec.demand.opposing_volume_vphpl * lanes
    if s.mode == "permissive":
        return {
            "g_s": math.inf,
            "C_s": math.inf,
            "g_u_s": math.inf,
            "s_p_vph": tm.hcm_permitted_saturation_vph(v_o),
            "hcm_vph": tm.hcm_permitted_saturation_vph(v_o),
            "hcm_sneakers_vph": tm.hcm_permitted_saturation_vph(v_o),
        }
    cycle = s.major_green_s + s.minor_green_s + 2 * s.yellow_s
    red = cycle - s.major_green_s
    g_q = tm.queue_clearance_s(spec.demand.opposing_volume_vphpl, SATURATION_VPHPL, red)
    g_u = max(s.major_green_s - g_q, 0.0)
    return {
        "g_s": s.major_green_s,
        "C_s": cycle,
        "g_u_s": g_u,
        "s_p_vph": tm.hcm_permitted_saturation_vph(v_o),
        "hcm_vph": tm.hcm_permitted_capacity_vph(v_o, g_u, cycle),
        "hcm_sneakers_vph": tm.hcm_permitted_capacity_vph(v_o, g_u, cycle, 2.0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--volumes", default="300,600,900")
    ap.add_argument("--modes", default="permissive,fixed")
    ap.add_argument("--approach", type=float, default=600.0, help="veh/h/lane, both lanes")
    ap.add_argument(
        "--aggressive-share",
        type=float,
        default=0.5,
        help="share of SUMO's drivers with [aggressive]'s 1 s headway and 2.5 m/s^2 launch "
        "(the rest [normal]'s 2 s and 1.5 m/s^2)",
    )
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    network_dir = Path(".cache-anchor")
    rows = []
    for mode in args.modes.split(","):
        for vol in (float(x) for x in args.volumes.split(",")):
            spec = anchor_spec(vol, mode, args.duration, args.approach, args.aggressive_share)
            seeds = range(args.first_seed, args.first_seed + args.seeds)
            got = np.array([measured_vph(spec, k, network_dir) for k in seeds])
            half = 1.96 * got.std(ddof=1) / math.sqrt(len(got)) if len(got) > 1 else math.nan
            row = {
                "signal": mode,
                "opposing_vphpl": vol,
                "opposing_vph": 2 * vol,
                "seeds": len(got),
                "left_demand_vph": 2 * args.approach,
                "aggressive_share": args.aggressive_share,
                "sumo_vph": got.mean(),
                "sumo_ci95_vph": half,
                **hcm_vph(spec, 2),
            }
            row["sumo_over_hcm"] = row["sumo_vph"] / row["hcm_vph"]
            row["sumo_over_hcm_sneakers"] = row["sumo_vph"] / row["hcm_sneakers_vph"]
            rows.append(row)
            print(pd.DataFrame([row]).round(2).to_string(index=False, header=len(rows) == 1))
    table = pd.DataFrame(rows)
    if args.out is not None:
        table.to_csv(args.out, index=False)


if __name__ == "__main__":
    main()
