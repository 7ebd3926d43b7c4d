"""The physics convergence study (``wipcart physics-check``): do the headline figures hold
when a reviewer changes the MuJoCo release, the timestep, the solver or the contacts?

:func:`check` records the runs of :mod:`~wipcart.experiments.physics.physics_runs` that are
missing for the installed MuJoCo and writes the tables of every recorded run: per
physics, lost-cart rule and controller row, the mean RMS tracking error and its relative
change from the reference (the default setting on :data:`REFERENCE_RELEASE`), the
failures with the exact paired (McNemar) p value against the reference's on the same
episodes, safety events per episode, and the peak grip force's quantiles. A setting
converges when every row's RMS is within :data:`RMS_TOLERANCE`, no failure count differs
at p <= :data:`P_THRESHOLD`, and the rows rank the same by RMS.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from wipcart.core.checks import check_choice
from wipcart.core.errors import UsageError
from wipcart.core.files import write_text_atomic
from wipcart.core.tables import markdown_table
from wipcart.experiments.benchmark.specs import controller_name
from wipcart.experiments.physics import grip_event
from wipcart.experiments.physics.physics_runs import (
    BASES,
    EPISODE_SETS,
    GRIP_RULES,
    SETTINGS,
    read_run,
    run_path,
    run_setting,
    write_run,
)
from wipcart.experiments.stats.paired import paired_failures

# The release constraints.in pins, on which the committed tables were made.
REFERENCE_RELEASE = "4.1.0"
RMS_TOLERANCE = 0.03
P_THRESHOLD = 0.05


def row_summary(row: Mapping[str, Any], rule: str) -> dict[str, Any]:
    """Headline statistics of one controller row's episodes (:func:`columns`) under one
    lost-cart rule."""
    m = {key: np.asarray(values) for key, values in row[rule].items()}
    # The failure events of wipcart.envs.task.FAILURE_EVENTS, as the metrics name them.
    failed = np.maximum.reduce([m["fell"], m["cart_lost"], m["physics_error"]])
    q50, q90, q99 = np.quantile(row["peak_grip_force_n"], [0.5, 0.9, 0.99])
    return {
        "episodes": len(failed),
        "rms_tracking_error_m": float(np.mean(m["rms_tracking_error_m"])),
        "fell": int(m["fell"].sum()),
        "cart_lost": int(m["cart_lost"].sum()),
        "physics_error": int(m["physics_error"].sum()),
        "failed": int(failed.sum()),
        "failed_per_episode": failed,
        "safety_events_per_episode": float(np.mean(m["safety_events"])),
        "peak_grip_q50_q90_q99_n": [float(q50), float(q90), float(q99)],
    }


def read_runs(out: Path) -> list[dict[str, Any]]:
    """Every recorded run under ``out``, sorted by base, release and setting."""
    runs = [read_run(p) for p in out.glob("mujoco-*/*/*.json.gz")]
    bases, settings = list(BASES), list(SETTINGS)
    return sorted(
        runs,
        key=lambda r: (bases.index(r["base"]), r["mujoco"], settings.index(r["setting"])),
    )


def _reference(runs: Sequence[Mapping[str, Any]], base: str, release: str) -> Mapping[str, Any]:
    for run in runs:
        if (run["base"], run["mujoco"], run["setting"]) == (base, release, "default"):
            return run
    raise UsageError(
        f"no run of {base!r} at its default setting on MuJoCo {release} to compare with; "
        f"run `wipcart physics-check --physics {base} --setting default` with MuJoCo "
        f"{release} installed"
    )


def _pooled(run: Mapping[str, Any], controller: str, rule: str) -> dict[str, Any]:
    per_env = list(run["rows"][controller].values())
    pooled: dict[str, Any] = {
        "peak_grip_force_n": [x for env in per_env for x in env["peak_grip_force_n"]]
    }
    pooled[rule] = {key: [x for env in per_env for x in env[rule][key]] for key in per_env[0][rule]}
    return row_summary(pooled, rule)


def compare(
    run: Mapping[str, Any], reference: Mapping[str, Any], rule: str
) -> dict[str, dict[str, Any]]:
    """Per controller row of ``run``: its pooled statistics under ``rule``, the relative RMS
    difference from ``reference``, the failures' p value and whether the row converged."""
    out = {}
    for controller in run["rows"]:
        row = _pooled(run, controller, rule)
        ref = _pooled(reference, controller, rule)
        row["rms_change"] = row["rms_tracking_error_m"] / ref["rms_tracking_error_m"] - 1.0
        # The same episodes: McNemar's exact test on the episodes failed by one of the two.
        paired = paired_failures(row["failed_per_episode"], ref["failed_per_episode"])
        row["failed_p"] = paired["p_value"]
        row["converged"] = abs(row["rms_change"]) <= RMS_TOLERANCE and row["failed_p"] > P_THRESHOLD
        out[controller] = row
    return out


