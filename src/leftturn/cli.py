"""The ``leftturn`` command line."""

from __future__ import annotations

import contextlib
import errno
import inspect
import json
import os
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from leftturn.errors import InputError

if TYPE_CHECKING:  # the CLI imports its modules lazily: only for the annotations
    from leftturn.config import ScenarioSpec

# Plain help text: the help names config sections such as [network], which Rich markup
# would swallow as tags.
app = typer.Typer(
    rich_markup_mode=None,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Situation-aware left-turning CAV on SUMO: scenarios, episodes, studies.",
)
scenario_app = typer.Typer(
    rich_markup_mode=None, no_args_is_help=True, help="Build and inspect scenarios."
)
app.add_typer(scenario_app, name="scenario")


def _version(value: bool) -> None:
    if value:
        from leftturn.provenance import leftturn_version
        from leftturn.sim.backend import sumo_version

        typer.echo(f"leftturn {leftturn_version()}")
        typer.echo(f"SUMO {sumo_version()}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            callback=_version,
            is_eager=True,
            help="Print leftturn's and SUMO's versions.",
        ),
    ] = False,
) -> None:
    """Situation-aware left-turning CAV on SUMO: scenarios, episodes, studies."""


def _out_dir(flag: str, path: Path) -> Path:
    """An output folder: created if missing; refused if it is a file or cannot be made."""
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{flag} {path}: cannot create the folder ({err.strerror})") from None
    if not os.access(path, os.W_OK):
        raise InputError(f"{flag} {path}: folder is not writable")
    return path


def _notes(text: str) -> None:
    typer.echo(f"note: {text}", err=True)


def _fresh_db(path: Path, new_db: bool) -> None:
    """--new-db: keep an existing database under a dated name and start a new one."""
    if new_db:
        from leftturn.store.sqlite import set_aside

        kept = set_aside(path)
        if kept is not None:
            _notes(f"kept the old database as {kept}")


StrictOpt = Annotated[
    bool,
    typer.Option(
        "--strict",
        help="Refuse a database with any damaged episode record (default: leave "
        "them out, counted and named).",
    ),
]


NewDbOpt = typer.Option(
    "--new-db",
    help="Keep an existing database under a dated name and start a new one (for a file an "
    "older leftturn wrote).",
)
SpecOpt = Annotated[
    Path | None, typer.Option("--spec", help="Scenario TOML (default: the paper's Table I).")
]


def _spec(path: Path | None, volume: float | None, noise: str | None = None):
    from leftturn.config import load_scenario, with_noise

    spec = load_scenario(path)
    if noise is not None:
        spec = with_noise(spec, noise)
    if volume is not None:
        spec = spec.with_volume(volume)
    return spec


def _net_scenario(net: Path, settings: ScenarioSpec | None = None) -> ScenarioSpec:
    """The scenario on the network file ``net`` (its own signal program), checked to be a
    SUMO network: the defaults, with what ``settings`` (a ScenarioSpec loaded from a TOML)
    sets outside its network."""
    from leftturn.config import resolve_net_file, validate_scenario
    from leftturn.scenario.movements import read_net

    read_net(net)
    data = {} if settings is None else settings.model_dump(exclude={"network"}, exclude_unset=True)
    data["network"] = {"net_file": str(net)}
    data = resolve_net_file(data, Path.cwd(), "--net")
    return validate_scenario(data, source="--net")


cache_app = typer.Typer(
    rich_markup_mode=None, help="The cache of built networks and warm states.", no_args_is_help=True
)
app.add_typer(cache_app, name="cache")


@cache_app.command("info")
def cache_info() -> None:
    """Where the cache is, what it holds and its size bound (LEFTTURN_CACHE_MB)."""
    from leftturn.experiment import cache

    root = cache.cache_dir()
    found = cache.entries(root)
    nets = sum(1 for e in found if e.path.is_dir())
    size = sum(e.size_bytes for e in found)
    typer.echo(f"cache: {root}")
    typer.echo(
        f"{nets} networks, {len(found) - nets} warm states, {size / 1e6:.1f} MB of "
        f"{cache.limit_bytes() / 1e6:.0f} MB (least recently used entries go first)"
    )


@cache_app.command("clear")
def cache_clear() -> None:
    """Remove every cached network and warm state (they are rebuilt when needed)."""
    from leftturn.experiment import cache

    root = cache.cache_dir()
    typer.echo(f"removed {cache.clear(root)} entries from {root}")


@scenario_app.command("show")
def scenario_show(
    spec: Annotated[Path | None, typer.Argument(help="Scenario TOML.")] = None,
) -> None:
    """Print the resolved scenario spec as TOML."""
    from leftturn.config import scenario_to_toml

    typer.echo(scenario_to_toml(_spec(spec, None)), nl=False)


