"""Common random numbers for ARS: every candidate of one update meets the same episodes.

ARS (sb3-contrib) scores each of its ``2 n_delta`` perturbed policies on
``n_eval_episodes`` fresh episodes and steps along the differences of the
``+delta`` and ``-delta`` scores. On a cart scenario the episodes differ in the cart's
mass and friction, which move the return far more than a small perturbation of the
weights does, so on fresh episodes the differences are mostly the carts'. Scoring all
candidates of an update on the same episodes (common random numbers; the fixed
scenarios of PEGASUS, Ng & Jordan 2000) leaves only the policies' difference in them.
Each update draws new episodes, so the search still sees the whole training split.

The wrapper sits between the per-episode envs and :class:`VecNormalize`: ARS starts
every candidate with ``reset()``, and an episode that ends is followed by the next one
of the update's list (seeded by ``reset(seed=...)``; SB3's own automatic reset before it
is discarded). A ``reset()`` with no step since the one before starts no new candidate:
SB3's ``learn`` resets once before ARS's first update (and again on a resumed run),
which would otherwise shift every update's last candidate onto the next update's
episodes. The env's own ``seed()`` is overridden by the schedule at every reset; update
numbers count from 0 in each training session (a resumed one gets its own ``seed``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper


class CommonEpisodes(VecEnvWrapper):
    """Seed the episodes of each ARS update's candidates alike.

    Parameters
    ----------
    venv : VecEnv
        One env (ARS's synchronous evaluation), unnormalised.
    seed : int
        The run's seed; update ``u``'s episode seeds come from ``SeedSequence([seed, u])``.
    candidates_per_update : int
        ``2 n_delta``: the resets after which a new update, with new episodes, begins.
    episodes_per_candidate : int
        ARS's ``n_eval_episodes``.
    """

    def __init__(
        self, venv: VecEnv, seed: int, candidates_per_update: int, episodes_per_candidate: int
    ) -> None:
        if venv.num_envs != 1:
            raise ValueError(
                f"common_episodes needs n_envs 1 (ARS evaluates one candidate at a time), "
                f"got {venv.num_envs}"
            )
        if candidates_per_update < 1 or episodes_per_candidate < 1:
            raise ValueError(
                "candidates_per_update and episodes_per_candidate must be >= 1, got "
                f"{candidates_per_update} and {episodes_per_candidate}"
            )
        super().__init__(venv)
        self.seed_ = int(seed)
        self.candidates_per_update = candidates_per_update
        self.episodes_per_candidate = episodes_per_candidate
        self._candidates = 0
        self._seeds: list[int] = []
        self._episode = 0
        self._stepped = False

    def update_seeds(self, update: int) -> list[int]:
        """The episode seeds of update ``update`` (0-based)."""
        state = np.random.SeedSequence([self.seed_, update]).generate_state(
            self.episodes_per_candidate
        )
        return [int(s) for s in state]

    def reset(self) -> Any:
        if self._stepped or not self._seeds:
            self._seeds = self.update_seeds(self._candidates // self.candidates_per_update)
            self._candidates += 1
        self._stepped = False
        self._episode = 0
        self.venv.seed(self._seeds[0])
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        self._stepped = True
        if dones[0]:
            self._episode += 1
            if self._episode < len(self._seeds):
                new_obs, _ = self.venv.env_method("reset", seed=self._seeds[self._episode])[0]
                obs[0] = new_obs
        return obs, rewards, dones, infos
