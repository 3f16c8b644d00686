"""Named studies beyond the paper (Sec. VI's future work): ``leftturn study NAME``.

A named study is one or more sweeps, each over one dimension (``x``), and the metrics its
report page shows against it. The definitions are values: a study is looked up by name in
``leftturn.registry.named_studies``, so a package can add its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from leftturn.config import ScenarioSpec, SweepSpec


@dataclass(frozen=True)
class StudyPart:
    """One sweep of a study and the column its x axis reads."""

    title: str
    sweep: SweepSpec
    x: str
    """The export column of the sweep's dimension."""
    x_label: str


@dataclass(frozen=True)
class NamedStudy:
    name: str
    title: str
    about: str
    """What the study asks, for its page."""
    parts: Callable[[tuple[int, ...], tuple[float, ...], ScenarioSpec], list[StudyPart]]
    """(seeds, volumes, the base scenario) -> the sweeps."""
    seeds: int
    """Seeds per cell of the small default run."""
    volumes_vphpl: tuple[float, ...] = (800.0,)
    metrics: tuple[tuple[str, str], ...] = ()
    """(column, label) of each metric the page plots against x."""
    regions: bool = False
    """The page names the safe operating region of x (and where the CAV also classifies
    the follower right)."""
    needs_net: bool = False
    """It runs on the network file ``--net`` names (its base scenario names it)."""
    compare_parts: bool = False
    """The page compares the strategies across its parts (one per movement): each one's
    mean leader travel time per part, and on how many parts the situation-aware CAV is
    at or below base #2."""


BASE_METRICS = (
    ("follower_any_abrupt_brake", "share of episodes the follower brakes abruptly"),
    ("leader_travel_time_s", "leader travel time (s)"),
    ("follower_travel_time_s", "follower travel time (s)"),
    ("leader_waiting_time_s", "leader waiting time (s)"),
)

LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)


def _spectrum(
    seeds: tuple[int, ...], volumes: tuple[float, ...], base: ScenarioSpec
) -> list[StudyPart]:
    # The CAV hurries by its estimate of the level, not only by the class.
    scen = base.model_copy(update={"cav": base.cav.model_copy(update={"hurry_by": "level"})})
    sweep = SweepSpec(
        volumes_vphpl=volumes,
        seeds=seeds,
        scenario=scen,
        dimensions={"aggressiveness_levels": LEVELS},
    )
    return [
        StudyPart(
            "Follower aggressiveness", sweep, "follower_aggressiveness", "aggressiveness level"
        )
    ]


SPECTRUM = NamedStudy(
    "spectrum",
    "A spectrum of aggressiveness",
    "The follower's aggressiveness runs from 0 (the careful IDM driver) to 1 (the paper's "
    "aggressive driver). The CAV estimates the level from the follower's launch "
    "(leader_intent_level, at the moment it commits to its turn) and may cruise above the "
    "limit by that share of its margin. How well does the estimate track the true level, "
    "and how do braking and travel time change along the spectrum, for each strategy?",
    _spectrum,
    seeds=10,
    metrics=(
        *BASE_METRICS,
        ("follower_max_decel_mps2", "follower's hardest deceleration (m/s^2)"),
    ),
)


SHARES = (0.0, 0.25, 0.5, 0.75, 1.0)


def _one_axis(title: str, name: str, values: tuple, x: str, x_label: str, **sweep):
    """A study of one part: ``name`` over ``values`` (``sweep``: more SweepSpec fields)."""

    def parts(
        seeds: tuple[int, ...], volumes: tuple[float, ...], base: ScenarioSpec
    ) -> list[StudyPart]:
        spec = SweepSpec(
            volumes_vphpl=volumes, seeds=seeds, scenario=base, dimensions={name: values}, **sweep
        )
        return [StudyPart(title, spec, x, x_label)]

    return parts


# The base AVs ask nobody: the share changes nothing for them.
_cooperative = _one_axis(
    "Cooperative opposing CAVs",
    "cav_shares",
    SHARES,
    "opposing_cav_share",
    "connected share",
    strategies=("situation-aware",),
)


COOPERATIVE = NamedStudy(
    "cooperative",
    "Cooperative opposing CAVs",
    "A share of the opposing stream is connected. When the left-turning CAV needs a conflict "
    "area it asks over V2V; a connected vehicle that would be in the area meanwhile slows, at "
    "no more than 1 m/s^2 and never below 6 m/s, by at most 10 s in all, so that it enters "
    "1.5 s after the CAV has left. The CAV still takes only gaps its own prediction and "
    "camera confirm. How much less does it wait, and what does it cost the opposing stream?",
    _cooperative,
    seeds=10,
    volumes_vphpl=(1000.0,),
    metrics=(
        ("leader_waiting_time_s", "leader waiting time (s)"),
        ("leader_travel_time_s", "leader travel time (s)"),
        ("follower_any_abrupt_brake", "share of episodes the follower brakes abruptly"),
        ("opposing_yield_delay_s", "delay the opposing vehicles agreed to, total (s)"),
        ("opposing_delay_s", "time lost per opposing vehicle recorded (s)"),
        ("opposing_cooperated", "opposing vehicles that slowed for the CAV"),
    ),
)


_weather = _one_axis("Weather", "weathers", ("dry", "wet", "snow"), "weather", "weather preset")


WEATHER = NamedStudy(
    "weather",
    "Weather: dry, wet, snow",
    "Friction caps every acceleration and deceleration (SUMO's vehicle parameters too) at "
    "friction x g: 0.8 g dry, 0.5 g wet, 0.3 g snow; the cameras see 80% / 50% as far with "
    "more noise; human drivers are 5% / 20% slower and keep 20% / 50% longer headways. Does "
    "the safety envelope hold, and what is left of the CAV's advantage? In snow no vehicle "
    "can brake at the 3 m/s^2 that counts as abrupt: read the follower's hardest "
    "deceleration there.",
    _weather,
    seeds=10,
    regions=True,
    metrics=(
        *BASE_METRICS,
        ("follower_max_decel_mps2", "follower's hardest deceleration (m/s^2)"),
        ("leader_min_pet_s", "smallest post-encroachment time (s)"),
    ),
)


IMPAIRMENT_VALUES = {
    "sensor_noise_scales": (0.0, 1.0, 2.0, 4.0, 8.0),
    "v2i_delays_s": (0.0, 0.5, 1.0, 2.0, 4.0),
    "v2i_losses": (0.0, 0.5, 0.8, 0.95),
}
_IMPAIRMENT_AXES = {
    "sensor_noise_scales": ("Sensor noise", "sensor_noise_scale", "noise (x realistic preset)"),
    "v2i_delays_s": ("V2I delay", "v2i_delay_s", "V2I delay (s)"),
    "v2i_losses": ("V2I loss", "v2i_loss", "share of V2I messages lost"),
}


def _impairments(
    seeds: tuple[int, ...], volumes: tuple[float, ...], base: ScenarioSpec
) -> list[StudyPart]:
    parts = []
    for name, values in IMPAIRMENT_VALUES.items():
        title, column, label = _IMPAIRMENT_AXES[name]
        # Both classes, so that classification accuracy means something.
        axis = _one_axis(
            title,
            name,
            values,
            column,
            label,
            strategies=("situation-aware",),
            followers=("aggressive", "normal"),
        )
        parts += axis(seeds, volumes, base)
    return parts


IMPAIRMENTS = NamedStudy(
    "impairments",
    "Impairment studies: sensor noise, V2I delay, V2I loss",
    "How much sensing and communication impairment does the situation-aware CAV tolerate? "
    "Each impairment is swept alone, behind an aggressive and behind a careful follower: "
    "classification accuracy (the class at the turn against the follower's true class), "
    "safety from the recorded truth, and travel times. The safe operating region is the "
    "range of each impairment over which every episode kept the safety envelope.",
    _impairments,
    seeds=8,
    regions=True,
    metrics=(
        ("intent_correct", "classification accuracy (share)"),
        ("safe", "share of episodes within the safety envelope"),
        *BASE_METRICS,
    ),
)


