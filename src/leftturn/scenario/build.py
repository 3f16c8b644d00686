"""Scenario spec -> SUMO files: network, routes and a ``.sumocfg`` that opens in sumo-gui."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sumolib

from leftturn.config import ScenarioSpec
from leftturn.errors import InputError, require_regular
from leftturn.provenance import file_sha256, json_hash
from leftturn.scenario.demand import (
    OpposingVehicle,
    opposing_movements,
    opposing_stream,
    vehicle_attributes,
    write_routes,
)
from leftturn.scenario.geometry import study_corridor, study_roads, waiting_setback_m
from leftturn.scenario.network import NetworkFiles, build_network
from leftturn.scenario.pedestrians import (
    Crosswalk,
    Pedestrian,
    crosswalks,
    pedestrian_stream,
    person_lines,
    walked_crosswalks,
)
from leftturn.scenario.roads import Corridor, Roads, load_net
from leftturn.scenario.tools import netconvert_version
from leftturn.scenario.traffic import (
    ApproachLanes,
    ApproachVehicle,
    approach_lanes,
    approach_traffic,
    controlled_turners,
    route_parts,
)


@dataclass(frozen=True)
class ScenarioFiles:
    """One runnable SUMO scenario on disk."""

    network: NetworkFiles
    routes: Path
    sumocfg: Path
    corridor_start_m: float
    """Position on the entry lane where the corridor starts (``approach_length_m``
    before the stop line)."""
    opposing: tuple[OpposingVehicle, ...]
    roads: Roads
    approach: tuple[ApproachVehicle, ...] = ()
    """The approach traffic of ``[traffic]`` (empty: the paper's pair)."""
    lanes: ApproachLanes | None = None
    """The approach's lanes by movement (with ``[traffic]``)."""
    pedestrians: tuple[Pedestrian, ...] = ()
    """The people on the crosswalks (with ``[pedestrians]``)."""
    crosswalks: tuple[Crosswalk, ...] = ()
    """The crosswalks they cross."""


def corridor_start_m(net: sumolib.net.Net, spec: ScenarioSpec, roads: Roads) -> float:
    """Where the corridor starts on its entry lane; refuses an approach the network does
    not have room for."""
    return study_corridor(net, spec, roads).depart_pos_m


def external_network(spec: ScenarioSpec) -> NetworkFiles:
    """The user's network file, checked against the content the spec was loaded with."""
    path = Path(spec.network.net_file or "")
    require_regular(path, "network.net_file:", "a SUMO network")
    digest = file_sha256(path)
    if spec.network.net_file_sha256 not in (None, digest):
        raise InputError(
            f"network.net_file: {path} changed since the scenario was loaded; load it again"
        )
    return NetworkFiles.in_dir(path.parent, net_name=path.name)


def ensure_network(spec: ScenarioSpec, cache_dir: Path | str) -> NetworkFiles:
    """The network of ``spec`` from the cache under ``cache_dir``, built on a miss.

    An entry is keyed by its content (the network and signal spec and the netconvert
    version), carries a manifest of its files' SHA-256 and is checked against it before
    every use; a damaged entry is rebuilt. Entries are built in a private folder and renamed
    into place, so a reader never sees half an entry, and nothing is left behind."""
    cache_dir = Path(cache_dir)  # a caller's string path too
    cache_dir.mkdir(parents=True, exist_ok=True)
    content: dict = {
        "network": spec.network.model_dump(),
        "signal": spec.signal.model_dump(),
        "netconvert": netconvert_version(),
    }
    if spec.pedestrians.walkable:
        # Sidewalks and crosswalks make another network (without them: the key as before).
        content["sidewalk_width_m"] = spec.pedestrians.sidewalk_width_m
    key = json_hash(content)
    directory = cache_dir / f"net-{key}"
    if not _verified(directory):
        tmp = Path(tempfile.mkdtemp(prefix=".tmp-net-", dir=cache_dir))
        try:
            build_network(spec, tmp)
            _write_manifest(tmp)
            # Damaged: move it out of the way first. Never a good one another process
            # has just put in place (it may be reading it).
            if directory.exists() and not _verified(directory):
                stale = Path(tempfile.mkdtemp(prefix=".stale-net-", dir=cache_dir))
                with contextlib.suppress(OSError):
                    directory.rename(stale / "entry")
                shutil.rmtree(stale, ignore_errors=True)
            with contextlib.suppress(OSError):  # another process put one in place first
                tmp.rename(directory)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        if not _verified(directory):
            raise InputError(f"network cache {directory}: entry fails its checksum after rebuild")
    else:
        with contextlib.suppress(OSError):
            os.utime(directory)  # used now: the cache's bound evicts the least recent first
    return NetworkFiles.in_dir(directory)


_MANIFEST = "manifest.json"


def _write_manifest(directory: Path) -> None:
    files = sorted(p for p in directory.iterdir() if p.is_file() and p.name != _MANIFEST)
    manifest = {p.name: file_sha256(p) for p in files}
    (directory / _MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True))


