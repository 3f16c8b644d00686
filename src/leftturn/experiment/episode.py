"""One episode: build the scenario for a seed, run it on SUMO, record, measure."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from leftturn.config import MAX_SEED, ScenarioSpec
from leftturn.control.cooperative import OpposingFleet
from leftturn.errors import InputError
from leftturn.experiment import cache
from leftturn.experiment.agents import (
    Agent,
    AsksForGaps,
    Commandable,
    ReportsIntent,
    SeesPeople,
    TimesDecisions,
    check_names,
    make_agents,
    make_fleet,
)
from leftturn.experiment.rng import EpisodeRandom
from leftturn.experiment.traffic import TrafficLoop
from leftturn.metrics import bodies, safety
from leftturn.metrics import episode as m
from leftturn.metrics import pedestrians as pm
from leftturn.metrics import traffic as tm
from leftturn.metrics.ssm import collision_typed, ssm_pair
from leftturn.planning.following import following_cap_mps
from leftturn.provenance import file_sha256, json_hash, leftturn_version, scenario_hash
from leftturn.registry import episode_metrics, sweep_dimensions
from leftturn.scenario.build import ScenarioFiles, build_scenario
from leftturn.scenario.demand import FOLLOWER_ID, LEADER_ID, OPPOSING_PREFIX
from leftturn.scenario.geometry import JunctionMap, read_junction_map
from leftturn.scenario.roads import Roads
from leftturn.sensing.v2i import Upstream
from leftturn.sim.backend import BackendName, Collision, SumoBackend, sumo_version, warm_up
from leftturn.state import CrosswalkSignal, LinkSignal, VehicleState

AHEAD_RANGE_M = 100.0
"""How far along its route a studied vehicle looks for one ahead of it to follow, m."""

TRAJ_COLUMNS = [
    "time_s",
    "vid",
    "route_pos_m",
    "edge",
    "lane",
    "lane_pos_m",
    "x_m",
    "y_m",
    "speed_mps",
    "accel_mps2",
    "signal",
    "angle_deg",
]
"""``signal``: what the vehicle's own signal link shows (SUMO's state character);
``angle_deg``: the heading (SUMO's degrees, 0 north, clockwise; with x/y, the front
bumper's centre, it places the body)."""
OPP_COLUMNS = [
    "time_s",
    "vid",
    "edge",
    "lane",
    "lane_pos_m",
    "x_m",
    "y_m",
    "speed_mps",
    "signal",
    "angle_deg",
]
"""``signal``: what the opposing through movement of the vehicle's lane shows;
``angle_deg`` as in ``TRAJ_COLUMNS``."""


@dataclass
class EpisodeResult:
    """Everything one episode produced. ``summary`` is what ``run --json`` prints."""

    summary: dict[str, Any]
    trajectories: pd.DataFrame
    opposing: pd.DataFrame
    collisions: list[Collision] = field(default_factory=list)
    scenario_dir: Path | None = None
    intent: pd.DataFrame = field(
        default_factory=lambda: pd.DataFrame(columns=["t_s", "p_aggressive"])
    )
    """P(aggressive) over time, as the situation-aware CAV updated it."""
    decision_times_s: tuple[float, ...] = ()
    """Wall time of each of the leader controller's decisions, s."""
    controlled: tuple[str, ...] = ()
    """With ``[traffic]``: the vehicles the strategy drove (the left-turning CAVs)."""
    pedestrians: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=pm.PED_COLUMNS))
    """The people on foot within ``simulation.record_range_m`` (``[pedestrians]``)."""

    def to_frame(self) -> pd.DataFrame:
        """One row: the summary."""
        return pd.DataFrame([self.summary])


@dataclass(frozen=True)
class EpisodeData:
    """What a registered metric computes from (``leftturn.registry.episode_metrics``)."""

    spec: ScenarioSpec
    trajectories: pd.DataFrame
    """The leader's and follower's recorded steps (``TRAJ_COLUMNS``)."""
    opposing: pd.DataFrame
    """Opposing vehicles within ``simulation.record_range_m`` (``OPP_COLUMNS``)."""
    junction: JunctionMap
    """The network's own geometry (the truth the safety metrics use)."""
    summary: dict[str, Any]
    """The built-in metrics (a copy)."""


