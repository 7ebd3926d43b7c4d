"""Throughput benchmark: env steps per second against a bare ``mj_step`` loop on the same episodes.

The env runs a state-feedback law written in plain Python floats, so that the robot
stays up and the episodes are the scenes the env is for. The bare loop replays each
episode as soon as the env has ended it (the two loops alternate, see :func:`run`): from
its reset's state, on a copy of that episode's model, it applies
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
from collections.abc import Callable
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


def integration_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """MuJoCo's integration state (:data:`_STATE`) of ``data``."""
    state = np.empty(mujoco.mj_stateSize(model, _STATE))
    mujoco.mj_getState(model, data, state, _STATE)
    return state


def _snapshot(env: Any) -> Episode:
    """The env's model (a copy: a reset writes a new cart into it) and state, after a reset."""
    physics = env.unwrapped.physics
    model = physics.model
    return Episode(copy.deepcopy(model), integration_state(model, physics.data), physics.n_substeps)


def env_rate(
    env_id: str | gym.Env,
    steps: int,
    seed: int = 0,
    *,
    record: bool = False,
    between: Callable[[int], None] | None = None,
) -> tuple[float, Any, list[Episode]]:
    """Env steps per second of ``gym.make(env_id)`` under the balancing feedback; also the
    env and, with ``record``, the episodes it ran, as :func:`replay` replays them.

    ``between(i)``, if given, is called when episode ``i`` has ended (and the env has reset
    to the next), off the clock: :func:`run` replays episode ``i`` there, so that the two
    loops alternate every episode. A recording run's rate is not the env's (its lists of
    controls wake Python's garbage collector): :func:`run` records one run and times
    another without recording, which the env's determinism makes the same episodes.
    ``env_id`` may also be a made env, timed as it is (the convergence study times its
    physics settings so).
    """
    env = gym.make(env_id) if isinstance(env_id, str) else env_id
    f1, f2, f3, f4 = _feedback_gains(env.unwrapped.nominal_params)
    obs, _ = env.reset(seed=seed)
    physics = env.unwrapped.physics
    episodes = [_snapshot(env)] if record else []
    action = np.zeros(1, dtype=np.float32)
    ended = 0
    paused = 0.0  # seconds spent in ``between``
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
                episodes[-1].final_state = integration_state(physics.model, physics.data)
            obs, _ = env.reset()
            if record:
                physics = env.unwrapped.physics  # a reset may build a new one
                episodes.append(_snapshot(env))
            if between is not None:
                pause = time.perf_counter()
                between(ended)
                paused += time.perf_counter() - pause
            ended += 1
    elapsed = time.perf_counter() - start - paused
    if record:
        episodes[-1].final_state = integration_state(physics.model, physics.data)
    return steps / elapsed, env, episodes


def replay(episode: Episode) -> tuple[float, bool]:
    """Seconds taken by the MuJoCo calls of the env's steps, replayed on one of its
    episodes: per step the motor torque, the pulses where they change, then ``mj_step2``,
    ``mj_step`` with the other ``n_substeps - 1`` and ``mj_step1``; also whether the replay
    ended in the env's integration state bit for bit (the same physics, contact for
    contact). An episode with a physics error does not: MuJoCo has zeroed the inputs by the
    time they are recorded.
    """
    model, data = start_replay(episode)
    elapsed = run_plan(model, data, plan_of(episode), episode.n_substeps)
    return elapsed, bool(np.array_equal(integration_state(model, data), episode.final_state))


Plan = list[tuple[float, tuple[list[float], list[float]] | None]]


