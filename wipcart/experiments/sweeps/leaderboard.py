"""``wipcart leaderboard DIR``: the statistics of a sweep's finished jobs (docs/sweeps.md).

Per split, scenario and controller, from each finished job's ``episodes.csv``: the
episode RMS tracking error as a matrix ``[training seed, episode]`` (one row for a classical
controller; column ``j`` is the same episode for every seed and controller, the harness's
pairing), summarised with :mod:`.aggregate`'s two-way bootstrap; the paired comparison with
the reference controller (:data:`.summary.REFERENCE_CONTROLLER`) when the sweep has it; and
the normalised score (RMS over the reference's RMS on the same episode), aggregated across
scenarios with the stratified bootstrap. Every interval is a 95 % percentile interval of
``N_RESAMPLES`` replicates drawn from ``default_rng(BOOTSTRAP_SEED)``: the same files give
the same leaderboard.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wipcart.core.errors import UsageError
from wipcart.core.files import json_text, write_text_atomic
from wipcart.core.tables import markdown_table
from wipcart.experiments.benchmark.results import read_csv
from wipcart.experiments.benchmark.summary import REFERENCE_CONTROLLER
from wipcart.experiments.stats import seeds as agg
from wipcart.experiments.stats.paired import iqm, probability_of_improvement
from wipcart.experiments.sweeps.sweep_config import STRESS, plan_jobs, read_done, stored_config

N_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
RMS, ENERGY = "rms_tracking_error_m", "energy_n2m2s"
METRICS = (RMS, "failed", "safety_events", "collisions_missed", "false_alarms", ENERGY)
# The columns of a scenario's table (a stressed sweep adds its failure rate under stress)
# and of a paired comparison's.
SCENARIO_COLUMNS = (
    "controller",
    "seeds",
    "mean RMS (m) [95 % CI]",
    "IQM RMS (m) [95 % CI]",
    "per-seed mean (m)",
    "failure rate",
    "CVaR 90 % (m)",
    "safety events / ep",
    "missed bumps / false alarms per ep",
    "energy (N² m² s)",
)
VERSUS_COLUMNS = ("improvement [95 % CI]", "per seed", "energy ratio", "P(better)")
AGGREGATE_COLUMNS = (
    "controller",
    "scenarios",
    "IQM [95 % CI]",
    "mean [95 % CI]",
    "failure rate",
    "safety events / ep",
)


def write_leaderboard(sweep_dir: str | Path) -> dict[str, Any]:
    """Write ``DIR/leaderboard/{leaderboard.md, leaderboard.json, *.png}``; return the JSON.

    Parameters
    ----------
    sweep_dir : str or Path
        The ``--out`` of ``wipcart sweep``: ``sweep.json`` and ``jobs/<job_id>/``.

    Returns
    -------
    dict
        ``sweep``, ``command``, ``settings``, ``reference`` (None if not in the sweep),
        ``jobs`` (``finished``, ``failed``, ``not_finished`` job ids), ``splits``
        (split -> ``scenarios`` (env id -> controller -> statistics) and ``aggregate``
        (controller -> normalised-score aggregates)) and ``figures`` (file names).

    Raises
    ------
    UsageError
        If ``sweep_dir`` holds no sweep or none of its jobs has finished.
    """
    from wipcart.experiments.sweeps.leaderboard_plots import (
        interval_figure,
        learning_curve_figure,
        profile_figure,
    )

    root = Path(sweep_dir)
    cfg, jobs, groups = _collect(root)
    out = root / "leaderboard"
    if not jobs["finished"]:  # an earlier build's tables would describe jobs no longer there
        for stale in (*out.glob("*.png"), out / "leaderboard.md", out / "leaderboard.json"):
            stale.unlink(missing_ok=True)
        raise UsageError(
            f"no job of {root} has finished yet; run `wipcart sweep CONFIG --out {root}` first"
        )
    ref = REFERENCE_CONTROLLER if REFERENCE_CONTROLLER in cfg["classical"] else None
    order = [*cfg["classical"], *(m["name"] for m in cfg["methods"])]
    bases = {m["name"]: m["base"] for m in cfg["methods"]}
    board: dict[str, Any] = {
        "sweep": cfg["name"],
        "command": f"wipcart leaderboard {sweep_dir}",
        "settings": {k: cfg[k] for k in ("envs", "seeds", "episodes", "splits", "benchmark_seed")},
        "reference": ref,
        "bootstrap": {"n_resamples": N_RESAMPLES, "confidence": 0.95, "seed": BOOTSTRAP_SEED},
        "jobs": jobs,
        "splits": {},
    }
    if cfg.get("stress"):  # older sweeps have none: their tables stay as they were
        board["settings"]["stress"] = cfg["stress"]
    for split in cfg["splits"]:
        scen = {}
        for env_id in cfg["envs"]:
            found = {c: groups[(split, env_id, c)] for c in order if (split, env_id, c) in groups}
            if found:
                scen[env_id] = {
                    c: _stats(m, found.get(ref), found.get(bases.get(c)), bases.get(c))
                    for c, m in found.items()
                }
            if split == "test":
                _add_stress(scen.get(env_id, {}), groups, env_id)
        aggregates = _aggregates(groups, split, ref)
        aggregates = {c: aggregates[c] for c in order if c in aggregates}
        board["splits"][split] = {"scenarios": scen, "aggregate": aggregates}
    out.mkdir(exist_ok=True)
    for stale in out.glob("*.png"):  # a figure this build does not draw must not linger
        stale.unlink()
    board["figures"] = []
    for split, part in board["splits"].items():
        board["figures"].append(interval_figure(out / f"intervals_{split}.png", split, part, ref))
        if ref is not None and part["aggregate"]:
            scores = _normalized(groups, split, ref)
            board["figures"].append(profile_figure(out / f"profiles_{split}.png", split, scores))
    curves = _curves(root, cfg, set(jobs["finished"]))
    if curves:
        board["figures"].append(learning_curve_figure(out / "learning_curves.png", curves))
    write_text_atomic(out / "leaderboard.json", json_text(board))
    write_text_atomic(out / "leaderboard.md", leaderboard_markdown(board))
    return json.loads(json_text(board))  # as written: NaN and inf become None


def read_settings(root: Path) -> dict[str, Any]:
    """The validated config a sweep wrote into ``root``; UsageError if ``root`` holds none."""
    settings = root / "sweep.json"
    if not settings.exists():
        raise UsageError(
            f"{root} holds no sweep (no sweep.json); pass the --out directory of `wipcart sweep`"
        )
    return stored_config(root)


def _collect(root: Path) -> tuple[dict[str, Any], dict[str, list[str]], dict[tuple, dict]]:
    """The sweep's config, its jobs by state, and (split, env, controller) -> matrices."""
    cfg = read_settings(root)
    jobs: dict[str, list[str]] = {"finished": [], "failed": [], "not_finished": []}
    rows: dict[tuple, list[tuple[int, list[dict[str, Any]]]]] = {}
    for job in plan_jobs(cfg):
        done = read_done(root, job["job_id"])
        if done is None or done.get("status") != "ok":
            jobs["not_finished" if done is None else "failed"].append(job["job_id"])
            continue
        jobs["finished"].append(job["job_id"])
        for split, rel in done["episodes"].items():
            key = (split, job["env_id"], job["controller"])
            found = read_csv(root / "jobs" / job["job_id"] / rel)
            found = [r for r in found if (split, r["env_id"], r["controller"]) == key]
            rows.setdefault(key, []).append((job["seed"], found))
    return cfg, jobs, {key: _matrices(key, runs, cfg["episodes"]) for key, runs in rows.items()}


