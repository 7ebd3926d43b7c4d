"""The batched env (:class:`~wipcart.envs.vector.WipCartVectorEnv`) as a Stable-Baselines3
``VecEnv``, so that SB3's algorithms train on it.

SB3's vector envs reset a world on the step its episode ends and return the reset's
observation, the last one in ``infos[i]["terminal_observation"]`` (Gymnasium calls this
``SAME_STEP``); the batched env resets on the next step (``NEXT_STEP``). The adapter resets
the worlds that ended at once (``reset_mask``, unseeded: as the batched env's own
autoreset, so each world runs the same episodes) and lays the step out as
``DummyVecEnv`` does: float32 rewards, ``dones = terminated | truncated`` and
``infos[i]["TimeLimit.truncated"]``. Its infos hold those keys only (building each world's
dict of the full info would cost more than the physics); ``info_keys`` copies the named
ones besides, a world's value each.

:meth:`BatchedVecEnv.hold_ended` makes the worlds wait after their episode instead (an
env made with ``autoreset_mode="disabled", hold_ended=True``), for a caller that resets them itself
(:meth:`BatchedVecEnv.reset_worlds`): ARS's parallel evaluation
(:mod:`wipcart.agents.parallel_ars`) resets a world only when it has an episode for it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from wipcart.envs.vector import WipCartVectorEnv


class BatchedVecEnv(VecEnv):
    """``env`` (a :class:`~wipcart.envs.vector.WipCartVectorEnv`) as an SB3 ``VecEnv``.

    Parameters
    ----------
    env : WipCartVectorEnv
        The batched env; ``gym.make_vec(id, num_envs=N)`` makes one.
    info_keys : iterable of str
        Keys of the env's info to copy into each world's SB3 info (e.g. ``"cost"``).
    """

    def __init__(self, env: WipCartVectorEnv, info_keys: Iterable[str] = ()) -> None:
        if not isinstance(env.unwrapped, WipCartVectorEnv):
            raise ValueError(
                "BatchedVecEnv needs wipcart's batched env, e.g. gym.make_vec(id, num_envs=N, "
                f"vectorization_mode='vector_entry_point'), got {env!r}"
            )
        self.env = env
        self.info_keys = tuple(info_keys)
        self._actions: np.ndarray | None = None
        self._hold = np.zeros(env.num_envs, dtype=bool)
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def hold_ended(self, mask: np.ndarray) -> None:
        """From now to the next :meth:`reset`, a world of ``mask`` whose episode ends is not
        reset: its ``done`` step returns the last observation (also in
        ``terminal_observation``), and then it waits (observation repeated, reward 0,
        ``done`` False) until :meth:`reset_worlds` resets it. Needs an env made with
        ``autoreset_mode="disabled", hold_ended=True``, in which an ended world waits
        (ValueError otherwise)."""
        if not self.env.unwrapped.hold_ended:
            raise ValueError(
                "hold_ended needs the batched env made with autoreset_mode='disabled' and "
                "hold_ended=True (in NEXT_STEP mode an ended world resets on its next step)"
            )
        self._hold = np.asarray(mask, dtype=bool).copy()

    def reset(self) -> np.ndarray:
        """Reset every world with the seeds and options set since the last reset (SB3's
        ``seed`` / ``set_options``); worlds of different options reset in groups."""
        groups: dict[str, tuple[dict[str, Any], list[int]]] = {}
        for w, options in enumerate(self._options):
            groups.setdefault(repr(sorted(options.items())), (options, []))[1].append(w)
        obs = None
        for options, worlds in groups.values():
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[worlds] = True
            obs, info = self.env.reset(seed=self._seeds, options={**options, "reset_mask": mask})
            self._keep_reset_infos(info, worlds)
        self._reset_seeds()
        self._reset_options()
        self._hold[:] = False
        return obs

    def reset_worlds(self, mask: np.ndarray) -> np.ndarray:
        """Reset the worlds of ``mask`` now, unseeded (as after an episode: the next of
        each world's episodes); every world's observation (the others' as they were)."""
        obs, info = self.env.reset(options={"reset_mask": mask})
        self._keep_reset_infos(info, np.flatnonzero(mask).tolist())
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        cut = (truncated & ~terminated).tolist()
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": c} for c in cut]
        for key in self.info_keys:
            for w, world_info in enumerate(infos):
                world_info[key] = _world_value(info, key, w)
        if np.count_nonzero(dones):
            for w in np.flatnonzero(dones).tolist():
                infos[w]["terminal_observation"] = obs[w].copy()
            resets = dones & ~self._hold
            if np.count_nonzero(resets):
                reset_obs, reset_info = self.env.reset(options={"reset_mask": resets})
                obs[resets] = reset_obs[resets]
                self._keep_reset_infos(reset_info, np.flatnonzero(resets).tolist())
        return obs, reward.astype(np.float32), dones, infos

    def _keep_reset_infos(self, info: dict[str, Any], worlds: Sequence[int]) -> None:
        """SB3's ``reset_infos`` of the ``worlds`` just reset: their parameters."""
        for w in worlds:
            self.reset_infos[w] = {"params": _world_value(info, "params", w)}

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of each world's single env (which resets it)."""
        return [
            getattr(self.env.unwrapped.worlds[i], attr_name) for i in self._get_indices(indices)
        ]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._get_indices(indices):
            setattr(self.env.unwrapped.worlds[i], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        return [
            getattr(self.env.unwrapped.worlds[i], method_name)(*method_args, **kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """No world is wrapped: the batch steps them itself."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.env.render()
        return [None] * self.num_envs if frames is None else list(frames)


def _world_value(info: dict[str, Any], key: str, w: int) -> Any:
    """World ``w``'s value of ``key`` in a vector info (a dict key's as a dict), or None
    where its mask says the world has none."""
    value = info.get(key)
    if value is None or not info[f"_{key}"][w]:
        return None
    if isinstance(value, dict):
        return {k: _world_value(value, k, w) for k in value if not k.startswith("_")}
    return value[w].tolist() if isinstance(value[w], np.generic) else value[w]