def _verified(directory: Path) -> bool:
    """Every file of the entry is there and matches its manifest."""
    try:
        manifest = json.loads((directory / _MANIFEST).read_text())
        names = {p.name for p in directory.iterdir()} - {_MANIFEST}
        return (
            isinstance(manifest, dict)
            and "net.net.xml" in manifest
            and names == set(manifest)
            and all(file_sha256(directory / n) == h for n, h in manifest.items())
        )
    except (OSError, ValueError):
        return False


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


def _movement(spec: ScenarioSpec, network: NetworkFiles) -> tuple[sumolib.net.Net, Roads, Corridor]:
    """The parsed network, the study movement on it and where its vehicles enter; refuses,
    in one line naming the field, a network file that is no SUMO network or cannot carry
    the study."""
    try:
        net = load_net(network.net)
    except InputError as err:
        raise InputError(f"network.net_file: {err}") from None
    roads = study_roads(net, spec)
    entry = study_corridor(net, spec, roads)
    limit = net.getLane(entry.lanes.lanes[0]).getSpeed()
    if spec.demand.entry_speed_mps > limit:
        raise InputError(
            f"demand.entry_speed_mps: {spec.demand.entry_speed_mps:g} exceeds the approach's "
            f"speed limit {limit:g} m/s"
        )
    return net, roads, entry


def check_scenario(spec: ScenarioSpec, network_dir: Path) -> None:
    """Refuse a scenario whose network cannot carry its study, before anything runs or is
    stored (a sweep's episodes would each fail the same way): the network file is read,
    the movement found and the corridor placed; a generated network is built into the
    cache under ``network_dir``."""
    network = external_network(spec) if spec.network.net_file else ensure_network(spec, network_dir)
    _movement(spec, network)


def build_scenario(
    spec: ScenarioSpec,
    out_dir: Path,
    seed: int,
    traffic_rng: np.random.Generator,
    network_dir: Path | None = None,
    approach_rng: np.random.Generator | None = None,
    pedestrian_rng: np.random.Generator | None = None,
) -> ScenarioFiles:
    """Write network (or reuse a cached one), routes for ``seed`` and the sumocfg.
    ``approach_rng`` draws the approach traffic of ``[traffic]`` (needed with it),
    ``pedestrian_rng`` the people of ``[pedestrians]`` (needed with them)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if spec.network.net_file is not None:
        network = external_network(spec)
    elif network_dir is None:
        network = build_network(spec, out_dir)
    else:
        network = ensure_network(spec, network_dir)
    net, roads, entry = _movement(spec, network)
    vehicles = opposing_movements(
        spec, opposing_stream(spec, traffic_rng, roads.opposing_lanes), roads, seed
    )
    setback = waiting_setback_m(net, roads, spec.vehicle.length_m, spec.vehicle.width_m)
    approach: list[ApproachVehicle] = []
    lanes = None
    extra: dict = {}
    if spec.traffic.enabled:
        if approach_rng is None:
            raise ValueError("build_scenario: [traffic] needs the approach generator")
        lanes = approach_lanes(net, roads, entry)
        approach = approach_traffic(spec, approach_rng, lanes)
        extra = {
            "traffic": route_parts(spec, approach, lanes, entry, roads, vehicle_attributes(spec)),
            "ignored": controlled_turners(approach),
        }
    people: list[Pedestrian] = []
    walked: tuple[Crosswalk, ...] = ()
    if spec.pedestrians.enabled:
        if pedestrian_rng is None:
            raise ValueError("build_scenario: [pedestrians] needs the pedestrian generator")
        walked = walked_crosswalks(spec, crosswalks(net, roads), roads)
        people = pedestrian_stream(spec, pedestrian_rng, walked)
        extra["persons"] = person_lines(
            net, roads.junction, walked, people, spec.pedestrians.late_window_s
        )
    routes = write_routes(
        spec,
        vehicles,
        out_dir / "routes.rou.xml",
        entry,
        spec.demand.entry_speed_mps,
        roads,
        waiting_setback_m=setback,
        **extra,
    )
    cfg = write_sumocfg(spec, out_dir / "scenario.sumocfg", network.net, routes, seed)
    return ScenarioFiles(
        network,
        routes,
        cfg,
        entry.depart_pos_m,
        tuple(vehicles),
        roads,
        tuple(approach),
        lanes,
        tuple(people),
        walked,
    )