def _curves(root: Path, cfg: dict[str, Any], finished: set[str]) -> dict[str, dict]:
    """Env id -> method -> training seed -> (decisions, RMS) of the finished runs' eval.csv."""
    out: dict[str, dict] = {}
    for job in plan_jobs(cfg):
        path = root / "jobs" / job["job_id"] / "train" / job["controller"] / "eval.csv"
        if job["kind"] == "train" and job["job_id"] in finished and path.exists():
            rows = read_csv(path)
            curve = ([int(r["timesteps"]) for r in rows], [float(r[RMS]) for r in rows])
            out.setdefault(job["env_id"], {}).setdefault(job["controller"], {})[job["seed"]] = curve
    return out


def _matrices(key: tuple, runs: list, episodes: int) -> dict[str, Any]:
    """Metric -> matrix ``[seed, episode]`` of one (split, env, controller), seeds ascending."""
    runs = sorted(runs, key=lambda r: -1 if r[0] is None else r[0])
    by_seed = []
    for seed, rows in runs:
        ep = {int(r["episode"]): r for r in rows}
        if sorted(ep) != list(range(episodes)):
            raise UsageError(
                f"{key}: training seed {seed} has episodes {sorted(ep)}, not 0..{episodes - 1}; "
                "re-run `wipcart sweep` with the same config to finish them"
            )
        by_seed.append([ep[i] for i in range(episodes)])
    out: dict[str, Any] = {
        m: np.array([[float(r[m]) for r in eps] for eps in by_seed]) for m in METRICS
    }
    out["seeds"] = [seed for seed, _ in runs]
    return out


