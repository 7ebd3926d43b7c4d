"""``wipcart train``: SB3 training of residual (or pure RL) policies with checkpoints and resume.

A run directory holds, when training ends: ``model.zip``, ``vecnormalize.pkl``
(if normalised), ``manifest.json``, ``eval.csv`` and ``learning_curve.png``
(RMS tracking error of deterministic evaluation episodes against steps),
``monitor/`` (episode returns), ``tb/`` (TensorBoard) and ``checkpoints/``.
Timesteps count agent decisions (``action_repeat`` env steps each); PPO
rounds the total up to whole rollouts.

``--resume`` loads the newest checkpoint (model, normalisation statistics and,
for SAC/TD3, the replay buffer), drops learning-curve rows written after it,
appends to the episode logs and trains the remaining steps. PPO checkpoints at
rollout boundaries and off-policy learners after any step (and on Ctrl-C), so
the resumed model has trained on every counted step exactly once; work done
after the last checkpoint is redone.
"""

from __future__ import annotations

import copy
import csv
import io
import json
import platform
import re
import subprocess
import time
from collections.abc import Sequence
from importlib import resources
from importlib.metadata import version
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecNormalize

import wipcart
from wipcart.agents.policies import LearnedPolicy
from wipcart.agents.residual import ResidualWrapper, make_composer, residual_settings
from wipcart.baselines import VARIANTS
from wipcart.errors import UsageError
from wipcart.experiments.rollout import rollout
from wipcart.files import write_atomic, write_text_atomic

ALGOS: dict[str, Any] = {"ppo": PPO, "sac": SAC, "td3": TD3}
CONFIG_KEYS = frozenset(
    {
        "n_envs",
        "n_timesteps",
        "residual_scale",
        "include_signals",
        "normalize",
        "checkpoint_freq",
        "eval_freq",
        "eval_episodes",
        "policy",
        "policy_kwargs",
        "hyperparams",
        "action_noise_std",
        "action_repeat",
        "env_kwargs",
    }
)
EVAL_SEED0 = 900_000  # learning-curve episodes: train split, seeds kept apart from benchmarks
_CKPT = re.compile(r"model_(\d+)_steps\.zip$")


class TrainConfigError(UsageError):
    """Bad env id, algorithm, baseline or configuration; raised before any training step."""


def load_config(
    algo: str, env_id: str, path: str | None = None, overrides: Sequence[str] | None = None
) -> dict[str, Any]:
    """The merged config for ``env_id``: file's ``default``, then its ``env_id`` section, then
    ``overrides`` (``dotted.key=YAML value``)."""
    if algo not in ALGOS:
        raise TrainConfigError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
    source = f"shipped configs/{algo}.yaml" if path is None else path
    try:
        if path is None:
            text = resources.files("wipcart.agents").joinpath(f"configs/{algo}.yaml").read_text()
        else:
            text = Path(path).read_text()
        data = yaml.safe_load(text) or {}
    except (OSError, yaml.YAMLError) as err:
        raise TrainConfigError(f"cannot read config {source}: {err}") from err
    if not isinstance(data, dict) or "default" not in data:
        raise TrainConfigError(f"{source} must be a mapping with a 'default' section")
    cfg = _merge(data["default"], data.get(env_id, {}))
    for item in overrides or ():
        key, sep, raw = item.partition("=")
        if not sep:
            raise TrainConfigError(f"--set takes KEY=VALUE, got {item!r}")
        node = cfg
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = yaml.safe_load(raw)
    unknown = sorted(set(cfg) - CONFIG_KEYS)
    if unknown:
        raise TrainConfigError(
            f"unknown config key(s) {unknown} in {source}; valid ones are {sorted(CONFIG_KEYS)}"
        )
    for key in ("n_envs", "n_timesteps", "checkpoint_freq", "eval_freq", "eval_episodes"):
        if not isinstance(cfg.get(key), int) or cfg[key] < 1:
            raise TrainConfigError(
                f"config {key} must be a whole number >= 1, got {cfg.get(key)!r}"
            )
    return cfg


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def make_training_env(
    env_id: str,
    base: str | None,
    cfg: dict[str, Any],
    seed: int,
    monitor_dir: Path | None,
    norm_reward: bool,
    resume: bool = False,
) -> Any:
    """The vectorised (and, if configured, normalised) training env."""
    venv = make_vec_env(
        env_id,
        n_envs=cfg["n_envs"],
        seed=seed,
        env_kwargs={"split": "train", **cfg.get("env_kwargs", {})},
        wrapper_class=ResidualWrapper,
        wrapper_kwargs={
            "base": base,
            "scale": cfg["residual_scale"],
            "include_signals": cfg["include_signals"],
            "action_repeat": cfg.get("action_repeat", 1),
        },
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        # A resumed session appends to the episode logs instead of wiping them.
        monitor_kwargs={"override_existing": not resume},
    )
    if cfg["normalize"]:
        venv = VecNormalize(
            venv,
            norm_obs=True,
            norm_reward=norm_reward,
            gamma=cfg["hyperparams"].get("gamma", 0.99),
        )
    return venv


