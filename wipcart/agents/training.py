"""``wipcart train``: SB3 training of residual (or pure RL) policies with checkpoints and resume.

A run directory holds, when training ends: ``model.zip``, ``vecnormalize.pkl``
(if normalised), ``manifest.json``, ``eval.csv`` (RMS tracking error of
deterministic evaluation episodes against steps and against wall time since the run
began, summed over resumed sessions), ``monitor/`` (episode
returns), ``tb/`` (TensorBoard) and ``checkpoints/``; the command line adds
``learning_curve.png``. Timesteps count agent decisions (``action_repeat`` env
steps each); PPO rounds the total up to whole rollouts and ARS to whole updates
(``n_delta`` x 2 x ``n_eval_episodes`` episodes: about 9000 decisions on PullCart).

``--resume`` loads the newest checkpoint (model, normalisation statistics and,
for SAC/TD3, the replay buffer), drops learning-curve rows written after it,
appends to the episode logs and trains the remaining steps
(:mod:`wipcart.agents.checkpoints`).
"""

from __future__ import annotations

import copy
import inspect
import json
import platform
import shutil
import subprocess
import time
from collections.abc import Callable, Sequence
from importlib.metadata import version
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecNormalize

from wipcart.agents.algorithms import OFF_POLICY, TrainConfigError, algo_class
from wipcart.agents.callbacks import EnvStepProgress, TrainingCallback
from wipcart.agents.checkpoints import (
    check_same_run,
    checkpoint_steps,
    latest_checkpoint,
    load_checkpoint,
    trim_eval_log,
)
from wipcart.agents.common_episodes import CommonEpisodes
from wipcart.agents.config import apply_env_counts, check_combination, load_config
from wipcart.agents.external import ExternalControllerError
from wipcart.agents.residual import check_base, residual_settings
from wipcart.agents.vector_residual import make_batched_training_env
from wipcart.agents.warm_start import CriticWarmup, zero_last_actor_layer
from wipcart.agents.wrapper import ResidualWrapper
from wipcart.core.checks import env_error_text
from wipcart.core.files import check_out_kind, write_atomic, write_text_atomic
from wipcart.envs.scenarios import check_env_id


def make_training_env(
    env_id: str,
    algo: str,
    base: str | None,
    cfg: dict[str, Any],
    seed: int,
    *,
    monitor_dir: Path | None = None,
    resume: bool = False,
) -> Any:
    """The vectorised (and, if configured, normalised) training env of ``algo``."""
    wrapper_kwargs = {
        "base": base,
        "scale": cfg["residual_scale"],
        "include_signals": cfg["include_signals"],
        "action_repeat": cfg.get("action_repeat", 1),
        "hold_zero": cfg.get("hold_zero", False),
        "residual_penalty": cfg.get("residual_penalty", 0.0),
        "cost_penalty": cfg.get("cost_penalty", 0.0),
        "preview_s": cfg.get("preview_s"),
        "residual_inputs": cfg.get("residual_inputs", "all"),
        "fade_above": cfg.get("fade_above"),
        "detector_penalty": cfg.get("detector_penalty", 0.0),
        "grip_penalty": cfg.get("grip_penalty", 0.0),
    }

    def residual_env(**env_kwargs: Any) -> ResidualWrapper:
        return ResidualWrapper(
            gym.make(env_id, render_mode="rgb_array", **env_kwargs), **wrapper_kwargs
        )

    # The Monitor goes outside the residual wrapper (make_vec_env would put it inside): its
    # episode returns are the shaped ones the agent is trained on, and ARS scores its
    # candidates with them (SB3's evaluate_policy reads the Monitor's returns).
    if cfg.get("num_envs") is not None:
        venv = make_batched_training_env(
            env_id,
            base,
            {k: v for k, v in wrapper_kwargs.items() if k != "base"},
            num_envs=cfg["num_envs"],
            num_threads=cfg.get("num_threads") or 1,
            env_kwargs={"split": "train", **cfg.get("env_kwargs", {})},
            monitor=(monitor_dir, resume),
        )
        venv.seed(seed)  # world k: seed + k, as make_vec_env seeds its env k
        return _wrap_training_env(venv, algo, cfg, seed)
    venv = make_vec_env(
        residual_env,
        n_envs=cfg["n_envs"],
        seed=seed,
        env_kwargs={"split": "train", **cfg.get("env_kwargs", {})},
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        # A resumed session appends to the episode logs instead of wiping them.
        monitor_kwargs={"override_existing": not resume},
    )
    return _wrap_training_env(venv, algo, cfg, seed)


