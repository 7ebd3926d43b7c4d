"""The training callback: periodic checkpoints and learning-curve evaluations (``eval.csv``)."""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from wipcart.agents.checkpoints import save_checkpoint
from wipcart.agents.policies import LearnedPolicy
from wipcart.agents.residual import make_composer
from wipcart.core.files import write_atomic, write_text_atomic
from wipcart.core.progress import progress_bar
from wipcart.evaluation.metrics import episode_metrics
from wipcart.evaluation.rollout import rollout

EVAL_SEED0 = 900_000  # learning-curve episodes: train split, seeds kept apart from benchmarks


class TrainingCallback(BaseCallback):
    """Periodic checkpoints and learning-curve evaluations (``eval.csv``).

    Off-policy learners checkpoint between steps (the replay buffer holds every
    step they trained on). PPO checkpoints when a rollout starts, after the
    previous one was trained on, so a resume neither skips nor repeats steps.
    """

    def __init__(
        self,
        out: Path,
        env_id: str,
        base: str | None,
        cfg: dict[str, Any],
        *,
        off_policy: bool,
        on_checkpoint: Callable[[Path], None] | None = None,
    ) -> None:
        super().__init__()
        self.out, self.env_id, self.base, self.cfg = out, env_id, base, cfg
        self.off_policy = off_policy
        self.on_checkpoint = on_checkpoint
        self.next_ckpt = self.next_eval = 0
        self.start = time.perf_counter()
        self.eval_env = gym.make(env_id, split="train", **cfg.get("env_kwargs", {}))
        self.composer = make_composer(
            self.eval_env,
            base,
            cfg["residual_scale"],
            cfg["include_signals"],
            hold_zero=cfg.get("hold_zero", False),
            preview_s=cfg.get("preview_s"),
            inputs=cfg.get("residual_inputs", "all"),
            fade_above=cfg.get("fade_above"),
        )

    def close(self) -> None:
        """Release the evaluation env."""
        self.eval_env.close()

    def _on_training_start(self) -> None:
        n = self.model.num_timesteps
        # A resumed session's clock goes on from the last learning-curve row it kept.
        path, last = self.out / "eval.csv", 0.0
        if n > 0 and path.exists():  # resumed (a fresh run starts its clock at 0)
            with open(path, newline="") as fh:
                rows = list(csv.DictReader(fh))
            last = float(rows[-1]["wall_time_s"]) if rows else 0.0
        self.start = time.perf_counter() - last
        self.next_ckpt = n + self.cfg["checkpoint_freq"]
        self.next_eval = n if n == 0 else n + self.cfg["eval_freq"]
        if n == 0 and self.off_policy:
            self._due(0)  # off-policy learners call back only after a step: step 0 is here

    def _on_rollout_start(self) -> None:
        # Between rollouts the policy is the one being learned (during ARS's rollouts it
        # holds a perturbed candidate): evaluate and checkpoint there.
        if not self.off_policy:
            self._due(self.model.num_timesteps)

    def _on_step(self) -> bool:
        if self.off_policy:
            # SB3 calls back before the last step's gradient updates: the final policy is
            # evaluated once, after them (wipcart.agents.training.train), not also here.
            n = self.model.num_timesteps
            self._due(n, evaluate=n < self.cfg["n_timesteps"])
        return True

    def _due(self, n: int, evaluate: bool = True) -> None:
        if evaluate and n >= self.next_eval:
            self.evaluate(self.model)
            self.next_eval = n + self.cfg["eval_freq"]
        if n >= self.next_ckpt:
            self.save_checkpoint(self.model)
            self.next_ckpt = n + self.cfg["checkpoint_freq"]

    def save_checkpoint(self, model: Any) -> None:
        """A checkpoint of ``model`` now (:func:`~wipcart.agents.checkpoints.save_checkpoint`)."""
        save_checkpoint(self.out, model, self.off_policy)
        if self.on_checkpoint is not None:
            self.on_checkpoint(self.out)

    def evaluate(self, model: Any) -> dict[str, float]:
        """Deterministic episodes on fixed train-split seeds; appends a row to ``eval.csv``."""
        venv = model.get_env()
        normalized = isinstance(venv, VecNormalize)
        policy = LearnedPolicy(
            model,
            self.composer,
            obs_mean=venv.obs_rms.mean if normalized else None,
            obs_var=venv.obs_rms.var if normalized else None,
            action_repeat=int(self.cfg.get("action_repeat", 1)),
        )
        rms, lengths, failures = [], [], 0
        for i in range(self.cfg["eval_episodes"]):
            tr = rollout(self.eval_env, policy, seed=EVAL_SEED0 + i)
            m = episode_metrics(tr)  # a failure is scored over the registered length
            rms.append(m["rms_tracking_error_m"])
            failures += m["failed"]
            lengths.append(tr.steps)
        row = {
            "timesteps": int(model.num_timesteps),
            "wall_time_s": round(time.perf_counter() - self.start, 1),
            "rms_tracking_error_m": float(np.mean(rms)),
            "falls": failures,  # every failure; the column keeps its first name
            "mean_episode_steps": float(np.mean(lengths)),
        }
        path = self.out / "eval.csv"
        new = not path.exists()
        with open(path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)
        self.logger.record("eval/rms_tracking_error_m", row["rms_tracking_error_m"])
        if self.cfg.get("keep_best"):
            self._keep_if_best(model, row)
        return row

    def _keep_if_best(self, model: Any, row: dict[str, float]) -> None:
        """Save ``model`` (and its statistics) as ``best/`` if its learning-curve RMS is the
        lowest so far (a failure counts over the whole episode, so a falling policy is never
        the best); ``best/best.json`` says when."""
        best = self.out / "best"
        path = best / "best.json"
        if path.exists():
            known = json.loads(path.read_text())
            if known["rms_tracking_error_m"] <= row["rms_tracking_error_m"]:
                return
        best.mkdir(exist_ok=True)
        env = model.get_env()
        if isinstance(env, VecNormalize):
            write_atomic(best / "vecnormalize.pkl", lambda p: env.save(str(p)))
        write_atomic(best / "model.zip", model.save)
        write_text_atomic(path, json.dumps(row))


class EnvStepProgress(BaseCallback):
    """A progress bar of the run in env steps (decisions x ``action_repeat``), whose total
    is the config's budget; a learner that ends past it (ARS finishes its last update)
    moves the total with it, so the bar never reads more done than planned."""

    def __init__(self, budget_decisions: int, action_repeat: int) -> None:
        super().__init__()
        self.repeat = int(action_repeat)
        self.total = int(budget_decisions) * self.repeat
        self.bar: Any = None

    def _on_training_start(self) -> None:
        done = self.model.num_timesteps * self.repeat
        self.bar = progress_bar(
            self.total, unit=" env step", desc="train", initial=done, scale=True
        )

    def _on_step(self) -> bool:
        done = self.model.num_timesteps * self.repeat
        if done > self.bar.total:
            self.bar.total = done
        self.bar.update(done - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        self._on_step()
        self.bar.close()