def _stats(
    m: dict[str, Any],
    ref: dict[str, Any] | None,
    base: dict[str, Any] | None = None,
    base_name: str | None = None,
) -> dict[str, Any]:
    """One controller on one scenario and split (module docstring); ``base`` is a learned
    method's own base controller when the sweep benchmarks it and it is not the reference."""
    boot = {"n_resamples": N_RESAMPLES, "seed": BOOTSTRAP_SEED}
    s = agg.summarize_matrix(m[RMS], **boot)
    labels = ["-" if seed is None else str(seed) for seed in m["seeds"]]
    out: dict[str, Any] = {
        "seeds": s["seeds"],
        "training_seeds": [seed for seed in m["seeds"] if seed is not None],
        "episodes": s["episodes"],
        "mean_rms_m": s["mean"],
        "mean_rms_ci_m": [s["mean_ci_low"], s["mean_ci_high"]],
        "iqm_rms_m": s["iqm"],
        "iqm_rms_ci_m": [s["iqm_ci_low"], s["iqm_ci_high"]],
        "seed_mean_rms_m": dict(zip(labels, s["seed_means"], strict=True)),
        "failure_rate": float(np.mean(m["failed"])),
        "cvar90_rms_m": s["cvar90"],
        "safety_events_per_episode": float(np.mean(m["safety_events"])),
        "missed_bumps_per_episode": float(np.mean(m["collisions_missed"])),
        "false_alarms_per_episode": float(np.mean(m["false_alarms"])),
        "energy_n2m2s": float(np.mean(m[ENERGY])),
    }
    if base is not None and base is not ref and base[RMS].shape[1] == m[RMS].shape[1]:
        out["vs_base"] = {"base": base_name, **_versus(m, base, labels, boot)}
    if ref is None or ref[RMS].shape[1] != m[RMS].shape[1]:
        return out
    norm = agg.normalized_scores(m[RMS], ref[RMS])
    out["normalized_score_mean"] = float(np.mean(norm))
    out["normalized_score_iqm"] = iqm(norm.ravel())
    if m is not ref:
        out["vs_reference"] = _versus(m, ref, labels, boot)
    return out


def _add_stress(rows: dict[str, dict[str, Any]], groups: dict[tuple, dict], env_id: str) -> None:
    """The test split's rows gain the failure rate of the same episodes under `stress`."""
    for ctrl, row in rows.items():
        stressed = groups.get((STRESS, env_id, ctrl))
        if stressed is not None:
            row["stress_failure_rate"] = float(np.mean(stressed["failed"]))


def _versus(
    m: dict[str, Any], other: dict[str, Any], labels: list[str], boot: dict[str, int]
) -> dict[str, Any]:
    """``m`` paired with a classical controller ``other`` on the same episodes."""
    # The primary test: per training seed, 1 - its mean RMS / the other's on the same
    # episodes, with the two-way interval of its mean (seeds and episodes redrawn).
    gain = agg.relative_improvement(m[RMS], other[RMS])
    other_energy = float(np.mean(other[ENERGY]))
    return {
        "relative_improvement": float(np.mean(gain)),
        "relative_improvement_ci": list(agg.relative_improvement_ci(m[RMS], other[RMS], **boot)),
        "relative_improvement_per_seed": dict(zip(labels, map(float, gain), strict=True)),
        "energy_ratio": float(np.mean(m[ENERGY])) / other_energy if other_energy > 0 else None,
        "p_better": probability_of_improvement(
            m[RMS].ravel(), np.tile(other[RMS][0], m[RMS].shape[0])
        ),
    }


def _normalized(groups: dict[tuple, dict], split: str, ref: str) -> dict[str, dict[str, Any]]:
    """Controller -> env id -> normalised score matrix, on the scenarios with the reference."""
    out: dict[str, dict[str, Any]] = {}
    for (s, env_id, ctrl), m in groups.items():
        r = groups.get((split, env_id, ref))
        if s == split and r is not None and r[RMS].shape[1] == m[RMS].shape[1]:
            out.setdefault(ctrl, {})[env_id] = agg.normalized_scores(m[RMS], r[RMS])
    return out


