"""``wipcart reproduce``: the paper's experiments on the nominal parameters, paper vs simulation.

Every number comes from a simulation run here; the paper's values (:data:`PAPER`) are
quoted from the seed text and never enter a measurement. Two of them are design targets
of the baselines and are taken from there: the observer's 4 s settling time
(:data:`~wipcart.baselines.controllers.OBSERVER_SETTLING_S`) and the 0.4 m uncompensated
ramp error the LQR weights are calibrated for (:data:`~wipcart.baselines.lqr.CALIBRATION_ERROR_M`).
Error definitions (:mod:`wipcart.evaluation.metrics`): steady-state error = mean |e| over
the last ``STEADY_WINDOW_S`` (2 s) of an episode, after the reference has stopped.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from wipcart.baselines import margins
from wipcart.baselines.controllers import OBSERVER_SETTLING_S
from wipcart.baselines.identification import compensating_direction, equivalent_pitch_row
from wipcart.baselines.lqr import (
    CALIBRATION_ERROR_M,
    CALIBRATION_SLOPE_DEG,
    calibrated_weights,
    static_wheel_error_m,
)
from wipcart.baselines.observer import SETTLING_FRACTION
from wipcart.calibration import identify
from wipcart.calibration.factory import controller
from wipcart.core.files import json_text, write_text_atomic
from wipcart.core.progress import progress_bar
from wipcart.core.version import __version__
from wipcart.evaluation.metrics import episode_metrics, match_bumps, steady_steps
from wipcart.evaluation.rollout import Trace, episode_seed, rollout
from wipcart.experiments.benchmark import plots

FIG7_FORCES_N = (5.0, 10.0, 15.0, 20.0)
COMPARED = (
    "lqr",
    "lqr_dob",
    "lqr_dob_ff",
    "lqr_dob_ff_handforce",
    "lqr_dob_ff_analytic",
    "lqr_dob_ff_exact",
    "lqr_dob_ff_2dof",
)
DETECTOR_EPISODES = 30
BUMP_FREE_IDS = ("wipcart/RampTraverse-v2", "wipcart/PushCartRamp-v2", "wipcart/PullCart-v2")
# The paper's experiments run with ideal sensing (the true state, no delay), as the paper
# reports them; the report also shows the rows and the detector under -v2's default sensing.
IDEAL: dict[str, Any] = {"sensor_noise_scale": 0.0, "action_delay_steps": 0}
SENSING_CASES: dict[str, dict[str, Any]] = {
    "ideal": IDEAL,
    "default (-v2)": {},
    "2x noise": {"sensor_noise_scale": 2.0},
}
MARGIN_DELAYS = (0, 1, 3)
# The tuned rows the README's leaderboard ranks (docs/classical.md; wipcart tune wrote them
# for these ids' robots).
TUNED_IDS = ("wipcart/PushCartRamp-v2", "wipcart/PullCart-v2", "wipcart/PushCartBump-v2")
# Effects a real robot has and the nominal simulation does not, tried on the two steady
# errors smaller than the paper's: the robustness table's sensor noise (docs/learned.md,
# "Robustness on -v1"), a delay, an IMU pitch bias, and a D whose scale is off (each noisy
# case over GAP_SEEDS).
GAP_SEEDS = 4
GAP_CASES: dict[str, dict[str, Any]] = {
    "nominal": {},
    "sensor noise": {
        "sensor_noise_std": {
            "pitch_rad": 0.002,
            "pitch_rate_radps": 0.02,
            "wheel_angle_rad": 0.001,
            "wheel_rate_radps": 0.05,
        }
    },
    "action delay 30 ms": {"action_delay_steps": 3},
    "pitch bias (std 0.01 rad)": {"sensor_bias_std": {"pitch_rad": 0.01}},
    "D scaled x 0.8": {"d_scale": 0.8},
    "D scaled x 1.25": {"d_scale": 1.25},
}
PAPER = {
    "observer_settling_time_s": OBSERVER_SETTLING_S,
    "ramp_error_no_ff_m": CALIBRATION_ERROR_M,
    "ramp_error_ff_m": 0.1,
    "cart_ramp_steady_error_m": 0.12,
}


def settling_time_s(t: np.ndarray, y: np.ndarray, target: float, start_s: float) -> float:
    """Time after ``start_s`` from which ``y`` stays within 2 % of ``target`` (inf if never)."""
    band = SETTLING_FRACTION * abs(target)
    outside = np.nonzero((np.abs(y - target) > band) & (t >= start_s))[0]
    if len(outside) == 0:
        return 0.0
    last = outside[-1]
    return math.inf if last == len(t) - 1 else float(t[last + 1] - start_s)


def _nominal(env_id: str, sensing: dict[str, Any] = IDEAL) -> Any:
    return gym.make(env_id, randomize=False, **sensing)


def observer_experiment() -> dict[str, Any]:
    """Fig. 5-7: a known force on the body; estimate, settling, offsets vs magnitude.

    The force acts at ``test_force_height_m`` (0.6 m), a height the identification of ``D``
    did not use (0.4 and 0.8 m): a check that the fit holds between the heights it saw (the
    cart experiments are the independent test of the compensation). Its estimate
    should settle at the force's equivalent pitch torque ``u . d`` (the quantity Eq. 15
    needs, :mod:`wipcart.baselines.identification`), computed from the true generalised
    disturbance; the moment ``F h`` about the axle is reported beside it.
    """
    env = _nominal("wipcart/ObserverTest-v2")
    p = env.unwrapped.nominal_params
    paper = controller("lqr_dob_ff", env)
    trace = rollout(env, paper, seed=0)
    n = steady_steps(trace.dt)
    true_d = np.array([np.mean(trace["tau_d_psi_nm"][-n:]), np.mean(trace["tau_d_theta_nm"][-n:])])
    target = float(equivalent_pitch_row(paper.model, paper.gains) @ true_d)
    t = trace["ctrl_time_s"]
    estimate = trace["ctrl_tau_d_hat_nm"]
    settle = settling_time_s(t, estimate, target, p["test_force_start_s"])
    final = float(np.mean(estimate[-n:]))
    offsets = []
    offset_traces = []
    for force in FIG7_FORCES_N:
        tr = rollout(
            env, controller("lqr", env), seed=0, options={"params": {"test_force_n": force}}
        )
        n = steady_steps(tr.dt)
        offsets.append(
            {
                "force_n": force,
                "applied_torque_nm": force * p["test_force_height_m"],
                "pitch_offset_rad": float(np.mean(tr["pitch_rad"][-n:])),
                "wheel_offset_m": float(np.mean(tr["x"][-n:])),
            }
        )
        offset_traces.append(tr)
    return {
        "force_n": p["test_force_n"],
        "height_m": p["test_force_height_m"],
        "identification_heights_m": list(identify.HEIGHTS_M),
        "applied_torque_nm": p["test_force_n"] * p["test_force_height_m"],
        "true_d_nm": true_d.tolist(),
        "equivalent_pitch_torque_nm": target,
        "estimate_final_nm": final,
        "observer_settling_time_s": settle,
        "observer_steady_error_rel": abs(final - target) / abs(target),
        "designed_settling_time_s": paper.observer.settling_time_s,
        "offsets": offsets,
        "_trace": trace,
        "_offset_traces": offset_traces,
    }


def compare_experiment(env_id: str, sensing: dict[str, Any] = IDEAL) -> dict[str, Any]:
    """Run every compared controller on the nominal episode of ``env_id`` (ideal sensing
    unless ``sensing`` gives the env's sensing keywords)."""
    env = _nominal(env_id, sensing)
    rows = {}
    traces = {}
    for name in COMPARED:
        trace = rollout(env, controller(name, env), seed=0)
        traces[name] = trace
        n = steady_steps(trace.dt)
        m = episode_metrics(trace)
        rows[name] = {
            "steady_error_m": m["final_tracking_error_m"],
            "rms_error_m": m["rms_tracking_error_m"],
            "max_error_m": m["max_tracking_error_m"],
            "fell": bool(m["fell"]),
            "alarms": int(np.sum(trace["ctrl_detector_alarm"]))
            if "ctrl_detector_alarm" in trace.columns
            else 0,
            "true_d_final_nm": [
                float(np.mean(trace["tau_d_psi_nm"][-n:])),
                float(np.mean(trace["tau_d_theta_nm"][-n:])),
            ],
            "estimate_final_nm": (
                np.atleast_1d(np.mean(trace["ctrl_tau_d_hat_nm"][-n:], axis=0)).tolist()
                if "ctrl_tau_d_hat_nm" in trace.columns
                else None
            ),
            "final_x_m": float(np.mean(trace["x"][-n:])),
        }
    return {"rows": rows, "_traces": traces}


def breakaway(trace: Trace) -> dict[str, float]:
    """When the cart first rolls (> 1 cm/s), the grip force's peak there and its dip after.

    The peak is the largest grip force within 0.2 s of the first motion, the dip
    the smallest in the 0.5 s after the peak: static friction gives way to kinetic.
    The overshoot is the largest lead of the wheel over its reference after it.
    """
    v = trace["cart_velocity_mps"]
    t = trace["time_s"]
    moving = np.nonzero(np.abs(v) > 0.01)[0]
    if len(moving) == 0:
        return {"time_s": math.nan}
    k = int(moving[0])
    w = round(0.2 / trace.dt)
    grip = trace["grip_force_n"]
    lo = max(0, k - w)
    peak = lo + int(np.argmax(grip[lo : k + w]))
    return {
        "time_s": float(t[k]),
        "grip_peak_n": float(grip[peak]),
        "grip_dip_after_n": float(np.min(grip[peak : peak + round(0.5 / trace.dt)])),
        "max_overshoot_after_m": float(np.max(trace["x"][k:] - trace["x_ref"][k:])),
    }


def detector_experiment(
    episodes: int = DETECTOR_EPISODES,
    sensing: dict[str, Any] = IDEAL,
    names: tuple[str, ...] = ("lqr_dob_ff", "lqr_dob_ff_exact"),
) -> dict[str, Any]:
    """Bumps caught, latency and false alarms of the collision detector.

    Measured on the benchmark's test episodes (``episode_seed(0, env_id, i)``, test split),
    not on the train-split seeds 0-29 its threshold was chosen on
    (:data:`wipcart.baselines.detector.DEFAULT_THRESHOLD_NM`). Bumps: PushCartBump under
    the paper's controller. False alarms: bump-free episodes of RampTraverse,
    PushCartRamp and PullCart under ``names`` (the paper's controller and the exact
    variant). ``sensing``: the env's sensing keywords (ideal by default).
    """

    def episodes_of(env_id: str) -> list[int]:
        return [episode_seed(0, env_id, i) for i in range(episodes)]

    test = {"split": "test"}
    env = gym.make("wipcart/PushCartBump-v2", **sensing)
    paper = controller("lqr_dob_ff", env)
    threshold = paper.detector.threshold_nm
    bumps: list[dict[str, Any]] = []
    unmatched = 0
    for seed in episodes_of("wipcart/PushCartBump-v2"):
        records, false_alarms = match_bumps(rollout(env, paper, seed=seed, options=test))
        bumps.extend(records)
        unmatched += false_alarms
    quiet: dict[str, dict[str, int]] = {}
    peak: dict[str, float] = {}
    for name in names:
        quiet[name] = {}
        peak[name] = 0.0
        for env_id in BUMP_FREE_IDS:
            e = gym.make(env_id, **sensing)
            c = controller(name, e)
            alarms = 0
            for seed in episodes_of(env_id):
                tr = rollout(e, c, seed=seed, options=test)
                alarms += int(np.sum(tr["ctrl_detector_alarm"]))
                peak[name] = max(peak[name], float(np.max(tr["ctrl_detector_statistic_nm"])))
            quiet[name][env_id] = alarms
    sizes = np.array([b["size_nm"] for b in bumps])
    caught = np.array([b["detected"] for b in bumps])
    latency = np.array([b["latency_s"] for b in bumps if b["detected"]])
    above = sizes >= 1.5 * threshold
    return {
        "threshold_nm": threshold,
        "baseline_time_s": paper.detector.baseline_time_s,
        "episodes": episodes,
        "bumps": len(bumps),
        "detected": int(caught.sum()),
        "detection_rate": float(caught.mean()),
        "bumps_above_1_5x_threshold": int(above.sum()),
        "detection_rate_above_1_5x_threshold": float(caught[above].mean())
        if above.any()
        else math.nan,
        "latency_median_s": float(np.median(latency)) if len(latency) else math.nan,
        "latency_max_s": float(np.max(latency)) if len(latency) else math.nan,
        "alarms_not_near_a_bump": unmatched,
        "false_alarms_bump_free": quiet,
        "peak_statistic_bump_free_nm": peak,
        "_bumps": bumps,
    }


def sensing_rows() -> dict[str, dict[str, dict[str, Any]]]:
    """The two ramp experiments' rows again under -v2's default sensing: env id ->
    controller -> steady and RMS error (m) and whether it fell."""
    out = {}
    for env_id in ("wipcart/RampTraverse-v2", "wipcart/PushCartRamp-v2"):
        rows = compare_experiment(env_id, SENSING_CASES["default (-v2)"])["rows"]
        keys = ("steady_error_m", "rms_error_m", "fell")
        out[env_id] = {name: {k: row[k] for k in keys} for name, row in rows.items()}
    return out


def detector_sensing(ideal: dict[str, Any]) -> dict[str, dict[str, float]]:
    """The detector of the paper's controller under each of :data:`SENSING_CASES` (the
    ideal case is ``ideal``, :func:`detector_experiment`'s result): detection rate,
    latency (s), false alarms in the bump-free episodes and alarms away from any bump."""
    out = {}
    for case, sensing in SENSING_CASES.items():
        d = (
            ideal
            if sensing is IDEAL
            else detector_experiment(sensing=sensing, names=("lqr_dob_ff",))
        )
        out[case] = {
            "detection_rate": d["detection_rate"],
            "latency_median_s": d["latency_median_s"],
            "latency_max_s": d["latency_max_s"],
            "alarms_not_near_a_bump": d["alarms_not_near_a_bump"],
            "false_alarms_bump_free": sum(d["false_alarms_bump_free"]["lqr_dob_ff"].values()),
            "peak_statistic_bump_free_nm": d["peak_statistic_bump_free_nm"]["lqr_dob_ff"],
        }
    return out


def loop_margins() -> dict[str, dict[str, dict[str, Any]]]:
    """Gain and phase margins (:func:`wipcart.baselines.margins.margins`) of every compared
    row on the nominal robot, and of each cart scenario's tuned row (``lqr_dob_ff_tuned
    (<Scenario-v2>)``: its gains are the scenario's own), at each of :data:`MARGIN_DELAYS`
    periods of delay."""
    env = _nominal("wipcart/RampTraverse-v2")
    rows = {name: controller(name, env) for name in COMPARED}
    for env_id in TUNED_IDS:
        rows[f"lqr_dob_ff_tuned ({env_id.split('/')[1]})"] = controller(
            "lqr_dob_ff_tuned", _nominal(env_id)
        )
    return {
        name: {str(d): margins.margins(c, d) for d in MARGIN_DELAYS} for name, c in rows.items()
    }


def calibration() -> dict[str, Any]:
    """The LQR weight rule, the gains and the disturbance directions, with the shipped
    identification experiments (``wipcart identify``)."""
    env = _nominal("wipcart/RampTraverse-v2")
    p = env.unwrapped.nominal_params
    c = controller("lqr_dob_ff", env)
    d_closed = compensating_direction(c.model, c.gains).ravel()
    d_identified = c.disturbance_direction.ravel()
    _, runs = identify.paper_direction(p)
    return {
        "gravity_torque_nm_per_rad": c.model.gravity_torque_nm_per_rad,
        "wheel_radius_m": p["wheel_radius_m"],
        "cart_static_friction_n": p["cart_static_friction_n"],
        "cart_kinetic_friction_n": p["cart_kinetic_friction_n"],
        "lqr_weights_q": calibrated_weights(c.model).tolist(),
        "lqr_gains_f": c.gains.tolist(),
        "predicted_uncompensated_ramp_error_m": static_wheel_error_m(
            c.model, c.gains, CALIBRATION_SLOPE_DEG
        ),
        "closed_loop_poles": [
            [z.real, z.imag]
            for z in np.linalg.eigvals(c.model.A + c.model.B @ c.gains.reshape(1, 4))
        ],
        "equivalent_pitch_row_u": equivalent_pitch_row(c.model, c.gains).tolist(),
        "D_identified": d_identified.tolist(),
        "D_closed_form": d_closed.tolist(),
        "D_identified_rel_error": float(
            np.max(np.abs(d_identified[2:] - d_closed[2:]) / np.abs(d_closed[2:]))
        ),
        "D_handforce": controller("lqr_dob_ff_handforce", env)
        .disturbance_direction.ravel()
        .tolist(),
        "D_analytic": c.model.D_analytic.ravel().tolist(),
        "identification_experiments": runs,
    }


def gap_experiment() -> dict[str, dict[str, float]]:
    """Case of :data:`GAP_CASES` -> env id -> ``lqr_dob_ff``'s steady error (m), the mean
    over :data:`GAP_SEEDS` seeds where the case is random: what could explain a real
    robot's larger errors on the ramp and with the cart."""
    rows: dict[str, dict[str, float]] = {}
    for case, kwargs in GAP_CASES.items():
        kwargs = dict(kwargs)
        scale = kwargs.pop("d_scale", 1.0)
        rows[case] = {}
        for env_id in ("wipcart/RampTraverse-v2", "wipcart/PushCartRamp-v2"):
            env = gym.make(env_id, randomize=False, **{**IDEAL, **kwargs})
            d = controller("lqr_dob_ff", env).disturbance_direction
            c = controller("lqr_dob_ff", env, disturbance_direction=scale * d)
            errors = [
                episode_metrics(rollout(env, c, seed=seed))["final_tracking_error_m"]
                for seed in range(GAP_SEEDS if kwargs else 1)
            ]
            rows[case][env_id] = float(np.mean(errors))
    return rows


# The experiments of a run, in the order they run (each name is a key of the result; the
# detector under other sensing reads the ideal one's).
EXPERIMENTS: dict[str, Any] = {
    "observer": lambda done: observer_experiment(),
    "ramp": lambda done: compare_experiment("wipcart/RampTraverse-v2"),
    "cart_ramp": lambda done: compare_experiment("wipcart/PushCartRamp-v2"),
    "detector": lambda done: detector_experiment(),
    "detector_sensing": lambda done: detector_sensing(done["detector"]),
    "gap": lambda done: gap_experiment(),
    "calibration": lambda done: calibration(),
    "sensing_rows": lambda done: sensing_rows(),
    "margins": lambda done: loop_margins(),
}


def _run_experiments(*, progress: bool) -> dict[str, Any]:
    """The result of each of :data:`EXPERIMENTS` by name; ``progress``: a bar of them."""
    done: dict[str, Any] = {}
    total = len(EXPERIMENTS)
    with progress_bar(total, unit=" experiment", desc="reproduce", enabled=progress) as bar:
        for name, experiment in EXPERIMENTS.items():
            done[name] = experiment(done)
            bar.update(1)
    return done


def run(out_dir: str | os.PathLike[str], *, progress: bool = True) -> dict[str, Any]:
    """Run all experiments, write ``reproduction.json``, ``reproduction.md`` and figures;
    ``progress`` shows a bar of the experiments on stderr.

    Nothing of the run's clock enters the files: rerun into the committed folder, they
    change only if a result does."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    done = _run_experiments(progress=progress)
    obs, ramp, cart, det, gap, cal = (
        done[k] for k in ("observer", "ramp", "cart_ramp", "detector", "gap", "calibration")
    )
    cart_break = {
        name: breakaway(cart["_traces"][name]) for name in ("lqr_dob_ff", "lqr_dob_ff_handforce")
    }
    steady = {f"ramp_error_{k}_m": v["steady_error_m"] for k, v in ramp["rows"].items()}
    steady |= {
        f"cart_ramp_steady_error_{k}_m": v["steady_error_m"] for k, v in cart["rows"].items()
    }
    summary = {
        "observer_settling_time_s": obs["observer_settling_time_s"],
        "observer_steady_error_rel": obs["observer_steady_error_rel"],
        "D_identified_rel_error": cal["D_identified_rel_error"],
        "ramp_error_no_ff_m": ramp["rows"]["lqr"]["steady_error_m"],
        "ramp_error_ff_m": ramp["rows"]["lqr_dob_ff"]["steady_error_m"],
        "cart_ramp_steady_error_m": cart["rows"]["lqr_dob_ff"]["steady_error_m"],
        **steady,
        "offsets_grow_with_force": _monotonic(obs["offsets"]),
        "detector_detection_rate": det["detection_rate"],
        "detector_latency_median_s": det["latency_median_s"],
        "detector_false_alarms_bump_free": sum(
            det["false_alarms_bump_free"]["lqr_dob_ff"].values()
        ),
    }
    figures = plots.reproduction_figures(out, obs, ramp, cart, cart_break)
    result = {
        "summary": summary,
        "paper": PAPER,
        "observer": _public(obs),
        "ramp": _public(ramp),
        "cart_ramp": {**_public(cart), "breakaway": cart_break},
        "detector": _public(det),
        "gap": gap,
        "sensing": {"rows": done["sensing_rows"], "detector": done["detector_sensing"]},
        "margins": done["margins"],
        "gap_seeds": GAP_SEEDS,
        "calibration": cal,
        "figures": figures,
        "wipcart_version": __version__,
    }
    write_text_atomic(out / "reproduction.json", json_text(result))
    write_text_atomic(out / "reproduction.md", render_markdown(result))
    return result


def _monotonic(offsets: list[dict[str, float]]) -> bool:
    pitch = [abs(o["pitch_offset_rad"]) for o in offsets]
    wheel = [abs(o["wheel_offset_m"]) for o in offsets]
    return bool(np.all(np.diff(pitch) > 0) and np.all(np.diff(wheel) > 0))


def _public(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if not k.startswith("_")}


def render_markdown(result: dict[str, Any]) -> str:
    """The paper-vs-simulation report (filled in by :mod:`wipcart.experiments.paper.report`)."""
    from wipcart.experiments.paper.report import reproduction_markdown

    return reproduction_markdown(result)
