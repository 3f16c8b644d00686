"""The simulation backend: the only code that imports SUMO's Python bindings.

One :class:`SumoBackend` wraps one SUMO instance, through libsumo (in-process, fast) or
TraCI (a socket to a ``sumo`` process; same API, same results). The handle is passed to
whoever needs it; there is no module state. Reads go through subscriptions so that TraCI
costs one round trip per step, not one per value.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

from leftturn.errors import InputError
from leftturn.scenario.tools import sumo_binary
from leftturn.state import ALWAYS_PERMISSIVE, LinkSignal, PersonState, VehicleState, is_green

BackendName = Literal["libsumo", "traci"]
BACKENDS: tuple[BackendName, ...] = ("libsumo", "traci")

# SUMO speed mode 32: no safe-speed, acceleration, deceleration, right-of-way or red-light
# checks, and right of way inside the junction disregarded. What the vehicle does is then
# exactly what its controller commanded.
SPEED_MODE_UNCHECKED = 32
# Safe speed (bit 0), right of way at junctions (bit 3) and red lights (bit 4), and the
# right of way of foes already inside the junction (bit 5 clear, as SUMO's drivers have
# it; with it set, followers turning from a bay drove into opposing cars inside the
# junction on 3 city networks); SUMO's limits on the acceleration stay off.
SPEED_MODE_YIELDING = 25
LANE_CHANGE_MODE_NONE = 0


@dataclass(frozen=True, slots=True)
class Collision:
    collider: str
    victim: str
    kind: str
    lane: str
    pos_m: float


class Backend(Protocol):
    """What the episode loop needs from a simulator."""

    def step(self) -> None: ...
    def time_s(self) -> float: ...
    def departed(self) -> list[str]: ...
    def arrived(self) -> list[str]: ...
    def track(self, vid: str) -> None: ...
    def tracked(self) -> dict[str, VehicleState]: ...
    def leader(self, vid: str, range_m: float) -> tuple[str, float] | None: ...
    def nearby(self) -> dict[str, VehicleState]: ...
    def look_within(self, radius_m: float) -> None: ...
    def set_speed(self, vid: str, speed_mps: float) -> None: ...
    def take_control(self, vid: str) -> None: ...
    def yield_at_junctions(self, vid: str) -> None: ...
    def forbid_lane_changes(self, vid: str) -> None: ...
    def release(self, vid: str) -> None: ...
    def signal(self, tls: str | None, links: tuple[int, ...]) -> tuple[LinkSignal, ...]: ...
    def collisions(self) -> list[Collision]: ...
    def close(self) -> None: ...


_labels = itertools.count()


@functools.cache
def sumo_version() -> str:
    """The SUMO release of the bindings episodes run on (``"1.28.0"``). libsumo and the
    ``sumo`` binary TraCI starts come from one pinned release."""
    import libsumo

    return str(libsumo.getVersion()[1]).removeprefix("SUMO ").strip()


def _start(cmd: list[str], backend: BackendName) -> tuple[str | None, Any]:
    """(TraCI label or None, connection) of a SUMO started with ``cmd``."""
    if backend == "libsumo":
        import libsumo

        libsumo.start(cmd)
        return None, libsumo
    import traci

    label = f"leftturn-{next(_labels)}"
    # traci prints "Retrying in 1 seconds" on stdout while SUMO starts listening: noise on
    # --json's channel and in the bench's table. A connection that never comes raises.
    with open(os.devnull, "w") as quiet, contextlib.redirect_stdout(quiet):
        traci.start(cmd, label=label)
    return label, traci.getConnection(label)


# Every digit and the random number generators: a run continued from the state is the run
# that saved it, to the last bit (SUMO's default keeps 2 decimals and fresh generators).
# The people on the crosswalks too (SUMO leaves persons out of a state unless asked).
STATE_OPTIONS = [
    "--save-state.precision",
    "17",
    "--save-state.rng",
    "--save-state.transportables",
]


def warm_up(sumocfg: Path, until_s: float, state: Path, backend: BackendName = "libsumo") -> None:
    """Simulate ``sumocfg`` up to ``until_s`` with nothing subscribed and nothing
    controlled, and save SUMO's complete state there to ``state``."""
    _, conn = _start([sumo_binary("sumo"), "-c", str(sumocfg), *STATE_OPTIONS], backend)
    try:
        conn.simulationStep(until_s)
        conn.simulation.saveState(str(state))
    finally:
        conn.close()


