"""Throughput benchmark: env steps per second against a bare ``mj_step`` loop on the same episodes.

The env runs a state-feedback law written in plain Python floats, so that the robot
stays up and the episodes are the scenes the env is for. The bare loop then replays
those episodes: from each reset's state, on a copy of that episode's model, it applies
the controls each step applied and makes exactly the MuJoCo calls of an env step
(:meth:`wipcart.envs.physics.Physics.step`: ``mj_step2``, ``mj_step`` with the remaining
substeps, ``mj_step1`` for the returned state), and ends every episode in the env's state
bit for bit (checked: a replay that does not is refused, no rate printed). Both loops thus
pay for the same contacts and constraints, and the ratio of the two rates is what the
Python layer (action checks, forces, observation, reward, info) costs.
"""

from __future__ import annotations

import copy
import platform
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import lqr_gains
from wipcart.calibration import factory
from wipcart.core.errors import UsageError
from wipcart.core.observation import (
    PITCH,
    PITCH_RATE,
    REF_WHEEL_ANGLE,
    REF_WHEEL_RATE,
    WHEEL_ANGLE,
    WHEEL_RATE,
)
from wipcart.core.version import __version__
from wipcart.envs.scenarios import ENV_IDS

# A familiar Gymnasium MuJoCo env, and the wipcart id whose rate is compared with it.
REFERENCE_ID = "InvertedPendulum-v5"
PAIRED_ID = "wipcart/PushCartRamp-v1"
# Everything mj_step reads: the state and the inputs (controls, applied forces, warm start).
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass
class Episode:
    """One episode of the env loop, as the bare loop replays it."""

    model: mujoco.MjModel
    state: np.ndarray  # MuJoCo's integration state after the reset (_STATE)
    n_substeps: int
    inputs: list[tuple[list[float], list[float]]] = field(default_factory=list)
    """Per env step: ``data.ctrl`` and the x row of ``data.xfrc_applied`` (N) it applied."""
    final_state: np.ndarray | None = None


def _feedback_gains(params: dict[str, float]) -> tuple[float, float, float, float]:
    """A balancing LQR state feedback in normalised-action units (see :mod:`wipcart.baselines`)."""
    gains = lqr_gains(LinearModel.from_params(params)) / params["torque_limit_nm"]
    return tuple(float(g) for g in gains)  # type: ignore[return-value]


def _state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """MuJoCo's integration state (:data:`_STATE`) of ``data``."""
    state = np.empty(mujoco.mj_stateSize(model, _STATE))
    mujoco.mj_getState(model, data, state, _STATE)
    return state


def _snapshot(env: Any) -> Episode:
    """The env's model (a copy: a reset writes a new cart into it) and state, after a reset."""
    physics = env.unwrapped.physics
    model = physics.model
    return Episode(copy.deepcopy(model), _state(model, physics.data), physics.n_substeps)


