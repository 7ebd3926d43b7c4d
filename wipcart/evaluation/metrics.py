"""Per-episode metrics of a :class:`~wipcart.evaluation.rollout.Trace` (docs/design.md, Scoring).

Error definitions used everywhere: *final* (steady-state) error = mean |e| over
the last 2 s of the episode, after the reference has stopped; *RMS* and *max*
error over the whole episode.

Scores cannot be gamed by ending early. Every error magnitude is capped at
:data:`FAILURE_ERROR_M`, twice the longest reference move (5 m), and an episode that
ends in a failure (a fall, a lost cart, a physics blow-up) is scored over the
scenario's registered length: every step it did not live counts the cap, as if the
robot had stayed that far off. No lived error exceeds the cap, so ending early never
scores better than living on, whatever the errors would have been; and a robot that
falls early scores worse than one that stands still and does nothing (whose error
never exceeds the move). Upright errors beyond 5 m occur under the controllers that
leave a disturbance uncompensated or compensate the wrong one (plain LQR and the
fifth-term and ``D = G [1, 1]`` variants on ObserverTest's ood forces, the hand-force
``D`` on the ramp), which count 5 m there. A failure in the last moments of an episode
adds little, as the steps it loses are few. RMS, max and final error, and everything
built on them (IQM, probability of improvement, CVaR), use the completed error.

Safety events count, per episode: a failure (once), each entry into the tilt
margin (the one that ends in a fall is the fall), each missed bump and each
false alarm of the collision detector. The missed bumps, the energy and the saturated
share are completed like the error, so that falling cannot lower them either: every bump
scheduled after a failure counts as met and missed, and every step not lived as spent at
full torque (``torque_limit_nm``) and saturated. Tilt entries and false alarms are not
(a robot could enter the margin every other step): the total can fall with a failure,
which is why failures are compared on their own (docs/design.md, Scoring).
The peak grip force is the lived steps' (a lost cart, its failure, is counted).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wipcart.envs.scenarios import SCENARIOS
from wipcart.envs.task import FAILURE_EVENTS
from wipcart.evaluation.rollout import Trace

STEADY_WINDOW_S = 2.0
# Twice the longest reference move of the scenarios (2.5 m): see the module docstring.
FAILURE_ERROR_M = 2.0 * max(abs(s.goal_m) for s in SCENARIOS.values())
# An alarm up to DETECT_WINDOW_S after a bump's end detects it. A bump's consequences
# (the cart struck into motion, then caught by the grip) last about a second: later
# alarms up to AFTERMATH_WINDOW_S belong to the bump and are not counted as false.
DETECT_WINDOW_S = 0.3
AFTERMATH_WINDOW_S = 1.0
# Both windows are closed: an alarm on their first or last control period counts, though
# the env's clock, a sum of substeps, can read a bump's first period a hair before its start
# (3.6799999999998 s for 3.68 s), and the sum of a bump's end and the window can round below
# its last (5.1 + 0.3 < 5.4 in floats).
_WINDOW_TOLERANCE_S = 1e-9

# Every per-episode metric and its type, in the order of episodes.csv's columns.
METRIC_TYPES: dict[str, type] = {
    "rms_tracking_error_m": float,
    "max_tracking_error_m": float,
    "final_tracking_error_m": float,
    "failed": int,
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
    """How many control periods of ``dt`` (s) the steady-state window (the last 2 s) spans."""
    return round(STEADY_WINDOW_S / dt)


def match_alarms(
    alarm_times_s: np.ndarray, bump_schedule: list[dict[str, Any]], end_s: float
) -> tuple[list[tuple[dict[str, Any], np.ndarray]], int]:
    """The bumps that start before ``end_s`` (s), each with the alarms (times in s) that
    detect it, and how many alarms are false.

    An alarm from a bump's start to :data:`DETECT_WINDOW_S` after its end detects it; one up
    to :data:`AFTERMATH_WINDOW_S` after its end belongs to it; any other alarm is false. One
    rule for the metric (:func:`match_bumps`) and for training signals that charge the
    detector's mistakes (``detector_penalty`` of the residual wrapper).

    Returns
    -------
    met : list of (dict, ndarray)
        In schedule order, each bump starting before ``end_s`` and the indices into
        ``alarm_times_s`` of the alarms that detect it (empty: missed).
    false_alarms : int
        Alarms belonging to no bump.
    """
    alarm_times_s = np.asarray(alarm_times_s, dtype=float)
    used = np.zeros(len(alarm_times_s), dtype=bool)
    met = []
    for bump in bump_schedule:
        t0 = bump["start_s"]
        if t0 >= end_s:
            continue  # the episode ended first
        after = alarm_times_s - (t0 + bump["duration_s"])
        started = alarm_times_s >= t0 - _WINDOW_TOLERANCE_S
        detecting = started & (after <= DETECT_WINDOW_S + _WINDOW_TOLERANCE_S)
        met.append((bump, np.nonzero(detecting)[0]))
        used[started & (after <= AFTERMATH_WINDOW_S + _WINDOW_TOLERANCE_S)] = True
    return met, int((~used).sum())


def bumps_starting(bump_schedule: list[dict[str, Any]], from_s: float, to_s: float) -> int:
    """How many bumps of ``bump_schedule`` start in ``[from_s, to_s)`` (s): after a failure
    at ``from_s``, the bumps the episode's registered length ``to_s`` still held, each
    counted as met and missed."""
    return sum(1 for b in bump_schedule if from_s <= b["start_s"] < to_s)


def match_bumps(trace: Trace) -> tuple[list[dict[str, Any]], int]:
    """One record per bump (true size, detected, latency) and the count of false alarms
    (:func:`match_alarms`).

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
    met, false_alarms = match_alarms(alarm_times, trace.bump_schedule, t[-1])
    records = []
    for bump, detecting in met:
        t0 = bump["start_s"]
        t1 = t0 + bump["duration_s"]
        # The last row before the bump acts is the one at its start time (row k is the state
        # after step k); found by time, as t0 / dt may round below the step it names.
        before = d[min(int(np.searchsorted(t, t0 - _WINDOW_TOLERANCE_S)), len(d) - 1)]
        during = (t >= t0) & (t < t1 + 0.1)
        size = float(np.max(np.linalg.norm(d[during] - before, axis=1))) if during.any() else 0.0
        records.append(
            {
                "target": bump["target"],
                "force_n": bump["force_n"],
                "duration_s": bump["duration_s"],
                "size_nm": size,
                "detected": len(detecting) > 0,
                "latency_s": float(alarm_times[detecting[0]] - t0) if len(detecting) else math.nan,
            }
        )
    return records, false_alarms


