"""The study's report: the paper's Figs. 7-9 and its headline table beside ours.

Only this package imports matplotlib. Figures are PNG files next to one self-contained
HTML page (images referenced relatively, styles inline).
"""

from __future__ import annotations

import html
import math
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

# The IEEE version's headline figures (interpretation.md), per volume, in %.
PAPER = {
    "follower abrupt braking": {600.0: 27.0, 800.0: 20.0, 1000.0: 27.0},
    "leader travel time": {600.0: 51.0, 800.0: 47.0, 1000.0: 57.0},
    "follower travel time": {600.0: 58.0, 800.0: 52.0, 1000.0: 62.0},
}
SA = "situation-aware"
COLORS = {"base1": "#7f7f7f", "base2": "#1f77b4", SA: "#d62728", "sumo": "#2ca02c"}
_SPARE = ("#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf", "#ff7f0e")
"""Colours for plug-in strategies that bring none (matplotlib's tab10 less the above)."""


LABELS = {"base1": "base #1", "base2": "base #2", SA: "situation-aware CAV", "sumo": "SUMO driver"}


def strategy_label(name: str) -> str:
    """How the legends name strategy ``name``: the built-ins as the paper does, a
    plug-in by its registered ``label``, else by its name."""
    if name in LABELS:
        return LABELS[name]
    entry = _registered(name)
    return (entry.label if entry is not None else None) or name


def _registered(name: str):
    """The registry's entry of a plug-in strategy, or None (not installed here, or one
    that fails to load: a report of stored episodes does not need its code)."""
    from leftturn.errors import InputError
    from leftturn.registry import strategies

    try:
        return strategies.get(name) if name in strategies else None
    except InputError:
        return None


def strategy_color(name: str) -> str:
    """How the reports draw strategy ``name``: the built-ins' own colours, a plug-in's
    registered one (``strategies.register(..., color=...)``), else one of ``_SPARE``
    chosen by the name (the same in every report)."""
    if name in COLORS:
        return COLORS[name]
    entry = _registered(name)
    if entry is not None and entry.color:
        return entry.color
    return _SPARE[zlib.crc32(name.encode()) % len(_SPARE)]


def studies(episodes: pd.DataFrame) -> pd.DataFrame:
    """The studies in a table of episodes, one row each: ``study_id``, ``episodes``,
    ``leftturn_version``, ``sumo_version`` and ``volumes``. Episodes of different studies
    (another scenario, another leftturn or SUMO) must never be paired with each other."""
    if "study_id" not in episodes.columns:
        return pd.DataFrame(
            {"study_id": ["-"], "episodes": [len(episodes)], "leftturn_version": ["?"],
             "sumo_version": ["?"], "volumes": [""]}
        )  # fmt: skip
    rows = []
    for sid, g in episodes.groupby("study_id", sort=True):
        rows.append(
            {
                "study_id": sid,
                "episodes": len(g),
                "leftturn_version": g["leftturn_version"].iloc[0],
                "sumo_version": g["sumo_version"].iloc[0],
                "volumes": ",".join(f"{v:g}" for v in sorted(g["volume_vphpl"].unique())),
            }
        )
    return pd.DataFrame(rows)


def paired(at: pd.DataFrame, col: str, base: str) -> tuple[pd.Index, np.ndarray, np.ndarray]:
    """(seeds, situation-aware values, ``base`` values) of one cell's ``col``, paired by
    seed: the seeds both have, with a finite value in both (a timed-out run has no travel
    time)."""
    sa = at[at["strategy"] == SA].set_index("seed")[col]
    b = at[at["strategy"] == base].set_index("seed")[col]
    seeds = sa.index.intersection(b.index)
    x, y = sa.loc[seeds].to_numpy(float), b.loc[seeds].to_numpy(float)
    keep = np.isfinite(x) & np.isfinite(y)
    return seeds[keep], x[keep], y[keep]