def _ranking(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    return sorted(rows, key=lambda c: rows[c]["rms_tracking_error_m"])


def _rate(run: Mapping[str, Any]) -> str:
    rate = run.get("env_steps_per_s")
    return "–" if rate is None else f"{rate:,.0f}"


def _cell(row: Mapping[str, Any]) -> str:
    rms = f"{row['rms_tracking_error_m']:.3f} m ({100 * row['rms_change']:+.1f} %)"
    failed = f"{row['failed']} failed (p {row['failed_p']:.2f})"
    return f"{rms}, {failed}, {row['safety_events_per_episode']:.2f} events/ep"


def table_markdown(
    runs: Sequence[Mapping[str, Any]], base: str, reference_release: str, rule: str
) -> str:
    """The convergence table of the runs of ``base`` under one lost-cart rule (Markdown)."""
    runs = [run for run in runs if run["base"] == base]
    reference = _reference(runs, base, reference_release)
    ref_rank = _ranking(compare(reference, reference, rule))
    controllers = list(reference["rows"])
    table = []
    for run in runs:
        rows = compare(run, reference, rule)
        same = _ranking(rows) == ref_rank
        ok = same and all(r["converged"] for r in rows.values())
        table.append(
            [
                run["mujoco"],
                run["setting"],
                _rate(run),
                *(_cell(rows[c]) for c in controllers),
                "same" if same else "changed",
                "yes" if ok else "no",
            ]
        )
    header = ["MuJoCo", "setting", "steps/s", *controllers, "ranking", "converged"]
    return markdown_table(header, table)


def peaks_markdown(runs: Sequence[Mapping[str, Any]], base: str) -> str:
    """The peak grip force's quantiles (N) per run of ``base`` and controller row."""
    runs = [run for run in runs if run["base"] == base]
    controllers = list(runs[0]["rows"])
    rule = next(iter(GRIP_RULES))
    rows = [
        [
            run["mujoco"],
            run["setting"],
            *(
                " / ".join(f"{v:.0f}" for v in _pooled(run, c, rule)["peak_grip_q50_q90_q99_n"])
                for c in controllers
            ),
        ]
        for run in runs
    ]
    return markdown_table(["MuJoCo", "setting", *controllers], rows)


def _refuse_other_runs(out: Path, episodes: Sequence[tuple[str, int]], controllers: list[str]):
    """UsageError if ``out`` holds runs of another episode set or other controller rows."""
    wanted = [list(e) for e in episodes]
    for run in read_runs(out):
        if run["episode_set"] != wanted or list(run["rows"]) != controllers:
            raise UsageError(
                f"{out} holds runs of other episodes or controllers ({run['episode_set']}, "
                f"{list(run['rows'])}); compare like with like: choose another --out"
            )


def tables_markdown(runs: Sequence[Mapping[str, Any]], reference_release: str) -> str:
    """Every convergence table of ``runs`` (per physics and rule), then the peak grip forces."""
    bases = list(dict.fromkeys(r["base"] for r in runs))
    sections = [
        f"## {base}, lost cart after {rule}\n\n{BASES[base].doc}.\n\n"
        f"{table_markdown(runs, base, reference_release, rule)}\n"
        for base in bases
        for rule in GRIP_RULES
    ]
    sections += [
        f"## {base}, peak grip force per episode: median / 90th / 99th percentile (N)\n\n"
        f"{peaks_markdown(runs, base)}\n"
        for base in bases
    ]
    return "\n".join(sections)


def check(
    out: Path,
    bases: Sequence[str],
    settings: Sequence[str],
    controllers: Sequence[str],
    *,
    workers: int = 2,
    reference_release: str = REFERENCE_RELEASE,
    episode_set: str = "canonical",
) -> str:
    """Run the (physics, setting) pairs not yet recorded under ``out`` for the installed
    MuJoCo, then write and return the convergence tables of every run there
    (``out/convergence.md``)."""
    for name in bases:
        check_choice(name, BASES, "physics base", UsageError)
    for name in settings:
        check_choice(name, SETTINGS, "physics setting", UsageError)
    check_choice(episode_set, EPISODE_SETS, "episode set", UsageError)
    episodes = EPISODE_SETS[episode_set]
    names = [controller_name(c) for c in controllers]
    _refuse_other_runs(out, episodes, names)
    for base in bases:
        for name in settings:
            if not run_path(out, mujoco.__version__, base, name).exists():
                write_run(
                    run_setting(base, name, controllers, episode_set=episodes, workers=workers), out
                )
    text = tables_markdown(read_runs(out), reference_release)
    write_text_atomic(out / "convergence.md", text)
    return text


def grip_figure(out: Path) -> str | None:
    """Record the grip force around the loss of the ``-v1`` PushCartBump episode 242 on the
    installed release (:mod:`~wipcart.experiments.physics.grip_event`) and draw every release's."""
    grip_event.record(out)
    return grip_event.figure(out)
