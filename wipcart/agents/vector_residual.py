"""The residual on N worlds: :class:`~wipcart.agents.wrapper.ResidualWrapper` over the
batched env (:class:`~wipcart.envs.vector.WipCartVectorEnv`), and the SB3 training env
``wipcart train --num-envs`` steps.

Each world has its own :class:`~wipcart.agents.wrapper.ResidualWrapper` around its single
env (the world's :class:`~wipcart.envs.env.WipCartEnv`, which the batch resets): its base
controller, the composer's observation and action, the preview and the reward shaping are
that wrapper's objects, called in the wrapper's order on the world's own values. The batch
only steps the physics, so world ``k`` of a batch trains on what ``gym.make(id)`` under
``ResidualWrapper`` with ``k``'s seed gives, step for step
(``tests/test_training_batched.py``).

An action is held for ``action_repeat`` env steps; a world whose episode ends within them
waits out the rest of the block (the batched env's ``autoreset_mode=DISABLED`` with
``hold_ended=True``) and stays
ended until ``reset(options={"reset_mask": ...})`` resets it, as SB3's adapter
(:class:`~wipcart.agents.vec_env.BatchedVecEnv`) does at once.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.vec_env import VecMonitor

from wipcart.agents.vec_env import BatchedVecEnv
from wipcart.agents.wrapper import ResidualWrapper
from wipcart.envs.vector import WipCartVectorEnv
from wipcart.envs.vector_info import check_reset_mask


class ResidualVectorEnv(VectorWrapper):
    """The residual of ``base`` on every world of ``env``.

    Parameters
    ----------
    env : VectorEnv
        A :class:`~wipcart.envs.vector.WipCartVectorEnv` made with
        ``autoreset_mode="disabled", hold_ended=True`` (ValueError otherwise): an ended
        world must wait for the end of the action's block.
    base : str or None
        The base controller (:func:`~wipcart.agents.residual.base_controller`); one instance
        per world, reset with its world.
    **residual
        :class:`~wipcart.agents.wrapper.ResidualWrapper`'s keyword arguments.

    Its observations are the learner's (one row per world), its actions the residuals
    (``(num_envs, 1)`` in [-1, 1]) and its rewards the shaped ones. The info is the last env
    step's (a world that ended earlier in the block waits there: its entries are its last
    state's) with ``base_action`` and ``residual_action`` of the worlds that acted.
    """

    def __init__(self, env: VectorEnv, base: str | None, **residual: Any) -> None:
        super().__init__(env)
        u = env.unwrapped
        if not (isinstance(u, WipCartVectorEnv) and u.hold_ended):
            raise ValueError(
                "ResidualVectorEnv needs wipcart's batched env holding its ended worlds "
                "(gym.make_vec(id, num_envs=N, vectorization_mode='vector_entry_point', "
                f"autoreset_mode='disabled', hold_ended=True)), got {env!r}"
            )
        # The wrappers are never stepped: each lends its world's composer and shaping.
        self.residuals = [ResidualWrapper(world, base, **residual) for world in u.worlds]
        first = self.residuals[0]
        self.action_repeat = first.action_repeat
        n = self.num_envs
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, n)
        self.action_space = batch_space(first.action_space, n)
        self._views = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._ended = np.zeros(n, dtype=bool)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the worlds (those of ``options["reset_mask"]``) and their residuals."""
        obs, info = self.env.reset(seed=seed, options=options)
        mask = check_reset_mask((options or {}).get("reset_mask"), self.num_envs)
        times_s = info["time_s"].tolist()
        limits_n = info["params"]["grip_force_limit_n"].tolist()
        for w in np.flatnonzero(mask).tolist():
            residual = self.residuals[w]
            residual.composer.reset()
            self._views[w] = residual.composer.observe(obs[w])
            residual.shaping.reset(times_s[w], info["bump_schedule"][w], limits_n[w])
        self._ended[mask] = False
        return self._views.copy(), info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One decision of every world that has not ended: ``action_repeat`` env steps (fewer
        if its episode ends), each composed with its base's action and shaped."""
        n = self.num_envs
        block = _Block(np.asarray(actions).reshape(n, -1), acting=~self._ended)
        info: dict[str, Any] = {}
        for _ in range(self.action_repeat):
            live = np.flatnonzero(block.going).tolist()
            if not live:
                break
            env_actions = block.compose(self.residuals, live)
            obs, reward, terminated, truncated, info = self.env.step(env_actions)
            block.shape(self.residuals, live, (reward, terminated, truncated, info))
            for w in live:
                self._views[w] = self.residuals[w].composer.observe(obs[w])
        self._ended |= block.terminated | block.truncated
        info = {
            **info,
            "base_action": block.base_action,
            "_base_action": block.acting,
            "residual_action": block.residual_action,
            "_residual_action": block.acting,
        }
        return (
            self._views.copy(),
            np.asarray(block.totals),
            block.terminated,
            block.truncated,
            info,
        )