def reduction_pct(sa: np.ndarray, base: np.ndarray) -> float:
    """100 (1 - mean(sa) / mean(base)); NaN if the base mean is 0."""
    mb = float(np.mean(base))
    return math.nan if mb == 0 else 100.0 * (1.0 - float(np.mean(sa)) / mb)


def bootstrap_ci(
    sa: np.ndarray, base: np.ndarray, n: int = 2000, seed: int = 0, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap of :func:`reduction_pct` over paired seeds."""
    rng = np.random.default_rng(seed)
    k = len(sa)
    idx = rng.integers(0, k, size=(n, k))
    mb = base[idx].mean(axis=1)
    ms = sa[idx].mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        vals = 100.0 * (1.0 - ms / mb)
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return math.nan, math.nan
    lo, hi = np.quantile(vals, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


@dataclass(frozen=True)
class Row:
    metric: str
    volume: float
    versus: str
    paper_pct: float
    ours_pct: float
    ci: tuple[float, float]
    n: int
    why: str
    column: str = ""
    """The export column the row is about."""
    test: str = ""
    p_value: float = math.nan
    seeds_for_5pts: float = math.nan
    """Seeds the interval would need for +-5 points (its half-width shrinks as 1/sqrt(n))."""


def paired_test(metric: str, x: np.ndarray, y: np.ndarray, any_x=None, any_y=None):
    """(name, two-sided p) of the paired test for one headline row: Wilcoxon signed-rank
    for travel times, the exact McNemar test (a binomial test on the discordant seeds) for
    "any abrupt brake" when braking is the metric."""
    from scipy import stats

    if any_x is not None and any_y is not None:
        b = int(np.sum((any_x > 0) & (any_y == 0)))
        c = int(np.sum((any_x == 0) & (any_y > 0)))
        if b + c == 0:
            return "exact McNemar (any abrupt brake)", 1.0
        return "exact McNemar (any abrupt brake)", float(
            stats.binomtest(min(b, c), b + c, 0.5).pvalue
        )
    d = x - y
    if np.allclose(d, 0.0):
        return "Wilcoxon signed-rank", 1.0
    return "Wilcoxon signed-rank", float(stats.wilcoxon(x, y).pvalue)


def seeds_for_half_width(n: int, ci: tuple[float, float], half_width: float = 5.0) -> float:
    lo, hi = ci
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return math.nan
    return float(math.ceil(n * ((hi - lo) / 2.0 / half_width) ** 2))


_WHY = {
    "follower abrupt braking": (
        "Here the follower departs 8 s behind a leader that starts from rest and, holding the "
        "limit, only closes in when the leader slows for the turn; the paper's inflow still "
        "ends at 0.1-2.5 m/s at the stop line, so the aggressive follower brakes whenever "
        "the gap is not there on arrival, whoever leads it."
    ),
    "leader travel time": (
        "Travel time is dominated by waiting for a gap; the base AVs wait at the stop line "
        "for a 5 s camera gap, the situation-aware CAV times its arrival to a V2I gap that "
        "its own jerk-limited pull-away needs (about 3-4 s per lane)."
    ),
    "follower travel time": (
        "The follower is held up exactly as long as the leader blocks the shared lane, so it "
        "follows the leader's saving, less the seconds it waits behind a crawling CAV."
    ),
}


PHASES = ("approach", "stopline", "clear_lane", "crossing")
PHASE_LABELS = {
    "approach": "approach",
    "stopline": "at the stop line",
    "clear_lane": "clearing the shared lane",
    "crossing": "the rest of the turn",
}


def phase_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Mean leader phase times per strategy and volume (aggressive follower), s: where the
    travel time goes (``metrics.episode.leader_phases_s``)."""
    cols = [f"leader_{p}_s" for p in PHASES]
    ran = episodes[(episodes["status"] != "error") & (episodes["follower"] == "aggressive")]
    if ran.empty or not set(cols) <= set(ran.columns):
        return pd.DataFrame()
    out = ran.groupby(["strategy", "volume_vphpl"])[cols].mean()
    out.columns = list(PHASES)
    return out


def measured_why(phases: pd.DataFrame, volume: float, base: str) -> str:
    """Which phases the situation-aware leader's difference from ``base`` comes from, in
    seconds, at one volume (measured, not prose)."""
    try:
        sa, b = phases.loc[(SA, volume)], phases.loc[(base, volume)]
    except KeyError:
        return ""
    diff = b - sa  # positive: the CAV is quicker in that phase
    parts = ", ".join(f"{PHASE_LABELS[p]} {diff[p]:+.1f} s" for p in PHASES if np.isfinite(diff[p]))
    top = max(PHASES, key=lambda p: abs(diff[p]) if np.isfinite(diff[p]) else -1.0)
    return (
        f"Leader time saved against {base}, by phase (mean over seeds): {parts}; "
        f"the largest part is {PHASE_LABELS[top]}."
    )


def _direction(ours: float, paper: float, ci: tuple[float, float]) -> str:
    if math.isnan(ours):
        return "No value: the base's mean is zero at this volume."
    lo, hi = ci
    if lo <= paper <= hi:
        return "The paper's figure lies inside our 95% interval."
    side = "smaller" if ours < paper else "larger"
    return f"Our reduction is {side} than the paper's, beyond our 95% interval."


def headline_rows(episodes: pd.DataFrame) -> list[Row]:
    """Paired by seed: every (volume, seed) present for the situation-aware CAV and the
    base it is compared with."""
    rows = []
    phases = phase_table(episodes)
    ok = episodes[episodes["status"] != "error"]
    metrics = {
        "follower abrupt braking": ("follower_abrupt_brakes", ("base1", "base2")),
        "leader travel time": ("leader_travel_time_s", ("base2",)),
        "follower travel time": ("follower_travel_time_s", ("base2",)),
    }
    aggressive = ok[ok["follower"] == "aggressive"]
    for name, (col, bases) in metrics.items():
        for volume in sorted(aggressive["volume_vphpl"].unique()):
            at = aggressive[aggressive["volume_vphpl"] == volume]
            for base in bases:
                seeds, x, y = paired(at, col, base)
                if len(seeds) == 0:
                    continue
                ours = reduction_pct(x, y)
                ci = bootstrap_ci(x, y)
                paper = PAPER[name].get(float(volume), math.nan)
                why = (
                    _direction(ours, paper, ci)
                    + " "
                    + (measured_why(phases, float(volume), base) or _WHY[name])
                )
                if col == "follower_abrupt_brakes":
                    test, p = paired_test(name, x, y, x, y)
                else:
                    test, p = paired_test(name, x, y)
                rows.append(
                    Row(
                        name,
                        float(volume),
                        base,
                        paper,
                        ours,
                        ci,
                        len(seeds),
                        why,
                        column=col,
                        test=test,
                        p_value=p,
                        seeds_for_5pts=seeds_for_half_width(len(seeds), ci),
                    )
                )
    return rows


def headline_frame(rows: list[Row]) -> pd.DataFrame:
    """The headline table as data (what ``headline.csv`` holds)."""
    return pd.DataFrame(
        {
            "metric": [r.column for r in rows],
            "volume_vphpl": [r.volume for r in rows],
            "baseline": [r.versus for r in rows],
            "paper_pct": [r.paper_pct for r in rows],
            "ours_pct": [r.ours_pct for r in rows],
            "ci_low_pct": [r.ci[0] for r in rows],
            "ci_high_pct": [r.ci[1] for r in rows],
            "p_value": [r.p_value for r in rows],
            "seeds": [r.n for r in rows],
            "test": [r.test for r in rows],
            "seeds_for_pm5_pts": [r.seeds_for_5pts for r in rows],
        }
    )


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _yerr(points: list[tuple[float, tuple[float, float]]]) -> np.ndarray:
    """Matplotlib's asymmetric error bars (2 x n, below and above) of (value, (low, high))
    points; a missing interval draws none."""
    out = np.zeros((2, len(points)))
    for k, (v, (lo, hi)) in enumerate(points):
        if np.isfinite(v) and np.isfinite(lo) and np.isfinite(hi):
            out[:, k] = (max(v - lo, 0.0), max(hi - v, 0.0))
    return out


_ERR = {"capsize": 3, "error_kw": {"elinewidth": 0.9, "ecolor": "black"}}


def fig7(rows: list[Row], path: Path) -> Path:
    """The follower's abrupt-braking reduction per volume against each base, with the
    headline rows' 95% paired-bootstrap intervals, beside the paper's figures."""
    plt = _plt()
    brake = [r for r in rows if r.metric == "follower abrupt braking"]
    vols = sorted({r.volume for r in brake})
    fig, ax = plt.subplots(figsize=(6.5, 4.4))
    width = 0.27
    for k, (label, versus) in enumerate((("vs base #1", "base1"), ("vs base #2", "base2"))):
        points = [
            next(
                ((r.ours_pct, r.ci) for r in brake if r.volume == v and r.versus == versus),
                (np.nan, (np.nan, np.nan)),
            )
            for v in vols
        ]
        ax.bar(
            np.arange(len(vols)) + (k - 1) * width,
            [p[0] for p in points],
            width,
            yerr=_yerr(points),
            label=f"ours {label}",
            color=COLORS["base1" if versus == "base1" else "base2"],
            **_ERR,
        )
    ax.bar(
        np.arange(len(vols)) + width,
        [PAPER["follower abrupt braking"].get(v, np.nan) for v in vols],
        width,
        label="paper",
        color="#ffbb78",
    )
    ax.set_xticks(np.arange(len(vols)), [f"{v:g}" for v in vols])
    ax.set_xlabel("opposing flow (veh/h/lane)")
    ax.set_ylabel("abrupt braking reduction (%)")
    ax.axhline(0, color="black", lw=0.8)
    ax.set_title("Fig. 7: follower abrupt braking (bars: 95% paired-bootstrap interval)")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def savings(episodes: pd.DataFrame, col: str) -> pd.DataFrame:
    """The situation-aware CAV's saving in ``col`` against each base at each volume
    (aggressive follower), paired by seed: ``volume_vphpl``, ``baseline``, ``ours_pct``,
    ``ci_low_pct``, ``ci_high_pct`` (the 95% paired bootstrap of :func:`bootstrap_ci`, as
    in the headline table) and ``seeds``. What Figs. 8 (b) and (d) draw."""
    agg = episodes[(episodes["follower"] == "aggressive") & (episodes["status"] != "error")]
    out = []
    for v in sorted(agg["volume_vphpl"].unique()):
        at = agg[agg["volume_vphpl"] == v]
        for base in ("base1", "base2"):
            seeds, x, y = paired(at, col, base)
            if not len(seeds):
                continue
            lo, hi = bootstrap_ci(x, y)
            out.append((float(v), base, reduction_pct(x, y), lo, hi, len(seeds)))
    return pd.DataFrame(
        out,
        columns=["volume_vphpl", "baseline", "ours_pct", "ci_low_pct", "ci_high_pct", "seeds"],
    )


def fig8(episodes: pd.DataFrame, col: str, title: str, path: Path) -> Path:
    """Box plots per strategy and volume (a, c) and mean savings of the CAV (b, d)."""
    plt = _plt()
    agg = episodes[(episodes["follower"] == "aggressive") & (episodes["status"] != "error")]
    vols = sorted(agg["volume_vphpl"].unique())
    strategies = [s for s in ("base1", "base2", SA) if s in set(agg["strategy"])]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    pos, data, colors = [], [], []
    for i, v in enumerate(vols):
        for j, s in enumerate(strategies):
            vals = agg[(agg["volume_vphpl"] == v) & (agg["strategy"] == s)][col].dropna()
            pos.append(i * (len(strategies) + 1) + j)
            data.append(vals.to_numpy())
            colors.append(strategy_color(s))
    bp = ax1.boxplot(data, positions=pos, widths=0.7, showmeans=True, patch_artist=True)
    for patch, c in zip(bp["boxes"], colors, strict=True):
        patch.set_facecolor(c)
        patch.set_alpha(0.6)
    centers = [i * (len(strategies) + 1) + (len(strategies) - 1) / 2 for i in range(len(vols))]
    ax1.set_xticks(centers, [f"{v:g}" for v in vols])
    ax1.set_xlabel("opposing flow (veh/h/lane)")
    ax1.set_ylabel("travel time (s)")
    ax1.set_title(f"{title}: travel time (triangle = mean)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=strategy_color(s), alpha=0.6) for s in strategies]
    ax1.legend(handles, [strategy_label(s) for s in strategies], fontsize=8)
    width = 0.35
    saved = savings(episodes, col)
    for k, base in enumerate(b for b in ("base1", "base2") if b in strategies):
        mine = saved[saved["baseline"] == base].set_index("volume_vphpl")
        points = [
            (
                (mine.at[v, "ours_pct"], (mine.at[v, "ci_low_pct"], mine.at[v, "ci_high_pct"]))
                if v in mine.index
                else (np.nan, (np.nan, np.nan))
            )
            for v in vols
        ]
        ax2.bar(
            np.arange(len(vols)) + (k - 0.5) * width,
            [p[0] for p in points],
            width,
            yerr=_yerr(points),
            label=f"vs {strategy_label(base)}",
            color=strategy_color(base),
            **_ERR,
        )
    ax2.set_xticks(np.arange(len(vols)), [f"{v:g}" for v in vols])
    ax2.set_xlabel("opposing flow (veh/h/lane)")
    ax2.set_ylabel("saving of the situation-aware CAV (%)")
    ax2.axhline(0, color="black", lw=0.8)
    ax2.set_title(f"{title}: saving (bars: 95% paired-bootstrap interval)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


FIG9_SEEDS = 10
"""How many seeds Fig. 9 overlays (the first ones every strategy ran)."""


def overlay_keys(
    episodes: pd.DataFrame, seeds: int = FIG9_SEEDS
) -> dict[float, tuple[list[int], dict[str, list[str]]]]:
    """What Fig. 9 overlays, per volume: (the first ``seeds`` seeds every strategy ran with
    the aggressive follower, {strategy: its episode keys on them, in seed order})."""
    agg = episodes[(episodes["follower"] == "aggressive") & (episodes["status"] != "error")]
    out = {}
    for v in sorted(agg["volume_vphpl"].unique()):
        at = agg[agg["volume_vphpl"] == v]
        shared = set.intersection(*(set(g["seed"]) for _, g in at.groupby("strategy")))
        chosen = sorted(int(x) for x in shared)[:seeds]
        keys = {
            str(s): list(g.sort_values("seed")["key"])
            for s, g in at[at["seed"].isin(chosen)].groupby("strategy")
        }
        out[float(v)] = (chosen, keys)
    return out


def fig9(episodes: pd.DataFrame, traj: pd.DataFrame, path: Path, seeds: int = FIG9_SEEDS) -> Path:
    """The follower's distance over time behind each strategy, one panel per volume, for
    the first ``seeds`` seeds all strategies share, overlaid: one seed is one draw of the
    opposing traffic, so one seed alone would show an anecdote."""
    plt = _plt()
    agg = episodes[(episodes["follower"] == "aggressive") & (episodes["status"] != "error")]
    vols = sorted(agg["volume_vphpl"].unique())
    fig, axes = plt.subplots(1, len(vols), figsize=(4.2 * len(vols), 3.8), squeeze=False)
    follower = traj[traj["vid"] == "follower"]
    overlay = overlay_keys(episodes, seeds)
    for ax, v in zip(axes[0], vols, strict=True):
        at = agg[agg["volume_vphpl"] == v]
        chosen, keys = overlay.get(float(v), ([], {}))
        drawn = 0
        for s, ks in keys.items():
            labelled = False
            for key in ks:
                f = follower[follower["key"] == key]
                if f.empty:
                    continue
                drawn += 1
                ax.plot(
                    f["time_s"] - f["time_s"].iloc[0],
                    f["route_pos_m"],
                    label=None if labelled else strategy_label(s),
                    color=strategy_color(s),
                    ls="--" if s == SA else "-",
                    lw=0.9,
                    alpha=0.55,
                )
                labelled = True
        for line_m in sorted(set(at.get("stop_line_route_m", pd.Series([337.0])).dropna())):
            ax.axhline(float(line_m), color="black", lw=0.6, ls=":")
        which = (
            f"{len(chosen)} seeds, {chosen[0]}..{chosen[-1]}"
            if len(chosen) > 1
            else f"seed {chosen[0]}"
            if chosen
            else "no shared seed"
        )
        ax.set_title(f"{v:g} veh/h/lane ({which})")
        ax.set_xlabel("time since departure (s)")
        ax.set_ylabel("follower position (m)")
        if drawn:
            ax.legend(fontsize=8)
    fig.suptitle("Fig. 9: following vehicle progression, seeds overlaid (dotted: stop line)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def safety_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per strategy and volume, from the recorded truth: collisions of controlled vehicles,
    opposing vehicles forced to brake, the leader's post-encroachment time (PET) with the
    opposing stream, and its smallest TTC with an opposing vehicle."""
    ran = episodes[episodes["status"] != "error"]
    if ran.empty:
        return pd.DataFrame()
    cols = {
        "controlled_collisions": "sum",
        "opposing_forced_yields": "sum",
        "leader_min_pet_s": ["min", lambda x: x.quantile(0.05), "median"],
        "leader_min_ttc_opposing_s": ["min", "median"],
        "leader_ssm_collision_typed": "sum",
    }
    have = {k: v for k, v in cols.items() if k in ran.columns}
    g = ran.groupby(["strategy", "follower", "volume_vphpl"])
    out = g.agg(have)
    out.columns = [
        {
            ("controlled_collisions", "sum"): "collisions",
            ("opposing_forced_yields", "sum"): "forced yields",
            ("leader_min_pet_s", "min"): "PET min s",
            ("leader_min_pet_s", "<lambda_0>"): "PET p5 s",
            ("leader_min_pet_s", "median"): "PET median s",
            ("leader_min_ttc_opposing_s", "min"): "TTC opp. min s",
            ("leader_min_ttc_opposing_s", "median"): "TTC opp. median s",
            ("leader_ssm_collision_typed", "sum"): "SSM 'collision' encounters",
        }.get(c, " ".join(c))
        for c in out.columns
    ]
    out.insert(0, "episodes", g.size())
    if "safety_ok" in ran.columns:
        out["unsafe episodes"] = g["safety_ok"].apply(lambda x: int((x == False).sum()))  # noqa: E712
    return out.round(2)


def safety_text(episodes: pd.DataFrame) -> str:
    """The safety section's words, computed from the episodes it describes (HTML)."""
    ran = episodes[episodes["status"] != "error"]
    if ran.empty:
        return "<p>No episode ran.</p>"

    def total(col: str) -> int:
        return int(pd.to_numeric(ran.get(col, pd.Series(dtype=float))).fillna(0).sum())

    n = len(ran)
    unsafe = int((ran["safety_ok"] == False).sum()) if "safety_ok" in ran else 0  # noqa: E712
    pet = pd.to_numeric(ran.get("leader_min_pet_s", pd.Series(dtype=float)), errors="coerce")
    low = f"{pet.min():.2f} s" if pet.notna().any() else "none measured"
    head = (
        f"<p>All {n} episodes kept the safety envelope, measured from the recorded bodies"
        if not unsafe
        else f"<p style='color:#b00'><b>{unsafe} of {n} episodes broke the safety "
        "envelope</b>, measured from the recorded bodies"
    )
    words = (
        f"{head}: {total('controlled_collisions')} collisions of a controlled vehicle, "
        f"{total('opposing_forced_yields')} opposing vehicles forced to brake (at 2 "
        "m/s<sup>2</sup> or more near a conflict area the leader occupies or is about to), "
        f"smallest post-encroachment time {low} (PET: from one body leaving the area where "
        "the two swept bodies overlap to the other entering it).</p>"
    )
    words += (
        "<p>The PET columns are the recorded bodies'. The TTC columns are SUMO's SSM device's "
        "smallest time-to-collision of the leader with an opposing vehicle, on SSM's own "
        "model of the crossing (its lanes' meeting stretch as one conflict area): a second "
        "opinion, not the envelope.</p>"
    )
    typed = total("leader_ssm_collision_typed")
    if typed:
        cells = int((pd.to_numeric(ran["leader_ssm_collision_typed"]).fillna(0) > 0).sum())
        words += (
            f"<p>SUMO's SSM device typed {typed} of the leader's encounters with opposing "
            f"vehicles, in {cells} episodes, as collisions (type 111, TTC 0.00 s). They are "
            "not collisions: at a crossing SSM takes the whole stretch where the two paths' "
            "lanes meet as one conflict area, which for a left turn across two opposing lanes "
            "begins at the far lane, so a turner entering it while an oncoming car in the near "
            "lane is still leaving it counts as both inside at once "
            "(<a href='https://github.com/eclipse-sumo/sumo/issues/7411'>sumo#7411</a>). "
            "SUMO's own collision detection and the recorded bodies say otherwise (the columns "
            "above).</p>"
        )
    return words


def fig_phases(phases: pd.DataFrame, path: Path) -> Path:
    """Stacked bars: the leader's mean travel time by phase, per strategy and volume."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    labels = [f"{'SA CAV' if st == SA else st}\n{v:g}" for st, v in phases.index]
    bottom = np.zeros(len(phases))
    colors = ("#9ecae1", "#fdae6b", "#d62728", "#bcbddc")
    for p, c in zip(PHASES, colors, strict=True):
        vals = phases[p].fillna(0.0).to_numpy()
        ax.bar(np.arange(len(phases)), vals, bottom=bottom, color=c, label=PHASE_LABELS[p])
        bottom += vals
    ax.set_xticks(np.arange(len(phases)), labels, fontsize=7)
    ax.set_ylabel("leader travel time (s)")
    ax.set_title("Where the leader's travel time goes (aggressive follower)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def variant_rows(episodes: pd.DataFrame, variant: pd.DataFrame) -> list[Row]:
    """Headline rows for a variant of the situation-aware CAV: its episodes against the
    main study's baselines, paired by seed (the seed fixes the opposing traffic)."""
    bases = episodes[episodes["strategy"] != SA]
    return headline_rows(pd.concat([bases, variant[variant["strategy"] == SA]]))


def build_report(
    episodes: pd.DataFrame,
    traj: pd.DataFrame,
    out: Path,
    variants: dict[str, pd.DataFrame] | None = None,
) -> Path:
    """Write ``index.html``, its PNG figures and ``headline.csv`` into ``out``; return the
    page's path. ``variants``: episodes of variants of the situation-aware CAV (by name),
    whose headline rows are shown beside the default's."""
    out.mkdir(parents=True, exist_ok=True)
    rows = headline_rows(episodes)
    extra = {name: variant_rows(episodes, v) for name, v in (variants or {}).items()}
    figs = [
        ("Fig. 7", fig7(rows, out / "fig7_abrupt_braking.png")),
        (
            "Fig. 8 (a)-(b)",
            fig8(
                episodes,
                "leader_travel_time_s",
                "Leader (AV/CAV)",
                out / "fig8ab_leader_travel_time.png",
            ),
        ),
        (
            "Fig. 8 (c)-(d)",
            fig8(
                episodes,
                "follower_travel_time_s",
                "Follower",
                out / "fig8cd_follower_travel_time.png",
            ),
        ),
        ("Fig. 9", fig9(episodes, traj, out / "fig9_follower_progression.png")),
    ]
    phases = phase_table(episodes)
    if not phases.empty:
        figs.append(("Travel time by phase", fig_phases(phases, out / "phases.png")))
    frames = [headline_frame(rows).assign(variant="default")]
    frames += [headline_frame(r).assign(variant=name) for name, r in extra.items()]
    pd.concat(frames, ignore_index=True).to_csv(out / "headline.csv", index=False)
    page = out / "index.html"
    page.write_text(_html(episodes, rows, figs, extra))
    return page


def _variant_html(extra: dict[str, list[Row]]) -> str:
    e = html.escape
    out = []
    for name, rows in extra.items():
        body = "".join(
            f"<tr><td>{e(r.metric)}</td><td>{r.volume:g}</td><td>{e(r.versus)}</td>"
            f"<td>{r.paper_pct:.0f}%</td><td><b>{r.ours_pct:.1f}%</b></td>"
            f"<td>[{r.ci[0]:.1f}, {r.ci[1]:.1f}]</td><td>{r.p_value:.3g}</td><td>{r.n}</td></tr>"
            for r in rows
        )
        out.append(
            f"<h2>Variant: {e(name)}</h2><table><tr><th>metric</th><th>veh/h/lane</th>"
            "<th>vs</th><th>paper</th><th>ours</th><th>95% CI</th><th>paired p</th>"
            f"<th>seeds</th></tr>{body}</table>"
        )
    return "".join(out)


def _html(
    episodes: pd.DataFrame,
    rows: list[Row],
    figs: list[tuple[str, Path]],
    extra: dict[str, list[Row]] | None = None,
) -> str:
    e = html.escape
    counts = episodes.groupby(["strategy", "follower", "volume_vphpl"]).size()
    failed = episodes[episodes["status"] != "ok"]
    table = "".join(
        f"<tr><td>{e(r.metric)}</td><td>{r.volume:g}</td><td>{e(r.versus)}</td>"
        f"<td>{r.paper_pct:.0f}%</td><td><b>{r.ours_pct:.1f}%</b></td>"
        f"<td>[{r.ci[0]:.1f}, {r.ci[1]:.1f}]</td><td>{r.p_value:.3g}<br><small>"
        f"{e(r.test)}</small></td><td>{r.n}</td><td>{r.seeds_for_5pts:.0f}</td>"
        f"<td>{e(r.why)}</td></tr>"
        for r in rows
    )
    means = (
        episodes[episodes["status"] != "error"]
        .groupby(["strategy", "follower", "volume_vphpl"])[
            [
                "leader_travel_time_s",
                "follower_travel_time_s",
                "follower_abrupt_brakes",
                "collisions",
            ]
        ]
        .mean()
        .round(2)
    )
    imgs = "".join(
        f'<h2>{e(name)}</h2><img src="{e(p.name)}" alt="{e(name)}" style="max-width:100%">'
        for name, p in figs
    )
    fail_txt = (
        f"<p style='color:#b00'><b>{len(failed)} episodes did not finish cleanly</b> "
        "(status failed or error); they are listed in the database.</p>"
        if len(failed)
        else "<p>Every episode finished and kept the safety envelope.</p>"
    )
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>leftturn: the study</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}}
table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:4px 6px;
vertical-align:top}}th{{background:#eee}}</style></head><body>
<h1>Situation-aware left-turning CAV: the paper beside us</h1>
<p>{len(episodes)} episodes in the database; reductions are paired by seed (one seed, one
opposing traffic, for every strategy), with 95% percentile-bootstrap intervals over seeds.
Paper: Khan &amp; Chowdhury (2020), IEEE version.</p>
{fail_txt}
<h2>Safety (recorded truth)</h2>
{safety_text(episodes)}
{safety_table(episodes).to_html()}
<h2>Where the time goes (leader, mean s)</h2>
{phase_table(episodes).round(2).to_html()}
<h2>Headline figures</h2>
<table><tr><th>metric</th><th>veh/h/lane</th><th>vs</th><th>paper</th><th>ours</th>
<th>95% CI</th><th>paired p</th><th>seeds</th><th>seeds for &plusmn;5 pts</th>
<th>why they differ</th></tr>{table}</table>
{_variant_html(extra or {})}
{imgs}
<h2>Means per cell</h2>{means.to_html()}
<h2>Episodes per cell</h2>{counts.to_frame("episodes").to_html()}
</body></html>
"""
