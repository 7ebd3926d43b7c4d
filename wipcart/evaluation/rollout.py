"""Run one episode of a controller on an env and record what the evaluation needs.

A *policy* here is any callable ``obs -> action``; if it has ``reset()`` it is
called at the start of the episode, and if it has a ``signals`` dict (the
baselines' internal signals) its entries are recorded too.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wipcart.envs.task import SAFETY_EVENTS


@dataclass
class Trace:
    """Per-step record of one episode (arrays of length ``steps``) and its episode-level facts.

    Row ``k`` holds the env's ``info`` after step ``k`` (``time_s`` = (k + 1) dt) and
    the policy's signals computed from the observation before it (``ctrl_time_s`` = k dt).
    """

    seed: int
    params: dict[str, float]
    bump_schedule: list[dict[str, Any]]
    dt: float  # control period (s)
    registered_steps: int  # the scenario's length; metrics score failures over it
    steps: int = 0
    terminated: bool = False
    truncated: bool = False
    columns: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]


# Per-step columns of a Trace, copied from info; plus pitch_rad, tau_d_psi_nm,
# tau_d_theta_nm, bump_active, the SAFETY_EVENTS flags and ctrl_* signals.
INFO_COLUMNS: tuple[str, ...] = (
    "time_s",
    "x",
    "x_ref",
    "tracking_error",
    "torque_nm",
    "grip_force_n",
    "cart_x_m",
    "cart_velocity_mps",
    "external_force_n",
    "slope_rad",
)
# What the benchmark keeps of episode 0 of each controller, as an example trajectory.
EXAMPLE_TRACE_COLUMNS: tuple[str, ...] = (
    "time_s",
    "x",
    "x_ref",
    "tracking_error",
    "pitch_rad",
    "torque_nm",
    "grip_force_n",
)


def episode_seed(seed: int, env_id: str, episode: int) -> int:
    """The seed of ``episode`` of ``env_id`` in a set of episodes numbered from ``seed``.

    Every controller evaluated with the same ``seed`` faces the same episodes (the env
    draws all of an episode's randomness from this seed); another ``seed`` gives another,
    disjoint set (the benchmark uses 0, the tuning search 1).
    """
    state = np.random.SeedSequence([seed, zlib.crc32(env_id.encode()), episode]).generate_state(1)
    return int(state[0])


def rollout(
    env: Any,
    policy: Callable[[np.ndarray], np.ndarray],
    seed: int,
    options: dict[str, Any] | None = None,
) -> Trace:
    """Reset ``env`` with ``seed`` and ``options``, run ``policy`` to the episode's end, record."""
    if hasattr(policy, "reset"):
        policy.reset()
    obs, info = env.reset(seed=seed, options=options)
    trace = Trace(
        seed=seed,
        params=dict(info["params"]),
        bump_schedule=info["bump_schedule"],
        dt=env.unwrapped.dt,
        registered_steps=env.unwrapped.episode_steps,
    )
    rows: dict[str, list[Any]] = {k: [] for k in (*INFO_COLUMNS, *SAFETY_EVENTS)}
    rows.update(pitch_rad=[], tau_d_psi_nm=[], tau_d_theta_nm=[], bump_active=[])
    signals = getattr(policy, "signals", None)
    signal_rows: dict[str, list[Any]] = {}
    # The policy acts on the observation of time t; info describes t + dt. Signals are
    # kept with the time of the observation they came from (ctrl_time_s).
    obs_times: list[float] = []
    done = False
    while not done:
        obs_times.append(info["time_s"])
        action = policy(obs)
        if signals is not None:
            for key, value in policy.signals.items():
                signal_rows.setdefault(key, []).append(np.array(value, dtype=float).ravel())
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        for key in INFO_COLUMNS:
            rows[key].append(info[key])
        for key in SAFETY_EVENTS:
            rows[key].append(info["safety"][key])
        rows["pitch_rad"].append(info["pitch_rad"])
        rows["tau_d_psi_nm"].append(info["tau_d"][0])
        rows["tau_d_theta_nm"].append(info["tau_d"][1])
        rows["bump_active"].append(info["bump_active"])
    trace.steps = len(rows["x"])
    trace.terminated = bool(terminated)
    trace.truncated = bool(truncated)
    trace.columns = {k: np.asarray(v) for k, v in rows.items()}
    trace.columns["ctrl_time_s"] = np.asarray(obs_times)
    for key, values in signal_rows.items():
        arr = np.vstack(values)
        trace.columns[f"ctrl_{key}"] = arr[:, 0] if arr.shape[1] == 1 else arr
    return trace