JUNCTION_STRATEGIES = ("base1", "base2", "situation-aware", "sumo")
"""The paper's three controllers, and SUMO's own driver: what a human-like gap acceptance
achieves at the same junction, seed and volume."""


def _junctions(
    seeds: tuple[int, ...], volumes: tuple[float, ...], base: ScenarioSpec
) -> list[StudyPart]:
    """One part per runnable left-turn movement of ``base``'s network file (the first
    opposing approach of each, the longest approach the network has room for, up to the
    paper's)."""
    from pathlib import Path

    from leftturn.errors import InputError
    from leftturn.scenario.movements import PAPER_APPROACH_M, movements, read_net

    net_file = base.network.net_file
    if net_file is None:
        raise InputError("--net: the junctions study runs on a network file (a .net.xml)")
    parts, seen = [], set()
    for m in movements(read_net(Path(net_file))):
        if not m.runnable or (m.approach_edge, m.turn_edge) in seen:
            continue
        seen.add((m.approach_edge, m.turn_edge))
        network = base.network.model_copy(
            update={
                "approach_edge": m.approach_edge,
                "turn_edge": m.turn_edge,
                "opposing_edge": m.opposing_edge,
                "approach_length_m": math.floor(10.0 * min(PAPER_APPROACH_M, m.approach_length_m))
                / 10.0,
            }
        )
        sweep = SweepSpec(
            volumes_vphpl=volumes,
            seeds=seeds,
            scenario=base.model_copy(update={"network": network}),
            strategies=JUNCTION_STRATEGIES,
        )
        title = f"{m.name} (opposing {m.opposing_edge}, {m.lane} lane)"
        parts.append(StudyPart(title, sweep, "volume_vphpl", "opposing volume (veh/h/lane)"))
    if not parts:
        raise InputError(
            f"--net: {net_file} has no left-turn movement the study can run "
            "(leftturn scenario movements lists them, with the reasons)"
        )
    return parts


JUNCTIONS = NamedStudy(
    "junctions",
    "Every left turn of a network",
    "Every left-turn movement at a signalized junction of the network that the study can run "
    "(leftturn scenario movements), each with its own lanes, signal program and approach: "
    "the base AVs, the situation-aware CAV and SUMO's own driver, over the same seeds and "
    "opposing volumes. Travel times, waiting and the follower's braking per movement, and "
    "safety from the recorded bodies. A movement where SUMO's driver finishes and a "
    "controller reaches the time limit shows as failed.",
    _junctions,
    seeds=3,
    volumes_vphpl=(300.0, 600.0),
    metrics=BASE_METRICS,
    needs_net=True,
    compare_parts=True,
)


PENETRATION_APPROACH_VPHPL = (300.0, 500.0)
"""The approach volumes of the penetration study, veh/h/lane (each a part of its own)."""

TRAFFIC_METRICS = (
    ("mean_delay_s", "mean delay per approach vehicle (s)"),
    ("p95_delay_s", "95th percentile delay (s)"),
    ("mean_delay_left_s", "mean delay of the left-turners (s)"),
    ("left_turn_throughput_vph", "left-turn throughput (veh/h)"),
    ("abrupt_brakes_per_100_human", "abrupt braking events per 100 human drivers"),
    ("rear_end_conflicts", "rear-end conflicts (TTC < 1.5 s), pairs per episode"),
    ("opposing_delay_s", "time lost per opposing vehicle recorded (s)"),
    ("min_pet_s", "smallest PET of a controlled turn (s)"),
)