class SumoBackend:
    """A running SUMO instance.

    Parameters
    ----------
    sumocfg
        The scenario's configuration file.
    backend
        ``"libsumo"`` or ``"traci"``.
    junction
        Junction around which nearby vehicles are reported.
    nearby_range_m
        Radius of that report, m.
    extra_args
        More SUMO command-line options (outputs, devices).
    state
        A state saved by :func:`warm_up` to start from (its time is the start time).
    """

    def __init__(
        self,
        sumocfg: Path,
        junction: str,
        nearby_range_m: float,
        backend: BackendName = "libsumo",
        extra_args: list[str] | None = None,
        state: Path | None = None,
    ) -> None:
        if backend not in BACKENDS:
            raise InputError(f"backend: unknown {backend!r}; allowed: {', '.join(BACKENDS)}")
        import traci.constants as tc

        self._tc = tc
        # The studied vehicles: all of it. Everyone else: what sensors and the recorder read
        # (their acceleration and odometer are left out, NaN, and cost nothing each step).
        self._vars = [
            tc.VAR_ROAD_ID,
            tc.VAR_LANE_INDEX,
            tc.VAR_LANEPOSITION,
            tc.VAR_POSITION,
            tc.VAR_SPEED,
            tc.VAR_ACCELERATION,
            tc.VAR_DISTANCE,
            tc.VAR_ANGLE,
        ]
        # Nearby vehicles (a few dozen every step, where SUMO's cost is per vehicle and per
        # value): the lane as one string, split once per lane (lane ids are the edge's, "_",
        # the index), instead of the edge and the index as two values.
        self._nearby_vars = [
            tc.VAR_LANE_ID,
            tc.VAR_LANEPOSITION,
            tc.VAR_POSITION,
            tc.VAR_SPEED,
            tc.VAR_ANGLE,
        ]
        self._lanes: dict[str, tuple[str, int]] = {}
        cmd = [sumo_binary("sumo"), "-c", str(sumocfg), *(extra_args or [])]
        if state is not None:
            cmd += ["--load-state", str(state)]
        self._label, self._conn = _start(cmd, backend)
        self.name: BackendName = backend
        self.sumo_version = str(self._conn.getVersion()[1]).removeprefix("SUMO ").strip()
        """The SUMO release this instance runs (as it reports itself)."""
        self._junction = junction
        self._dt_s = float(self._conn.simulation.getDeltaT())
        self._radius_m = math.nan
        self.look_within(nearby_range_m)
        self._tracked: list[str] = []
        self._conn.simulation.subscribe(
            [
                tc.VAR_TIME,
                tc.VAR_DEPARTED_VEHICLES_IDS,
                tc.VAR_ARRIVED_VEHICLES_IDS,
                tc.VAR_COLLIDING_VEHICLES_NUMBER,
            ]
        )
        self._step: dict[int, Any] = {}
        self._programs: dict[str, list[str]] = {}
        self._min_durations: dict[str, list[float]] = {}
        self._durations: dict[str, list[float]] = {}
        """Each phase's duration (its minimum, for an actuated program), s."""
        self._rests: dict[tuple[str, int, int, str], tuple[float, ...] | None] = {}
        self._green_runs: dict[tuple[str, int, int, str], tuple[float, ...] | None] = {}
        self._min_gaps: dict[str, float] = {}
        self._open = True

    # -- stepping -------------------------------------------------------------------
    def step(self) -> None:
        self._conn.simulationStep()
        # One read of the step's clock, departures, arrivals and collision count.
        self._step = self._conn.simulation.getSubscriptionResults() or {}

    def time_s(self) -> float:
        t = self._step.get(self._tc.VAR_TIME)
        return float(self._conn.simulation.getTime() if t is None else t)

    def departed(self) -> list[str]:
        return list(self._step.get(self._tc.VAR_DEPARTED_VEHICLES_IDS, ()))

    def arrived(self) -> list[str]:
        return list(self._step.get(self._tc.VAR_ARRIVED_VEHICLES_IDS, ()))

    # -- reading --------------------------------------------------------------------
    def track(self, vid: str) -> None:
        """Subscribe to a vehicle's state (call once, after it departed)."""
        self._conn.vehicle.subscribe(vid, self._vars)
        self._tracked.append(vid)

    def _state(self, vid: str, res: dict[int, Any]) -> VehicleState:
        tc = self._tc
        x, y = res[tc.VAR_POSITION]
        return VehicleState(
            vid,
            res[tc.VAR_ROAD_ID],
            int(res[tc.VAR_LANE_INDEX]),
            float(res[tc.VAR_LANEPOSITION]),
            float(x),
            float(y),
            float(res[tc.VAR_SPEED]),
            float(res[tc.VAR_ACCELERATION]),
            float(res[tc.VAR_DISTANCE]),
            float(res[tc.VAR_ANGLE]),
        )

    def tracked(self) -> dict[str, VehicleState]:
        """States of the tracked vehicles still in the network."""
        arrived = self._step.get(self._tc.VAR_ARRIVED_VEHICLES_IDS, ())
        if arrived:  # gone for good: never asked again (traffic tracks hundreds)
            gone = set(arrived)
            self._tracked = [vid for vid in self._tracked if vid not in gone]
        out = {}
        for vid in self._tracked:
            res = self._conn.vehicle.getSubscriptionResults(vid)
            if res:
                out[vid] = self._state(vid, res)
        return out

    def nearby(self) -> dict[str, VehicleState]:
        """States of every vehicle within range of the junction (acceleration and
        odometer NaN: see ``tracked``)."""
        res = self._conn.junction.getContextSubscriptionResults(self._junction) or {}
        lane_id, pos, xy, speed, angle = self._nearby_vars
        lanes, nan, make = self._lanes, math.nan, VehicleState
        out = {}
        for vid in sorted(res):
            r = res[vid]
            lane = r[lane_id]
            place = lanes.get(lane)
            if place is None:
                edge, _, index = lane.rpartition("_")
                place = lanes[lane] = (edge, int(index))
            x, y = r[xy]
            # SUMO's doubles arrive as Python floats on both backends.
            out[vid] = make(vid, place[0], place[1], r[pos], x, y, r[speed], nan, nan, r[angle])
        return out

    def leader(self, vid: str, range_m: float) -> tuple[str, float] | None:
        """The vehicle ahead of ``vid`` along its route within ``range_m`` (SUMO's own
        leader search, across junctions) and the bumper gap to it, m; None: nobody.
        (SUMO reports the gap less the vehicle's ``minGap``: it is added back.)"""
        res = self._conn.vehicle.getLeader(vid, range_m)
        if not res or not res[0]:
            return None
        return str(res[0]), float(res[1]) + self._min_gap(vid)

    def _min_gap(self, vid: str) -> float:
        gap = self._min_gaps.get(vid)
        if gap is None:
            gap = self._min_gaps[vid] = float(self._conn.vehicle.getMinGap(vid))
        return gap

    def look_within(self, radius_m: float) -> None:
        """Report the vehicles within ``radius_m`` of the junction from the next step on
        (SUMO is asked again only when the radius changes). SUMO takes the square around
        the junction, ``radius_m`` to each side, and everything in it (a superset of the
        circle; readers apply their own ranges)."""
        if radius_m == self._radius_m:
            return
        domain = self._tc.CMD_GET_VEHICLE_VARIABLE
        junction = self._conn.junction
        if not math.isnan(self._radius_m):
            # A subscription of another range is another subscription: both would run.
            junction.unsubscribeContext(self._junction, domain, self._radius_m)
        junction.subscribeContext(self._junction, domain, radius_m, self._nearby_vars)
        self._radius_m = radius_m

    def watch_people(self) -> None:
        """Report the people on foot from the next step on (:meth:`people`)."""
        self._people_seen: set[str] = set()
        self._people_on = True

    def people(self) -> dict[str, PersonState]:
        """States of every person on foot in the network (empty unless
        :meth:`watch_people` asked). Each is subscribed to once, when first seen: one
        read a step for each after that."""
        if not getattr(self, "_people_on", False):
            return {}
        tc, person = self._tc, self._conn.person
        seen = self._people_seen
        out = {}
        for pid in person.getIDList():
            if pid not in seen:
                person.subscribe(pid, [tc.VAR_ROAD_ID, tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ANGLE])
                seen.add(pid)
                continue  # its first values come with the next step
            r = person.getSubscriptionResults(pid)
            if not r:
                continue
            x, y = r[tc.VAR_POSITION]
            out[pid] = PersonState(
                pid, r[tc.VAR_ROAD_ID], float(x), float(y), float(r[tc.VAR_SPEED]),
                float(r[tc.VAR_ANGLE]),
            )  # fmt: skip
        return out

    # -- acting ---------------------------------------------------------------------
    def take_control(self, vid: str) -> None:
        """Switch SUMO's own checks off for this vehicle only."""
        self._conn.vehicle.setSpeedMode(vid, SPEED_MODE_UNCHECKED)

    def yield_at_junctions(self, vid: str) -> None:
        """Keep a controlled vehicle's commanded speed, but under SUMO's safe speed, which
        holds the right of way at junctions: a human driver's own gap acceptance when it
        turns across traffic. (The right-of-way bit alone does nothing while the safe speed
        is off: a follower turning left from a bay then hit opposing cars.)"""
        self._conn.vehicle.setSpeedMode(vid, SPEED_MODE_YIELDING)

    def forbid_lane_changes(self, vid: str) -> None:
        self._conn.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE_NONE)

    def set_speed(self, vid: str, speed_mps: float) -> None:
        self._conn.vehicle.setSpeed(vid, max(0.0, float(speed_mps)))

    def release(self, vid: str) -> None:
        """Hand a vehicle's speed back to SUMO's own driver."""
        self._conn.vehicle.setSpeed(vid, -1.0)

    def signal(self, tls: str | None, links: tuple[int, ...]) -> tuple[LinkSignal, ...]:
        """The signal state of each link index of ``tls`` now, with the time to the next
        phase change and the state after it (read from the running program)."""
        if tls is None:
            return tuple(ALWAYS_PERMISSIVE for _ in links)
        tl, tc = self._conn.trafficlight, self._tc
        program = self._programs.get(tls)
        if program is None:
            logic = next(
                lg for lg in tl.getAllProgramLogics(tls) if lg.programID == tl.getProgram(tls)
            )
            program = self._programs[tls] = [ph.state for ph in logic.phases]
            # A program that is not fixed-time (actuated, delay-based) may end a phase
            # from its minimum duration on: that is the earliest change it can promise.
            actuated = int(logic.type) != 0
            if actuated:
                self._min_durations[tls] = [float(ph.minDur) for ph in logic.phases]
            self._durations[tls] = [
                float(ph.minDur if actuated else ph.duration) for ph in logic.phases
            ]
            tl.subscribe(
                tls, [tc.TL_RED_YELLOW_GREEN_STATE, tc.TL_NEXT_SWITCH, tc.TL_CURRENT_PHASE]
            )
        res = tl.getSubscriptionResults(tls)
        if res:
            state = res[tc.TL_RED_YELLOW_GREEN_STATE]
            switch, phase = res[tc.TL_NEXT_SWITCH], res[tc.TL_CURRENT_PHASE]
        else:  # subscribed this step: the first results come with the next
            state, switch, phase = (
                tl.getRedYellowGreenState(tls),
                tl.getNextSwitch(tls),
                tl.getPhase(tls),
            )
        # SUMO switches a program at its next switch after that step's moves: the state the
        # vehicles move by (and that is read) changes one step later. A red switching "at
        # 112.0" still held the move from 112.0 to 112.1, and a CAV timed to cross at
        # 112.045 crossed on red (Hamburg 401531649). The SPaT says when the state changes.
        left = switch - self.time_s() + self._dt_s
        min_durations = self._min_durations.get(tls)
        if min_durations is not None:
            # An actuated phase ends at its minimum at the earliest (the state read changes
            # one step after, as above); past it, any step: no promise (0).
            to_min = min_durations[phase] - tl.getSpentDuration(tls)
            left = min(left, to_min + self._dt_s if to_min > 1e-9 else 0.0)
        after = program[(phase + 1) % len(program)]
        if len(program) == 1:
            left = float("inf")
            return tuple(
                LinkSignal(
                    state[i],
                    left,
                    after[i],
                    (),
                    left,
                    True,
                    left if is_green(state[i]) else math.nan,
                )
                for i in links
            )
        out = []
        for i in links:
            until = self._through(left, self._state_rest(tls, phase, i, state[i]))
            green_ends = self._through(left, self._green_run(tls, phase, i, state[i]))
            out.append(
                LinkSignal(state[i], left, after[i], (), until, min_durations is None, green_ends)
            )
        return tuple(out)

    def _green_run(self, tls: str, phase: int, link: int, state: str) -> tuple[float, ...] | None:
        """The durations of the phases after ``phase`` of ``tls`` up to the end of the green
        ``link`` shows in ``state``, or, showing none, of the next green it will show, s
        (None: a green without end; ``(nan,)``: no green to come, so that the sum is NaN).
        Once per (phase, link), as :meth:`_state_rest`; green as :func:`is_green` says."""
        key = (tls, phase, link, state)
        if key not in self._green_runs:
            program, durations = self._programs[tls], self._durations[tls]
            n = len(program)
            rest, k = [], (phase + 1) % n
            green_now = is_green(state)
            if not green_now:
                while not is_green(program[k][link]) and k != phase:
                    rest.append(durations[k])
                    k = (k + 1) % n
            found = green_now or k != phase
            while found and is_green(program[k][link]) and k != phase:
                rest.append(durations[k])
                k = (k + 1) % n
            endless = green_now and k == phase
            self._green_runs[key] = None if endless else tuple(rest) if found else (math.nan,)
        return self._green_runs[key]

    @staticmethod
    def _through(left: float, rest: tuple[float, ...] | None) -> float:
        """``left`` and then every phase of ``rest`` (None: without end), s."""
        if rest is None:
            return float("inf")
        until = left
        for d in rest:  # one by one, as the program runs: the same bits every step
            until += d
        return until

    def _state_rest(self, tls: str, phase: int, link: int, state: str) -> tuple[float, ...] | None:
        """The durations of the phases after ``phase`` of ``tls`` in which ``link`` keeps
        showing ``state`` (None: all of them, it never changes), s. A function of the
        program alone, so worked out once per (phase, link) rather than every step."""
        key = (tls, phase, link, state)
        if key not in self._rests:
            program, durations = self._programs[tls], self._durations[tls]
            rest, k = [], (phase + 1) % len(program)
            while program[k][link] == state and k != phase:
                rest.append(durations[k])
                k = (k + 1) % len(program)
            self._rests[key] = None if k == phase else tuple(rest)
        return self._rests[key]

    def collisions(self) -> list[Collision]:
        if self._step.get(self._tc.VAR_COLLIDING_VEHICLES_NUMBER, 1) == 0:
            return []
        return [
            Collision(c.collider, c.victim, c.type, c.lane, float(c.pos))
            for c in self._conn.simulation.getCollisions()
        ]

    def close(self) -> None:
        if self._open:
            self._open = False
            self._conn.close()

    def __enter__(self) -> SumoBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
