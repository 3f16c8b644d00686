"""The report page of a named study (``leftturn study NAME``): each metric against the
study's dimension, per strategy, with 95% intervals over seeds; safety from the recorded
truth; and each study's own figures (the level estimate against the true level, the safe
operating region of each impairment)."""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from leftturn.report.study import COLORS, _plt

ACCURATE = 0.9
"""The classification accuracy an operating region asks for."""


def derived_columns(episodes: pd.DataFrame) -> pd.DataFrame:
    """The columns the pages compute: ``safe`` (1 when the episode kept the safety
    envelope) and ``intent_correct`` (the CAV's class at the turn against the follower's
    true class: level >= 0.5 is aggressive; NaN where either is missing)."""
    out = episodes.copy()
    out["safe"] = out["safety_ok"].astype(float) if "safety_ok" in out else np.nan
    if "leader_intent_aggressive" in out and "follower_aggressiveness" in out:
        said = pd.to_numeric(out["leader_intent_aggressive"], errors="coerce")
        truth = pd.to_numeric(out["follower_aggressiveness"], errors="coerce") >= 0.5
        correct = (said == truth.astype(float)).astype(float)
        correct[said.isna() | out["follower_aggressiveness"].isna()] = np.nan
        out["intent_correct"] = correct
    return out


def mean_ci(values: np.ndarray, resamples: int = 2000) -> tuple[float, float, float, int]:
    """(mean, lower, upper, n) with a 95% interval over the finite values: Wilson's for a
    share (every value 0 or 1), else the percentile bootstrap of the mean (waiting times
    are skewed: a normal interval would reach below zero)."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return math.nan, math.nan, math.nan, 0
    m = float(v.mean())
    n = v.size
    if np.all((v == 0.0) | (v == 1.0)):
        z = 1.96
        centre = (m + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(m * (1 - m) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return m, centre - half, centre + half, int(n)
    if n < 2:
        return m, math.nan, math.nan, int(n)
    rng = np.random.default_rng(0)  # the page is the same every time it is built
    means = v[rng.integers(0, n, size=(resamples, n))].mean(axis=1)
    lo, hi = np.quantile(means, [0.025, 0.975])
    return m, float(lo), float(hi), int(n)


def cell_table(episodes: pd.DataFrame, x: str, metrics: list[str]) -> pd.DataFrame:
    """One row per (strategy, follower, volume, x): n, and mean with its 95% interval of
    each metric (volumes are never pooled)."""
    rows = []
    keys = ["strategy", "follower", "volume_vphpl"] + ([x] if x != "volume_vphpl" else [])
    for key, g in episodes.groupby(keys, observed=True, sort=True):
        strategy, follower, volume = key[:3]
        xv = key[3] if len(key) > 3 else volume
        row: dict[str, Any] = {
            "strategy": strategy,
            "follower": follower,
            "volume_vphpl": volume,
            x: xv,
            "n": len(g),
        }
        for col in metrics:
            if col not in g:
                continue
            m, lo, hi, _ = mean_ci(pd.to_numeric(g[col], errors="coerce").to_numpy(float))
            row[col] = m
            row[f"{col}_lo"], row[f"{col}_hi"] = lo, hi
        rows.append(row)
    return pd.DataFrame(rows)


def fig_metrics(
    cells: pd.DataFrame,
    x: str,
    x_label: str,
    metrics,
    title: str,
    path: Path,
    order: list[str] | None = None,
):
    """Each metric against ``x``, one line per strategy (and follower); ``order``: the
    positions of named values of x."""
    plt = _plt()
    cells = cells.copy()
    if order is not None:
        cells["_pos"] = [order.index(v) for v in cells[x]]
        x_plot = "_pos"
    else:
        x_plot = x
    shown = [(c, label) for c, label in metrics if c in cells]
    cols = 2
    rows = max(1, math.ceil(len(shown) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(10, 3.4 * rows), squeeze=False)
    for ax, (col, label) in zip(axes.flat, shown, strict=False):
        volumes = sorted(cells["volume_vphpl"].unique())
        styles = ["-", "--", ":", "-."]
        for (strategy, follower, volume), g in cells.groupby(
            ["strategy", "follower", "volume_vphpl"]
        ):
            g = g.sort_values(x_plot)
            name = strategy if cells["follower"].nunique() == 1 else f"{strategy} / {follower}"
            if len(volumes) > 1:
                name += f" @ {volume:g}"
            k = volumes.index(volume) + (2 if follower == "normal" else 0)
            line = styles[k % len(styles)]
            ax.errorbar(
                g[x_plot],
                g[col],
                # Rounding can put an interval's end a hair inside its mean.
                yerr=[
                    (g[col] - g[f"{col}_lo"]).clip(lower=0.0).fillna(0.0),
                    (g[f"{col}_hi"] - g[col]).clip(lower=0.0).fillna(0.0),
                ],
                label=name,
                color=COLORS.get(strategy),
                ls=line,
                marker="o",
                capsize=3,
            )
        if order is not None:
            ax.set_xticks(range(len(order)), order)
        ax.set_xlabel(x_label)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(shown) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def level_tracking(episodes: pd.DataFrame) -> tuple[float, float, int]:
    """(Spearman rank correlation, its p-value, n) of the CAV's level estimate at the
    turn against the follower's true level."""
    from scipy import stats

    sa = episodes[episodes["strategy"] == "situation-aware"]
    both = sa[["follower_aggressiveness", "leader_intent_level"]].apply(
        pd.to_numeric, errors="coerce"
    )
    both = both.dropna()
    if len(both) < 3 or both["follower_aggressiveness"].nunique() < 2:
        return math.nan, math.nan, len(both)
    r = stats.spearmanr(both["follower_aggressiveness"], both["leader_intent_level"])
    return float(r.statistic), float(r.pvalue), len(both)