def _wrap_training_env(venv: Any, algo: str, cfg: dict[str, Any], seed: int) -> Any:
    """``venv`` with the config's common episodes (ARS) and normalisation."""
    if cfg.get("common_episodes"):  # ARS only (check_combination)
        n_delta = hyperparameter(algo, cfg, "n_delta")
        venv = CommonEpisodes(venv, seed, 2 * n_delta, hyperparameter(algo, cfg, "n_eval_episodes"))
    if cfg["normalize"]:
        # Reward normalisation helps PPO's value function; SAC's entropy target and TD3's
        # critic want the reward on its own scale. The return it divides by is discounted
        # with the learner's gamma (ARS has none: VecNormalize's own).
        gamma = hyperparameter(algo, cfg, "gamma")
        venv = VecNormalize(
            venv,
            norm_obs=True,
            norm_reward=algo == "ppo",
            **({} if gamma is None else {"gamma": gamma}),
        )
    return venv


def hyperparameter(algo: str, cfg: dict[str, Any], name: str) -> Any:
    """The run's hyperparameter ``name``: the config's (``hyperparams``), else the default of
    ``algo``'s constructor in the installed SB3 or sb3-contrib (None if it takes none), so
    the checks follow the library that trains."""
    value = cfg["hyperparams"].get(name)
    if value is None:  # null in a config asks for the library's default, as for n_top
        param = inspect.signature(algo_class(algo)).parameters.get(name)
        value = None if param is None else param.default
    return value