class _Block:
    """One decision of the worlds: the learned ``actions`` (a row per world) held over the
    block's env steps, the worlds still stepping, and what each has earned."""

    def __init__(self, actions: np.ndarray, acting: np.ndarray) -> None:
        n = len(actions)
        self.actions = actions
        self.acting = acting
        self.going = acting.copy()
        self.totals = [0.0] * n
        self.terminated = np.zeros(n, dtype=bool)
        self.truncated = np.zeros(n, dtype=bool)
        self.base_action = np.zeros(n)
        self.residual_action = np.zeros(n)
        self._env_actions = np.zeros((n, 1), dtype=np.float32)

    def compose(self, residuals: list[ResidualWrapper], live: list[int]) -> np.ndarray:
        """The env actions of an env step: each live world's base plus its residual (the
        actions of the others are ignored by the batch)."""
        for w in live:
            residual = residuals[w]
            self._env_actions[w] = residual.composer.compose(self.actions[w])
            self.base_action[w] = residual.composer.base_action
            residual.shaping.record_alarm(residual.alarm_raised())
        return self._env_actions

    def shape(
        self,
        residuals: list[ResidualWrapper],
        live: list[int],
        result: tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]],
    ) -> None:
        """Add an env step's shaped rewards (``result``: its rewards, flags and info) to the
        live worlds' totals; the worlds whose episode ended stop stepping."""
        reward, terminated, truncated, info = result
        columns = {
            "terminated": terminated.tolist(),
            "truncated": truncated.tolist(),
            "cost": info["cost"].tolist(),
            "grip_force_n": info["grip_force_n"].tolist(),
            "time_s": info["time_s"].tolist(),
        }
        rewards = reward.tolist()
        for w in live:
            step = {key: column[w] for key, column in columns.items()}
            residual = float(self._env_actions[w, 0]) - float(self.base_action[w])
            self.residual_action[w] = residual
            self.totals[w] = residuals[w].shaping.add(self.totals[w], rewards[w], residual, step)
            if step["terminated"] or step["truncated"]:
                self.going[w] = False
                self.terminated[w], self.truncated[w] = step["terminated"], step["truncated"]


def make_batched_training_env(
    env_id: str,
    base: str | None,
    residual: dict[str, Any],
    *,
    num_envs: int,
    num_threads: int,
    env_kwargs: dict[str, Any],
    monitor: tuple[Path | None, bool] = (None, False),
) -> VecMonitor:
    """The SB3 training env of ``wipcart train --num-envs``: ``num_envs`` worlds of
    ``env_id`` on ``num_threads`` threads, each under the residual of ``base``
    (``residual``: :class:`~wipcart.agents.wrapper.ResidualWrapper`'s keyword arguments),
    as a ``VecEnv`` with SB3's ``VecMonitor`` on top. ``monitor`` is (the folder of its
    ``monitor.csv``, or None for none; whether to append to it, as a resumed run does)."""
    env = gym.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        num_threads=num_threads,
        autoreset_mode=AutoresetMode.DISABLED,
        hold_ended=True,
        render_mode="rgb_array",
        **env_kwargs,
    )
    venv = VecMonitor(BatchedVecEnv(ResidualVectorEnv(env, base, **residual)))
    folder, append = monitor
    if folder is not None:
        # VecMonitor always starts its file anew; a resumed run appends, as Monitor does.
        venv.results_writer = ResultsWriter(
            str(folder),
            header={"t_start": venv.t_start, "env_id": env_id},
            override_existing=not append,
        )
    return venv
