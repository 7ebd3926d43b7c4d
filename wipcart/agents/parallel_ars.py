"""ARS whose candidates' episodes run side by side in the worlds of a batched env.

sb3-contrib's ARS scores its ``2 n_delta`` candidates one after another, each with
``evaluate_policy`` on the whole ``VecEnv``: on N worlds each candidate's
``n_eval_episodes`` episodes run on that many worlds while the others step unused, and
``num_timesteps`` grows by N per step whatever the worlds did. :class:`ParallelARS`
instead deals the update's ``2 n_delta x n_eval_episodes`` episodes (candidate-major) to
the worlds: each world runs one episode of one candidate, with that candidate's weights,
and takes the next episode when it ends; ``num_timesteps`` counts the decisions of those
episodes only (their lengths' sum, what ARS counts on one env). A world is reset only
when it has an episode to run
(:meth:`~wipcart.agents.vec_env.BatchedVecEnv.hold_ended`, ``reset_worlds``): one left
without one at an update's end waits, unstepped, until the update's last episode ends, so
``monitor.csv`` holds the candidates' episodes only. Its env is therefore the batched one.

Observation normalisation (``VecNormalize``, ARS V2) learns from the observations the
candidates act on only: the worlds' first observations and each observation a candidate's
policy is given, not those of the idle worlds. The policy of every world is evaluated in
one call (``torch.func.vmap`` over the worlds' weight vectors).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from sb3_contrib import ARS
from stable_baselines3.common.callbacks import BaseCallback


class ParallelARS(ARS):
    """:class:`sb3_contrib.ARS` with :meth:`evaluate_candidates` over the worlds of its env
    (see the module docstring); on one env it is ARS itself."""

    def evaluate_candidates(
        self, candidate_weights: th.Tensor, callback: BaseCallback, async_eval: Any
    ) -> th.Tensor:
        """The return of each candidate: its episodes' summed rewards (plus the alive bonus
        offset times their lengths)."""
        if async_eval is not None or self.env.num_envs == 1:
            return super().evaluate_candidates(candidate_weights, callback, async_eval)
        self.ep_info_buffer = []
        callback.on_rollout_start()
        episodes = _Episodes(self.pop_size, self.n_eval_episodes, self.env.num_envs)
        self._run(episodes, candidate_weights, callback)
        candidate_returns = th.zeros(self.pop_size, device=self.device)
        for c, (rewards, lengths) in enumerate(episodes.results):
            candidate_returns[c] = sum(rewards) + self.alive_bonus_offset * sum(lengths)
            self._mimic_monitor_wrapper(np.asarray(rewards), np.asarray(lengths))
        callback.on_rollout_end()
        return candidate_returns

    def _run(self, episodes: _Episodes, weights: th.Tensor, callback: BaseCallback) -> None:
        """Step the worlds until every episode of ``episodes`` has ended."""
        policy = _BatchedPolicy(self.policy)
        normalizer = self._vec_normalize_env
        training = normalizer is not None and normalizer.training
        if training:
            normalizer.training = False  # its statistics learn from the acting worlds only
        try:
            obs = self._observe(self._raw(self.env.reset()), episodes.acting(), learn=training)
            self.env.hold_ended(np.ones(self.env.num_envs, dtype=bool))
            while not episodes.done():
                acting = episodes.acting()
                actions = policy(weights[th.as_tensor(episodes.candidates())], obs)
                actions[~acting] = 0.0  # a waiting world's action is ignored
                obs, rewards, dones, _ = self.env.step(actions)
                self.num_timesteps += int(np.count_nonzero(acting))
                callback.on_step()
                raw = self._raw(obs)
                fresh = episodes.record(rewards, dones)
                if np.count_nonzero(fresh):
                    raw[fresh] = self.env.reset_worlds(fresh)[fresh]
                obs = self._observe(raw, episodes.acting(), learn=training)
        finally:
            if training:
                normalizer.training = True

    def _raw(self, obs: np.ndarray) -> np.ndarray:
        """The env's observations before ``VecNormalize`` (``obs``, which it returned)."""
        normalizer = self._vec_normalize_env
        return obs if normalizer is None else normalizer.get_original_obs()

    def _observe(self, raw: np.ndarray, acting: np.ndarray, *, learn: bool) -> np.ndarray:
        """The observations the policies are given: with ``VecNormalize``, its statistics
        updated (if ``learn``: it was training) with the acting worlds' ``raw`` observations
        first, as it would on one env."""
        normalizer = self._vec_normalize_env
        if normalizer is None:
            return raw
        if learn and np.count_nonzero(acting):
            normalizer.obs_rms.update(raw[acting])
        return normalizer.normalize_obs(raw)


