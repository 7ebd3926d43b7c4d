"""Robustness curves: each controller over a grid of sensor noise and computation delay.

Every cell of the grid (``sensor_noise_scale`` x ``action_delay_steps``) is a paired
benchmark (:func:`wipcart.experiments.benchmark.harness.benchmark`) of the same episodes, in its own
resumable folder ``<out>/<Scenario>/noise<s>_delay<d>``; the grid's table
(``robustness.md``, ``robustness.json``) and one figure per scenario (failure rate as
colour, mean RMS written in each cell) are drawn from them. The episodes' worlds (carts,
friction, bumps) do not depend on the sensing (:mod:`wipcart.envs.sensing`), so a row's
cells differ by what it senses and when it acts, nothing else.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from wipcart.core.files import json_text, write_text_atomic
from wipcart.core.progress import progress_bar
from wipcart.core.tables import markdown_table
from wipcart.experiments.benchmark import harness
from wipcart.experiments.benchmark.plots import save_figure
from wipcart.experiments.benchmark.specs import BenchmarkError, controller_name

NOISE_SCALES: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 4.0)
DELAYS: tuple[int, ...] = (0, 1, 2, 3)


def cell_name(noise_scale: float, delay_steps: int) -> str:
    """The folder of one cell, e.g. ``noise2_delay3``."""
    return f"noise{noise_scale:g}_delay{delay_steps}"


def run(
    env_ids: Sequence[str],
    controllers: Sequence[str],
    *,
    episodes: int = 100,
    split: str = "test",
    out_dir: str | Path = "robustness",
    workers: int = 2,
    seed: int = 0,
    progress: bool = True,
    noise_scales: Sequence[float] = NOISE_SCALES,
    delays: Sequence[int] = DELAYS,
) -> dict[str, Any]:
    """Benchmark ``controllers`` on every cell of ``noise_scales`` x ``delays`` per env;
    write ``robustness.json``, ``robustness.md`` and a figure per env; return the grid.
    ``progress``: one bar on stderr of every episode of the grid (envs x cells x
    controllers x ``episodes``)."""
    if not noise_scales or not delays:
        raise BenchmarkError("the grid needs at least one noise scale and one delay")
    out = Path(out_dir)
    grid: dict[str, Any] = {
        "settings": {
            "env_ids": list(env_ids),
            # Their names in the results (as a benchmark's settings): a LABEL=SPEC is LABEL.
            "controllers": [controller_name(c) for c in controllers],
            "episodes": episodes,
            "split": split,
            "seed": seed,
            "noise_scales": [float(s) for s in noise_scales],
            "delays": [int(d) for d in delays],
        },
        "envs": {},
    }
    total = len(env_ids) * len(noise_scales) * len(delays) * len(controllers) * episodes

    def cell(env_id: str, noise_scale: float, delay_steps: int, bar: Any) -> dict[str, Any]:
        summary = harness.benchmark(
            [env_id],
            controllers,
            episodes=episodes,
            split=split,
            out_dir=out / env_id.split("/")[-1] / cell_name(noise_scale, delay_steps),
            workers=workers,
            seed=seed,
            env_kwargs={"sensor_noise_scale": noise_scale, "action_delay_steps": delay_steps},
            figures=False,
            bar=bar,
        )
        return _cell(summary["envs"][env_id]["controllers"])

    with progress_bar(total, unit=" episode", desc="robustness", enabled=progress) as bar:
        for env_id in env_ids:
            grid["envs"][env_id] = {
                cell_name(s, d): cell(env_id, s, d, bar) for s in noise_scales for d in delays
            }
    write_text_atomic(out / "robustness.json", json_text(grid))
    write_text_atomic(out / "robustness.md", markdown(grid))
    grid["figures"] = [figure(grid, env_id, out) for env_id in env_ids]
    return grid


def _cell(controllers: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Per controller: mean RMS (m), failure rate and safety events per episode."""
    return {
        name: {
            "rms_tracking_error_m": res["rms_tracking_error_m"]["mean"],
            "failure_rate": res["failure_rate"],
            "safety_events": res["safety_events"]["mean"],
        }
        for name, res in controllers.items()
    }


def markdown(grid: dict[str, Any]) -> str:
    """One table per env and controller: noise scales down, delays across, each cell
    ``RMS m (failures %)``."""
    s = grid["settings"]
    lines = [
        f"Robustness: {s['episodes']} paired episodes per cell, split `{s['split']}`, seed "
        f"{s['seed']}; each cell is the mean RMS tracking error [m] and, in brackets, the "
        "share of failed episodes, at `sensor_noise_scale` (rows; 0 = the true state, 1 = "
        "the datasheet's sensors) and `action_delay_steps` (columns; control periods).",
    ]
    header = ["noise scale", *(f"delay {d}" for d in s["delays"])]
    for env_id, cells in grid["envs"].items():
        for name in s["controllers"]:
            rows = [
                ["0 (true state)" if scale == 0 else f"{scale:g}"]
                + [_cell_text(cells[cell_name(scale, d)][name]) for d in s["delays"]]
                for scale in s["noise_scales"]
            ]
            lines += ["", f"### {env_id}: `{name}`", "", markdown_table(header, rows)]
    return "\n".join(lines) + "\n"


def _cell_text(c: dict[str, float]) -> str:
    return f"{c['rms_tracking_error_m']:.3f} ({100 * c['failure_rate']:.0f} %)"


def figure(grid: dict[str, Any], env_id: str, out: Path) -> str:
    """Heat-maps of one env: failure rate as colour, mean RMS (m) in each cell, one panel
    per controller; returns the file name."""
    s = grid["settings"]
    names, scales, delays = s["controllers"], s["noise_scales"], s["delays"]
    cells = grid["envs"][env_id]
    fig, axes = plt.subplots(
        1,
        len(names) + 1,
        figsize=(3.4 * len(names) + 0.8, 3.4),
        gridspec_kw={"width_ratios": [1.0] * len(names) + [0.06]},
    )
    for ax, name in zip(axes[:-1], names, strict=True):
        rate = np.array(
            [[cells[cell_name(n, d)][name]["failure_rate"] for d in delays] for n in scales]
        )
        image = ax.imshow(rate, vmin=0.0, vmax=1.0, cmap="Reds", origin="lower", aspect="auto")
        for i, n in enumerate(scales):
            for j, d in enumerate(delays):
                rms = cells[cell_name(n, d)][name]["rms_tracking_error_m"]
                ax.text(j, i, f"{rms:.2f}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(delays)), [str(d) for d in delays])
        ax.set_yticks(range(len(scales)), [f"{n:g}" if n else "0 (true)" for n in scales])
        ax.set(xlabel="action delay [periods]", ylabel="sensor noise scale", title=name)
    fig.colorbar(image, cax=axes[-1], label="failure rate")
    short = env_id.split("/")[-1]
    fig.suptitle(f"{short}: failure rate (colour) and mean RMS [m] (text)")
    return save_figure(fig, out / f"{short}_robustness.png")
