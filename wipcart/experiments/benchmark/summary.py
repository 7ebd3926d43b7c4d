"""Statistics of a benchmark and its markdown tables: per controller, and paired against the
reference controller (:data:`REFERENCE_CONTROLLER`)."""

from __future__ import annotations

from typing import Any

from wipcart.core.tables import markdown_table
from wipcart.evaluation.metrics import FAILURE_ERROR_M
from wipcart.experiments.stats import paired as stats
from wipcart.experiments.stats.seeds import cvar

REFERENCE_CONTROLLER = "lqr_dob_ff"
SUMMARY_METRICS = (
    "rms_tracking_error_m",
    "max_tracking_error_m",
    "final_tracking_error_m",
    "safety_events",
    "collisions_missed",
    "false_alarms",
    "failed",
    "fell",
    "energy_n2m2s",
)
SUMMARY_HEADER = (
    "controller",
    "RMS error [m]",
    "IQM RMS [m]",
    "CVaR 90 % RMS [m]",
    "final error [m]",
    "failures",
    "safety events / ep (missed bumps, false alarms)",
    "energy",
    "Δ RMS vs ref [m]",
    "P(better than ref)",
)


def benchmark_summary(
    rows: list[dict[str, Any]], names: list[str], env_ids: list[str]
) -> dict[str, Any]:
    """Mean and IQM with 95 % bootstrap CIs per controller, failure rate and CVaR 90 % of the
    RMS error (the mean of the worst decile), and paired comparisons: bootstrap for the
    continuous metrics, McNemar's exact test for the failures."""
    reference = REFERENCE_CONTROLLER if REFERENCE_CONTROLLER in names else names[0]
    result: dict[str, Any] = {"reference_controller": reference, "envs": {}}
    for env_id in env_ids:
        by_ctrl = {
            n: sorted(
                (r for r in rows if r["env_id"] == env_id and r["controller"] == n),
                key=lambda r: int(r["episode"]),
            )
            for n in names
        }
        # A controller without rows here (a partial table) has nothing to summarise.
        by_ctrl = {n: rs for n, rs in by_ctrl.items() if rs}
        env_res: dict[str, Any] = {"controllers": {}, "comparisons": {}}
        for n, rs in by_ctrl.items():
            env_res["controllers"][n] = {
                m: stats.summarize([float(r[m]) for r in rs]) for m in SUMMARY_METRICS
            }
            env_res["controllers"][n]["episodes"] = len(rs)
            rms = [float(r["rms_tracking_error_m"]) for r in rs]
            env_res["controllers"][n]["rms_cvar90_m"] = cvar(rms)
            env_res["controllers"][n]["failure_rate"] = sum(int(r["failed"]) for r in rs) / len(rs)
        ref_rows = by_ctrl.get(reference, [])
        ref_episodes = [int(r["episode"]) for r in ref_rows]
        for n, rs in by_ctrl.items():
            # Paired on the same episodes only (both lists are sorted by episode).
            if n == reference or [int(r["episode"]) for r in rs] != ref_episodes:
                continue
            env_res["comparisons"][n] = {
                m: stats.compare([float(r[m]) for r in rs], [float(r[m]) for r in ref_rows])
                for m in ("rms_tracking_error_m", "final_tracking_error_m", "safety_events")
            }
            env_res["comparisons"][n]["failed"] = stats.paired_failures(
                [int(r["failed"]) for r in rs], [int(r["failed"]) for r in ref_rows]
            )
            env_res["comparisons"][n]["safety"] = stats.safety_non_inferiority(
                [float(r["safety_events"]) for r in rs],
                [float(r["safety_events"]) for r in ref_rows],
                [int(r["failed"]) for r in rs],
                [int(r["failed"]) for r in ref_rows],
            )
        result["envs"][env_id] = env_res
    return result


