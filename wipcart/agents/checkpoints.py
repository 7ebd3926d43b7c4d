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

from wipcart.agents.algorithms import TrainConfigError
from wipcart.core.files import read_json_object, write_atomic, write_text_atomic

# A checkpoint at n steps is its model, model_<n>_steps.zip (written last: the checkpoint
# counts once it exists), and model_<part>_<n>_steps.pkl for each of _PARTS it has (SB3's
# CheckpointCallback's names). The sweep ships and prunes run folders by these patterns.
_PARTS = ("vecnormalize", "replay_buffer")  # normalisation statistics, replay buffer
CHECKPOINT_MODEL = re.compile(r"model_(\d+)_steps\.zip$")
CHECKPOINT_FILE = re.compile(rf"model_(?:(?:{'|'.join(_PARTS)})_)?(\d+)_steps\.(?:zip|pkl)$")


def _part(folder: Path, part: str, steps: int) -> Path:
    """The file of checkpoint ``steps``'s ``part`` (one of ``_PARTS``) in ``folder``."""
    return folder / f"model_{part}_{steps}_steps.pkl"


def latest_checkpoint(ckpt_dir: Path) -> Path | None:
    """The checkpoint with the most steps in ``ckpt_dir`` (None if none)."""
    found = [
        (int(m.group(1)), p)
        for p in ckpt_dir.glob("model_*_steps.zip")
        if (m := CHECKPOINT_MODEL.search(p.name))
    ]
    return max(found)[1] if found else None


def checkpoint_steps(path: Path) -> int:
    """The step count in a checkpoint's file name."""
    return int(CHECKPOINT_MODEL.search(path.name).group(1))


def save_checkpoint(out: Path, model: Any, off_policy: bool) -> None:
    """Model, normalisation statistics and (off-policy) replay buffer at the current step."""
    # Imported here: the sweep's driver reads the name patterns above without the train extra.
    from stable_baselines3.common.vec_env import VecNormalize

    d = out / "checkpoints"
    d.mkdir(exist_ok=True)
    n = model.num_timesteps
    env = model.get_env()
    # Statistics and buffer first: the model file completes the checkpoint.
    if isinstance(env, VecNormalize):
        write_atomic(_part(d, "vecnormalize", n), lambda p: env.save(str(p)))
    if off_policy:
        write_atomic(_part(d, "replay_buffer", n), model.save_replay_buffer)
    write_atomic(d / f"model_{n}_steps.zip", model.save)


def load_checkpoint(
    algo_cls: Any,
    latest: Path,
    steps: int,
    venv: Any,
    cfg: dict[str, Any],
    *,
    out: Path,
    off_policy: bool,
) -> Any:
    """The model of checkpoint ``latest`` with its statistics (and replay buffer) on ``venv``."""
    from stable_baselines3.common.vec_env import VecNormalize  # as in save_checkpoint

    stats = _part(latest.parent, "vecnormalize", steps)
    buffer = _part(latest.parent, "replay_buffer", steps)
    for part, needed in ((stats, cfg["normalize"]), (buffer, off_policy)):
        if needed and not part.exists():
            raise TrainConfigError(f"--resume: {part} is missing beside {latest.name}")
    try:
        model = algo_cls.load(latest, env=venv, device="cpu", tensorboard_log=str(out / "tb"))
        if cfg["normalize"]:
            model.set_env(VecNormalize.load(str(stats), venv.venv))
        if off_policy:
            model.load_replay_buffer(buffer)
    except Exception as err:  # a truncated or foreign file: SB3 and pickle raise anything
        raise TrainConfigError(
            f"--resume: cannot load checkpoint {latest.name} ({type(err).__name__}: {err}); "
            "delete its files in checkpoints/ to resume from the one before, or choose another "
            "--out"
        ) from err
    return model


def check_same_run(
    out: Path, env_id: str, algo: str, base: str | None, *, seed: int, cfg: dict[str, Any]
) -> None:
    """Refuse to resume ``out`` with another env, algo, base, seed or config (but the budget,
    ``n_timesteps``) than the run it holds: its manifest would describe another run."""
    path = out / "manifest.json"
    if not path.exists():
        raise TrainConfigError(f"--resume: {path} is missing; cannot tell what run this is")
    try:
        old = read_json_object(path)
    except ValueError as err:
        raise TrainConfigError(f"--resume: {path} is not a run's manifest ({err})") from err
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