def _penetration(
    seeds: tuple[int, ...], volumes: tuple[float, ...], base: ScenarioSpec
) -> list[StudyPart]:
    """One part per approach volume: the CAV share of the approach traffic over
    :data:`SHARES`, each of the three strategies driving every left-turning CAV."""
    parts = []
    for approach in PENETRATION_APPROACH_VPHPL:
        traffic = base.traffic.model_copy(update={"approach_volume_vphpl": approach})
        scen = base.model_copy(update={"traffic": traffic})
        sweep = SweepSpec(
            volumes_vphpl=volumes,
            seeds=seeds,
            scenario=scen,
            strategies=("base1", "base2", "situation-aware"),
            dimensions={"traffic_cav_shares": SHARES},
        )
        parts.append(
            StudyPart(
                f"Approach {approach:g} veh/h/lane",
                sweep,
                "traffic_cav_share",
                "CAV share of the approach traffic",
            )
        )
    return parts


PENETRATION = NamedStudy(
    "penetration",
    "Traffic: a growing share of CAVs on the approach",
    "Instead of the paper's pair, traffic arrives on every approach lane ([traffic]: 30% turn "
    "left from the shared lane, 10% right; half the human drivers are the paper's aggressive "
    "driver, half the careful one). A share of the arrivals are CAVs: every left-turning CAV "
    "runs the strategy, the other CAVs drive the careful model. What does situation-awareness "
    "give every vehicle on the approach at 0, 25, 50, 75 and 100% CAVs: delay, left-turn "
    "throughput, abrupt braking per 100 human drivers, rear-end conflicts, and safety from "
    "the recorded bodies for every controlled turn? At a share of 0 no vehicle is controlled: "
    "the three strategies' cells are the same traffic.",
    _penetration,
    seeds=5,
    volumes_vphpl=(600.0, 900.0),
    metrics=TRAFFIC_METRICS,
)


PEDESTRIAN_VOLUMES_PPH = (0.0, 300.0, 600.0, 1200.0)
"""The pedestrians study's people per hour on the turn road's crosswalk."""

PEDESTRIAN_METRICS = (
    ("leader_travel_time_s", "leader travel time (s)"),
    ("follower_travel_time_s", "follower travel time (s)"),
    ("follower_any_abrupt_brake", "share of episodes the follower brakes abruptly"),
    ("pedestrian_delay_s", "time lost per person on foot (s)"),
    ("leader_min_pet_pedestrian_s", "smallest PET between the leader and a person (s)"),
    ("completed", "share of episodes the leader turned within the time limit"),
)


def _pedestrians(
    seeds: tuple[int, ...], volumes: tuple[float, ...], base: ScenarioSpec
) -> list[StudyPart]:
    """One sweep: people per hour on the turn road's crosswalk over
    :data:`PEDESTRIAN_VOLUMES_PPH`, the three strategies, the volumes."""
    # Every cell on the network with sidewalks, none but the people differing.
    walk = base.pedestrians.model_copy(update={"sidewalks": True})
    sweep = SweepSpec(
        volumes_vphpl=volumes,
        seeds=seeds,
        scenario=base.model_copy(update={"pedestrians": walk}),
        strategies=("base1", "base2", "situation-aware"),
        dimensions={"pedestrian_volumes_pph": PEDESTRIAN_VOLUMES_PPH},
    )
    return [
        StudyPart(
            "People on the turn road's crosswalk",
            sweep,
            "pedestrian_volume_pph",
            "people per hour on the crosswalk",
        )
    ]


PEDESTRIANS = NamedStudy(
    "pedestrians",
    "Pedestrians on the crosswalk the left turn drives over",
    "A permissive left-turner crosses two conflicts: the opposing stream, and the people on "
    "the crosswalk of the road it turns into, who walk with the same green and never yield "
    "to it ([pedestrians]: sidewalks and crosswalks on every arm, people arriving at "
    "random, each at a walking speed of its own). Every controller's envelope keeps "
    "pedestrians.pet_margin_s (2 s) from every person it senses, or could not yet sense. "
    "What does the situation-aware CAV's advantage become with people on the crosswalk, "
    "what do the people pay for it, and is everyone safe by the recorded bodies? Every cell, "
    "0 people per hour included, runs on the network with sidewalks and crosswalks.",
    _pedestrians,
    seeds=5,
    volumes_vphpl=(600.0, 1000.0),
    metrics=PEDESTRIAN_METRICS,
)