def lost_steps(trace: Trace) -> int:
    """How many control periods of the registered length a failed episode did not live
    (0 for an episode that ran to its end)."""
    return max(0, trace.registered_steps - trace.steps) if trace.terminated else 0


def completed_error(trace: Trace) -> np.ndarray:
    """The tracking error magnitude (m), capped at ``FAILURE_ERROR_M``, over the registered
    length: a failed episode's missing steps count the cap (module docstring)."""
    e = np.minimum(np.abs(np.asarray(trace["tracking_error"], dtype=float)), FAILURE_ERROR_M)
    missing = lost_steps(trace)
    if not missing:
        return e
    return np.concatenate([e, np.full(missing, FAILURE_ERROR_M)])


def skipped_bumps(trace: Trace) -> int:
    """How many scheduled bumps a failed episode never met: those starting after its
    last step and before the registered length ends. Each counts as missed."""
    if not lost_steps(trace):
        return 0
    return bumps_starting(
        trace.bump_schedule, trace["time_s"][-1], trace.registered_steps * trace.dt
    )


def episode_metrics(trace: Trace) -> dict[str, float]:
    """The :data:`METRIC_COLUMNS` of one episode."""
    e = completed_error(trace)
    lost = lost_steps(trace)
    skipped = skipped_bumps(trace)
    # Only a failed episode needs the torque limit (its lost steps spend it).
    lost_energy = lost * trace.params["torque_limit_nm"] ** 2 if lost else 0.0
    n = steady_steps(trace.dt)
    tilt = np.asarray(trace["tilt_margin"], dtype=bool)
    fell = bool(trace["fall"].any())
    # The tilt-margin entry that ends in a fall is the fall: count it once.
    tilt_entries = int(tilt[0]) + int(np.sum(tilt[1:] & ~tilt[:-1])) - int(fell and tilt[-1])
    bumps, false_alarms = match_bumps(trace)
    detected = [b for b in bumps if b["detected"]]
    cart_lost = bool(trace["cart_lost"].any())
    physics_error = bool(trace["physics_error"].any())
    failed = any(bool(trace[event].any()) for event in FAILURE_EVENTS)
    missed = len(bumps) - len(detected) + skipped
    return {
        "rms_tracking_error_m": float(np.sqrt(np.mean(e**2))),
        "max_tracking_error_m": float(np.max(e)),
        "final_tracking_error_m": float(np.mean(e[-n:])),
        "failed": int(failed),
        "fell": int(fell),
        "safety_events": int(failed) + tilt_entries + missed + false_alarms,
        "tilt_margin_entries": tilt_entries,
        "cart_lost": int(cart_lost),
        "physics_error": int(physics_error),
        "torque_saturation_fraction": float(
            (np.sum(trace["torque_saturation"]) + lost) / (trace.steps + lost)
        ),
        "bumps": len(bumps) + skipped,
        "collisions_detected": len(detected),
        "collisions_missed": missed,
        "false_alarms": false_alarms,
        "detection_latency_mean_s": (
            float(np.mean([b["latency_s"] for b in detected])) if detected else math.nan
        ),
        "peak_grip_force_n": float(np.max(np.abs(trace["grip_force_n"]))),
        "energy_n2m2s": float((np.sum(trace["torque_nm"] ** 2) + lost_energy) * trace.dt),
        "episode_steps": trace.steps,
    }