def train(
    env_id: str,
    algo: str,
    *,
    base: str | None = "lqr_dob_ff",
    timesteps: int | None = None,
    seed: int = 0,
    out_dir: str = "runs/train",
    config: str | None = None,
    overrides: Sequence[str] | None = None,
    resume: bool = False,
    n_envs: int | None = None,
    num_envs: int | None = None,
    num_threads: int | None = None,
    progress: bool = True,
    command: str | None = None,
    on_checkpoint: Callable[[Path], None] | None = None,
) -> dict[str, Any]:
    """Train; return a summary (steps, wall time, final evaluation). See the module docstring.

    ``algo`` has no default here: the command line's (``wipcart train --algo``) is the one.
    ``n_envs`` copies of the env in ``DummyVecEnv``, or ``num_envs`` worlds of the batched
    env on ``num_threads`` threads (:mod:`wipcart.agents.vector_residual`; ARS then runs its
    candidates in parallel worlds, :mod:`wipcart.agents.parallel_ars`); None: the config's.
    ``command`` is recorded in the manifest (the CLI passes its own command line);
    ``on_checkpoint(out_dir)`` is called after every checkpoint is written (a sweep on a
    cluster copies the run directory home from there).
    """
    check_env_id(env_id, TrainConfigError)
    base = check_base(base, TrainConfigError)  # a file of your own: its absolute path
    counts = {"n_envs": n_envs, "num_envs": num_envs, "num_threads": num_threads}
    cfg = _run_config(env_id, algo, base, config, overrides, counts=counts, timesteps=timesteps)
    out = Path(out_dir)
    latest = _check_out(out, cfg, resume=resume, run=(env_id, algo, base, seed))
    steps_done = checkpoint_steps(latest) if resume else 0
    algo_cls = _algo_class(algo, batched=cfg.get("num_envs") is not None)
    if not resume:  # a bad hyperparameter fails here, before any file is written
        try:
            dry = make_training_env(env_id, algo, base, cfg, seed)
        except ExternalControllerError:
            raise  # a base of your own that cannot be built: its message names it
        except ValueError as err:  # a robot the base's design cannot take
            raise TrainConfigError(f"--base {base}: {err}") from err
        _new_model(algo, algo_cls, dry, cfg, seed=seed, tb=None).env.close()
    out.mkdir(parents=True, exist_ok=True)
    (out / "monitor").mkdir(exist_ok=True)
    # Small MLPs gain nothing from intra-op threads; one thread leaves the other core to
    # the envs and makes runs repeatable.
    torch.set_num_threads(1)

    # A resumed session seeds its envs anew so that it does not replay the run's first episodes.
    venv = make_training_env(
        env_id, algo, base, cfg, seed + steps_done, monitor_dir=out / "monitor", resume=resume
    )
    off_policy = algo in OFF_POLICY
    if resume:
        model = load_checkpoint(
            algo_cls, latest, steps_done, venv, cfg, out=out, off_policy=off_policy
        )
        trim_eval_log(out / "eval.csv", steps_done)
    else:
        model = _new_model(algo, algo_cls, venv, cfg, seed=seed, tb=str(out / "tb"))
    manifest = _manifest(env_id, algo, base, cfg, seed=seed, command=command)
    write_text_atomic(out / "manifest.json", json.dumps({**manifest, "complete": False}, indent=2))

    _warm_start(model, algo, cfg, fresh=not resume)
    callback = TrainingCallback(
        out, env_id, base, cfg, off_policy=off_policy, on_checkpoint=on_checkpoint
    )
    wall = _learn(model, callback, cfg, progress=progress, resume=resume)
    return _finish(
        model,
        callback,
        cfg,
        out=out,
        manifest=manifest,
        wall_s=wall,
        resumed_from_step=steps_done,
    )


def _run_config(
    env_id: str,
    algo: str,
    base: str | None,
    config: str | None,
    overrides: Sequence[str] | None,
    *,
    counts: dict[str, int | None],
    timesteps: int | None,
) -> dict[str, Any]:
    """The run's training config with the command line's counts (``n_envs``, ``num_envs``,
    ``num_threads``; None: the config's), checked as a whole."""
    cfg = load_config(algo, env_id, config, overrides)
    if timesteps is not None:
        cfg["n_timesteps"] = timesteps
    apply_env_counts(cfg, **counts)
    if cfg["n_timesteps"] < 1:
        raise TrainConfigError(f"--timesteps must be >= 1, got {cfg['n_timesteps']}")
    check_env_kwargs(env_id, cfg.get("env_kwargs", {}))
    check_budget(algo, cfg)
    check_combination(algo, base, cfg)
    return cfg


def _algo_class(algo: str, *, batched: bool) -> Any:
    """The class that trains ``algo``: on the batched env, ARS evaluates its candidates in
    parallel worlds (:class:`~wipcart.agents.parallel_ars.ParallelARS`)."""
    cls = algo_class(algo)
    if algo == "ars" and batched:
        from wipcart.agents.parallel_ars import ParallelARS  # sb3-contrib, checked above

        return ParallelARS
    return cls