def summary_markdown(summary: dict[str, Any]) -> str:
    """A table per env: mean [95 % CI] and IQM per controller, and the paired comparison;
    below it, the controllers whose failed episodes differ from the reference's."""
    ref = summary["reference_controller"]
    s = summary["settings"]
    lines = [
        f"Benchmark: {s['episodes']} paired episodes per controller, split `{s['split']}`, "
        f"seed {s['seed']}. Mean [95 % bootstrap CI]; IQM = interquartile mean; CVaR 90 % = "
        "mean of the worst decile; failures = falls, lost carts and blow-ups, each scored over "
        f"the registered length (the steps it lost count the error's cap of {FAILURE_ERROR_M:g} m, "
        "full torque "
        "and every bump they held as missed); safety events = failures, tilt-margin entries, "
        "missed bumps and false alarms (the last two in brackets); energy = mean of the "
        "integral of torque squared [N^2 m^2 s]. "
        f"Comparisons are paired against `{ref}` (lower is better).",
    ]
    for env_id, env_res in summary["envs"].items():
        lines += [
            "",
            f"### {env_id}",
            "",
            markdown_table(SUMMARY_HEADER, _summary_rows(env_res, ref)),
        ]
        paired = [
            f"`{name}` {f['only_candidate']} / {f['only_baseline']} (p = {f['p_value']:.2g})"
            for name, cmp_ in env_res["comparisons"].items()
            if (f := cmp_["failed"])["only_candidate"] + f["only_baseline"]
        ]
        if paired:
            lines += [
                "",
                f"Failures paired against `{ref}` (episodes failed only by the controller / "
                "only by the reference; exact two-sided McNemar p): " + "; ".join(paired) + ".",
            ]
        lines += _safety_lines(env_res["comparisons"], ref)
    return "\n".join(lines) + "\n"


def _summary_rows(env_res: dict[str, Any], ref: str) -> list[list[str]]:
    """One row per controller of an env's table (:data:`SUMMARY_HEADER`)."""
    rows = []
    for name, res in env_res["controllers"].items():
        rms = res["rms_tracking_error_m"]
        cmp_ = env_res["comparisons"].get(name, {}).get("rms_tracking_error_m")
        delta = (
            f"{cmp_['mean_difference']:+.3f} [{cmp_['difference_ci_low']:+.3f}, "
            f"{cmp_['difference_ci_high']:+.3f}]"
            if cmp_
            else "reference"
            if name == ref
            else "-"
        )
        rows.append(
            [
                f"`{name}`",
                _ci(rms),
                f"{rms['iqm']:.3f}",
                f"{res['rms_cvar90_m']:.3f}",
                _ci(res["final_tracking_error_m"]),
                f"{round(res['failure_rate'] * res['episodes'])}/{res['episodes']}",
                f"{res['safety_events']['mean']:.2f} ({res['collisions_missed']['mean']:.2f}, "
                f"{res['false_alarms']['mean']:.2f})",
                f"{res['energy_n2m2s']['mean']:.0f}",
                delta,
                f"{cmp_['probability_of_improvement']:.2f}" if cmp_ else "-",
            ]
        )
    return rows


def _safety_lines(comparisons: dict[str, Any], ref: str) -> list[str]:
    """The safety verdict per controller: non-inferior to ``ref`` or not, and whether the
    episodes are enough to decide
    (:func:`~wipcart.experiments.stats.paired.safety_non_inferiority`)."""
    verdicts = []
    for name, cmp_ in comparisons.items():
        if "safety" not in cmp_:  # a summary written before the criterion
            continue
        v = cmp_["safety"]
        verdict = "non-inferior" if v["non_inferior"] else "not shown non-inferior"
        if not v["enough_episodes"]:
            verdict += f" (indicative: {v['episodes']} < {stats.NON_INFERIORITY_EPISODES} episodes)"
        verdicts.append(
            f"`{name}` Δ events/ep {v['events_difference']:+.3f} "
            f"(upper {v['events_upper_bound']:+.3f}), "
            f"failures {v['failures']} vs {v['reference_failures']} "
            f"(allowed {v['failures_allowed']:g}): {verdict}"
        )
    if not verdicts:
        return []
    return [
        "",
        f"Safety against `{ref}` (non-inferior: 95 % paired bootstrap upper bound of Δ safety "
        f"events per episode <= +{stats.SAFETY_EVENTS_MARGIN:g} and failures <= the "
        f"reference's + {stats.FAILURES_MARGIN_PER_1000} per 1000 episodes, decided on "
        f"{stats.NON_INFERIORITY_EPISODES} paired episodes): " + "; ".join(verdicts) + ".",
    ]


def _ci(s: dict[str, float]) -> str:
    return f"{s['mean']:.3f} [{s['mean_ci_low']:.3f}, {s['mean_ci_high']:.3f}]"