def train(
    env_id: str,
    algo: str = "ppo",
    base: str | None = "lqr_dob_ff",
    timesteps: int | None = None,
    seed: int = 0,
    out_dir: str = "runs/train",
    config: str | None = None,
    overrides: Sequence[str] | None = None,
    resume: bool = False,
    n_envs: int | None = None,
    progress: bool = True,
    command: str | None = None,
) -> dict[str, Any]:
    """Train; return a summary (steps, wall time, final evaluation). See the module docstring.

    ``command`` is recorded in the manifest (the CLI passes its own command line).
    """
    if env_id not in wipcart.ENV_IDS:
        raise TrainConfigError(f"unknown env id {env_id!r}; valid ids are {list(wipcart.ENV_IDS)}")
    base = None if base in (None, "none") else base
    if base is not None and base not in VARIANTS:
        raise TrainConfigError(
            f"unknown --base {base!r}; choose 'none' or one of {sorted(VARIANTS)}"
        )
    cfg = load_config(algo, env_id, config, overrides)
    if n_envs is not None:
        cfg["n_envs"] = n_envs
    if timesteps is not None:
        cfg["n_timesteps"] = timesteps
    if cfg["n_timesteps"] < 1 or cfg["n_envs"] < 1:
        raise TrainConfigError("timesteps and n_envs must be >= 1")
    _check_env_kwargs(env_id, cfg.get("env_kwargs", {}))
    out = Path(out_dir)
    ckpt_dir = out / "checkpoints"
    latest = latest_checkpoint(ckpt_dir)
    if resume:
        if latest is None:
            raise TrainConfigError(
                f"--resume: no checkpoint in {ckpt_dir}; drop --resume to start a new run"
            )
        _check_same_run(out, env_id, algo, base)
    elif latest is not None or (out / "model.zip").exists():
        raise TrainConfigError(
            f"{out} already holds a run; pass --resume to continue it or choose another --out"
        )
    steps_done = int(_CKPT.search(latest.name).group(1)) if resume else 0
    out.mkdir(parents=True, exist_ok=True)
    (out / "monitor").mkdir(exist_ok=True)
    # Small MLPs gain nothing from intra-op threads; one thread leaves the other core to
    # the envs and makes runs repeatable.
    torch.set_num_threads(1)

    # Reward normalisation helps PPO's value function; SAC's entropy target and TD3's
    # critic want the reward on its own scale. A resumed session seeds its envs anew so
    # that it does not replay the run's first episodes.
    venv = make_training_env(
        env_id,
        base,
        cfg,
        seed + steps_done,
        out / "monitor",
        norm_reward=algo == "ppo",
        resume=resume,
    )
    algo_cls = algo_class(algo)
    if resume:
        model = _load_checkpoint(algo_cls, latest, steps_done, venv, cfg, out)
        venv = model.get_env()
        _trim_eval_log(out / "eval.csv", steps_done)
    else:
        kwargs = dict(cfg["hyperparams"])
        if algo == "td3":
            kwargs["action_noise"] = NormalActionNoise(
                np.zeros(1), np.full(1, cfg["action_noise_std"])
            )
        try:
            model = algo_cls(
                cfg["policy"],
                venv,
                seed=seed,
                verbose=0,
                device="cpu",
                tensorboard_log=str(out / "tb"),
                policy_kwargs=cfg.get("policy_kwargs"),
                **kwargs,
            )
        except TypeError as err:
            raise TrainConfigError(f"bad hyperparameter for {algo}: {err}") from err
    remaining = cfg["n_timesteps"] - model.num_timesteps
    manifest = _manifest(env_id, algo, base, cfg, seed, command)
    write_text_atomic(out / "manifest.json", json.dumps({**manifest, "complete": False}, indent=2))

    callback = TrainingCallback(out, env_id, base, cfg, off_policy=algo != "ppo")
    start = time.perf_counter()
    try:
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=callback,
                progress_bar=progress,
                reset_num_timesteps=not resume,
                tb_log_name="run",
            )
    except KeyboardInterrupt:
        # Off-policy learners have trained on every stored step, so the current state is
        # a consistent checkpoint; PPO's half-collected rollout is not, so it resumes from
        # its last rollout-boundary checkpoint.
        if algo != "ppo":
            callback.save_checkpoint(model)
        raise
    finally:
        callback.close()
    wall = time.perf_counter() - start
    callback.save_checkpoint(model)
    write_atomic(out / "model.zip", model.save)
    if cfg["normalize"]:
        write_atomic(out / "vecnormalize.pkl", lambda p: model.get_env().save(str(p)))
    final = callback.evaluate(model)
    manifest.update(
        complete=True,
        timesteps=int(model.num_timesteps),
        env_steps_approx=int(model.num_timesteps) * int(cfg.get("action_repeat", 1)),
        resumed_from_step=steps_done,
        wall_time_s_this_session=round(wall, 1),
        final_eval=final,
    )
    write_text_atomic(out / "manifest.json", json.dumps(manifest, indent=2))
    plot_learning_curve(out, cfg["eval_episodes"])
    venv.close()
    return {
        "out": str(out),
        "timesteps": int(model.num_timesteps),
        "wall_time_s": round(wall, 1),
        "final_eval": final,
    }