def _check_out(
    out: Path, cfg: dict[str, Any], *, resume: bool, run: tuple[str, str, str | None, int]
) -> Path | None:
    """Refuse an ``--out`` that cannot take this run; return its latest checkpoint.

    ``run`` is (env id, algo, base, seed): a resumed run must be the one ``out`` holds.
    """
    if out.exists() and not out.is_dir():
        raise TrainConfigError(f"--out {out} is a file; give a folder (e.g. --out results)")
    check_out_kind(out, "manifest.json", TrainConfigError)
    ckpt_dir = out / "checkpoints"
    latest = latest_checkpoint(ckpt_dir)
    if resume:
        if latest is None:
            raise TrainConfigError(
                f"--resume: no checkpoint in {ckpt_dir}; drop --resume to start a new run"
            )
        env_id, algo, base, seed = run
        check_same_run(out, env_id, algo, base, seed=seed, cfg=cfg)
        done = json.loads((out / "manifest.json").read_text())
        if done.get("complete") and done.get("timesteps", 0) >= cfg["n_timesteps"]:
            raise TrainConfigError(
                f"--resume: {out} is complete ({done['timesteps']} of {cfg['n_timesteps']} "
                "steps); pass a larger --timesteps to train on"
            )
    elif latest is not None or (out / "model.zip").exists():
        raise TrainConfigError(
            f"{out} already holds a run; pass --resume to continue it or choose another --out"
        )
    elif (out / "manifest.json").exists():
        raise TrainConfigError(
            f"{out} holds a run stopped before its first checkpoint, which cannot resume; "
            "delete it or choose another --out"
        )
    return latest


def _learn(
    model: Any, callback: TrainingCallback, cfg: dict[str, Any], *, progress: bool, resume: bool
) -> float:
    """Train to the config's budget; return the session's wall time (s)."""
    remaining = cfg["n_timesteps"] - model.num_timesteps
    start = time.perf_counter()
    try:
        if remaining > 0:
            callbacks = [callback, CriticWarmup(cfg.get("critic_warmup_steps", 0))]
            if progress:
                repeat = cfg.get("action_repeat", 1)
                callbacks.append(EnvStepProgress(cfg["n_timesteps"], repeat))
            model.learn(
                total_timesteps=remaining,
                callback=CallbackList(callbacks),
                reset_num_timesteps=not resume,
                tb_log_name="run",
            )
    except KeyboardInterrupt:
        # Off-policy learners have trained on every stored step, so the current state is
        # a consistent checkpoint; PPO's half-collected rollout is not, so it resumes from
        # its last rollout-boundary checkpoint.
        if callback.off_policy:
            callback.save_checkpoint(model)
        raise
    finally:
        callback.close()
    return time.perf_counter() - start


def _finish(
    model: Any,
    callback: TrainingCallback,
    cfg: dict[str, Any],
    *,
    out: Path,
    manifest: dict[str, Any],
    wall_s: float,
    resumed_from_step: int,
) -> dict[str, Any]:
    """Write the final checkpoint, the model, its statistics and the complete manifest."""
    callback.save_checkpoint(model)
    write_atomic(out / "model.zip", model.save)
    if cfg["normalize"]:
        write_atomic(out / "vecnormalize.pkl", lambda p: model.get_env().save(str(p)))
    final = callback.evaluate(model)
    selected = _select_best(out, cfg, final)
    manifest.update(
        complete=True,
        selected=selected,
        timesteps=int(model.num_timesteps),
        env_steps_approx=int(model.num_timesteps) * int(cfg.get("action_repeat", 1)),
        resumed_from_step=resumed_from_step,
        wall_time_s_this_session=round(wall_s, 1),
        final_eval=final,
    )
    write_text_atomic(out / "manifest.json", json.dumps(manifest, indent=2))
    model.get_env().close()
    return {
        "out": str(out),
        "timesteps": int(model.num_timesteps),
        "wall_time_s": round(wall_s, 1),
        "final_eval": final,  # the last update's policy
        "selected": selected,  # the one in model.zip
    }


def _new_model(
    algo: str, algo_cls: Any, venv: Any, cfg: dict[str, Any], *, seed: int, tb: str | None
) -> Any:
    kwargs = dict(cfg["hyperparams"])
    if algo == "td3":
        kwargs["action_noise"] = NormalActionNoise(np.zeros(1), np.full(1, cfg["action_noise_std"]))
    try:
        return algo_cls(
            cfg["policy"],
            venv,
            seed=seed,
            verbose=0,
            device="cpu",
            tensorboard_log=tb,
            policy_kwargs=copy.deepcopy(cfg.get("policy_kwargs")),  # SB3 adds keys in place
            **kwargs,
        )
    except (TypeError, ValueError, AssertionError) as err:
        venv.close()
        raise TrainConfigError(f"bad hyperparameter for {algo}: {err}") from err


