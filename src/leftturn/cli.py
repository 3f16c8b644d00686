"""The ``leftturn`` command line."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from leftturn.errors import InputError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Situation-aware left-turning CAV on SUMO: scenarios, episodes, studies.",
)
scenario_app = typer.Typer(no_args_is_help=True, help="Build and inspect scenarios.")
app.add_typer(scenario_app, name="scenario")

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
    from leftturn.config import scenario_to_toml
    from leftturn.experiment.rng import EpisodeRandom
    from leftturn.scenario.build import build_scenario

    resolved = _spec(spec, volume)
    files = build_scenario(resolved, out, seed, EpisodeRandom.from_seed(seed).traffic)
    (out / "scenario.toml").write_text(scenario_to_toml(resolved))
    typer.echo(f"wrote {files.sumocfg} (open with: sumo-gui -c {files.sumocfg})")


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
    if as_json:
        typer.echo(json.dumps(s, default=str))
    else:
        typer.echo(
            f"{s['strategy']} / {s['follower']} at {s['volume_vphpl']:g} veh/h/lane, "
            f"seed {s['seed']}: leader {s['leader_travel_time_s']:.1f} s, "
            f"follower {s['follower_travel_time_s']:.1f} s, "
            f"follower abrupt brakes {s['follower_abrupt_brakes']}, "
            f"collisions {s['collisions']}"
        )
        if out is not None:
            typer.echo(f"outputs in {out}")
    if not s["completed"]:
        typer.echo(
            f"warning: time limit reached at {s['sim_end_s']:.1f} s before both vehicles "
            "reached their target roads",
            err=True,
        )
    if not s["safety_ok"]:
        typer.secho(
            f"SAFETY FAILURE: {s['safety_violation']}",
            fg="red",
            err=True,
            bold=True,
        )
        raise typer.Exit(1)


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
) -> None:
    """The paper's whole study: the default sweep into OUT/results.sqlite, the brisk-inflow
    variant of the CAV into OUT/variant-brisk-inflow.sqlite, then the report."""
    from leftturn.config import CAVSpec, ScenarioSpec, SweepSpec

    if not 1 <= seeds <= 100_000:
        raise InputError(f"--seeds: must be in 1..100000 (got {seeds})")
    if not 0 <= variant_seeds <= 100_000:
        raise InputError(f"--variant-seeds: must be in 0..100000 (got {variant_seeds})")
    from leftturn.experiment.sweep import describe
    from leftturn.report.study import build_report
    from leftturn.store.sqlite import ResultsStore

    out.mkdir(parents=True, exist_ok=True)
    db = out / "results.sqlite"
    with ResultsStore(db) as store:
        rep = _sweep_with_progress(
            SweepSpec(seeds=tuple(range(1, seeds + 1))), store, workers, None
        )
        episodes = store.episodes()
        traj = store.trajectories()
    typer.echo(describe(rep))
    variants = {}
    if variant_seeds:
        brisk = SweepSpec(
            seeds=tuple(range(1, variant_seeds + 1)),
            strategies=("situation-aware",),
            scenario=ScenarioSpec(cav=CAVSpec(aggressive_inflow_max_duration_s=7.0)),
        )
        with ResultsStore(out / "variant-brisk-inflow.sqlite") as store:
            typer.echo(describe(_sweep_with_progress(brisk, store, workers, None)))
            variants[BRISK_VARIANT] = store.episodes()
    page = build_report(episodes, traj, out / "report", variants)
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
) -> None:
    """Run volumes x seeds x strategies x followers into a results database (resumable)."""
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
    }
    if workers is not None and workers < 1:
        raise InputError(f"--workers: must be at least 1 (got {workers})")
    resolved = load_sweep(spec, overrides)
    with ResultsStore(db) as store:
        report = _sweep_with_progress(resolved, store, workers, scheduler)
    typer.echo(describe(report))
    typer.echo(f"results in {db.resolve()}")
    if report.failed:
        typer.secho(
            f"{report.failed} episodes FAILED (safety or time limit): see the database",
            fg="red",
            err=True,
        )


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


def _number(flag: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{flag}: {text!r} is not a number") from None


@app.command("export")
def export(
    db: Annotated[Path, typer.Option(help="Results database.")],
    to: Annotated[Path, typer.Option(help="runs.parquet or runs.csv")],
) -> None:
    """One row per episode, with the field names of `run --json`."""
    from leftturn.store.sqlite import ResultsStore

    if to.suffix not in (".parquet", ".csv"):
        raise InputError(f"--to: must end in .parquet or .csv (got {to.name!r})")
    with ResultsStore(db, create=False) as store:
        frame = store.episodes()
    if to.suffix == ".parquet":
        frame.to_parquet(to, index=False)
    else:
        frame.to_csv(to, index=False)
    typer.echo(f"{len(frame)} episodes written to {to}")


@app.command("report")
def report(
    db: Annotated[Path, typer.Option(help="Results database.")] = Path("results.sqlite"),
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("report"),
) -> None:
    """Write an HTML page with the paper's Figs. 7-9 and its headline table beside ours."""
    from leftturn.report.study import build_report
    from leftturn.store.sqlite import ResultsStore

    with ResultsStore(db, create=False) as store:
        episodes = store.episodes()
        if episodes.empty:
            raise InputError(f"--db {db}: no episodes yet (run `leftturn sweep` first)")
        traj = store.trajectories()
    page = build_report(episodes, traj, out)
    typer.echo(f"report written to {page.resolve()}")


@app.command("bench")
def bench(
    volumes: Annotated[str, typer.Option(help="Volumes, veh/h/lane.")] = "600,1000",
    seeds: Annotated[str, typer.Option(help="Seeds.")] = "1-2",
    strategies: Annotated[str, typer.Option(help="Strategies.")] = "base1,base2,situation-aware",
) -> None:
    """Time the stack against bare sumo, libsumo against TraCI, and the CAV's decisions."""
    from leftturn.config import load_sweep, parse_list, parse_seeds
    from leftturn.experiment.bench import format_rows, run_bench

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
    typer.echo(format_rows(run_bench(spec)))


def main() -> None:
    try:
        app()
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
