"""Scenario spec -> SUMO files: network, routes and a ``.sumocfg`` that opens in sumo-gui."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sumolib

from leftturn.config import ScenarioSpec
from leftturn.scenario.demand import OpposingVehicle, opposing_stream, write_routes
from leftturn.scenario.network import APPROACH_EDGE, NetworkFiles, build_network


@dataclass(frozen=True)
class ScenarioFiles:
    """One runnable SUMO scenario on disk."""

    network: NetworkFiles
    routes: Path
    sumocfg: Path
    corridor_start_m: float
    """Position on the approach lane where the corridor starts (337 m before the stop line)."""
    opposing: tuple[OpposingVehicle, ...]


def approach_lane_length_m(net_path: Path, spec: ScenarioSpec) -> float:
    net = sumolib.net.readNet(str(net_path), withInternal=False)
    return net.getLane(f"{APPROACH_EDGE}_{spec.network.major_lanes - 1}").getLength()


def corridor_start_m(net_path: Path, spec: ScenarioSpec) -> float:
    start = approach_lane_length_m(net_path, spec) - spec.network.approach_length_m
    if start < 0:  # the node layout leaves upstream_margin_m for this; a guard, not a branch
        raise ValueError("approach edge shorter than the study approach")
    return start


def ensure_network(spec: ScenarioSpec, cache_dir: Path) -> NetworkFiles:
    """Build the network once per distinct network spec under ``cache_dir``."""
    directory = cache_dir / f"net-{spec.network_key()}"
    net = directory / "net.net.xml"
    if not net.is_file():
        tmp = cache_dir / f".tmp-net-{spec.network_key()}-{np.random.SeedSequence().entropy}"
        build_network(spec, tmp)
        try:
            tmp.rename(directory)
        except OSError:  # another process built it first: theirs is identical
            pass
    return NetworkFiles(
        directory=directory,
        nodes=directory / "net.nod.xml",
        edges=directory / "net.edg.xml",
        connections=directory / "net.con.xml",
        tllogic=directory / "net.tll.xml",
        net=net,
    )


def write_sumocfg(spec: ScenarioSpec, path: Path, net: Path, routes: Path, seed: int) -> Path:
    """A configuration that sumo and sumo-gui open as it is (paths relative to it)."""
    rel_net = Path(_relpath(net, path.parent))
    rel_routes = Path(_relpath(routes, path.parent))
    step = spec.simulation.step_length_s
    end = spec.demand.warmup_s + spec.simulation.time_limit_s + 10.0
    text = f"""<configuration>
    <input>
        <net-file value="{rel_net}"/>
        <route-files value="{rel_routes}"/>
    </input>
    <time>
        <begin value="0"/>
        <end value="{end:g}"/>
        <step-length value="{step:g}"/>
    </time>
    <processing>
        <time-to-teleport value="-1"/>
        <collision.action value="warn"/>
        <collision.check-junctions value="true"/>
        <collision.mingap-factor value="0"/>
    </processing>
    <random_number>
        <seed value="{seed}"/>
    </random_number>
    <report>
        <no-step-log value="true"/>
        <no-warnings value="true"/>
    </report>
</configuration>
"""
    path.write_text(text)
    return path


def _relpath(target: Path, start: Path) -> str:
    import os

    return os.path.relpath(target.resolve(), start.resolve())


def build_scenario(
    spec: ScenarioSpec,
    out_dir: Path,
    seed: int,
    traffic_rng: np.random.Generator,
    network_dir: Path | None = None,
) -> ScenarioFiles:
    """Write network (or reuse a cached one), routes for ``seed`` and the sumocfg."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if network_dir is None:
        network = build_network(spec, out_dir)
    else:
        network = ensure_network(spec, network_dir)
    start = corridor_start_m(network.net, spec)
    vehicles = opposing_stream(spec, traffic_rng)
    routes = write_routes(
        spec, vehicles, out_dir / "routes.rou.xml", start, spec.demand.entry_speed_mps
    )
    cfg = write_sumocfg(spec, out_dir / "scenario.sumocfg", network.net, routes, seed)
    return ScenarioFiles(network, routes, cfg, start, tuple(vehicles))