def _aggregates(groups: dict[tuple, dict], split: str, ref: str | None) -> dict[str, Any]:
    if ref is None:
        return {}
    boot = {"n_resamples": N_RESAMPLES, "seed": BOOTSTRAP_SEED}
    out = {}
    for ctrl, scores in _normalized(groups, split, ref).items():
        mats = list(scores.values())
        out[ctrl] = {
            "scenarios": list(scores),
            "normalized_iqm": agg.aggregate_iqm(mats),
            "normalized_iqm_ci": list(
                agg.stratified_bootstrap_ci(scores, agg.aggregate_iqm, **boot)
            ),
            "normalized_mean": agg.aggregate_mean(mats),
            "normalized_mean_ci": list(
                agg.stratified_bootstrap_ci(scores, agg.aggregate_mean, **boot)
            ),
        }
    return out


def _f(value: float | None, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def _ci(point: float | None, ci: Sequence[float | None], digits: int = 3) -> str:
    return f"{_f(point, digits)} [{_f(ci[0], digits)}, {_f(ci[1], digits)}]"


def _pct(point: float | None, ci: Sequence[float | None] | None = None) -> str:
    if point is None:
        return "n/a"
    text = f"{100 * point:+.1f} %"
    return text if ci is None else f"{text} [{100 * ci[0]:+.1f}, {100 * ci[1]:+.1f}]"


def _stress_label(kwargs: dict[str, Any]) -> str:
    """``{sensor_noise_scale: 2, action_delay_steps: 3}`` -> its column's words."""
    words = {"sensor_noise_scale": "noise x{}", "action_delay_steps": "delay {} periods"}
    return ", ".join(words.get(k, k + " {}").format(v) for k, v in kwargs.items())


def _ids(job_ids: list[str]) -> str:
    return f" ({', '.join(job_ids)})" if job_ids else ""


def _versus_cells(c: dict[str, Any]) -> list[str]:
    """Improvement [CI], per seed, energy ratio and P(better) of a paired comparison: the
    table cells."""
    per = ", ".join(f"{k}: {_pct(v)}" for k, v in c["relative_improvement_per_seed"].items())
    gain = _pct(c["relative_improvement"], c["relative_improvement_ci"])
    return [gain, per, _f(c["energy_ratio"], 2), _f(c["p_better"], 2)]


def _versus_base_lines(ranked: list[tuple[str, dict[str, Any]]]) -> list[str]:
    rows = [(n, s) for n, s in ranked if "vs_base" in s]
    if not rows:
        return []
    return [
        "",
        "Paired with each learned method's own base controller on the same episodes (the "
        "same statistics as against the reference).",
        "",
        markdown_table(
            ["controller", "base", *VERSUS_COLUMNS],
            [[name, f"`{s['vs_base']['base']}`", *_versus_cells(s["vs_base"])] for name, s in rows],
        ),
    ]


def leaderboard_markdown(board: dict[str, Any]) -> str:
    """The leaderboard as markdown tables (rows by mean RMS, best first)."""
    lines = _header_lines(board)
    for split, part in board["splits"].items():
        lines += ["", f"## Split `{split}`"]
        for env_id, ctrls in part["scenarios"].items():
            lines += _scenario_lines(env_id, ctrls, board)
        if part["aggregate"]:
            lines += _aggregate_lines(part, board["reference"])
    lines += ["", "## Figures", ""]
    lines += [f"![{name}]({name})" for name in board.get("figures", [])]
    return "\n".join(lines) + "\n"


def _header_lines(board: dict[str, Any]) -> list[str]:
    st, jobs = board["settings"], board["jobs"]
    some = " (a row's seeds: those finished)" if jobs["failed"] or jobs["not_finished"] else ""
    return [
        f"# Leaderboard of sweep `{board['sweep']}`",
        "",
        f"Regenerate with `{board['command']}`.",
        "",
        f"Episode RMS tracking error in metres (a failure is scored over the whole episode, "
        f"docs/design.md, Scoring) on {st['episodes']} paired episodes per split and scenario "
        f"(benchmark seed {st['benchmark_seed']}); learned methods over training seeds "
        f"{st['seeds']}{some}. Intervals: 95 % percentile bootstrap, {N_RESAMPLES} resamples, "
        "two-way over training seeds x episodes (the reference read on the same drawn "
        "episodes for the relative improvement), stratified by scenario for the aggregates.",
        "",
        f"Jobs: {len(jobs['finished'])} finished, {len(jobs['failed'])} failed"
        f"{_ids(jobs['failed'])}, {len(jobs['not_finished'])} not finished"
        f"{_ids(jobs['not_finished'])}.",
    ]


def _scenario_lines(
    env_id: str, ctrls: dict[str, dict[str, Any]], board: dict[str, Any]
) -> list[str]:
    """One scenario's table, its pairing with the reference and with each method's base."""
    st, ref = board["settings"], board["reference"]
    ranked = sorted(ctrls.items(), key=lambda kv: kv[1]["mean_rms_m"])
    stressed = any("stress_failure_rate" in s for s in ctrls.values())
    stress_column = [f"failure rate under {_stress_label(st['stress'])}"] if stressed else []
    lines = [
        "",
        f"### {env_id}",
        "",
        markdown_table(
            [*SCENARIO_COLUMNS, *stress_column],
            [_scenario_row(name, s, st["seeds"], stressed=stressed) for name, s in ranked],
        ),
    ]
    vs = [(n, s) for n, s in ranked if "vs_reference" in s]
    if vs:
        lines += [
            "",
            f"Paired with `{ref}` on the same episodes: relative improvement "
            "1 - mean RMS / reference's per training seed, its mean over seeds "
            "[95 % CI, two-way over seeds x paired episodes]; energy ratio; P(better) over "
            "paired episodes; "
            "normalised score (RMS / reference's RMS, per episode).",
            "",
            markdown_table(
                ["controller", *VERSUS_COLUMNS, "normalised mean / IQM"],
                [
                    [
                        name,
                        *_versus_cells(s["vs_reference"]),
                        f"{_f(s['normalized_score_mean'])} / {_f(s['normalized_score_iqm'])}",
                    ]
                    for name, s in vs
                ],
            ),
        ]
    return lines + _versus_base_lines(ranked)


def _scenario_row(
    name: str, s: dict[str, Any], seeds: list[int], *, stressed: bool
) -> list[object]:
    """One controller's row of a scenario's table (:data:`SCENARIO_COLUMNS`)."""
    per_seed = ", ".join(f"{k}: {_f(v)}" for k, v in s["seed_mean_rms_m"].items())
    # A seed whose job failed is missing from the row: the row says so.
    short = s["training_seeds"] and len(s["training_seeds"]) < len(seeds)
    row = [
        name,
        f"{s['seeds']} of {len(seeds)}" if short else s["seeds"],
        _ci(s["mean_rms_m"], s["mean_rms_ci_m"]),
        _ci(s["iqm_rms_m"], s["iqm_rms_ci_m"]),
        per_seed,
        _f(s["failure_rate"]),
        _f(s["cvar90_rms_m"]),
        _f(s["safety_events_per_episode"], 2),
        f"{_f(s['missed_bumps_per_episode'], 2)} / {_f(s['false_alarms_per_episode'], 2)}",
        _f(s["energy_n2m2s"], 1),
    ]
    return row + ([_f(s.get("stress_failure_rate"))] if stressed else [])


def _aggregate_lines(part: dict[str, Any], ref: str) -> list[str]:
    """The table across scenarios of the normalised score."""
    lines = [
        "",
        f"### Across scenarios: normalised score (RMS / `{ref}`'s RMS), lower is better",
        "",
        "Ranked by the mean, which counts a failed episode's completed error in "
        "full. The IQM pools every scenario's episodes and leaves out the best and "
        "worst quarter of the pool, so failures in up to a quarter of it, even all of "
        "one scenario's, can leave it unchanged: read it beside the failure rate and "
        "the safety events (means over the scenarios' episodes).",
        "",
    ]
    table = []
    for name, a in sorted(part["aggregate"].items(), key=lambda kv: kv[1]["normalized_mean"]):
        rows = [part["scenarios"][env_id][name] for env_id in a["scenarios"]]
        table.append(
            [
                name,
                len(a["scenarios"]),
                _ci(a["normalized_iqm"], a["normalized_iqm_ci"]),
                _ci(a["normalized_mean"], a["normalized_mean_ci"]),
                _f(float(np.mean([r["failure_rate"] for r in rows]))),
                _f(float(np.mean([r["safety_events_per_episode"] for r in rows])), 2),
            ]
        )
    return [*lines, markdown_table(AGGREGATE_COLUMNS, table)]