def start_replay(episode: Episode) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A data at ``episode``'s reset state, its stages computed (``mj_step2`` starts from
    the stages ``mj_step1`` computes)."""
    data = mujoco.MjData(episode.model)
    mujoco.mj_setState(episode.model, data, episode.state, _STATE)
    mujoco.mj_forward(episode.model, data)
    return episode.model, data


def plan_of(episode: Episode) -> Plan:
    """Per step of ``episode``: the motor torque, and the pulses' controls and forces where
    they change (else None)."""
    plan: Plan = []
    last = None
    for controls, forces in episode.inputs:
        pulses = (controls[1:], forces)
        plan.append((controls[0], None if pulses == last else pulses))
        last = pulses
    return plan


def run_plan(model: mujoco.MjModel, data: mujoco.MjData, plan: Plan, n_substeps: int) -> float:
    """Seconds taken by the MuJoCo calls of the steps of ``plan`` (:func:`plan_of`), as the
    env makes them."""
    ctrl, xfrc, n = data.ctrl, data.xfrc_applied, n_substeps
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
    return time.perf_counter() - start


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


def reference_loop(env_id: str = REFERENCE_ID) -> Callable[[int], float] | None:
    """A familiar Gymnasium MuJoCo env under fixed random actions, as a function that steps
    it ``n`` more times and returns the seconds taken (None if the env is absent)."""
    try:
        env = gym.make(env_id)
    except Exception:
        return None
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(1000)]
    done = 0

    def advance(n: int) -> float:
        nonlocal done
        start = time.perf_counter()
        for i in range(done, done + n):
            _, _, terminated, truncated, _ = env.step(actions[i % 1000])
            if terminated or truncated:
                env.reset()
        done += n
        return time.perf_counter() - start

    return advance


def reference_rate(steps: int, env_id: str = REFERENCE_ID) -> float | None:
    """Steps per second of :func:`reference_loop` over ``steps`` (None if the env is absent)."""
    advance = reference_loop(env_id)
    return None if advance is None else steps / advance(steps)


def alternating_rates(
    env_id: str,
    steps: int,
    episodes: list[Episode],
    reference: Callable[[int], float] | None = None,
) -> tuple[float, float, float | None, bool, Any]:
    """The env's steps per second on the recorded ``episodes`` (a run of ``steps``), with
    each episode's :func:`replay` run as the env ends it and, given a :func:`reference_loop`,
    that many steps of the reference env after it, both off the env's clock.

    Returns the env's rate, the bare loops' rate, the reference's rate (None without one),
    whether every replay and the timed run itself ended in the recorded states, and the env.
    """
    bare_s = reference_s = 0.0
    identical = True

    def alternate(i: int) -> None:
        nonlocal bare_s, reference_s, identical
        elapsed, same = replay(episodes[i])
        bare_s, identical = bare_s + elapsed, identical and same
        if reference is not None:
            reference_s += reference(len(episodes[i].inputs))

    env_sps, env, _ = env_rate(env_id, steps, between=alternate)
    alternate(len(episodes) - 1)  # the episode the step budget ended in
    physics = env.unwrapped.physics
    ended = integration_state(physics.model, physics.data)
    identical = identical and bool(np.array_equal(ended, episodes[-1].final_state))
    reference_sps = steps / reference_s if reference is not None else None
    return env_sps, steps / bare_s, reference_sps, identical, env


def run(steps: int = 20000, env_ids: tuple[str, ...] = ENV_IDS, repeats: int = 3) -> dict[str, Any]:
    """Measure every env id; returns the JSON-ready report printed by ``wipcart throughput``.

    Each id is measured ``repeats`` times (each repeat records its episodes first,
    untimed), and the medians are reported. Within a repeat the env loop and the bare loop
    alternate every episode: when the env ends an episode, that episode's replay runs (and
    for :data:`PAIRED_ID` the reference env, :data:`REFERENCE_ID`, as many steps), off the
    env's clock. A shared VM's load drifts over seconds; alternating every 0.1 s or so lets
    all loops see the same drift (timing the loops one after the other, 20 000 steps each,
    scattered PushCartRamp's ratio over 0.66-0.88 in five repeats where alternating gave
    0.69-0.74). Raises ``RuntimeError`` if a replay leaves the env's episodes (see
    :func:`replay`).
    """
    if steps < 100:
        raise UsageError(f"--steps must be >= 100 for a meaningful rate, got {steps}")
    if repeats < 1:
        raise UsageError(f"--repeats must be >= 1, got {repeats}")
    envs: dict[str, Any] = {}
    reference_rates: list[float] = []
    paired: list[float] = []
    for env_id in env_ids:
        envs[env_id] = _measure(env_id, steps, repeats, reference_rates, paired)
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


def _measure(
    env_id: str, steps: int, repeats: int, reference_rates: list[float], paired: list[float]
) -> dict[str, Any]:
    """``env_id``'s medians over ``repeats``; appends the reference env's rates (and the
    paired ratios) measured beside :data:`PAIRED_ID` to the two lists."""
    env_rates, bare_rates, ratios = [], [], []
    for _ in range(repeats):
        # Recorded first, so that the timed run can replay each episode as it ends.
        _, recorder, episodes = env_rate(env_id, steps, record=True)
        recorder.close()
        reference = reference_loop() if env_id == PAIRED_ID else None
        env_sps, bare, reference_sps, identical, env = alternating_rates(
            env_id, steps, episodes, reference
        )
        if not identical:
            raise RuntimeError(
                f"the bare loop's replay of {env_id} left the env's episodes: its rate "
                "would not be the same physics' (an input the replay misses, or a "
                "physics error in an episode)"
            )
        env_rates.append(env_sps)
        bare_rates.append(bare)
        ratios.append(env_sps / bare)
        physics = env.unwrapped.physics
        env.close()
        if reference_sps is not None:
            reference_rates.append(reference_sps)
            paired.append(env_sps / reference_sps)
    return {
        "env_steps_per_s": round(float(np.median(env_rates)), 1),
        "bare_mj_step_loops_per_s": round(float(np.median(bare_rates)), 1),
        "ratio_env_to_bare": round(float(np.median(ratios)), 3),
        "ratio_range": [round(min(ratios), 3), round(max(ratios), 3)],
        "substeps_per_env_step": physics.n_substeps,
        "physics_timestep_s": physics.model.opt.timestep,
    }
