"""Per-episode metrics of a :class:`~wipcart.experiments.rollout.Trace` (DESIGN.md, Evaluation).

Error definitions used everywhere: *final* (steady-state) error = mean |e| over
the last 2 s of the episode, after the reference has stopped; *RMS* and *max*
error over the whole episode. Safety events count, per episode: a fall, a lost
cart, a physics blow-up, each entry into the tilt margin, each missed bump and
each false alarm of the collision detector.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wipcart.evaluation.rollout import Trace

STEADY_WINDOW_S = 2.0
# An alarm up to DETECT_WINDOW_S after a bump's end detects it. A bump's consequences
# (the cart struck into motion, then caught by the grip) last about a second: later
# alarms up to AFTERMATH_WINDOW_S belong to the bump and are not counted as false.
DETECT_WINDOW_S = 0.3
AFTERMATH_WINDOW_S = 1.0

# Every per-episode metric and its type, in the order of episodes.csv's columns.
METRIC_TYPES: dict[str, type] = {
    "rms_tracking_error_m": float,
    "max_tracking_error_m": float,
    "final_tracking_error_m": float,
    "fell": int,
    "safety_events": int,
    "tilt_margin_entries": int,
    "cart_lost": int,
    "physics_error": int,
    "torque_saturation_fraction": float,
    "bumps": int,
    "collisions_detected": int,
    "collisions_missed": int,
    "false_alarms": int,
    "detection_latency_mean_s": float,
    "peak_grip_force_n": float,
    "energy_n2m2s": float,
    "episode_steps": int,
}
METRIC_COLUMNS: tuple[str, ...] = tuple(METRIC_TYPES)


def steady_steps(dt: float) -> int:
    """How many control periods the steady-state window (the last 2 s) spans."""
    return round(STEADY_WINDOW_S / dt)


def match_bumps(trace: Trace) -> tuple[list[dict[str, Any]], int]:
    """One record per bump (true size, detected, latency) and the count of false alarms.

    A bump's *size* is the largest change of the true generalised disturbance
    (norm of ``[d_psi, d_theta]``, N m) from just before it to 0.1 s after it
    ends. Without a detector (no ``ctrl_detector_alarm`` column) every bump is
    missed and there are no alarms.
    """
    t = trace["time_s"]
    if "ctrl_detector_alarm" in trace.columns:
        alarm_times = trace["ctrl_time_s"][np.asarray(trace["ctrl_detector_alarm"], dtype=bool)]
    else:
        alarm_times = np.zeros(0)
    d = np.column_stack([trace["tau_d_psi_nm"], trace["tau_d_theta_nm"]])
    used = np.zeros(len(alarm_times), dtype=bool)
    records = []
    for bump in trace.bump_schedule:
        t0 = bump["start_s"]
        t1 = t0 + bump["duration_s"]
        if t0 >= t[-1]:
            continue  # the episode ended first
        before = d[max(0, int(t0 / trace.dt) - 1)]
        during = (t >= t0) & (t < t1 + 0.1)
        size = float(np.max(np.linalg.norm(d[during] - before, axis=1))) if during.any() else 0.0
        hits = np.nonzero((alarm_times >= t0) & (alarm_times <= t1 + DETECT_WINDOW_S))[0]
        used[(alarm_times >= t0) & (alarm_times <= t1 + AFTERMATH_WINDOW_S)] = True
        records.append(
            {
                "target": bump["target"],
                "force_n": bump["force_n"],
                "duration_s": bump["duration_s"],
                "size_nm": size,
                "detected": len(hits) > 0,
                "latency_s": float(alarm_times[hits[0]] - t0) if len(hits) else math.nan,
            }
        )
    return records, int((~used).sum())


def episode_metrics(trace: Trace) -> dict[str, float]:
    """The :data:`METRIC_COLUMNS` of one episode."""
    e = trace["tracking_error"]
    n = steady_steps(trace.dt)
    tilt = np.asarray(trace["tilt_margin"], dtype=bool)
    tilt_entries = int(tilt[0]) + int(np.sum(tilt[1:] & ~tilt[:-1]))
    bumps, false_alarms = match_bumps(trace)
    detected = [b for b in bumps if b["detected"]]
    fell = bool(trace["fall"].any())
    cart_lost = bool(trace["cart_lost"].any())
    physics_error = bool(trace["physics_error"].any())
    missed = len(bumps) - len(detected)
    return {
        "rms_tracking_error_m": float(np.sqrt(np.mean(e**2))),
        "max_tracking_error_m": float(np.max(np.abs(e))),
        "final_tracking_error_m": float(np.mean(np.abs(e[-n:]))),
        "fell": int(fell),
        "safety_events": int(fell)
        + int(cart_lost)
        + int(physics_error)
        + tilt_entries
        + missed
        + false_alarms,
        "tilt_margin_entries": tilt_entries,
        "cart_lost": int(cart_lost),
        "physics_error": int(physics_error),
        "torque_saturation_fraction": float(np.mean(trace["torque_saturation"])),
        "bumps": len(bumps),
        "collisions_detected": len(detected),
        "collisions_missed": missed,
        "false_alarms": false_alarms,
        "detection_latency_mean_s": (
            float(np.mean([b["latency_s"] for b in detected])) if detected else math.nan
        ),
        "peak_grip_force_n": float(np.max(np.abs(trace["grip_force_n"]))),
        "energy_n2m2s": float(np.sum(trace["torque_nm"] ** 2) * trace.dt),
        "episode_steps": trace.steps,
    }