class _Recorder:
    def __init__(
        self, center_xy: tuple[float, float], lane_of: Callable[[str, int], int | None]
    ) -> None:
        self.rows: list[tuple] = []
        self.opp: list[tuple] = []
        self.ped: list[tuple] = []
        self.center_xy = center_xy
        self.lane_of = lane_of
        """The opposing lane whose path an (edge, lane index) is on (None: off them)."""

    def record(
        self,
        t: float,
        states: dict,
        nearby: dict,
        record_range_m: float,
        signals: dict[str, LinkSignal],
        opposing_signal: dict[int, str],
        lane_signal: dict[str, str] | None = None,
    ) -> None:
        cx, cy = self.center_xy
        hypot = math.hypot
        for vid, s in states.items():
            self.rows.append(
                (
                    t,
                    vid,
                    s.odometer_m,
                    s.edge,
                    s.lane_index,
                    s.lane_pos_m,
                    s.x_m,
                    s.y_m,
                    s.speed_mps,
                    s.accel_mps2,
                    signals[vid].state,
                    s.angle_deg,
                )
            )
        append, signal_of, lane_of = self.opp.append, opposing_signal.get, self.lane_of
        for vid, s in nearby.items():
            if vid.startswith(OPPOSING_PREFIX) and hypot(s.x_m - cx, s.y_m - cy) <= record_range_m:
                # time, the state's vid, edge, lane, position, x, y, speed, then signal and
                # angle: the signal it comes to next (one upstream, where there is one), that
                # of the opposing lane whose path it is on (its own lane index names that
                # lane on the opposing edge alone).
                sig = signal_of(lane_of(s.edge, s.lane_index), "g")
                if lane_signal:
                    sig = lane_signal.get(f"{s.edge}_{s.lane_index}", sig)
                append((t, *s[:7], sig, s.angle_deg))

    def record_people(self, t: float, people: dict, record_range_m: float) -> None:
        cx, cy = self.center_xy
        for pid, p in people.items():
            if math.hypot(p.x_m - cx, p.y_m - cy) <= record_range_m:
                self.ped.append((t, pid, p.edge, p.x_m, p.y_m, p.speed_mps, p.angle_deg))

    def people_frame(self) -> pd.DataFrame:
        return pd.DataFrame(self.ped, columns=pm.PED_COLUMNS)

    def frames(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        return (
            pd.DataFrame(self.rows, columns=TRAJ_COLUMNS),
            pd.DataFrame(self.opp, columns=OPP_COLUMNS),
        )


@dataclass(frozen=True)
class Role:
    """One studied vehicle of an episode: its id, the edge its route ends on (reaching it
    completes its part), and its agent (sensors and controller or driver model; None:
    SUMO drives it)."""

    vid: str
    target_edge: str
    agent: Agent | None = None


@dataclass(frozen=True)
class StepInfo:
    """What one step of an :class:`Episode` left: the simulation time, s, and whether the
    episode is over (every role reached its target, or the time limit)."""

    t_s: float
    done: bool


class Episode:
    """One seeded episode as a loop its caller drives: :meth:`reset` builds the scenario
    for a seed and starts SUMO from the warm-up's end, :meth:`step` runs one simulation
    step (sense, decide, act, record), :meth:`close` measures and cleans up.

    :func:`run_episode` is ``reset``, ``step`` until done, ``close``; a caller that wants
    to look at (or act on) every step drives it itself. The studied vehicles are its
    :attr:`roles` (the paper's pair: ``leader`` and ``follower``).

    Parameters are :func:`run_episode`'s.
    """

    def __init__(
        self,
        spec: ScenarioSpec,
        strategy: str = "sumo",
        follower: str = "aggressive",
        backend: BackendName = "libsumo",
        out_dir: Path | None = None,
        network_dir: Path | None = None,
    ) -> None:
        check_names(strategy, follower)
        self.given = spec
        # The episode runs the spec as its weather makes it; its identity stays the spec
        # given.
        self.spec = spec.under_weather()
        self.strategy = strategy
        self.follower = follower
        self.backend = backend
        self.out_dir = Path(out_dir).resolve() if out_dir is not None else None
        self.network_dir = network_dir
        self.seed: int | None = None
        self.roles: tuple[Role, ...] = ()
        self.sim: SumoBackend | None = None
        self.t_s = math.nan
        self.done = False
        self.work: Path | None = None
        """The folder of the episode's SUMO files (a temporary one without ``out_dir``)."""
        self._tmp: Path | None = None
        self._loop: _Loop | None = None
        self._ssm_file: Path | None = None
        self._trip_file = Path()
        self._wall0 = math.nan

    # -- the seam -------------------------------------------------------------------------
    def reset(self, seed: int) -> StepInfo:
        """Build the scenario for ``seed`` and start SUMO at the end of its warm-up."""
        if seed < 0 or seed > MAX_SEED:
            raise InputError(f"seed: must be in 0..{MAX_SEED} (got {seed})")
        self._shut()
        spec = self.spec
        self.seed, self.done, self.t_s = seed, False, math.nan
        rnd = EpisodeRandom.from_seed(seed)
        if self.out_dir is None:
            sweep_leftovers()
            self._tmp = Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-"))
            work = self._tmp
        else:
            # SUMO resolves output paths against the sumocfg's folder: hand it absolute ones.
            work = self.out_dir
        self.work = work
        try:
            files = build_scenario(
                spec,
                work,
                seed,
                rnd.traffic,
                network_dir=self.network_dir,
                approach_rng=rnd.approach,
                pedestrian_rng=rnd.pedestrians,
            )
            junction = read_junction_map(files.network.net, spec)
            # Safety is measured on the network's own geometry, whatever the controllers
            # think.
            truth = (
                junction
                if spec.conflict.path_model == "network"
                else read_junction_map(files.network.net, spec, path_model="network")
            )
            # The opposing vehicles the network's edge hides from a roadside unit that sees
            # past it: inserted at the lane's speed times their own factor (departSpeed
            # max).
            upstream = tuple(
                Upstream(o.vid, o.depart_s, o.lane, junction.opposing_speed_mps * o.speed_factor)
                for o in files.opposing
            )
            if spec.traffic.enabled:
                self._reset_traffic(files, junction, truth, upstream, rnd, work)
                return StepInfo(self.t_s, False)
            agents = make_agents(spec, self.strategy, self.follower, rnd, junction, upstream)
            roads = truth.roads
            self.roles = (
                Role(LEADER_ID, roads.turn_edge, agents.get(LEADER_ID)),
                Role(FOLLOWER_ID, roads.follower_edge, agents.get(FOLLOWER_ID)),
            )
            fleet = make_fleet(spec, rnd, junction)
            self._ssm_file = work / "ssm.xml"
            extra = [
                "--device.ssm.explicit",
                f"{LEADER_ID},{FOLLOWER_ID}",
                "--device.ssm.measures",
                "TTC DRAC",
                "--device.ssm.thresholds",
                "1000 0",
                "--device.ssm.range",
                "100",
                "--device.ssm.file",
                str(self._ssm_file),
            ]
            if self.out_dir is not None:
                extra += [
                    "--tripinfo-output",
                    str(work / "tripinfo.xml"),
                    "--fcd-output",
                    str(work / "fcd.xml"),
                ]
            self.sim = self._start_sumo(files, junction, extra, work)
            self._loop = _Loop(spec, self.sim, self.roles, truth, fleet)
            self._loop.desired_mps = {p.pid: p.speed_mps for p in files.pedestrians}
        except BaseException:
            self._shut()
            raise
        return StepInfo(self.t_s, False)

    def _start_sumo(
        self, files: ScenarioFiles, junction: JunctionMap, extra: list[str], work: Path
    ) -> SumoBackend:
        """SUMO on the episode's files from the end of the warm-up (the wall clock of
        ``wall_time_s`` starts here)."""
        self._wall0 = time.perf_counter()
        return SumoBackend(
            files.sumocfg,
            backend=self.backend,
            junction=junction.roads.junction,
            nearby_range_m=nearby_range_m(self.spec),
            extra_args=extra,
            state=warm_state(self.spec, files, work, self.backend, self.network_dir),
        )

    def _reset_traffic(self, files, junction, truth, upstream, rnd, work: Path) -> None:
        """:meth:`reset` for ``[traffic]``: every approach vehicle a role."""
        spec = self.spec
        assert files.lanes is not None  # build_scenario reads them with [traffic]
        exits = files.lanes.exits
        self.roles = tuple(Role(v.vid, exits[v.movement]) for v in files.approach)
        self._trip_file = work / "tripinfo.xml"
        extra = [
            "--tripinfo-output",
            str(self._trip_file),
            "--tripinfo-output.write-unfinished",
            "true",
        ]
        if self.out_dir is not None:
            extra += ["--fcd-output", str(work / "fcd.xml")]
        self.sim = self._start_sumo(files, junction, extra, work)
        recorder = _Recorder(truth.center_xy, truth.opposing_lane_at)
        self._loop = TrafficLoop(  # type: ignore[assignment]
            spec,
            self.sim,
            files.approach,
            exits,
            self.strategy,
            rnd,
            junction,
            truth,
            upstream,
            recorder,
        )

    def step(self) -> StepInfo:
        """One simulation step; refused once the episode is over or before :meth:`reset`."""
        if self._loop is None or self.done:
            raise InputError("episode: step() needs reset() first, and not after it is done")
        self.t_s, self.done = self._loop.step()
        return StepInfo(self.t_s, self.done)

    # -- for a caller that drives a vehicle itself (leftturn.env) --------------------------
    @property
    def states(self) -> dict[str, VehicleState]:
        """The studied vehicles' true states at the last step (for a caller's reward or
        bookkeeping; controllers see only their sensors)."""
        return dict(self._loop.states) if self._loop is not None else {}

    def reached(self, vid: str) -> bool:
        """Has role ``vid`` reached its target edge (or left the network)?"""
        return self._loop is not None and vid in self._loop.reached

    @property
    def collisions(self) -> tuple[Collision, ...]:
        """The collisions involving a studied vehicle so far."""
        return tuple(self._loop.collisions) if self._loop is not None else ()

    def controls(self, vid: str) -> bool:
        """Is role ``vid``'s speed its agent's at this step (departed, past any hand-over
        to SUMO's driver, not yet arrived)?"""
        loop = self._loop
        return (
            loop is not None
            and vid in loop.agents
            and vid in loop.states
            and vid not in loop.sumo_driven
        )

    def command(self, vid: str, speed_mps: float) -> None:
        """Replace the speed command role ``vid``'s agent gave at this step, m/s: the next
        :meth:`step` drives it at ``speed_mps`` (SUMO keeps the last command given), and
        the agent hears the command that was applied (its localiser predicts with it).
        Refused where the agent does not drive the vehicle now (:meth:`controls`)."""
        if not self.controls(vid):
            raise InputError(f"command: {vid!r} is not driven by its agent at this step")
        assert self.sim is not None and self._loop is not None  # controls() says so
        if not math.isfinite(speed_mps) or speed_mps < 0.0:
            raise InputError(f"command: speed_mps must be finite and >= 0 (got {speed_mps})")
        self.sim.set_speed(vid, speed_mps)
        agent = self._loop.agents[vid]
        if isinstance(agent, Commandable):
            agent.commanded(speed_mps)

    def close(self) -> EpisodeResult | None:
        """Measure what was recorded (None if nothing ran), stop SUMO, write the outputs
        (with ``out_dir``) and remove the temporary folder."""
        try:
            if self._loop is None or self.sim is None:
                return None
            if isinstance(self._loop, TrafficLoop):
                return self._close_traffic(self._loop)
            result = self._loop.result()
            sumo_release = self.sim.sumo_version
            self.sim.close()  # SSM writes its file as SUMO closes
            assert self._ssm_file is not None  # set with the loop, by reset()
            ttc, drac = ssm_pair(self._ssm_file, FOLLOWER_ID, foe=LEADER_ID)
            opp_ttc, _ = ssm_pair(self._ssm_file, LEADER_ID, foe_prefix=OPPOSING_PREFIX)
            result.summary.update(
                follower_min_ttc_s=ttc,
                follower_max_drac_mps2=drac,
                leader_min_ttc_opposing_s=opp_ttc,
                leader_ssm_collision_typed=collision_typed(
                    self._ssm_file, LEADER_ID, OPPOSING_PREFIX
                ),
            )
            return self._finish(result, sumo_release)
        finally:
            self._shut()

    def _close_traffic(self, loop: TrafficLoop) -> EpisodeResult:
        assert self.sim is not None
        sumo_release = self.sim.sumo_version
        self.sim.close()  # SUMO writes the trip information as it closes
        traj, opp = loop.rec.frames()
        summary = loop.summary(traj, opp, tm.trips(self._trip_file))
        times = tuple(loop.decision_times_s())
        result = EpisodeResult(
            summary,
            traj,
            opp,
            loop.collisions,
            decision_times_s=times,
            controlled=tuple(loop.turners),
        )
        return self._finish(result, sumo_release)

    def _finish(self, result: EpisodeResult, sumo_release: str) -> EpisodeResult:
        """What ran, by whom and with what (either episode kind's summary), and the
        outputs written with ``out_dir``."""
        result.summary.update(
            strategy=self.strategy,
            follower=self.follower,
            seed=self.seed,
            backend=self.backend,
            wall_time_s=time.perf_counter() - self._wall0,
            leftturn_version=leftturn_version(),
            sumo_version=sumo_release,
            scenario_hash=scenario_hash(self.given.model_dump_json()),
        )
        if self.out_dir is not None:
            _write_outputs(result, self.out_dir)
            result.scenario_dir = self.out_dir
        return result

    def _shut(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None
        self._loop = None
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self) -> Episode:
        return self

    def __exit__(self, *exc: object) -> None:
        self._shut()


def run_episode(
    spec: ScenarioSpec,
    strategy: str = "sumo",
    follower: str = "aggressive",
    seed: int = 0,
    backend: BackendName = "libsumo",
    out_dir: Path | None = None,
    network_dir: Path | None = None,
) -> EpisodeResult:
    """Run one seeded episode: an :class:`Episode` reset for ``seed`` and stepped until it
    is over.

    Parameters
    ----------
    spec
        The resolved scenario.
    strategy
        How the leader drives (``sumo`` is SUMO's own model).
    follower
        How the follower drives.
    seed
        Seeds the opposing traffic, sensor noise and SUMO itself.
    backend
        ``libsumo`` or ``traci``; both give the same results.
    out_dir
        Where the SUMO files, trajectories and SUMO's tripinfo/fcd outputs go; a temporary
        folder, removed afterwards, when ``None``.
    network_dir
        A folder where built networks are cached between episodes.
    """
    if seed < 0 or seed > MAX_SEED:
        raise InputError(f"seed: must be in 0..{MAX_SEED} (got {seed})")
    with Episode(spec, strategy, follower, backend, out_dir, network_dir) as episode:
        episode.reset(seed)
        while not episode.step().done:
            pass
        result = episode.close()
    assert result is not None
    return result


TEMP_PREFIX = "leftturn-ep-"
"""An episode's temporary folder: ``leftturn-ep-<pid>-XXXX``."""


def sweep_leftovers(root: Path | None = None) -> int:
    """Remove the temporary folders of episodes whose process is gone (killed with
    SIGKILL, or the machine went down: nothing ran their clean-up); returns how many. A
    folder of a live process, or of another user, is left alone."""
    root = Path(tempfile.gettempdir()) if root is None else root
    removed = 0
    for d in root.glob(f"{TEMP_PREFIX}*-*"):
        pid_text = d.name[len(TEMP_PREFIX) :].split("-", 1)[0]
        if not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        try:
            if d.stat().st_uid != os.getuid():
                continue
        except OSError:
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed += 1
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def warm_up_until_s(spec: ScenarioSpec) -> float:
    """The end of the warm-up: the step before the leader departs, s (0: none)."""
    dt = spec.simulation.step_length_s
    return max(round(spec.demand.warmup_s - dt, 6), 0.0)


def warm_state(
    spec: ScenarioSpec,
    files: ScenarioFiles,
    work: Path,
    backend: BackendName,
    cache_dir: Path | None,
) -> Path | None:
    """SUMO's state at the end of the warm-up (:func:`warm_up_until_s`), shared by every
    strategy and follower of a seed: none of them has a vehicle on the road before it.

    Nothing the controllers do reaches back into the warm-up, and the state keeps every
    digit and the random generators, so an episode started from it is, to the last bit, the
    episode that simulates the warm-up itself (tested). Cached under ``cache_dir`` by the
    content that determines it (network, routes, SUMO options, SUMO release); None when
    there is no warm-up."""
    until = warm_up_until_s(spec)
    if until <= 0.0 or spec.pedestrians.enabled:
        # With people on foot SUMO's saved state does not replay the pedestrian model to
        # the bit (the same episode came out otherwise after another one in the process):
        # such an episode simulates its own warm-up.
        return None
    cfg = files.sumocfg.read_text()
    key = json_hash(
        {
            "net": file_sha256(files.network.net),
            "routes": file_sha256(files.routes),
            # The options, without the paths that name where the files happen to lie.
            "config": re.sub(r"<input>.*?</input>", "", cfg, flags=re.S),
            "until_s": until,
            "sumo": sumo_version(),
        }
    )
    folder = cache_dir / "states" if cache_dir is not None else work
    folder.mkdir(parents=True, exist_ok=True)
    state = folder / f"state-{key}.xml"
    if not state.is_file():
        # Written aside and renamed: a concurrent episode of the same seed finds a whole
        # file or none (both would write the same one).
        part = folder / f".{state.name}.{os.getpid()}.part"
        try:
            warm_up(files.sumocfg, until, part, backend)
            os.replace(part, state)
        finally:
            part.unlink(missing_ok=True)
        if cache_dir is not None:
            cache.trim(cache_dir, keep=state)  # within its bound, least recently used out
    elif cache_dir is not None:
        cache.touch(state)
    return state


class _Loop:
    """The episode's per-step work over its roles: departures and hand-overs, the
    signals, the recorder, the agents' commands, the cooperating fleet; and, at the end,
    the result measured from the recording."""

    def __init__(
        self,
        spec: ScenarioSpec,
        sim: SumoBackend,
        roles: tuple[Role, ...],
        truth: JunctionMap,
        fleet: OpposingFleet | None = None,
    ) -> None:
        self.spec, self.sim, self.truth, self.fleet = spec, sim, truth, fleet
        self.agents: dict[str, Agent] = {r.vid: r.agent for r in roles if r.agent is not None}
        # Asked once: a runtime protocol check costs microseconds, and the step is hot.
        self.leader_asks = isinstance(self.agents.get(LEADER_ID), AsksForGaps)
        self.seeing = [a for a in self.agents.values() if isinstance(a, SeesPeople)]
        self.rec = _Recorder(truth.center_xy, truth.opposing_lane_at)
        self.dt = spec.simulation.step_length_s
        self.t_end = spec.demand.warmup_s + spec.simulation.time_limit_s
        roads = self.roads = truth.roads
        self.targets = {r.vid: r.target_edge for r in roles}
        self.links = (roads.leader_link, roads.follower_link, *roads.opposing_links)
        self.reached: set[str] = set()
        self.collisions: list[Collision] = []
        self.completed = False
        self.full = nearby_range_m(spec)
        self.waiting = set(self.agents)  # not departed yet: where they will see from unknown
        self.yielding = False
        # Departed, still before the last signal upstream: SUMO's own driver takes them
        # through it, and their controllers take over on the first lane past it.
        self.handover = truth.handover_lanes
        self.sumo_driven: set[str] = set()
        # The signals upstream that opposing cars come through: (lanes, links) per light.
        upstream: dict[str, tuple[list[str], list[int]]] = {}
        for lane_id, tls, link in truth.opposing_signals_ahead:
            lane_ids, tls_links = upstream.setdefault(tls, ([], []))
            lane_ids.append(lane_id)
            tls_links.append(link)
        self.upstream_signals = {k: (ids, tuple(ls)) for k, (ids, ls) in upstream.items()}
        self.t = math.nan
        self.states: dict[str, VehicleState] = {}
        """The studied vehicles' true states at the last step."""
        # People on the crosswalks: watched, recorded, and shown to the leader's sensors
        # with the walk signals of the crosswalks it drives over.
        self.people_on = spec.pedestrians.enabled
        self.walk_links = [(c.edge, c.tls, c.link_index) for c in truth.crosswalks if c.tls]
        self._red_since: dict[str, float] = {}
        """When each crosswalk's walk signal was first seen red, s (late starters)."""
        self.desired_mps: dict[str, float] = {}
        if self.people_on:
            sim.watch_people()

    def step(self) -> tuple[float, bool]:
        """One simulation step: (time s, over)."""
        spec, sim, truth, agents = self.spec, self.sim, self.truth, self.agents
        roads, targets = self.roads, self.targets
        sim.step()
        t = self.t = sim.time_s()
        for vid in sim.departed():
            if vid in targets:
                sim.track(vid)
                # Neither studied vehicle may change lanes (interpretation.md).
                sim.forbid_lane_changes(vid)
                if vid in agents:
                    self.waiting.discard(vid)
                    if self.handover:
                        self.sumo_driven.add(vid)
                    else:
                        sim.take_control(vid)
        states = self.states = sim.tracked()
        nearby = sim.nearby()
        for vid in tuple(self.sumo_driven):
            s = states.get(vid)
            if s is not None and f"{s.edge}_{s.lane_index}" not in self.handover:
                self.sumo_driven.discard(vid)
                if vid == FOLLOWER_ID and self.yielding:
                    sim.yield_at_junctions(vid)
                else:
                    sim.take_control(vid)
        if truth.follower_turns and FOLLOWER_ID in agents and FOLLOWER_ID in states:
            lead = states.get(LEADER_ID)
            if not self.yielding and (lead is None or lead.odometer_m >= truth.stop_line_route_m):
                # Once the leader is over its stop line, the follower turning behind it
                # is first at the junction: it yields as SUMO's drivers do (its braking
                # behind the leader up to then is its own model's).
                if FOLLOWER_ID not in self.sumo_driven:
                    sim.yield_at_junctions(FOLLOWER_ID)
                self.yielding = True
        lead_sig, fol_sig, *opp_sig = sim.signal(roads.tls, self.links)
        # The leader's SPaT carries the opposing movements' too (the roadside unit's).
        signals = {LEADER_ID: lead_sig._replace(foes=tuple(opp_sig)), FOLLOWER_ID: fol_sig}
        opposing_signal = {
            lane: x.state for lane, x in zip(roads.opposing_lanes, opp_sig, strict=True)
        }
        lane_signal = {}
        for tls, (lane_ids, tls_links) in self.upstream_signals.items():
            for lane_id, sig in zip(lane_ids, sim.signal(tls, tls_links), strict=True):
                lane_signal[lane_id] = sig.state
        self.rec.record(
            t, states, nearby, spec.simulation.record_range_m, signals, opposing_signal, lane_signal
        )
        if self.people_on:
            self._people_step(t)
        for c in sim.collisions():
            if c.collider in targets or c.victim in targets:
                self.collisions.append(c)
        for vid, s in states.items():
            if s.edge == targets[vid]:
                self.reached.add(vid)
        for vid in sim.arrived():
            if vid in targets:
                self.reached.add(vid)
        for vid, agent in agents.items():
            if vid in states and vid not in self.sumo_driven:
                cmd = agent.act(t, states, nearby, signals[vid])
                if cmd is not None:
                    if truth.turner_conflicts:
                        cmd = self._behind_ahead(vid, states[vid], nearby, cmd)
                    sim.set_speed(vid, cmd)
        fleet = self.fleet
        if fleet is not None:
            lead = agents.get(LEADER_ID)
            asks = self.leader_asks
            request = (
                lead.v2v_request(t, states[LEADER_ID]) if asks and LEADER_ID in states else None
            )  # type: ignore[union-attr]
            commands, releases, promises = fleet.act(t, nearby, request)
            for vid, speed in commands.items():
                sim.set_speed(vid, speed)
            for vid in releases:
                sim.release(vid)
            if asks:
                lead.promises = promises  # type: ignore[union-attr]  # heard at its next decision
        if fleet is None:
            sim.look_within(nearby_reach_m(spec, agents, states, self.full, self.waiting))
        if self.reached >= set(targets):
            self.completed = True
            return t, True
        return t, t >= self.t_end - 1e-9

    def _behind_ahead(
        self, vid: str, own: VehicleState, nearby: dict[str, VehicleState], cmd: float
    ) -> float:
        """With opposing turns, a right-turner may merge ahead of a studied vehicle on its
        road: its command is capped by the safe speed behind such a vehicle ahead on its
        route (as in traffic; the paper's stream never is)."""
        found = self.sim.leader(vid, AHEAD_RANGE_M)
        if found is None or found[0] in self.targets:
            # The follower's own model follows the leader (the paper's driver: its abrupt
            # braking is what is studied); only a vehicle that merged in is followed so.
            return cmd
        other = nearby.get(found[0]) or self.states.get(found[0])
        if other is None:
            return cmd
        v = self.spec.vehicle
        cap = following_cap_mps(
            own.speed_mps,
            other.speed_mps,
            found[1],
            v.comfort_decel_mps2,
            v.emergency_decel_mps2,
            v.min_gap_m,
            self.dt,
        )
        return min(cmd, cap)

    def _people_step(self, t: float) -> None:
        people = self.sim.people()
        self.rec.record_people(t, people, self.spec.simulation.record_range_m)
        walks = []
        for edge, tls, link in self.walk_links:
            (sig,) = self.sim.signal(tls, (link,))
            green = sig.state in "gG"
            soon = sig.time_to_change_s if sig.next_state in "gG" else math.inf
            if green:
                self._red_since.pop(edge, None)
                walks.append((edge, CrosswalkSignal(True, 0.0)))
                continue
            # Red since it was first seen red (at the loop's start: as if just now, which
            # late starters make the cautious reading).
            since = self._red_since.setdefault(edge, t)
            walks.append((edge, CrosswalkSignal(False, soon, t - since)))
        seen = tuple(walks)
        for agent in self.seeing:
            if agent.eyes is not None:
                agent.eyes.people = people
                agent.eyes.walks = seen

    def result(self) -> EpisodeResult:
        """What the recording measures (at any step: an episode stopped early is measured
        as far as it went)."""
        spec, agents, fleet = self.spec, self.agents, self.fleet
        traj, opp = self.rec.frames()
        summary = _summarise(
            spec, traj, opp, self.collisions, self.completed, self.t, self.dt, agents, self.truth
        )
        people = self.rec.people_frame()
        summary.update(self._people_summary(traj, people))
        if self.people_on and LEADER_ID in agents:
            broken = pm.violations(summary, spec.pedestrians.pet_margin_s)
            if broken:
                summary["safety_ok"] = False
                old = summary.get("safety_violation")
                summary["safety_violation"] = "; ".join(([old] if old else []) + broken)
        summary.update(fleet.summary() if fleet is not None else OpposingFleet.NOBODY)
        intent = pd.DataFrame(columns=["t_s", "p_aggressive"])
        lead_agent = agents.get(LEADER_ID)
        if isinstance(lead_agent, ReportsIntent):
            intent = pd.DataFrame(lead_agent.intent_history(), columns=["t_s", "p_aggressive"])
        times = tuple(lead_agent.decision_times_s) if isinstance(lead_agent, TimesDecisions) else ()
        return EpisodeResult(
            summary,
            traj,
            opp,
            self.collisions,
            intent=intent,
            decision_times_s=times,
            pedestrians=people,
        )

    def _people_summary(self, traj: pd.DataFrame, people: pd.DataFrame) -> dict[str, Any]:
        """The pedestrian keys (every summary has them) and, with people, their share of
        the safety verdict: a collision, a forced yield or a PET below the pedestrians'
        margin fails the run when our controller drives the leader."""
        spec = self.spec
        if not self.people_on:
            return dict(pm.NONE)
        size = (spec.vehicle.length_m, spec.vehicle.width_m)
        tracks = {vid: bodies.Track.of(traj[traj["vid"] == vid], *size) for vid in self.targets}
        out = pm.summary(people, tracks, LEADER_ID, self.desired_mps, self.dt)
        return out


def _summarise(
    spec: ScenarioSpec,
    traj: pd.DataFrame,
    opp: pd.DataFrame,
    collisions: list[Collision],
    completed: bool,
    t_stop: float,
    dt: float,
    agents: dict[str, Agent],
    truth: JunctionMap,
) -> dict[str, Any]:
    lead = traj[traj["vid"] == LEADER_ID]
    fol = traj[traj["vid"] == FOLLOWER_ID]
    thr = spec.metrics.abrupt_decel_mps2
    fol_acc = fol["accel_mps2"].to_numpy()
    brakes = m.abrupt_braking_events(
        fol_acc,
        thr,
        fol["speed_mps"].to_numpy(),
        dt,
        spec.metrics.abrupt_min_duration_s,
        spec.metrics.abrupt_min_speed_mps,
    )
    opp_paths = safety.opposing_paths(opp, truth)
    areas = safety.area_occupations(lead, opp_paths, truth)
    size = (spec.vehicle.length_m, spec.vehicle.width_m)
    pet_s, worst = bodies.min_pet(
        bodies.encounters(
            bodies.Track.of(lead, *size), bodies.tracks(safety.merged_cut(opp, truth), *size)
        )
    )
    summary: dict[str, Any] = {
        "volume_vphpl": spec.demand.opposing_volume_vphpl,
        "leader_travel_time_s": m.travel_time_s(
            lead,
            truth.roads.turn_edge,
            truth.stop_line_route_m + truth.turn_length_m,
            dt,
        ),
        "follower_travel_time_s": m.travel_time_s(
            fol,
            truth.roads.follower_edge,
            truth.stop_line_route_m + truth.through_length_m,
            dt,
        ),
        "follower_abrupt_brakes": brakes,
        "follower_any_abrupt_brake": int(brakes > 0),
        "follower_abrupt_runs_any": m.abrupt_braking_events(fol_acc, thr),
        "follower_max_decel_mps2": m.hardest_decel_mps2(fol_acc),
        "leader_waiting_time_s": m.waiting_time_s(lead["speed_mps"].to_numpy(), dt),
        "follower_waiting_time_s": m.waiting_time_s(fol["speed_mps"].to_numpy(), dt),
        "leader_stops": m.stops(lead["speed_mps"].to_numpy()),
        "follower_stops": m.stops(fol["speed_mps"].to_numpy()),
        "leader_entry_gap_true_s": safety.entry_gap_s(lead, opp, truth, *conflict_buffers_m(spec)),
        "leader_min_pet_s": pet_s,
        "leader_min_pet_foe": worst.other if worst is not None else None,
        "leader_min_pet_at_s": worst.subject[0] if worst is not None else math.nan,
        "opposing_forced_yields": safety.forced_yields(
            areas,
            opp_paths,
            truth,
            spec.metrics.forced_yield_decel_mps2,
            spec.metrics.forced_yield_horizon_s,
            spec.metrics.forced_yield_range_m,
        ),
        "stop_line_route_m": truth.stop_line_route_m,
        "leader_red_entries": safety.red_entries(lead, truth.stop_line_route_m),
        "follower_red_entries": safety.red_entries(fol, truth.stop_line_route_m),
        "collisions": len(collisions),
        "controlled_collisions": sum(
            1 for c in collisions if c.collider in agents or c.victim in agents
        ),
        "completed": completed,
        "sim_end_s": t_stop,
        "opposing_seen": int(opp["vid"].nunique()) if not opp.empty else 0,
        "opposing_delay_s": m.opposing_delay_s(opp, truth.major_speed_mps, dt),
    }
    for vid, agent in agents.items():
        summary.update(agent.summary(prefix="leader" if vid == LEADER_ID else "follower"))
    # Every sweep dimension's value, as a column of every episode (the follower's level
    # comes from the follower itself).
    for name in sweep_dimensions.names():
        dim = sweep_dimensions.get(name)
        if dim.read is not None:
            summary[dim.column] = dim.read(spec)
        else:
            summary.setdefault(dim.column, math.nan)
    phases = m.leader_phases_s(
        lead,
        truth.stop_line_route_m,
        truth.clear_s_m + truth.vehicle_length_m,
        summary["leader_travel_time_s"],
    )
    summary.update({f"leader_{k}_s": v for k, v in phases.items()})
    if collisions:
        first = collisions[0]
        summary["collision_detail"] = f"{first.collider} hit {first.victim} on {first.lane}"
    data = EpisodeData(spec, traj, opp, truth, dict(summary))
    for name in episode_metrics.names():
        extra = episode_metrics.get(name)(data)
        clash = set(extra) & set(summary)
        if clash:
            raise InputError(f"metric {name!r}: would overwrite {', '.join(sorted(clash))}")
        summary.update(extra)
    broken = safety.violations(summary, spec.safety.pet_margin_s, LEADER_ID in agents)
    summary["safety_ok"] = not broken
    summary["safety_violation"] = "; ".join(broken) or None
    return summary


def conflict_buffers_m(spec: ScenarioSpec) -> tuple[float, float]:
    """(before, after) the crossing point that a vehicle occupies a conflict area, m."""
    return spec.conflict.buffers_m()


def _write_outputs(result: EpisodeResult, out_dir: Path) -> None:
    result.trajectories.to_csv(out_dir / "trajectories.csv", index=False)
    result.opposing.to_csv(out_dir / "opposing.csv", index=False)
    if not result.pedestrians.empty:
        result.pedestrians.to_csv(out_dir / "pedestrians.csv", index=False)
    (out_dir / "summary.json").write_text(json.dumps(result.summary, indent=2, default=str))


def opposing_on_approach(opp: pd.DataFrame, roads: Roads) -> pd.DataFrame:
    """Rows of opposing vehicles still approaching the junction (on the opposing edge or
    the lanes upstream of it)."""
    upstream = {lane.rsplit("_", 1)[0] for c in roads.opposing_chains for lane in c.lanes}
    return opp[opp["edge"].isin(upstream | {roads.opposing_edge})]


# SUMO is asked for a new radius only when it crosses a multiple of this.
_REACH_STEP_M = 25.0


def nearby_reach_m(
    spec: ScenarioSpec,
    agents: dict[str, Agent],
    states: dict[str, VehicleState],
    full_m: float,
    waiting: set[str],
) -> float:
    """The radius around the junction that the next step must report: what the recorder
    keeps and what each agent's sensors may see from where it is now
    (:meth:`~leftturn.experiment.agents.Agent.reach_m`), never more than
    :func:`nearby_range_m`. Per-step work then grows with the vehicles some reader can
    use: a base AV waiting at its stop line reads 24 vehicles of the 39 the whole range
    holds (1000 veh/h/lane, seed 2).

    Nothing a reader gets changes (each applies its own range to what it is handed, and
    the radius covers it), so results stay the same to the last bit (tested). While an
    agent has not departed (``waiting``), the whole :func:`nearby_range_m`: it may appear
    at the next step."""
    if waiting:
        return full_m
    reach = spec.simulation.record_range_m + _MARGIN_M
    for vid, agent in agents.items():
        own = states.get(vid)
        if own is not None:
            reach = max(reach, agent.reach_m(own))
    return min(math.ceil(reach / _REACH_STEP_M) * _REACH_STEP_M, full_m)


# A vehicle's length and more: whatever point SUMO measures a vehicle's distance to, its
# front (what the readers measure) is covered.
_MARGIN_M = 10.0


def nearby_range_m(spec: ScenarioSpec) -> float:
    """Radius around the junction within which SUMO reports vehicles: far enough for every
    sensor, the roadside unit and the recorder (no range in the spec is cut short)."""
    s = spec.sensors
    return max(
        spec.simulation.record_range_m,
        spec.v2i.coverage_m,
        spec.network.approach_length_m + s.front_camera_range_m,
    )