class _Episodes:
    """An update's episodes (candidate-major: episode ``e`` of candidate ``c`` is job
    ``c n_eval + e``) dealt to ``num_worlds`` worlds, and their returns and lengths."""

    def __init__(self, pop_size: int, n_eval_episodes: int, num_worlds: int) -> None:
        self.n_eval = n_eval_episodes
        self.jobs = pop_size * n_eval_episodes
        self.job = np.arange(num_worlds)  # each world's job; >= jobs: idle
        self.next_job = num_worlds
        self.returns = np.zeros(num_worlds)
        self.lengths = np.zeros(num_worlds, dtype=np.int64)
        self.results: list[tuple[list[float], list[int]]] = [([], []) for _ in range(pop_size)]
        self.finished = 0

    def acting(self) -> np.ndarray:
        """Which worlds run an episode of the update."""
        return self.job < self.jobs

    def candidates(self) -> np.ndarray:
        """Each world's candidate (an idle world's: the last, whose action is then zeroed)."""
        return np.minimum(self.job, self.jobs - 1) // self.n_eval

    def done(self) -> bool:
        """Every episode of the update has ended."""
        return self.finished == self.jobs

    def record(self, rewards: np.ndarray, dones: np.ndarray) -> np.ndarray:
        """One step of the worlds: the acting worlds' rewards; an ended episode's return and
        length go to its candidate, and its world takes the next job. Returns which worlds
        took a job (theirs to reset)."""
        acting = self.acting()
        self.returns[acting] += rewards[acting]
        self.lengths[acting] += 1
        ended = dones & acting
        for w in np.flatnonzero(ended).tolist():
            rewards_c, lengths_c = self.results[self.job[w] // self.n_eval]
            rewards_c.append(float(self.returns[w]))
            lengths_c.append(int(self.lengths[w]))
            self.finished += 1
            self.returns[w], self.lengths[w] = 0.0, 0
            self.job[w] = self.next_job
            self.next_job += 1
        return ended & self.acting()


class _BatchedPolicy:
    """``policy``'s actions for a batch of observations, each world with its own flat weight
    vector (the order of ``policy.parameters()``, as ARS's ``load_from_vector``)."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        named = list(policy.named_parameters())
        self.names = [name for name, _ in named]
        self.shapes = [p.shape for _, p in named]
        self.sizes = [p.numel() for _, p in named]

        def one(flat: th.Tensor, obs: th.Tensor) -> th.Tensor:
            params = {
                name: chunk.view(shape)
                for name, chunk, shape in zip(
                    self.names, th.split(flat, self.sizes), self.shapes, strict=True
                )
            }
            return th.func.functional_call(policy, params, (obs.unsqueeze(0),))[0]

        self._batched = th.func.vmap(one)

    def __call__(self, weights: th.Tensor, obs: np.ndarray) -> np.ndarray:
        """The actions (a row per world) as ``policy.predict`` gives them: unscaled from a
        squashed output, else clipped to the action space."""
        with th.no_grad():
            out = self._batched(weights, th.as_tensor(obs, dtype=th.float32)).numpy()
        space = self.policy.action_space
        if self.policy.squash_output:
            return self.policy.unscale_action(out)
        return np.clip(out, space.low, space.high)