@scenario_app.command("build")
def scenario_build(
    spec: Annotated[Path | None, typer.Argument(help="Scenario TOML.")] = None,
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("scenario"),
    seed: Annotated[int, typer.Option(help="Seed of the opposing traffic.")] = 0,
    volume: Annotated[float | None, typer.Option(help="Opposing flow, veh/h/lane.")] = None,
) -> None:
    """Write SUMO files (plain XML, net.net.xml, routes, .sumocfg) for sumo-gui/netedit."""
    from leftturn.config import MAX_SEED, scenario_to_toml

    if not 0 <= seed <= MAX_SEED:
        raise InputError(f"--seed: must be in 0..{MAX_SEED} (got {seed})")
    from leftturn.experiment.rng import EpisodeRandom
    from leftturn.scenario.build import build_scenario

    resolved = _spec(spec, volume)
    _out_dir("--out", out)
    files = build_scenario(resolved, out, seed, EpisodeRandom.from_seed(seed).traffic)
    (out / "scenario.toml").write_text(scenario_to_toml(resolved))
    typer.echo(f"wrote {files.sumocfg} (open with: sumo-gui -c {files.sumocfg})")


@scenario_app.command("import-osm")
def scenario_import_osm(
    osm: Annotated[Path, typer.Argument(help="An OpenStreetMap extract (.osm).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("osm-scenario"),
    pedestrians: Annotated[
        bool,
        typer.Option("--pedestrians", help="With sidewalks and crosswalks (for [pedestrians])."),
    ] = False,
) -> None:
    """Import an OSM extract with netconvert: OUT/net.net.xml and OUT/scenario.toml, a
    template naming the left-turn movements the study can run on it."""
    import shutil
    import tempfile

    from leftturn.scenario.osm import convert_osm, left_turn_candidates, scenario_template

    _out_dir("--out", out)
    # Imported aside and moved into place only once the template is made: a refused
    # import leaves an earlier one in OUT as it was (network and template together).
    work = Path(tempfile.mkdtemp(prefix=".import-", dir=out))
    try:
        staged = convert_osm(osm, work, pedestrians)
        candidates = left_turn_candidates(staged)
        (work / "scenario.toml").write_text(scenario_template(staged.name, candidates))
        net = out / staged.name
        os.replace(staged, net)
        os.replace(work / "scenario.toml", out / "scenario.toml")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    for c in candidates:
        typer.echo(f"  {c.name} (opposing {c.roads.opposing_edge})")
    typer.echo(f"wrote {net} and {out / 'scenario.toml'} ({len(candidates)} movements)")


@scenario_app.command("movements")
def scenario_movements(
    net: Annotated[Path, typer.Argument(help="A SUMO network (.net.xml).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON lines.")] = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Write one scenario TOML per runnable movement here."),
    ] = None,
) -> None:
    """List every left-turn movement at the network's signalized junctions: its edges,
    whether the turn shares its lane or has a bay, the approach it has room for, and
    whether the study can run it (and why not)."""
    import json

    from leftturn.scenario.movements import movements, read_net, write_movement_tomls

    if out is not None:
        _out_dir("--out", out)
    found = movements(read_net(net))
    for m in found:
        if as_json:
            typer.echo(json.dumps(m.as_dict()))
        else:
            mark = "runnable" if m.runnable else f"not runnable: {m.reason}"
            if m.waiting_setback_m > 0:
                mark += (
                    f" (SUMO's drivers wait {m.waiting_setback_m:.1f} m short of its waiting point)"
                )
            if m.crossing_before_waiting_m > m.waiting_setback_m:
                mark += (
                    f" (SUMO's drivers cross an opposing lane {m.crossing_before_waiting_m:.1f} m"
                    " before their waiting point, and may stop in it)"
                )
            typer.echo(
                f"  {m.approach_edge} -> {m.turn_edge} (opposing {m.opposing_edge}, "
                f"{m.lane} lane, {m.approach_length_m:.0f} m): {mark}"
            )
    n_run = sum(m.runnable for m in found)
    written = write_movement_tomls(net, found, out) if out is not None else []
    tail = f"; wrote {len(written)} scenario files to {out}" if out is not None else ""
    typer.echo(f"{len(found)} movements, {n_run} runnable{tail}", err=as_json)


@app.command("run")
def run(
    spec: SpecOpt = None,
    volume: Annotated[float | None, typer.Option(help="Opposing flow, veh/h/lane.")] = None,
    seed: Annotated[int, typer.Option(help="Episode seed.")] = 0,
    strategy: Annotated[str, typer.Option(help="Leader strategy.")] = "sumo",
    follower: Annotated[str, typer.Option(help="Follower driver.")] = "aggressive",
    out: Annotated[Path | None, typer.Option(help="Write trajectories and SUMO outputs.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON summary.")] = False,
    traci: Annotated[bool, typer.Option("--traci", help="Use TraCI instead of libsumo.")] = False,
    noise: Annotated[
        str | None,
        typer.Option(help="Sensor and V2I noise preset: perfect or realistic (over the spec's)."),
    ] = None,
    courteous: Annotated[
        bool,
        typer.Option(
            "--courteous",
            help="Opposing drivers give way to a vehicle in the junction (not strict mode).",
        ),
    ] = False,
) -> None:
    """Run one seeded episode."""
    from leftturn.experiment.episode import run_episode

    resolved = _spec(spec, volume, noise)
    if out is not None:
        out = _out_dir("--out", out).resolve()
    if courteous:
        resolved = resolved.model_copy(
            update={"safety": resolved.safety.model_copy(update={"strict_opposing": False})}
        )
    result = run_episode(
        resolved,
        strategy=strategy,
        follower=follower,
        seed=seed,
        backend="traci" if traci else "libsumo",
        out_dir=out,
    )
    s = result.summary
    traffic = "controlled_turns" in s
    if as_json:
        typer.echo(json.dumps(s, default=str))
    elif traffic:
        typer.echo(
            f"{s['strategy']} in traffic at {s['volume_vphpl']:g} veh/h/lane opposing, "
            f"{s['approach_volume_vphpl']:g} approaching, CAV share "
            f"{s['traffic_cav_share']:g}, seed {s['seed']}: {s['vehicles']} vehicles, "
            f"{s['controlled_turns']} controlled turns, mean delay {s['mean_delay_s']:.1f} s "
            f"(p95 {s['p95_delay_s']:.1f} s), left turns {s['left_turn_throughput_vph']:.0f} "
            f"veh/h, abrupt brakes per 100 humans {s['abrupt_brakes_per_100_human']:.1f}, "
            f"rear-end conflicts {s['rear_end_conflicts']}, min PET {s['min_pet_s']:.2f} s, "
            f"collisions {s['collisions']}"
        )
        if out is not None:
            typer.echo(f"outputs in {out}")
    else:
        typer.echo(
            f"{s['strategy']} / {s['follower']} at {s['volume_vphpl']:g} veh/h/lane, "
            f"seed {s['seed']}: leader {s['leader_travel_time_s']:.1f} s, "
            f"follower {s['follower_travel_time_s']:.1f} s, "
            f"follower abrupt brakes {s['follower_abrupt_brakes']}, "
            f"collisions {s['collisions']}"
        )
        if s.get("pedestrians_seen"):
            typer.echo(
                f"people on foot: {s['pedestrians_seen']} seen, min PET to a person "
                f"{s['leader_min_pet_pedestrian_s']:.2f} s, hit {s['pedestrian_collisions']}, "
                f"forced to yield {s['pedestrian_forced_yields']}, time lost per person "
                f"{s['pedestrian_delay_s']:.1f} s"
            )
        if out is not None:
            typer.echo(f"outputs in {out}")
    if traffic and not s["completed"]:
        typer.echo(
            f"note: {s['vehicles_unfinished']} vehicles still on their way and "
            f"{s['vehicles_not_inserted']} never inserted at {s['sim_end_s']:.1f} s (measured "
            "as far as they came)",
            err=True,
        )
    elif not s["completed"]:
        typer.echo(
            f"warning: time limit reached at {s['sim_end_s']:.1f} s before both vehicles "
            "reached their target roads",
            err=True,
        )
    if not s["safety_ok"]:
        from leftturn.experiment.sweep import episode_status

        typer.secho(episode_status(s)[1] or "", fg="red", err=True, bold=True)
        raise typer.Exit(SAFETY_EXIT)


BRISK_VARIANT = "brisk inflow (T_max 7 s behind an aggressive follower)"


@app.command("reproduce")
def reproduce(
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results"),
    workers: Annotated[int | None, typer.Option(help="Worker processes.")] = None,
    seeds: Annotated[
        int, typer.Option(help="Seeds per cell, 1..N (the paper's 30 by default).")
    ] = 30,
    variant_seeds: Annotated[
        int,
        typer.Option(help="Seeds for the brisk-inflow variant (T_max 7 s); 0 skips it."),
    ] = 30,
    new_db: Annotated[bool, NewDbOpt] = False,
) -> None:
    """The paper's whole study: the default sweep into OUT/results.sqlite, the brisk-inflow
    variant of the CAV into OUT/variant-brisk-inflow.sqlite, then the report."""
    from leftturn.config import MAX_SEEDS, CAVSpec, ScenarioSpec, SweepSpec

    if not 1 <= seeds <= MAX_SEEDS:
        raise InputError(f"--seeds: must be in 1..{MAX_SEEDS} (got {seeds})")
    if not 0 <= variant_seeds <= MAX_SEEDS:
        raise InputError(f"--variant-seeds: must be in 0..{MAX_SEEDS} (got {variant_seeds})")
    if workers is not None and workers < 1:
        raise InputError(f"--workers: must be at least 1 (got {workers})")
    from leftturn.experiment.sweep import describe
    from leftturn.report.study import build_report
    from leftturn.store.sqlite import ResultsStore

    _out_dir("--out", out)
    db = out / "results.sqlite"
    variant_db = out / "variant-brisk-inflow.sqlite"
    _fresh_db(db, new_db)
    _fresh_db(variant_db, new_db and variant_seeds > 0)
    with ResultsStore(db) as store:
        rep = _sweep_with_progress(
            SweepSpec(seeds=tuple(range(1, seeds + 1))), store, workers, None
        )
        # This study's episodes only: the file may also hold other versions' or specs'.
        mine = store.episodes()
        mine = mine[mine["key"].isin(set(rep.keys))]
        traj = store.trajectories(mine["key"])
        _damage_check(store, strict=False)  # a resumed file's damaged records: named
        # An episode whose trajectory is damaged is left out whole, as in `report`.
        mine = mine[~mine["key"].isin(set(store.damaged))]
    typer.echo(describe(rep))
    variants = {}
    if variant_seeds:
        brisk = SweepSpec(
            seeds=tuple(range(1, variant_seeds + 1)),
            strategies=("situation-aware",),
            scenario=ScenarioSpec(cav=CAVSpec(aggressive_inflow_max_duration_s=7.0)),
        )
        with ResultsStore(variant_db) as store:
            vrep = _sweep_with_progress(brisk, store, workers, None)
            typer.echo(describe(vrep))
            v = store.episodes()
            _damage_check(store, strict=False)
            variants[BRISK_VARIANT] = v[v["key"].isin(set(vrep.keys))]
    episodes = mine
    with _written_whole(out / "report") as staging:
        build_report(episodes, traj, staging, variants)
    page = out / "report" / "index.html"
    typer.echo(f"results database: {db.resolve()}")
    typer.echo(f"report: {page.resolve()}")


def _only_strategies(parts: list, text: str) -> list:
    """The study's parts running only the strategies of ``--strategies`` ``text``."""
    import dataclasses

    from leftturn.config import parse_list
    from leftturn.registry import strategies as known

    names = parse_list("--strategies", text)
    for name in names:
        known.check(name, "--strategies")
    if len(set(names)) != len(names):
        raise InputError(f"--strategies: each strategy once (got {text!r})")
    return [
        dataclasses.replace(p, sweep=p.sweep.model_copy(update={"strategies": names}))
        for p in parts
    ]


@app.command("study")
def study(
    name: Annotated[
        str,
        typer.Argument(
            help="spectrum, impairments, cooperative, weather, junctions, penetration or "
            "pedestrians (and any a package adds)."
        ),
    ],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("studies"),
    seeds: Annotated[
        int | None, typer.Option(help="Seeds per cell, N of them (the study's small default).")
    ] = None,
    first_seed: Annotated[int, typer.Option(help="The first seed (then the next N-1).")] = 1,
    volumes: Annotated[
        str | None, typer.Option(help="e.g. 600,1000 (default: the study's).")
    ] = None,
    spec_file: Annotated[
        Path | None,
        typer.Option(
            "--spec", help="Scenario TOML (or a built-in: protected-permissive) to study."
        ),
    ] = None,
    workers: Annotated[int | None, typer.Option(help="Worker processes.")] = None,
    new_db: Annotated[bool, NewDbOpt] = False,
    net: Annotated[
        Path | None,
        typer.Option(
            help="A SUMO network (.net.xml): the junctions study runs on it (with --spec: "
            "that spec's every section but [network])."
        ),
    ] = None,
    noise: Annotated[
        str | None,
        typer.Option(help="Sensor and V2I noise preset: perfect or realistic (over the spec's)."),
    ] = None,
    strategies: Annotated[
        str | None,
        typer.Option(
            help="Only these strategies, e.g. situation-aware,base2 (default: the study's)."
        ),
    ] = None,
) -> None:
    """A study beyond the paper, run and reported: its sweeps into OUT/NAME.sqlite
    (resumable), its page at OUT/NAME/index.html. On the Table I intersection unless
    --spec names another; the junctions study on every left turn of --net."""
    from leftturn.config import parse_list
    from leftturn.experiment.sweep import describe
    from leftturn.registry import named_studies
    from leftturn.report.named import build_named_page
    from leftturn.store.sqlite import ResultsStore

    named_studies.check(name, "study")
    spec = named_studies.get(name)
    n = spec.seeds if seeds is None else seeds
    from leftturn.config import MAX_SEED, MAX_SEEDS

    if not 1 <= n <= MAX_SEEDS:
        raise InputError(f"--seeds: must be in 1..{MAX_SEEDS} (got {n})")

    if not 0 <= first_seed <= MAX_SEED - n + 1:
        raise InputError(f"--first-seed: must be in 0..{MAX_SEED - n + 1} (got {first_seed})")
    if workers is not None and workers < 1:
        raise InputError(f"--workers: must be at least 1 (got {workers})")
    vols = (
        spec.volumes_vphpl
        if volumes is None
        else tuple(_number("--volumes", x) for x in parse_list("--volumes", volumes))
    )
    from leftturn.config import volume_problem

    for v in vols:
        if (why := volume_problem(v)) is not None:
            raise InputError(f"--volumes: {why}")
    base = _spec(spec_file, None)
    if spec.needs_net:
        if net is None:
            raise InputError(f"--net: the {name} study runs on a network file (a .net.xml)")
        from leftturn.config import NetworkSpec

        if spec_file is not None and base.network != NetworkSpec():
            raise InputError(
                "--spec: with --net, the spec gives every section but [network] (the "
                f"network comes from --net); {spec_file} sets [network]"
            )
        base = _net_scenario(net, None if spec_file is None else base)
    elif net is not None:
        raise InputError(f"--net: the {name} study runs on its own scenario; drop --net")
    if noise is not None:
        from leftturn.config import with_noise

        base = with_noise(base, noise)
    parts = spec.parts(tuple(range(first_seed, first_seed + n)), vols, base)
    if strategies is not None:
        parts = _only_strategies(parts, strategies)
    _out_dir("--out", out)
    db = out / f"{name}.sqlite"
    _fresh_db(db, new_db)
    done = []
    with ResultsStore(db) as store:
        from leftturn.experiment.sweep import other_code_note

        for part in parts:
            stale = other_code_note(part.sweep, store)
            if stale is not None:
                _notes(f"{part.title}: {stale}")
            rep = _sweep_with_progress(part.sweep, store, workers, None)
            typer.echo(f"{part.title}: {describe(rep)}")
            mine = store.episodes()
            done.append((part, mine[mine["key"].isin(set(rep.keys))]))
        _damage_check(store, strict=False)  # a resumed file's damaged records: named
    label = "the paper's Table I intersection" if spec_file is None else str(spec_file)
    if net is not None:
        label = str(net) if spec_file is None else f"{net} with {spec_file}"
    if noise is not None:
        label += f", {noise} sensors"
    with _written_whole(out / name) as staging:
        build_named_page(spec, done, staging, label)
    page = out / name / "index.html"
    typer.echo(f"results database: {db.resolve()}")
    typer.echo(f"report: {page.resolve()}")


@app.command("sweep")
def sweep(
    spec: Annotated[Path | None, typer.Argument(help="Sweep TOML (default: the paper's).")] = None,
    db: Annotated[Path, typer.Option(help="Results database (SQLite).")] = Path("results.sqlite"),
    volumes: Annotated[str | None, typer.Option(help="e.g. 600,800")] = None,
    seeds: Annotated[str | None, typer.Option(help="e.g. 1-5 or 1,2,7")] = None,
    strategies: Annotated[str | None, typer.Option(help="e.g. base1,situation-aware")] = None,
    followers: Annotated[str | None, typer.Option(help="e.g. aggressive,normal")] = None,
    workers: Annotated[
        int | None, typer.Option(help="Worker processes (default: all cores).")
    ] = None,
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address.")] = None,
    new_db: Annotated[bool, NewDbOpt] = False,
    **dimensions: str | None,
) -> None:
    """Run volumes x dimensions x seeds x strategies x followers into a results database
    (resumable; sweeps running at once on one database share its episodes). Every
    registered sweep dimension has its flag (plug-ins' too)."""
    from leftturn.config import load_sweep, parse_list, parse_seeds
    from leftturn.experiment.sweep import describe
    from leftturn.store.sqlite import ResultsStore

    overrides = {
        "volumes_vphpl": None
        if volumes is None
        else tuple(_number("--volumes", x) for x in parse_list("--volumes", volumes)),
        "seeds": None if seeds is None else parse_seeds(seeds),
        "strategies": None if strategies is None else parse_list("--strategies", strategies),
        "followers": None if followers is None else parse_list("--followers", followers),
        **_dimension_flags(
            **{_DIMENSION_PARAMS[param]: text for param, text in dimensions.items()}
        ),
    }
    if workers is not None and workers < 1:
        raise InputError(f"--workers: must be at least 1 (got {workers})")
    resolved = load_sweep(spec, overrides, notes=_notes)
    from leftturn.experiment.sweep import preflight

    preflight(resolved)  # a network that cannot carry the study: before a database is made
    if scheduler is not None:  # refuse a bad address before a database is made
        from leftturn.experiment.sweep import connect_scheduler

        connect_scheduler(scheduler).close()
    _fresh_db(db, new_db)
    with ResultsStore(db) as store:
        from leftturn.experiment.sweep import other_code_note

        stale = other_code_note(resolved, store)
        if stale is not None:
            _notes(stale)
        report = _sweep_with_progress(resolved, store, workers, scheduler)
    typer.echo(describe(report))
    typer.echo(f"results in {db.resolve()}")
    from leftturn.experiment.sweep import failure_lines

    for line in failure_lines(report):
        typer.secho(line, fg="red", err=True)
    if report.unsafe:
        raise typer.Exit(SAFETY_EXIT)


def _sweep_with_progress(spec, store, workers: int | None, scheduler: str | None):
    """Run a sweep behind a Rich progress bar (counts and ETA)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from leftturn.experiment.sweep import run_sweep

    columns = (
        *Progress.get_default_columns()[:1],
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns) as bar:
        task = bar.add_task("episodes", total=None)
        return run_sweep(
            spec,
            store,
            workers=workers,
            scheduler=scheduler,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )


_FIXED_SWEEP = inspect.signature(sweep, eval_str=True)
# Typer reads the command's parameters from here: the fixed ones until main() adds a
# flag per sweep dimension (no **dimensions for Typer to read as an option of its own).
sweep.__signature__ = _FIXED_SWEEP.replace(  # type: ignore[attr-defined]
    parameters=[
        p for p in _FIXED_SWEEP.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD
    ]
)
_DIMENSION_PARAMS: dict[str, str] = {}
"""``sweep``'s keyword for each dimension flag -> the dimension's registry name."""


def _add_dimension_flags() -> None:
    """Give ``sweep`` one flag per registered sweep dimension, from the registry (the
    dimension's ``flag`` and ``help``): a plug-in's dimension gets its flag like a
    built-in. A flag already taken is left out, with a warning; the dimension still works
    from a sweep TOML."""
    from leftturn.registry import sweep_dimensions

    if _DIMENSION_PARAMS:
        return  # added already (main() runs once a process; a test may call it again)
    params = list(sweep.__signature__.parameters.values())
    taken = {"--spec", "--help"} | {"--" + p.name.replace("_", "-") for p in params}
    for name in sweep_dimensions.names():
        dim = sweep_dimensions.get(name)  # one that does not load: a one-line error
        if not str(getattr(dim, "flag", "")).startswith("--") or dim.flag in taken:
            _notes(
                f"sweep dimension {name!r}: flag {dim.flag!r} is taken or no --flag; use it "
                "from a sweep TOML"
            )
            continue
        taken.add(dim.flag)
        param = f"dimension_{len(_DIMENSION_PARAMS)}"
        _DIMENSION_PARAMS[param] = name
        option = typer.Option(dim.flag, help=dim.help or f"Values of the {name} dimension.")
        params.append(
            inspect.Parameter(
                param,
                inspect.Parameter.KEYWORD_ONLY,
                default=None,
                annotation=Annotated[str | None, option],
            )
        )
    sweep.__signature__ = sweep.__signature__.replace(parameters=params)  # type: ignore[attr-defined]


def _dimension_flags(**given: str | None) -> dict[str, tuple | None]:
    """Sweep dimensions from their flags: comma-separated values, by the dimension's
    kind."""
    from leftturn.config import parse_list
    from leftturn.registry import sweep_dimensions

    out: dict[str, tuple | None] = {}
    for name, text in given.items():
        if text is None:
            continue
        dim = sweep_dimensions.get(name)
        items = parse_list(dim.flag, text)
        out[name] = tuple(_number(dim.flag, x) for x in items) if dim.kind is float else items
    return out


def _number(flag: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{flag}: {text!r} is not a number") from None


StudyOpt = Annotated[
    str | None,
    typer.Option("--study", help="The study to use when the database holds several."),
]


def _one_study(episodes, db: Path, study: str | None):
    """The episodes of one study (one scenario up to volume, one leftturn, one SUMO):
    paired statistics over seeds must never pool different ones."""
    from leftturn.report.study import studies

    table = studies(episodes)
    if study is not None:
        if study not in set(table["study_id"]):
            raise InputError(
                f"--study: unknown {study!r}; the database holds {', '.join(table['study_id'])}"
            )
        return episodes[episodes["study_id"] == study]
    if len(table) > 1:
        listing = "; ".join(
            f"{r.study_id} ({r.episodes} episodes, leftturn {r.leftturn_version}, "
            f"SUMO {r.sumo_version}, volumes {r.volumes})"
            for r in table.itertuples()
        )
        raise InputError(
            f"--db {db}: holds {len(table)} studies that must not be pooled; pick one with "
            f"--study: {listing}"
        )
    return episodes


@app.command("export")
def export(
    db: Annotated[Path, typer.Option(help="Results database.")],
    to: Annotated[Path, typer.Option(help="runs.parquet or runs.csv")],
    strict: StrictOpt = False,
) -> None:
    """One row per episode, with the field names of `run --json` and each episode's
    provenance (leftturn_version, sumo_version, scenario_hash, sweep_id, study_id), and on
    a network file the movement (net_file, net_file_sha256, approach_edge, turn_edge,
    opposing_edge). The database is opened read-only."""
    from leftturn.store.sqlite import ResultsStore

    if to.suffix not in (".parquet", ".csv"):
        raise InputError(f"--to: must end in .parquet or .csv (got {to.name!r})")
    if to.is_dir():
        raise InputError(f"--to {to}: is a folder; name a file in it")
    if not to.parent.is_dir():
        raise InputError(f"--to {to}: folder {to.parent} does not exist")
    with ResultsStore(db, read_only=True) as store:
        frame = store.episodes()
        _damage_check(store, strict)
    if to.suffix == ".parquet":
        _atomic_write(to, lambda tmp: frame.to_parquet(tmp, index=False))
    else:
        _atomic_write(to, lambda tmp: frame.to_csv(tmp, index=False))
    typer.echo(f"{len(frame)} episodes written to {to}")


def _damage_check(store, strict: bool) -> None:
    """Damaged episode records (failed checksum, undecodable data, lost records): refused
    with --strict, else left out, counted and named on stderr."""
    if not store.damaged:
        return
    names = ", ".join(f"{k[:12]} ({why})" for k, why in list(store.damaged.items())[:5])
    more = f" and {len(store.damaged) - 5} more" if len(store.damaged) > 5 else ""
    text = f"--db {store.path}: {len(store.damaged)} damaged episode records: {names}{more}"
    if strict:
        raise InputError(text)
    _notes(f"{text}; left out (--strict refuses the file)")


def _atomic_write(path: Path, write) -> None:
    """Write through a temporary file in the same folder, renamed into place: a failure
    (a full disk) leaves neither a partial file nor the temporary behind."""
    import tempfile

    try:
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    except OSError as err:  # a folder nothing may be written in (/proc, read-only)
        raise InputError(f"--to {path}: cannot write there ({err.strerror or err})") from None
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        tmp.replace(path)
    except OSError as err:
        raise InputError(f"--to {path}: cannot write ({err.strerror or err})") from None
    finally:
        tmp.unlink(missing_ok=True)


@app.command("report")
def report(
    db: Annotated[Path, typer.Option(help="Results database.")] = Path("results.sqlite"),
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("report"),
    study: StudyOpt = None,
    strict: StrictOpt = False,
) -> None:
    """Write an HTML page with the paper's Figs. 7-9 and its headline table beside ours.
    The database is opened read-only; one study is reported at a time."""
    from leftturn.report.study import build_report
    from leftturn.store.sqlite import ResultsStore

    with ResultsStore(db, read_only=True) as store:
        episodes = store.episodes()
        if episodes.empty and not store.damaged:
            raise InputError(f"--db {db}: no episodes yet (run `leftturn sweep` first)")
        episodes = _one_study(episodes, db, study) if not episodes.empty else episodes
        traj = store.trajectories(list(episodes.get("key", ())))
        _damage_check(store, strict)
        # An episode whose trajectory is damaged is left out whole.
        if not episodes.empty:
            episodes = episodes[~episodes["key"].isin(set(store.damaged))]
        if episodes.empty:
            raise InputError(f"--db {db}: no undamaged episodes to report")
        if not traj.empty:
            traj = traj[traj["key"].isin(set(episodes["key"]))]
    _out_dir("--out", out)
    with _written_whole(out) as staging:
        build_report(episodes, traj, staging)
    page = out / "index.html"
    typer.echo(f"report written to {page.resolve()}")


@app.command("bench")
def bench(
    volumes: Annotated[str, typer.Option(help="Volumes, veh/h/lane.")] = "600,1000",
    seeds: Annotated[str, typer.Option(help="Seeds.")] = "1-2",
    strategies: Annotated[str, typer.Option(help="Strategies.")] = "base1,base2,situation-aware",
    parallel: Annotated[
        int, typer.Option(help="Also time N worker processes and a local Dask cluster.")
    ] = 0,
    history: Annotated[
        Path | None, typer.Option(help="Append this run to a CSV (e.g. benchmarks/history.csv).")
    ] = None,
    against: Annotated[
        Path | None,
        typer.Option(help="Another leftturn checkout: measure its code too, side by side."),
    ] = None,
) -> None:
    """Time the stack against bare sumo, the CAV's decisions, libsumo against TraCI, and
    peak memory (ratios measured in this one run, on this machine)."""
    from leftturn.config import load_sweep, parse_list, parse_seeds
    from leftturn.experiment.bench import append_history, format_rows, measure, measure_elsewhere

    spec = load_sweep(
        None,
        {
            "volumes_vphpl": tuple(
                _number("--volumes", x) for x in parse_list("--volumes", volumes)
            ),
            "seeds": parse_seeds(seeds),
            "strategies": parse_list("--strategies", strategies),
        },
    )
    if parallel < 0 or parallel == 1 or parallel > 256:
        raise InputError(f"--parallel: must be 0 (off) or 2..256 workers (got {parallel})")
    args = {
        "volumes": list(spec.volumes_vphpl),
        "seeds": list(spec.seeds),
        "strategies": list(spec.strategies),
        "parallel": parallel,
    }

    def say(text: str) -> None:
        typer.echo(f"bench: {text}", err=True)  # stdout holds only the table

    before, their = (
        measure_elsewhere(against.resolve(), args, progress=say)
        if against is not None
        else (None, "")
    )
    rows = measure(spec.volumes_vphpl, spec.seeds, spec.strategies, parallel=parallel, progress=say)
    typer.echo(format_rows(rows, before))
    if history is not None:
        append_history(rows, history)
        if before is not None:
            append_history(before, history, label="before", version=their)
        typer.echo(f"history appended to {history}")


# Failures of the machine rather than of the code: a full disk, a read-only or forbidden path.
_ENVIRONMENT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM}


SAFETY_EXIT = 1
"""The exit code of a run, or a sweep, with an episode that broke the safety invariant
(2 is bad input; a sweep still ran and stored every episode)."""

MAX_ERROR_CHARS = 400
"""An error line is cut to this length (a bad value may be a megabyte)."""


def _one_line(text: str) -> str:
    text = " ".join(text.split())
    return text if len(text) <= MAX_ERROR_CHARS else f"{text[: MAX_ERROR_CHARS - 3]}..."


INTERRUPTED = 130
"""The exit code after Ctrl-C or SIGTERM (128 + SIGINT, the shell's convention)."""


def main() -> None:
    # Typer's own (vendored click) exceptions: a usage error is one line here, not a box.
    from typer._click.exceptions import NoArgsIsHelpError, UsageError

    try:
        if sys.argv[1:2] == ["sweep"]:  # only then: a plug-in module is imported for it
            _add_dimension_flags()
        with _terminate_as_interrupt():
            code = app(standalone_mode=False)
    except NoArgsIsHelpError as err:
        err.show()
        sys.exit(err.exit_code)
    except UsageError as err:
        cmd = err.ctx.command_path if err.ctx is not None else "leftturn"
        print(f"error: {_one_line(err.format_message())} (see {cmd} --help)", file=sys.stderr)
        sys.exit(2)
    except InputError as err:
        print(f"error: {_one_line(str(err))}", file=sys.stderr)
        sys.exit(2)
    except OSError as err:
        if err.errno not in _ENVIRONMENT_ERRNOS:
            raise
        where = f" ({err.filename})" if err.filename else ""
        print(f"error: {err.strerror}{where}", file=sys.stderr)
        sys.exit(2)
    if code == INTERRUPTED:
        # Typer turns Ctrl-C into a silent exit 130: say what was kept.
        print(
            "interrupted: episodes that finished are kept in the database (a sweep resumes "
            "where it stopped)",
            file=sys.stderr,
        )
    sys.exit(code if isinstance(code, int) else 0)


REPORT_MANIFEST = ".leftturn-report"
"""The names of the files a report wrote into its folder (one per line)."""


@contextlib.contextmanager
def _written_whole(out: Path):
    """A report folder written whole: the report goes into a fresh folder beside ``out``
    and is renamed into place, so a failure (a full disk) or a kill leaves the old report
    as it was, never a mix of old and new files or a truncated figure. A folder that holds
    more than an earlier report's files (the user's own) is not swapped: the new files
    are moved in one by one, each whole, the page last; nothing else in it is touched."""
    import shutil
    import tempfile

    parent = out.parent
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=parent))
    except OSError as err:
        raise InputError(f"--out {out}: cannot write there ({err.strerror or err})") from None
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # a folder like any other the user makes, not mkdtemp's 0700
    try:
        yield tmp
        names = sorted(p.name for p in tmp.iterdir())
        (tmp / REPORT_MANIFEST).write_text("\n".join(names) + "\n")
        ours = _report_files(out)
        if not out.exists() or (ours is not None and set(os.listdir(out)) <= ours):
            old = parent / f".{out.name}.old-{os.getpid()}"
            if out.exists():
                out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            out.mkdir(exist_ok=True)
            page = [n for n in names if n == "index.html"]
            for name in [n for n in names if n != "index.html"] + page + [REPORT_MANIFEST]:
                os.replace(tmp / name, out / name)
    except OSError as err:
        raise InputError(f"--out {out}: cannot write the report ({err.strerror or err})") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _report_files(folder: Path) -> set[str] | None:
    """What an earlier report wrote into ``folder`` (its manifest among them), or None
    when it has no manifest."""
    try:
        names = (folder / REPORT_MANIFEST).read_text().split()
    except OSError:
        return None
    return {*names, REPORT_MANIFEST}


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM (a scheduler's kill, ``timeout``) as Ctrl-C: the same clean-up runs (temp
    folders removed, claims released, the database closed)."""

    def raise_interrupt(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, raise_interrupt)
    except ValueError:  # not the main thread: leave the signal alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    main()