def _warm_start(model: Any, algo: str, cfg: dict[str, Any], fresh: bool) -> None:
    """The options of :mod:`wipcart.agents.warm_start` (the critic warm-up is a callback)."""
    if fresh and cfg.get("zero_init_actor") and algo != "ars":  # ARS: zero_policy
        zero_last_actor_layer(model)
    if algo in OFF_POLICY:
        model.warmup_noise_std = cfg.get("warmup_noise_std")


def _select_best(out: Path, cfg: dict[str, Any], final: dict[str, float]) -> dict[str, Any]:
    """With ``keep_best``, the run's model is the learning curve's best (``best/``), not the
    last update's: an update can end on a worse policy (seen with ARS)."""
    if not cfg.get("keep_best") or not (out / "best" / "best.json").exists():
        return {"rule": "the last update", "timesteps": final["timesteps"]}
    best = json.loads((out / "best" / "best.json").read_text())
    for name in ("model.zip", "vecnormalize.pkl"):
        if (out / "best" / name).exists():
            write_atomic(out / name, lambda p, n=name: shutil.copyfile(out / "best" / n, p))
    return {
        "rule": "lowest learning-curve RMS (the fixed train-split episodes of eval.csv)",
        "timesteps": best["timesteps"],
        "rms_tracking_error_m": best["rms_tracking_error_m"],
    }


def check_budget(algo: str, cfg: dict[str, Any]) -> None:
    """Refuse a budget too small to learn anything: less than one PPO rollout, or no step
    past an off-policy learner's warm-up."""
    n = cfg["n_timesteps"]
    if algo in ("ppo", "recurrent_ppo"):
        rollout = int(hyperparameter(algo, cfg, "n_steps")) * cfg["n_envs"]
        if n < rollout:
            raise TrainConfigError(
                f"--timesteps {n} is less than one PPO rollout (n_steps x n_envs = {rollout}); "
                "raise --timesteps or lower hyperparams.n_steps"
            )
    elif algo in OFF_POLICY:
        warmup = int(hyperparameter(algo, cfg, "learning_starts"))
        if n <= warmup:
            raise TrainConfigError(
                f"--timesteps {n} ends within the warm-up (learning_starts = {warmup}); "
                "raise --timesteps or lower hyperparams.learning_starts"
            )


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> None:
    """Refuse env kwargs that training overrides (``split``) or that ``gym.make`` refuses."""
    if "split" in env_kwargs:
        raise TrainConfigError("env_kwargs may not set 'split': training always uses 'train'")
    try:
        gym.make(env_id, split="train", **env_kwargs).close()
    except (TypeError, ValueError) as err:
        raise TrainConfigError(f"bad env_kwargs {env_kwargs}: {env_error_text(err)}") from err


def _manifest(
    env_id: str, algo: str, base: str | None, cfg: dict[str, Any], *, seed: int, command: str | None
) -> dict:
    versions = {}
    for pkg in (
        "wipcart",
        "stable-baselines3",
        "sb3-contrib",
        "torch",
        "gymnasium",
        "mujoco",
        "numpy",
    ):
        try:
            versions[pkg] = version(pkg)
        except Exception:
            versions[pkg] = None
    versions["python"] = platform.python_version()
    return {
        "env_id": env_id,
        "env_kwargs": {"split": "train", **cfg.get("env_kwargs", {})},
        "algo": algo,
        **residual_settings(
            base,
            cfg["residual_scale"],
            cfg["include_signals"],
            hold_zero=cfg.get("hold_zero", False),
            preview_s=cfg.get("preview_s"),
            residual_inputs=cfg.get("residual_inputs", "all"),
            fade_above=cfg.get("fade_above"),
        ),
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
