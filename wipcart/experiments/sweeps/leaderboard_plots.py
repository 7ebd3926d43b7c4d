"""The leaderboard's figures: interval estimates and performance profiles (matplotlib Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from wipcart.experiments.benchmark.plots import save_figure
from wipcart.experiments.stats import seeds as agg

N_TAUS = 101


def _intervals(ax: Any, items: list[tuple[str, float, list[float]]], xlabel: str) -> None:
    """Horizontal intervals, the first item on top (the same order in every panel)."""
    items = items[::-1]
    y = np.arange(len(items))
    for i, (_, point, (low, high)) in enumerate(items):
        ax.plot([low, high], [i, i], color="tab:blue", lw=4, alpha=0.5, solid_capstyle="butt")
        ax.plot([point], [i], "o", color="tab:blue")
    ax.set_yticks(y, [name for name, _, _ in items])
    ax.set_xlabel(xlabel)
    ax.grid(axis="x", alpha=0.3)


def _partial(name: str, aggregate: dict[str, Any], n_scenarios: int) -> str:
    n = len(aggregate["scenarios"])
    return name if n == n_scenarios else f"{name} ({n} of {n_scenarios})"


def interval_figure(path: Path, split: str, part: dict[str, Any], ref: str | None) -> str:
    """IQM and mean with 95 % CIs: a column per scenario (RMS, m) and, with a reference,
    one for the aggregate normalised score; return the file name."""
    scen = part["scenarios"]
    cols = [*scen, "aggregate"] if part["aggregate"] else list(scen)
    n_ctrl = max(len(c) for c in scen.values()) if scen else 1
    fig, axes = plt.subplots(
        2, len(cols), figsize=(4.2 * len(cols), 1.2 + 0.9 * n_ctrl), squeeze=False
    )
    for j, col in enumerate(cols):
        for i, stat in enumerate(("iqm", "mean")):
            ax = axes[i, j]
            if col == "aggregate":
                items = [
                    (
                        _partial(name, a, len(scen)),
                        a[f"normalized_{stat}"],
                        a[f"normalized_{stat}_ci"],
                    )
                    for name, a in part["aggregate"].items()
                ]
                _intervals(ax, items, f"normalised score {stat.upper()} (RMS / {ref}'s)")
                ax.axvline(1.0, color="gray", ls="--", lw=1)
                title = f"aggregate of {len(scen)} scenarios"
            else:
                items = [
                    (name, s[f"{stat}_rms_m"], s[f"{stat}_rms_ci_m"])
                    for name, s in scen[col].items()
                ]
                _intervals(ax, items, f"{stat.upper()} of the episode RMS error (m)")
                title = col.split("/", 1)[-1]
            ax.set_title(f"{title}, split {split}", fontsize=10)
    fig.suptitle("95 % bootstrap intervals (lower is better)", fontsize=11)
    return save_figure(fig, path)


def profile_figure(path: Path, split: str, scores: dict[str, dict[str, Any]]) -> str:
    """Fraction of episodes (all scenarios pooled) with normalised score <= tau, with 95 %
    stratified bootstrap bands, one line per controller; return the file name."""
    pooled = np.concatenate([np.ravel(m) for s in scores.values() for m in s.values()])
    taus = np.linspace(0.0, max(1.5, float(np.quantile(pooled, 0.99))), N_TAUS)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for k, (name, score_dict) in enumerate(sorted(scores.items())):
        color = plt.get_cmap("tab10")(k % 10)
        low, high = agg.performance_profile_ci(score_dict, taus)
        ax.fill_between(taus, low, high, color=color, alpha=0.2, lw=0)
        ax.plot(taus, agg.performance_profile(score_dict, taus), color=color, label=name)
    ax.axvline(1.0, color="gray", ls="--", lw=1)
    ax.set_xlabel("normalised score tau (episode RMS / reference's RMS on that episode)")
    ax.set_ylabel("fraction of episodes with score <= tau")
    ax.set_ylim(0.0, 1.0)
    ax.set_title(f"Performance profiles, split {split} (higher and further left is better)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return save_figure(fig, path)


def learning_curve_figure(path: Path, curves: dict[str, dict[str, dict[int, Any]]]) -> str:
    """One panel per env: each learned method's learning curve (``eval.csv``: RMS on the
    run's fixed train-split episodes against decisions), one line per training seed."""
    envs = sorted(curves)
    fig, axes = plt.subplots(1, len(envs), figsize=(4.2 * len(envs), 3.4), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, env_id in zip(axes[0], envs, strict=True):
        for k, (method, seeds) in enumerate(sorted(curves[env_id].items())):
            for j, (seed, (steps, rms)) in enumerate(sorted(seeds.items())):
                label = method if j == 0 else None
                ax.plot(steps, rms, color=colors[k % len(colors)], alpha=0.7, lw=1, label=label)
                ax.annotate(str(seed), (steps[-1], rms[-1]), fontsize=6, alpha=0.7)
        ax.set_title(env_id.split("/")[-1], fontsize=9)
        ax.set_xlabel("decisions")
        ax.set_ylabel("learning-curve RMS [m]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path)