def algo_class(algo: str) -> Any:
    """The SB3 class of ``algo`` (``ppo``, ``sac`` or ``td3``)."""
    if algo not in ALGOS:
        raise TrainConfigError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
    return ALGOS[algo]


def _check_env_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> None:
    if "split" in env_kwargs:
        raise TrainConfigError("env_kwargs may not set 'split': training always uses 'train'")
    try:
        gym.make(env_id, split="train", **env_kwargs).close()
    except (TypeError, ValueError) as err:
        raise TrainConfigError(f"bad env_kwargs {env_kwargs}: {err}") from err


def _check_same_run(out: Path, env_id: str, algo: str, base: str | None) -> None:
    path = out / "manifest.json"
    if not path.exists():
        raise TrainConfigError(f"--resume: {path} is missing; cannot tell what run this is")
    old = json.loads(path.read_text())
    new = {"env_id": env_id, "algo": algo, "base": base or "none"}
    diff = {k: (old.get(k), v) for k, v in new.items() if old.get(k) != v}
    if diff:
        raise TrainConfigError(
            f"--resume: {out} holds a different run (saved, asked): {diff}; "
            "resume with the same --env, --algo and --base, or choose another --out"
        )


def _load_checkpoint(
    algo_cls: Any, latest: Path, steps: int, venv: Any, cfg: dict[str, Any], out: Path
) -> Any:
    model = algo_cls.load(latest, env=venv, device="cpu", tensorboard_log=str(out / "tb"))
    if cfg["normalize"]:
        stats = latest.with_name(f"model_vecnormalize_{steps}_steps.pkl")
        if not stats.exists():
            raise TrainConfigError(f"--resume: {stats} is missing beside {latest.name}")
        model.set_env(VecNormalize.load(str(stats), venv.venv))
    if algo_cls is not PPO:
        buffer = latest.with_name(f"model_replay_buffer_{steps}_steps.pkl")
        if not buffer.exists():
            raise TrainConfigError(f"--resume: {buffer} is missing beside {latest.name}")
        model.load_replay_buffer(buffer)
    return model


def _trim_eval_log(path: Path, steps: int) -> None:
    """Drop learning-curve rows written after the checkpoint the run resumes from."""
    if not path.exists():
        return
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    keep = [r for r in rows if int(r["timesteps"]) <= steps]
    if len(keep) == len(rows):
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(keep)
    write_text_atomic(path, buf.getvalue())


def latest_checkpoint(ckpt_dir: Path) -> Path | None:
    """The checkpoint with the most steps in ``ckpt_dir`` (None if none)."""
    found = [
        (int(m.group(1)), p)
        for p in ckpt_dir.glob("model_*_steps.zip")
        if (m := _CKPT.search(p.name))
    ]
    return max(found)[1] if found else None


def _manifest(
    env_id: str, algo: str, base: str | None, cfg: dict[str, Any], seed: int, command: str | None
) -> dict:
    versions = {}
    for pkg in ("wipcart", "stable-baselines3", "torch", "gymnasium", "mujoco", "numpy"):
        try:
            versions[pkg] = version(pkg)
        except Exception:
            versions[pkg] = None
    versions["python"] = platform.python_version()
    return {
        "env_id": env_id,
        "env_kwargs": {"split": "train", **cfg.get("env_kwargs", {})},
        "algo": algo,
        **residual_settings(base, cfg["residual_scale"], cfg["include_signals"]),
        "normalize": bool(cfg["normalize"]),
        "action_repeat": int(cfg.get("action_repeat", 1)),
        "seed": seed,
        "config": cfg,
        "versions": versions,
        "git_commit": _git_commit(),
        "command": command
        or f"wipcart train --env {env_id} --algo {algo} --base {base or 'none'} "
        f"--timesteps {cfg['n_timesteps']} --seed {seed}",
    }


def _git_commit() -> str | None:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


