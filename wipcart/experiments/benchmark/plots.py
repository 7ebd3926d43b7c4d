"""Figures: the paper's Fig. 6, 7, 10, 11, 13, 14 from simulation, and the benchmark's plots."""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from wipcart.baselines import VARIANTS
from wipcart.core.checks import check_choice
from wipcart.evaluation.rollout import Trace

# A colour per variant: the legend's labels are the variants' own (Variant.label).
_COLORS = {
    "lqr": "tab:gray",
    "lqr_dob": "tab:purple",
    "lqr_dob_ff": "tab:red",
    "lqr_dob_ff_handforce": "tab:brown",
    "lqr_dob_ff_analytic": "tab:orange",
    "lqr_dob_ff_exact": "tab:blue",
    "lqr_dob_ff_2dof": "tab:green",
    "lqr_dob_ff_tuned": "tab:pink",
}


def variant_style(name: str) -> tuple[str, str]:
    """``(colour, legend label)`` of the controller variant ``name`` (one of ``VARIANTS``)."""
    check_choice(name, VARIANTS, "controller variant")
    return _COLORS[name], VARIANTS[name].label


def save_figure(fig: Any, path: Path) -> str:
    """Save ``fig`` to ``path`` (120 dpi), close it and return the file name."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path.name


def _estimate(trace: Trace) -> np.ndarray:
    est = trace["ctrl_tau_d_hat_nm"]
    return est if est.ndim == 1 else est[:, 0]


def fig6(out: Path, obs: dict[str, Any]) -> str:
    """Applied and estimated disturbance torque (ObserverTest)."""
    tr = obs["_trace"]
    t = tr["time_s"]
    on = t >= tr.params["test_force_start_s"]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(t, np.where(on, obs["applied_torque_nm"], 0.0), "k:", label="moment  F h")
    ax.plot(
        t,
        np.where(on, obs["equivalent_pitch_torque_nm"], 0.0),
        "k--",
        label="equivalent pitch torque  u . d",
    )
    ax.plot(tr["ctrl_time_s"], _estimate(tr), "tab:red", label="estimated (reduced-order DOB)")
    ax.axvline(
        tr.params["test_force_start_s"] + obs["observer_settling_time_s"],
        color="0.6",
        lw=0.8,
        ls=":",
        label=f"2 % settled ({obs['observer_settling_time_s']:.2f} s)",
    )
    ax.set(
        xlabel="time [s]",
        ylabel="disturbance torque [N m]",
        title="Fig. 6: applied and estimated disturbance",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, out / "fig6_observer.png")


def fig7(out: Path, obs: dict[str, Any]) -> str:
    """Inclination angle and wheel displacement for growing disturbances (LQR only)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 4.6), sharex=True)
    for tr, row in zip(obs["_offset_traces"], obs["offsets"], strict=True):
        label = f"F = {row['force_n']:.0f} N  (tau_d = {row['applied_torque_nm']:.0f} N m)"
        a1.plot(tr["time_s"], np.degrees(tr["pitch_rad"]), label=label)
        a2.plot(tr["time_s"], tr["x"])
    a1.set(ylabel="inclination psi [deg]", title="Fig. 7: offsets grow with the disturbance")
    a2.set(xlabel="time [s]", ylabel="wheel displacement [m]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.legend(fontsize=7)
    return save_figure(fig, out / "fig7_offsets.png")


def wheel_figure(out: Path, traces: dict[str, Trace], name: str, title: str) -> str:
    """Reference and measured wheel displacement per controller (Fig. 10, 13)."""
    fig, ax = plt.subplots(figsize=(6, 3.4))
    first = next(iter(traces.values()))
    ax.plot(first["time_s"], first["x_ref"], "k--", label="reference")
    for key, tr in traces.items():
        color, label = variant_style(key)
        ax.plot(tr["time_s"], tr["x"], color=color, label=label)
    ax.set(xlabel="time [s]", ylabel="wheel displacement [m]", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, out / name)


def pitch_estimate_figure(
    out: Path,
    traces: dict[str, Trace],
    name: str,
    title: str,
    marks: Sequence[float] = (),
) -> str:
    """Inclination and estimated disturbance per controller (Fig. 11, 14); vertical lines at
    the times ``marks`` (s)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 4.8), sharex=True)
    for key, tr in traces.items():
        color, label = variant_style(key)
        a1.plot(tr["time_s"], np.degrees(tr["pitch_rad"]), color=color, label=label)
        if "ctrl_tau_d_hat_nm" in tr.columns:
            est = tr["ctrl_tau_d_hat_nm"]
            tc = tr["ctrl_time_s"]
            if est.ndim == 1:
                a2.plot(tc, est, color=color, label=f"{label}: tau_d_hat")
            else:
                a2.plot(tc, est[:, 0], color=color, label=f"{label}: d_psi_hat")
                a2.plot(tc, est[:, 1], color=color, ls="-.", label=f"{label}: d_theta_hat")
    ref = next(iter(traces.values()))
    a2.plot(ref["time_s"], ref["tau_d_psi_nm"], "k:", lw=1, label="true d_psi")
    a2.plot(ref["time_s"], ref["tau_d_theta_nm"], "k--", lw=1, label="true d_theta")
    for t in marks:
        for a in (a1, a2):
            a.axvline(t, color="0.4", ls="--", lw=0.8)
    a1.set(ylabel="inclination psi [deg]", title=title)
    a2.set(xlabel="time [s]", ylabel="disturbance [N m]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.legend(fontsize=6)
    a2.legend(fontsize=6, ncol=2)
    return save_figure(fig, out / name)


def reproduction_figures(
    out: Path,
    obs: dict[str, Any],
    ramp: dict[str, Any],
    cart: dict[str, Any],
    cart_break: dict[str, dict[str, float]],
) -> list[str]:
    """Write the six figures; return their file names."""
    shown = ("lqr", "lqr_dob_ff", "lqr_dob_ff_handforce", "lqr_dob_ff_analytic", "lqr_dob_ff_2dof")
    ramp_tr = {k: ramp["_traces"][k] for k in shown}
    cart_tr = {k: cart["_traces"][k] for k in shown}
    marks = sorted({b["time_s"] for b in cart_break.values() if np.isfinite(b["time_s"])})
    return [
        fig6(out, obs),
        fig7(out, obs),
        wheel_figure(
            out, ramp_tr, "fig10_ramp_wheel.png", "Fig. 10: wheel trajectory, 10 deg ramp"
        ),
        pitch_estimate_figure(
            out,
            {k: ramp_tr[k] for k in ("lqr_dob_ff", "lqr_dob_ff_handforce")},
            "fig11_ramp_pitch_estimate.png",
            "Fig. 11: inclination and estimated disturbance, ramp",
        ),
        wheel_figure(
            out,
            cart_tr,
            "fig13_cart_wheel.png",
            "Fig. 13: wheel trajectory, pushing a cart up the ramp",
        ),
        pitch_estimate_figure(
            out,
            {k: cart_tr[k] for k in ("lqr_dob_ff", "lqr_dob_ff_handforce")},
            "fig14_cart_pitch_estimate.png",
            "Fig. 14: cart up the ramp (dashed: breakaway)",
            marks,
        ),
    ]


_METRIC_LABELS = {
    "rms_tracking_error_m": "RMS tracking error [m]",
    "final_tracking_error_m": "final (steady-state) error [m]",
    "max_tracking_error_m": "max tracking error [m]",
}


def benchmark_figures(
    out: Path,
    rows: list[dict[str, Any]],
    names: list[str],
    env_ids: list[str],
    traces: Mapping[tuple[str, str], Mapping[str, np.ndarray]],
) -> list[str]:
    """Per env: metric distributions per controller, and episode 0 under each controller
    (``traces[env_id, name]``, the controllers without one left out)."""
    files = []
    for env_id in env_ids:
        short = env_id.split("/")[1]
        fig, axes = plt.subplots(1, len(_METRIC_LABELS), figsize=(4 * len(_METRIC_LABELS), 3.6))
        for ax, (metric, label) in zip(axes, _METRIC_LABELS.items(), strict=True):
            data = [
                [float(r[metric]) for r in rows if r["env_id"] == env_id and r["controller"] == n]
                for n in names
            ]
            ax.boxplot(data, showmeans=True)
            ax.set_xticks(range(1, len(names) + 1), names, rotation=30, ha="right", fontsize=8)
            for i, d in enumerate(data, start=1):
                jitter = np.linspace(-0.15, 0.15, len(d)) if len(d) > 1 else [0.0]
                ax.plot(i + np.asarray(jitter), d, ".", alpha=0.3, ms=3)
            ax.set(ylabel=label)
            ax.grid(alpha=0.3, axis="y")
        fig.suptitle(f"{short}: distributions over paired episodes")
        files.append(save_figure(fig, out / f"{short}_distributions.png"))
        fig, ax = plt.subplots(figsize=(6.5, 3.6))
        drawn_ref = False
        for n in names:
            if (env_id, n) not in traces:
                continue
            tr = traces[env_id, n]
            if not drawn_ref:
                ax.plot(tr["time_s"], tr["x_ref"], "k--", label="reference")
                drawn_ref = True
            ax.plot(tr["time_s"], tr["x"], label=n)
        ax.set(
            xlabel="time [s]",
            ylabel="wheel displacement [m]",
            title=f"{short}: episode 0 under each controller",
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        files.append(save_figure(fig, out / f"{short}_episode0.png"))
    return files


def plot_learning_curve(out: Path) -> Path | None:
    """``learning_curve.png`` of a run directory from its ``eval.csv`` and ``manifest.json``:
    RMS tracking error against env steps."""
    if not (out / "eval.csv").exists():
        return None
    manifest = json.loads((out / "manifest.json").read_text())
    with open(out / "eval.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    save_figure(learning_curve_figure(rows, manifest, out.name), out / "learning_curve.png")
    return out / "learning_curve.png"


def learning_curve_figure(rows: list[dict[str, str]], manifest: dict[str, Any], name: str) -> Any:
    """The learning curve of ``eval.csv``'s ``rows``: its title fits the figure and the
    y-axis reads in metres, never as an offset from a value printed apart."""
    steps = [int(r["timesteps"]) * manifest.get("action_repeat", 1) for r in rows]
    rms = [float(r["rms_tracking_error_m"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.plot(steps, rms, "o-", ms=3, label=name)
    # The column "falls" counts every failure (a fall, a lost cart): mark those evaluations.
    failed = [(x, y) for x, y, r in zip(steps, rms, rows, strict=True) if int(r["falls"])]
    if failed:
        ax.plot(*zip(*failed, strict=True), "kx", ms=8)
    episodes = manifest["config"]["eval_episodes"]
    ax.set(xlabel="env steps", ylabel="RMS tracking error [m]")
    ax.set_title(
        f"learning curve: deterministic, {episodes} fixed train-split episodes\n(x: a failure)",
        fontsize=10,
    )
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig
