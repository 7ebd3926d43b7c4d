"""Checkpoints of a training run: where they are, how to save and load them, and resume.

PPO checkpoints at rollout boundaries and off-policy learners after any step
(and on Ctrl-C), so the resumed model has trained on every counted step exactly
once; work done after the last checkpoint is redone.
"""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
from pathlib import Path
from typing import Any

from stable_baselines3.common.vec_env import VecNormalize

from wipcart.agents.algorithms import TrainConfigError
from wipcart.core.files import write_atomic, write_text_atomic

CHECKPOINT_NAME = re.compile(r"model_(\d+)_steps\.zip$")


def latest_checkpoint(ckpt_dir: Path) -> Path | None:
    """The checkpoint with the most steps in ``ckpt_dir`` (None if none)."""
    found = [
        (int(m.group(1)), p)
        for p in ckpt_dir.glob("model_*_steps.zip")
        if (m := CHECKPOINT_NAME.search(p.name))
    ]
    return max(found)[1] if found else None


def checkpoint_steps(path: Path) -> int:
    """The step count in a checkpoint's file name."""
    return int(CHECKPOINT_NAME.search(path.name).group(1))


def save_checkpoint(out: Path, model: Any, off_policy: bool) -> None:
    """Model, normalisation statistics and (off-policy) replay buffer at the current step."""
    d = out / "checkpoints"
    d.mkdir(exist_ok=True)
    n = model.num_timesteps
    env = model.get_env()
    # Statistics and buffer first: a checkpoint counts once its model file exists.
    if isinstance(env, VecNormalize):
        write_atomic(d / f"model_vecnormalize_{n}_steps.pkl", lambda p: env.save(str(p)))
    if off_policy:
        write_atomic(d / f"model_replay_buffer_{n}_steps.pkl", model.save_replay_buffer)
    write_atomic(d / f"model_{n}_steps.zip", model.save)


def load_checkpoint(
    algo_cls: Any,
    latest: Path,
    steps: int,
    venv: Any,
    cfg: dict[str, Any],
    out: Path,
    off_policy: bool,
) -> Any:
    """The model of checkpoint ``latest`` with its statistics (and replay buffer) on ``venv``."""
    model = algo_cls.load(latest, env=venv, device="cpu", tensorboard_log=str(out / "tb"))
    if cfg["normalize"]:
        stats = latest.with_name(f"model_vecnormalize_{steps}_steps.pkl")
        if not stats.exists():
            raise TrainConfigError(f"--resume: {stats} is missing beside {latest.name}")
        model.set_env(VecNormalize.load(str(stats), venv.venv))
    if off_policy:
        buffer = latest.with_name(f"model_replay_buffer_{steps}_steps.pkl")
        if not buffer.exists():
            raise TrainConfigError(f"--resume: {buffer} is missing beside {latest.name}")
        model.load_replay_buffer(buffer)
    return model


def check_same_run(
    out: Path, env_id: str, algo: str, base: str | None, seed: int, cfg: dict[str, Any]
) -> None:
    """Refuse to resume ``out`` with another env, algo, base, seed or config (but the budget,
    ``n_timesteps``) than the run it holds: its manifest would describe another run."""
    path = out / "manifest.json"
    if not path.exists():
        raise TrainConfigError(f"--resume: {path} is missing; cannot tell what run this is")
    old = json.loads(path.read_text())
    new = {"env_id": env_id, "algo": algo, "base": base or "none", "seed": seed}
    diff = {k: (old.get(k), v) for k, v in new.items() if old.get(k) != v}
    saved = old.get("config", {})
    asked = json.loads(json.dumps(cfg))  # as the manifest stores it
    if "use_sde" not in (asked.get("policy_kwargs") or {}):
        # Runs recorded before training passed SB3 a copy: SAC/TD3 wrote use_sde into it.
        (saved.get("policy_kwargs") or {}).pop("use_sde", None)
    for key in sorted((set(saved) | set(asked)) - {"n_timesteps"} if not diff else ()):
        if saved.get(key) != asked.get(key):
            diff[f"config {key}"] = (saved.get(key), asked.get(key))
    if diff:
        raise TrainConfigError(
            f"--resume: {out} holds a different run (saved, asked): {diff}; "
            "resume with the same --env, --algo, --base, --seed and config (only --timesteps "
            "may grow), or choose another --out"
        )


def trim_eval_log(path: Path, steps: int) -> None:
    """Drop learning-curve rows written after the checkpoint the run resumes from (and a
    best model kept from after it: the resumed run will not have seen that future)."""
    best = path.parent / "best" / "best.json"
    if best.exists() and json.loads(best.read_text())["timesteps"] > steps:
        shutil.rmtree(best.parent)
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
