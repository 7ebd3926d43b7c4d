"""Per-episode metrics on hand-made traces, and the scoring rule that makes falling never pay."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import wipcart
from wipcart.calibration.factory import controller
from wipcart.envs.task import SAFETY_EVENTS
from wipcart.evaluation.metrics import (
    FAILURE_ERROR_M,
    completed_error,
    episode_metrics,
    match_bumps,
)
from wipcart.evaluation.rollout import Trace, episode_seed, rollout

DT = 0.01


def _trace(errors, registered=None, terminated=False, **columns):
    n = len(errors)
    cols = {
        "time_s": DT * np.arange(1, n + 1),
        "ctrl_time_s": DT * np.arange(n),
        "tracking_error": np.asarray(errors, dtype=float),
        "torque_nm": np.zeros(n),
        "grip_force_n": np.zeros(n),
        "tau_d_psi_nm": np.zeros(n),
        "tau_d_theta_nm": np.zeros(n),
        **{k: np.zeros(n, dtype=bool) for k in SAFETY_EVENTS},
    }
    cols.update({k: np.asarray(v) for k, v in columns.items()})
    return Trace(
        seed=0,
        params={"torque_limit_nm": 30.0},
        bump_schedule=[],
        dt=DT,
        registered_steps=n if registered is None else registered,
        steps=n,
        terminated=terminated,
        truncated=not terminated,
        columns=cols,
    )


def test_errors_of_a_complete_episode():
    # The last 2 s: 1 s of 0.2, then 1 s alternating 0.3 / -0.4 (a 1 s window would read 0.35).
    e = [0.0] * 200 + [0.2] * 100 + [0.3, -0.4] * 50
    m = episode_metrics(_trace(e))
    assert m["rms_tracking_error_m"] == pytest.approx(
        math.sqrt((100 * 0.04 + 50 * (0.09 + 0.16)) / 400)
    )
    assert m["max_tracking_error_m"] == pytest.approx(0.4)
    assert m["final_tracking_error_m"] == pytest.approx((0.2 + 0.35) / 2)
    assert m["failed"] == m["fell"] == m["safety_events"] == 0


def test_a_failed_episode_is_scored_over_the_registered_length():
    fall = np.zeros(100, dtype=bool)
    fall[-1] = True
    trace = _trace([0.1] * 100, registered=400, terminated=True, fall=fall, tilt_margin=fall)
    e = completed_error(trace)
    assert len(e) == 400 and np.all(e[100:] == FAILURE_ERROR_M)
    m = episode_metrics(trace)
    assert m["rms_tracking_error_m"] == pytest.approx(math.sqrt((100 * 0.01 + 300 * 25) / 400))
    assert m["final_tracking_error_m"] == pytest.approx(FAILURE_ERROR_M)
    assert m["max_tracking_error_m"] == FAILURE_ERROR_M
    assert m["episode_steps"] == 100
    # The fall is one safety event, not also a tilt-margin entry.
    assert (m["failed"], m["fell"], m["tilt_margin_entries"], m["safety_events"]) == (1, 1, 0, 1)


def test_errors_beyond_the_cap_do_not_make_a_failure_pay():
    # An upright run drifting past 5 m (as the ablations with a wrong D do on ood) against
    # the same run ending in a fall at each step: the fall never scores better.
    drift = np.linspace(0.0, 2.0 * FAILURE_ERROR_M, 400)
    stayed = episode_metrics(_trace(drift))
    assert stayed["max_tracking_error_m"] == FAILURE_ERROR_M
    keys = ("rms_tracking_error_m", "max_tracking_error_m", "final_tracking_error_m")
    for k in range(1, 400, 7):
        fall = np.zeros(k, dtype=bool)
        fall[-1] = True
        fell = episode_metrics(
            _trace(drift[:k], registered=400, terminated=True, fall=fall, tilt_margin=fall)
        )
        for key in keys:
            assert fell[key] >= stayed[key], (k, key, fell[key], stayed[key])


def test_a_failure_completes_the_bumps_the_energy_and_the_saturation():
    n, registered = 100, 400
    fall = np.zeros(n, dtype=bool)
    fall[-1] = True
    sat = np.zeros(n, dtype=bool)
    sat[:4] = True
    trace = _trace(
        [0.0] * n,
        registered=registered,
        terminated=True,
        fall=fall,
        torque_saturation=sat,
        torque_nm=np.full(n, 3.0),
    )
    trace.bump_schedule = [
        {"start_s": t, "duration_s": 0.1, "force_n": 100.0, "target": "robot"}
        for t in (0.5, 2.0, 3.5, 4.5)  # met; after the fall (two); after the registered 4 s
    ]
    m = episode_metrics(trace)
    assert (m["bumps"], m["collisions_detected"], m["collisions_missed"]) == (3, 0, 3)
    assert m["safety_events"] == 1 + 3
    # The 300 lost steps count as full torque (30 N m) and saturated.
    assert m["energy_n2m2s"] == pytest.approx((n * 3.0**2 + 300 * 30.0**2) * DT)
    assert m["torque_saturation_fraction"] == pytest.approx((4 + 300) / registered)
    # An episode that ran to its end keeps its lived counts.
    whole = episode_metrics(_trace([0.0] * n, torque_saturation=sat, torque_nm=np.full(n, 3.0)))
    assert whole["energy_n2m2s"] == pytest.approx(n * 9.0 * DT)
    assert whole["torque_saturation_fraction"] == pytest.approx(0.04)


def test_an_error_beyond_the_cap_counts_the_cap_lived_and_lost():
    trace = _trace([-7.0] * 10, registered=20, terminated=True, cart_lost=[False] * 9 + [True])
    assert len(completed_error(trace)) == 20
    assert np.all(completed_error(trace) == FAILURE_ERROR_M)
    m = episode_metrics(trace)
    assert (m["failed"], m["fell"], m["cart_lost"], m["safety_events"]) == (1, 0, 1, 1)


def test_tilt_entries_saturation_energy_and_grip():
    tilt = np.array([1, 1, 0, 0, 1, 0, 1, 1, 0, 0], dtype=bool)
    sat = np.array([1, 0, 0, 0, 0, 0, 0, 0, 0, 1], dtype=bool)
    torque = np.arange(10.0)
    grip = np.array([0, -3, 2, 0, 0, 0, 0, 0, 0, 1.0])
    m = episode_metrics(
        _trace(
            [0.0] * 10, tilt_margin=tilt, torque_saturation=sat, torque_nm=torque, grip_force_n=grip
        )
    )
    assert m["tilt_margin_entries"] == 3 and m["safety_events"] == 3
    assert m["torque_saturation_fraction"] == pytest.approx(0.2)
    assert m["energy_n2m2s"] == pytest.approx(np.sum(torque**2) * DT)
    assert m["peak_grip_force_n"] == 3.0


def test_bumps_detected_missed_and_false_alarms():
    n = 500
    alarm = np.zeros(n, dtype=bool)
    alarm[105] = True  # 50 ms after the first bump starts: detected
    alarm[450] = True  # far from any bump: a false alarm
    d = np.zeros(n)
    d[99:110] = 30.0
    trace = _trace([0.0] * n, ctrl_detector_alarm=alarm, tau_d_psi_nm=d)
    trace.bump_schedule = [
        {"start_s": 1.0, "duration_s": 0.1, "force_n": 100.0, "target": "robot"},
        {"start_s": 3.0, "duration_s": 0.1, "force_n": -80.0, "target": "cart"},
    ]
    m = episode_metrics(trace)
    assert (m["bumps"], m["collisions_detected"], m["collisions_missed"]) == (2, 1, 1)
    assert m["false_alarms"] == 1 and m["safety_events"] == 2
    assert m["detection_latency_mean_s"] == pytest.approx(0.05)
    records, _ = match_bumps(trace)
    assert [r["size_nm"] for r in records] == [30.0, 0.0]  # the change of d during each


def test_a_bumps_size_is_measured_from_the_row_at_its_start():
    # 5.1 / 0.01 rounds below 510: the row at 5.10 s (row 509, the state before the bump
    # acts) is the reference, not the one a step earlier.
    n = 700
    d = np.zeros(n)
    d[509] = 10.0  # the disturbance just before the bump (a load that was already there)
    d[510:520] = 40.0
    trace = _trace([0.0] * n, tau_d_psi_nm=d)
    trace.bump_schedule = [{"start_s": 5.1, "duration_s": 0.1, "force_n": 100.0, "target": "robot"}]
    (record,), _ = match_bumps(trace)
    assert record["size_nm"] == 30.0


def test_the_detection_and_aftermath_windows_include_their_last_period():
    # 5.1 + 0.3 rounds below 5.4 in floats: an alarm at 5.40 s still detects the bump,
    # one at 5.41 s is late; one at 6.10 s is the bump's aftermath, one at 6.11 s false.
    n = 700
    for late_s, detected, false_alarms in ((5.40, 1, 0), (5.41, 0, 0), (6.10, 0, 0), (6.11, 0, 1)):
        alarm = np.zeros(n, dtype=bool)
        alarm[round(late_s / DT)] = True
        trace = _trace([0.0] * n, ctrl_detector_alarm=alarm)
        trace.bump_schedule = [
            {"start_s": 5.0, "duration_s": 0.1, "force_n": 100.0, "target": "robot"}
        ]
        m = episode_metrics(trace)
        assert (m["collisions_detected"], m["false_alarms"]) == (detected, false_alarms), late_s


def test_the_detection_window_includes_the_first_period_when_the_clock_reads_early():
    # The env's clock adds up substeps: a bump starting at 3.68 s can meet its first control
    # period at 3.6799999999998 s. An alarm then detects it; one a period earlier is false.
    n = 500
    for row, detected, false_alarms in ((368, 1, 0), (367, 0, 1)):
        alarm = np.zeros(n, dtype=bool)
        alarm[row] = True
        trace = _trace([0.0] * n, ctrl_detector_alarm=alarm)
        trace["ctrl_time_s"][368] = 3.68 - 2e-13
        trace.bump_schedule = [
            {"start_s": 3.68, "duration_s": 0.1, "force_n": 100.0, "target": "robot"}
        ]
        m = episode_metrics(trace)
        assert (m["collisions_detected"], m["false_alarms"]) == (detected, false_alarms), row


def _constant(value):
    return lambda obs: np.full(1, value, dtype=np.float32)


@pytest.mark.parametrize("env_id", wipcart.ENV_IDS)
def test_falling_scores_worse_than_lqr_on_every_scenario(env_id):
    env = gym.make(env_id)
    scores = {}
    for name, policy in (
        ("lqr", controller("lqr", env)),
        ("zero_torque", _constant(0.0)),
        ("full_forward", _constant(1.0)),  # falls on purpose, within a second
    ):
        m = episode_metrics(rollout(env, policy, seed=3, options={"split": "test"}))
        scores[name] = m
        # Zero torque balances an unperturbed robot at its exact equilibrium (RampTraverse)
        # until something pushes it; full torque always falls.
        assert m["failed"] == (name == "full_forward") or name == "zero_torque", name
    lqr, fell = scores["lqr"], scores["full_forward"]
    assert scores["zero_torque"]["rms_tracking_error_m"] > lqr["rms_tracking_error_m"]
    assert fell["rms_tracking_error_m"] > lqr["rms_tracking_error_m"]
    # Falling lowers no other score either: every bump it skips is missed, every lost
    # step full torque.
    assert fell["safety_events"] > lqr["safety_events"], (fell, lqr)
    assert fell["collisions_missed"] >= lqr["collisions_missed"]
    assert fell["bumps"] == lqr["bumps"]
    assert fell["energy_n2m2s"] > lqr["energy_n2m2s"]
    assert fell["torque_saturation_fraction"] > lqr["torque_saturation_fraction"]


def test_a_failure_can_replace_several_tilt_entries_in_the_safety_event_total():
    """The limit docs/design.md states: tilt entries cut off by a failure are not charged,
    so the total can fall while the failure column and every completed score rise."""
    env = gym.make("wipcart/PullCart-v1")
    lqr = controller("lqr", env)

    def kicked(hold: bool):
        steps = [0]

        def policy(obs):
            steps[0] += 1
            phase = steps[0] - 200  # full torque for 0.1 s every 2 s from 2 s on
            kick = phase >= 0 and (hold or phase % 200 < 10)
            return np.ones(1, dtype=np.float32) if kick else lqr(obs)

        lqr.reset()
        seed = episode_seed(0, env.spec.id, 0)
        return episode_metrics(rollout(env, policy, seed=seed, options={"split": "test"}))

    up, fell = kicked(hold=False), kicked(hold=True)
    assert (up["failed"], up["tilt_margin_entries"], up["safety_events"]) == (0, 2, 2)
    assert (fell["failed"], fell["safety_events"]) == (1, 1)
    assert fell["rms_tracking_error_m"] > 10 * up["rms_tracking_error_m"]
    assert fell["energy_n2m2s"] > up["energy_n2m2s"]