class TrainingCallback(BaseCallback):
    """Periodic checkpoints and learning-curve evaluations (``eval.csv``).

    Off-policy learners checkpoint between steps (the replay buffer holds every
    step they trained on). PPO checkpoints when a rollout starts, after the
    previous one was trained on, so a resume neither skips nor repeats steps.
    """

    def __init__(
        self, out: Path, env_id: str, base: str | None, cfg: dict[str, Any], off_policy: bool
    ) -> None:
        super().__init__()
        self.out, self.env_id, self.base, self.cfg = out, env_id, base, cfg
        self.off_policy = off_policy
        self.next_ckpt = self.next_eval = 0
        self.start = time.perf_counter()
        self.eval_env = gym.make(env_id, split="train", **cfg.get("env_kwargs", {}))
        self.composer = make_composer(
            self.eval_env, base, cfg["residual_scale"], cfg["include_signals"]
        )

    def close(self) -> None:
        """Release the evaluation env."""
        self.eval_env.close()

    def _on_training_start(self) -> None:
        n = self.model.num_timesteps
        self.start = time.perf_counter()
        self.next_ckpt = n + self.cfg["checkpoint_freq"]
        self.next_eval = n if n == 0 else n + self.cfg["eval_freq"]

    def _on_rollout_start(self) -> None:
        if not self.off_policy and self.model.num_timesteps >= self.next_ckpt:
            self.save_checkpoint(self.model)
            self.next_ckpt = self.model.num_timesteps + self.cfg["checkpoint_freq"]

    def _on_step(self) -> bool:
        n = self.model.num_timesteps
        if n >= self.next_eval:
            self.evaluate(self.model)
            self.next_eval = n + self.cfg["eval_freq"]
        if self.off_policy and n >= self.next_ckpt:
            self.save_checkpoint(self.model)
            self.next_ckpt = n + self.cfg["checkpoint_freq"]
        return True

    def save_checkpoint(self, model: Any) -> None:
        """Model, normalisation statistics and (off-policy) replay buffer at the current step."""
        d = self.out / "checkpoints"
        d.mkdir(exist_ok=True)
        n = model.num_timesteps
        env = model.get_env()
        # Statistics and buffer first: a checkpoint counts once its model file exists.
        if isinstance(env, VecNormalize):
            write_atomic(d / f"model_vecnormalize_{n}_steps.pkl", lambda p: env.save(str(p)))
        if self.off_policy:
            write_atomic(d / f"model_replay_buffer_{n}_steps.pkl", model.save_replay_buffer)
        write_atomic(d / f"model_{n}_steps.zip", model.save)

    def evaluate(self, model: Any) -> dict[str, float]:
        """Deterministic episodes on fixed train-split seeds; appends a row to ``eval.csv``."""
        venv = model.get_env()
        stats = (
            (venv.obs_rms.mean, venv.obs_rms.var)
            if isinstance(venv, VecNormalize)
            else (None, None)
        )
        policy = LearnedPolicy(
            model, self.composer, *stats, action_repeat=int(self.cfg.get("action_repeat", 1))
        )
        rms, lengths, falls = [], [], 0
        for i in range(self.cfg["eval_episodes"]):
            tr = rollout(self.eval_env, policy, seed=EVAL_SEED0 + i)
            rms.append(float(np.sqrt(np.mean(tr["tracking_error"] ** 2))))
            falls += int(tr["fall"].any())
            lengths.append(tr.steps)
        row = {
            "timesteps": int(model.num_timesteps),
            "wall_time_s": round(time.perf_counter() - self.start, 1),
            "rms_tracking_error_m": float(np.mean(rms)),
            "falls": falls,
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
        return row


def plot_learning_curve(out: Path, eval_episodes: int) -> Path | None:
    """``learning_curve.png`` from ``eval.csv``: RMS tracking error against env steps."""
    if not (out / "eval.csv").exists():
        return None
    return plot_learning_curves({out.name: out}, out / "learning_curve.png", eval_episodes)


def plot_learning_curves(runs: dict[str, Path], path: Path, eval_episodes: int) -> Path:
    """One figure of several runs' ``eval.csv``: RMS tracking error against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.4))
    for label, run in runs.items():
        repeat = json.loads((run / "manifest.json").read_text()).get("action_repeat", 1)
        with open(run / "eval.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        steps = [int(r["timesteps"]) * repeat for r in rows]
        rms = [float(r["rms_tracking_error_m"]) for r in rows]
        ax.plot(steps, rms, "o-", ms=3, label=label)
        # RMS over an episode cut short by a fall looks small; mark those points.
        fell = [(x, y) for x, y, r in zip(steps, rms, rows, strict=True) if int(r["falls"])]
        if fell:
            ax.plot(*zip(*fell, strict=True), "kx", ms=8)
    ax.set(
        xlabel="env steps",
        ylabel="RMS tracking error [m]",
        title=f"learning curve (deterministic, {eval_episodes} fixed train-split episodes; "
        "x: falls)",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