def fig_level(episodes: pd.DataFrame, path: Path) -> Path:
    plt = _plt()
    sa = episodes[episodes["strategy"] == "situation-aware"]
    fig, ax = plt.subplots(figsize=(5, 4.4))
    rng = np.random.default_rng(0)  # jitter only, for the eye
    true = sa["follower_aggressiveness"].to_numpy(float)
    ax.scatter(true + rng.uniform(-0.02, 0.02, true.size), sa["leader_intent_level"], s=14,
               color=COLORS["situation-aware"], alpha=0.7, label="episodes")  # fmt: skip
    ax.plot([0, 1], [0, 1], color="black", lw=0.8, label="estimate = truth")
    ax.set_xlabel("true aggressiveness level")
    ax.set_ylabel("CAV's estimate at the turn (leader_intent_level)")
    rho, _, n = level_tracking(episodes)
    ax.set_title(f"Level estimate: Spearman {rho:.2f} over {n} episodes", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def safety_rows(episodes: pd.DataFrame, x: str) -> pd.DataFrame:
    """Per x value: episodes, failed (safety or time limit), collisions, forced yields,
    smallest PET and the share within the safety envelope."""
    rows = []
    # The pair's columns, or those of [traffic] (every controlled turn of the approach).
    yields = "opposing_forced_yields" if "opposing_forced_yields" in episodes else "forced_yields"
    pet = "leader_min_pet_s" if "leader_min_pet_s" in episodes else "min_pet_s"
    for xv, g in episodes.groupby(x, observed=True, sort=True):
        row = {
            x: xv,
            "episodes": len(g),
            "not ok": int((g["status"] != "ok").sum()),
            "collisions": int(pd.to_numeric(g["collisions"], errors="coerce").sum()),
            "forced yields": int(pd.to_numeric(g[yields], errors="coerce").sum()),
            "min PET (s)": float(pd.to_numeric(g[pet], errors="coerce").min()),
            "safe share": float(g["safe"].mean()),
        }
        people = {
            k: pd.to_numeric(g[k], errors="coerce")
            for k in (
                "pedestrians_seen",
                "pedestrian_collisions",
                "pedestrian_forced_yields",
                "leader_min_pet_pedestrian_s",
            )
            if k in g
        }
        if len(people) == 4 and people["pedestrians_seen"].sum():
            # People on the crosswalks, from the recorded bodies too.
            row["people hit"] = int(people["pedestrian_collisions"].sum())
            row["people forced to yield"] = int(people["pedestrian_forced_yields"].sum())
            row["min PET to people (s)"] = float(people["leader_min_pet_pedestrian_s"].min())
        if "controlled_turns" in g:
            row["controlled turns"] = int(pd.to_numeric(g["controlled_turns"]).sum())
            row["controlled collisions"] = int(
                pd.to_numeric(g["controlled_collisions"], errors="coerce").sum()
            )
        rows.append(row)
    return pd.DataFrame(rows)


def safe_region(safety: pd.DataFrame, x: str, broken: str = "broke the envelope") -> str:
    """The values of x, from the smallest up, over which every episode was safe (for
    named values, such as weather presets: those in which every episode was). ``safety``
    has x and ``safe share``; ``broken`` says what the first value past the region did."""
    if not pd.api.types.is_numeric_dtype(safety[x]):
        pairs = zip(safety[x], safety["safe share"], strict=True)
        safe = [str(v) for v, share in pairs if share >= 1.0]
        return "safe in: " + (", ".join(safe) if safe else "none")
    ok = []
    pairs = safety.sort_values(x)[[x, "safe share"]].itertuples(index=False, name=None)
    for value, share in pairs:
        if share < 1.0:
            break
        ok.append(value)
    if not ok:
        return "none of the values swept"
    if len(ok) == len(safety):
        return f"every value swept (up to {ok[-1]:g})"
    return f"up to {ok[-1]:g} (the next value swept {broken})"


def part_comparison(
    parts: list[tuple[Any, pd.DataFrame]], reference: str = "sumo"
) -> tuple[pd.DataFrame, str]:
    """Per part, each strategy's mean leader travel time over its completed episodes (s),
    how many of its episodes completed, and its time-outs where ``reference`` (SUMO's own
    driver) completed the same volume and seed; and a sentence: on how many parts the
    situation-aware CAV's mean is at or below base #2's (parts where both completed)."""
    rows, at_or_below, both = [], 0, 0
    for part, episodes in parts:
        row: dict[str, Any] = {"part": part.title}
        done = episodes[pd.to_numeric(episodes["completed"], errors="coerce").fillna(0) > 0]
        ref = set(
            zip(
                done.loc[done["strategy"] == reference, "volume_vphpl"],
                done.loc[done["strategy"] == reference, "seed"],
                strict=True,
            )
        )
        means = {}
        for strategy in part.sweep.strategies:
            mine = episodes[episodes["strategy"] == strategy]
            fin = done[done["strategy"] == strategy]
            tt = pd.to_numeric(fin["leader_travel_time_s"], errors="coerce").dropna()
            means[strategy] = float(tt.mean()) if len(tt) else math.nan
            row[f"{strategy} leader travel (s)"] = round(means[strategy], 2)
            row[f"{strategy} completed"] = f"{len(fin)} / {len(mine)}"
            if strategy != reference and ref:
                missed = set(zip(mine["volume_vphpl"], mine["seed"], strict=True)) - set(
                    zip(fin["volume_vphpl"], fin["seed"], strict=True)
                )
                row[f"{strategy} time-outs where {reference} completes"] = len(missed & ref)
        cav, b2 = means.get("situation-aware", math.nan), means.get("base2", math.nan)
        if not (math.isnan(cav) or math.isnan(b2)):
            both += 1
            at_or_below += cav <= b2 + 1e-9
        rows.append(row)
    sentence = (
        f"The situation-aware CAV's mean leader travel time is at or below base #2's on "
        f"{at_or_below} of {both} movements where both completed."
        if both
        else ""
    )
    return pd.DataFrame(rows), sentence


def build_named_page(
    study: Any,
    parts: list[tuple[Any, pd.DataFrame]],
    out: Path,
    scenario: str = "the paper's Table I intersection",
) -> Path:
    """Write ``index.html``, its figures and ``cells.csv`` for ``study`` (a
    :class:`~leftturn.experiment.studies.NamedStudy`); ``parts``: each part with its
    episodes."""
    out.mkdir(parents=True, exist_ok=True)
    e = html.escape
    sections = []
    frames = []
    total = failed = collisions = 0
    for k, (part, episodes) in enumerate(parts):
        episodes = derived_columns(episodes)
        values = next(iter(part.sweep.dimensions.values()), ())
        order = None
        if values and isinstance(values[0], str):
            # Named values (weather presets) in the order the study gives them.
            order = list(values)
            episodes[part.x] = pd.Categorical(episodes[part.x], categories=order)
        total += len(episodes)
        failed += int((episodes["status"] != "ok").sum())
        collisions += int(pd.to_numeric(episodes["collisions"], errors="coerce").sum())
        metrics = [c for c, _ in study.metrics]
        cells = cell_table(episodes, part.x, metrics)
        frames.append(cells.assign(part=part.title))
        fig = fig_metrics(
            cells,
            part.x,
            part.x_label,
            study.metrics,
            part.title,
            out / f"part{k}_metrics.png",
            order,
        )
        safety = safety_rows(episodes, part.x)
        body = [f"<h2>{e(part.title)}</h2>"]
        if part.x == "follower_aggressiveness" and "leader_intent_level" in episodes:
            rho, p, n = level_tracking(episodes)
            lvl = fig_level(episodes, out / f"part{k}_level.png")
            body.append(
                f"<p>The CAV's level estimate against the true level: Spearman rank "
                f"correlation <b>{rho:.2f}</b> (p = {p:.2g}, {n} episodes).</p>"
                f'<img src="{e(lvl.name)}" alt="level estimate" style="max-width:60%">'
            )
        body.append(f'<img src="{e(fig.name)}" alt="{e(part.title)}" style="max-width:100%">')
        body.append(f"<h3>Safety (recorded truth)</h3>{safety.to_html(index=False)}")
        if getattr(study, "regions", False):
            body.append(f"<p>Safe operating region: <b>{e(safe_region(safety, part.x))}</b>.</p>")
        if (
            getattr(study, "regions", False)
            and "intent_correct" in episodes
            and part.sweep.followers != ("aggressive",)
            and episodes["intent_correct"].notna().any()
        ):
            acc = (
                episodes.groupby(part.x, observed=True)["intent_correct"]
                .mean()
                .rename("safe share")  # read by safe_region as the share that must be 1
                .reset_index()
            )
            acc["safe share"] = (acc["safe share"] >= ACCURATE).astype(float)
            body.append(
                f"<p>Where it also classifies at least {ACCURATE:.0%} of followers right: "
                f"<b>{e(safe_region(acc, part.x, 'classified fewer'))}</b>.</p>"
            )
        # The x column may be the volume itself (the junctions study): once.
        shown = list(
            dict.fromkeys(
                ["strategy", "follower", "volume_vphpl", part.x, "n"]
                + [c for c in metrics if c in cells]
            )
        )
        body.append(f"<h3>Means per cell</h3>{cells[shown].round(3).to_html(index=False)}")
        sections.append("".join(body))
    pd.concat(frames, ignore_index=True).to_csv(out / "cells.csv", index=False)
    verdict = (
        f"<p style='color:#b00'><b>{failed} of {total} episodes did not finish cleanly; "
        f"{collisions} collisions.</b></p>"
        if failed or collisions
        else f"<p>All {total} episodes finished within the safety envelope; no collisions.</p>"
    )
    compared = ""
    if getattr(study, "compare_parts", False):
        table, sentence = part_comparison(parts)
        table.to_csv(out / "movements.csv", index=False)
        compared = (
            f"<h2>Across the movements</h2><p>{e(sentence)}</p>"
            f"{table.to_html(index=False, na_rep='-')}"
        )
    page = out / "index.html"
    page.write_text(
        f"""<!doctype html>
<html><head><meta charset="utf-8"><title>leftturn study: {e(study.name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}}
table{{border-collapse:collapse;font-size:12px}}td,th{{border:1px solid #ccc;padding:3px 5px}}
th{{background:#eee}}</style></head><body>
<h1>{e(study.title)}</h1><p>{e(study.about)}</p>
<p>Scenario: {e(scenario)}.</p>
<p>Intervals: 95%, over seeds (Wilson's for shares, the percentile bootstrap of the mean
otherwise); one seed is one opposing traffic for every cell.</p>
{verdict}
{compared}
{"".join(sections)}
</body></html>
"""
    )
    return page