def env_rate(
    env_id: str, steps: int, seed: int = 0, *, record: bool = False
) -> tuple[float, Any, list[Episode]]:
    """Env steps per second of ``gym.make(env_id)`` under the balancing feedback; also the
    env and, with ``record``, the episodes it ran, as :func:`bare_rate` replays them.

    A recording run's rate is not the env's (its lists of controls wake Python's garbage
    collector): :func:`run` records one run and times another without recording, which the
    env's determinism makes the same episodes.
    """
    env = gym.make(env_id)
    f1, f2, f3, f4 = _feedback_gains(env.unwrapped.nominal_params)
    obs, _ = env.reset(seed=seed)
    physics = env.unwrapped.physics
    episodes = [_snapshot(env)] if record else []
    action = np.zeros(1, dtype=np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        # Plain floats, not the controller class: its NumPy calls would blur the env's rate.
        o = obs.tolist()
        action[0] = (
            f1 * o[PITCH]
            + f2 * (o[WHEEL_ANGLE] - o[REF_WHEEL_ANGLE])
            + f3 * o[PITCH_RATE]
            + f4 * (o[WHEEL_RATE] - o[REF_WHEEL_RATE])
        )
        obs, _, terminated, truncated, _ = env.step(action)
        if record:
            inputs = (physics.data.ctrl.tolist(), physics.data.xfrc_applied[:, 0].tolist())
            episodes[-1].inputs.append(inputs)
        if terminated or truncated:
            if record:
                episodes[-1].final_state = _state(physics.model, physics.data)
            obs, _ = env.reset()
            if record:
                physics = env.unwrapped.physics  # a reset may build a new one
                episodes.append(_snapshot(env))
    elapsed = time.perf_counter() - start
    if record:
        episodes[-1].final_state = _state(physics.model, physics.data)
    return steps / elapsed, env, episodes


def bare_rate(episodes: list[Episode]) -> tuple[float, bool]:
    """Loops per second of the MuJoCo calls of the env's steps, replayed on its own episodes:
    per step the motor torque, the pulses where they change, then ``mj_step2``, ``mj_step``
    with the other ``n_substeps - 1`` and ``mj_step1``; also whether every replayed episode
    ended in the env's integration state bit for bit (the same physics, contact for
    contact). An episode with a physics error does not: MuJoCo has zeroed the inputs by the
    time they are recorded.
    """
    elapsed, loops, identical = 0.0, 0, True
    for episode in episodes:
        model, n = episode.model, episode.n_substeps
        data = mujoco.MjData(model)
        mujoco.mj_setState(model, data, episode.state, _STATE)
        mujoco.mj_forward(model, data)  # mj_step2 starts from the stages mj_step1 computes
        ctrl, xfrc = data.ctrl, data.xfrc_applied
        plan, last = [], None
        for controls, forces in episode.inputs:
            pulses = (controls[1:], forces)
            plan.append((controls[0], None if pulses == last else pulses))
            last = pulses
        start = time.perf_counter()
        for torque, pulses in plan:
            if pulses is not None:
                ctrl[1:] = pulses[0]
                xfrc[:, 0] = pulses[1]
            ctrl[0] = torque
            mujoco.mj_step2(model, data)
            if n > 1:
                mujoco.mj_step(model, data, n - 1)
            mujoco.mj_step1(model, data)
        elapsed += time.perf_counter() - start
        loops += len(plan)
        identical = identical and bool(np.array_equal(_state(model, data), episode.final_state))
    return loops / elapsed, identical


def controller_cost(env_id: str, name: str, steps: int, seed: int = 0) -> dict[str, float]:
    """Microseconds per call of a named baseline and per env step, on the same episode."""
    env = gym.make(env_id)
    controller = factory.controller(name, env)
    obs, _ = env.reset(seed=seed)
    ctrl_s = env_s = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        action = controller(obs)
        t1 = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        t2 = time.perf_counter()
        ctrl_s += t1 - t0
        env_s += t2 - t1
        if terminated or truncated:
            obs, _ = env.reset()
            controller.reset()
    return {
        "controller_us_per_step": round(1e6 * ctrl_s / steps, 2),
        "env_us_per_step": round(1e6 * env_s / steps, 2),
        "controller_to_env_ratio": round(ctrl_s / env_s, 3),
    }


def reference_rate(steps: int, env_id: str = REFERENCE_ID) -> float | None:
    """Steps per second of a familiar Gymnasium MuJoCo env with random actions (None if absent)."""
    try:
        env = gym.make(env_id)
    except Exception:
        return None
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(1000)]
    start = time.perf_counter()
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[i % 1000])
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def run(steps: int = 20000, env_ids: tuple[str, ...] = ENV_IDS, repeats: int = 3) -> dict[str, Any]:
    """Measure every env id; returns the JSON-ready report printed by ``wipcart bench``.

    Each id is measured ``repeats`` times, the env and the bare loop alternating (each
    repeat records its episodes first, untimed), and the medians are reported: a shared
    VM's load drifts over seconds, and alternating lets both loops see the same drift.
    For the same reason the reference env (:data:`REFERENCE_ID`) is measured in each
    repeat of :data:`PAIRED_ID`, right after it, and their ratio is the median of the
    per-repeat ratios (one measurement of the reference varied by 20 % between idle runs).
    Raises ``RuntimeError`` if a replay leaves the env's episodes (see :func:`bare_rate`).
    """
    if steps < 100:
        raise UsageError(f"--steps must be >= 100 for a meaningful rate, got {steps}")
    if repeats < 1:
        raise UsageError(f"--repeats must be >= 1, got {repeats}")
    envs: dict[str, Any] = {}
    reference_rates: list[float] = []
    paired: list[float] = []
    for env_id in env_ids:
        env_rates, bare_rates, ratios = [], [], []
        for _ in range(repeats):
            # Recorded first, so that the timed env and bare loops run back to back.
            _, recorder, episodes = env_rate(env_id, steps, record=True)
            recorder.close()
            env_sps, env, _ = env_rate(env_id, steps)
            bare, identical = bare_rate(episodes)
            physics = env.unwrapped.physics
            ended = _state(physics.model, physics.data)
            if not (identical and np.array_equal(ended, episodes[-1].final_state)):
                raise RuntimeError(
                    f"the bare loop's replay of {env_id} left the env's episodes: its rate "
                    "would not be the same physics' (an input the replay misses, or a "
                    "physics error in an episode)"
                )
            env_rates.append(env_sps)
            bare_rates.append(bare)
            ratios.append(env_sps / bare)
            env.close()
            if env_id == PAIRED_ID:
                reference = reference_rate(steps)
                if reference is not None:
                    reference_rates.append(reference)
                    paired.append(env_sps / reference)
        envs[env_id] = {
            "env_steps_per_s": round(float(np.median(env_rates)), 1),
            "bare_mj_step_loops_per_s": round(float(np.median(bare_rates)), 1),
            "ratio_env_to_bare": round(float(np.median(ratios)), 3),
            "ratio_range": [round(min(ratios), 3), round(max(ratios), 3)],
            "substeps_per_env_step": physics.n_substeps,
            "physics_timestep_s": physics.model.opt.timestep,
        }
    if PAIRED_ID not in env_ids:
        reference_rates = [
            r for r in (reference_rate(steps) for _ in range(repeats)) if r is not None
        ]
    controllers = {
        name: controller_cost(env_id, name, steps)
        for env_id in ("wipcart/RampTraverse-v1",)
        for name in ("lqr_dob_ff", "lqr_dob_ff_exact")
    }
    reference_report: dict[str, Any] = {
        f"{REFERENCE_ID}_steps_per_s": (
            round(float(np.median(reference_rates)), 1) if reference_rates else None
        ),
        f"{REFERENCE_ID}_range": (
            [round(min(reference_rates), 1), round(max(reference_rates), 1)]
            if reference_rates
            else None
        ),
    }
    if paired:
        reference_report[f"{PAIRED_ID.split('/')[1]}_to_{REFERENCE_ID}"] = round(
            float(np.median(paired)), 3
        )
    report: dict[str, Any] = {
        "steps_per_measurement": steps,
        "envs": envs,
        "baseline_controllers_on_RampTraverse-v1": controllers,
        "reference": reference_report,
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
            "mujoco": mujoco.__version__,
            "gymnasium": gym.__version__,
            "wipcart": __version__,
        },
    }
    return report
