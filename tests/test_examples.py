"""Smoke tests for the training demos in examples/: each runs a few hundred frames, on the
single env and on 4 worlds of the batched env, and writes its policy, observation statistics
and reward CSV."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
FRAMES = 384  # one PPO batch: the demos use min(1024, frames) steps per batch


def run_example(script: str, tmp_path: Path, num_envs: int = 1) -> Path:
    out = tmp_path / "out"
    cmd = [sys.executable, str(EXAMPLES / script), "--frames", str(FRAMES), "--seed", "1"]
    # The wipcart of this checkout, whatever the environment's install points at.
    path = os.pathsep.join(filter(None, (str(ROOT), os.environ.get("PYTHONPATH"))))
    proc = subprocess.run(
        [*cmd, "--num-envs", str(num_envs), "--out", str(out)],
        cwd=tmp_path,  # anything written to a default path stays in tmp_path
        capture_output=True,
        text=True,
        timeout=180,
        env={**os.environ, "PYTHONPATH": path},
    )
    assert proc.returncode == 0, f"{script} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    return out


def check_outputs(out: Path) -> None:
    import torch

    for name in ("policy.pt", "obs_norm.pt"):
        state = torch.load(out / name, weights_only=False)
        assert isinstance(state, dict) and state, name
    policy = torch.load(out / "policy.pt")
    assert all(torch.isfinite(t).all() for t in policy.values())
    stats = torch.load(out / "obs_norm.pt", weights_only=False)
    assert 9 in {t.shape[-1] for t in tensors(stats) if t.ndim}  # one set over all worlds
    assert all(t.shape in ((), (1,), (9,)) for t in tensors(stats)), stats

    with open(out / "rewards.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1
    assert int(rows[0]["batch"]) == 0
    assert int(rows[0]["frames"]) == FRAMES
    mean_reward = float(rows[0]["mean_reward"])
    # Per-step reward: at most the healthy reward (1), at least one fall penalty (-10) per step.
    assert math.isfinite(mean_reward) and -11.0 < mean_reward <= 1.0


def tensors(state):
    """Every tensor of a (nested) state dict."""
    import torch

    for value in state.values():
        if isinstance(value, dict):
            yield from tensors(value)
        elif isinstance(value, torch.Tensor):
            yield value


@pytest.mark.parametrize("num_envs", [1, 4])
def test_torchrl_ppo_example(tmp_path, num_envs):
    pytest.importorskip("torchrl")
    check_outputs(run_example("torchrl_ppo.py", tmp_path, num_envs))


@pytest.mark.parametrize("num_envs", [1, 4])
def test_skrl_ppo_example(tmp_path, num_envs):
    pytest.importorskip("skrl")
    check_outputs(run_example("skrl_ppo.py", tmp_path, num_envs))


@pytest.mark.parametrize("script", ["torchrl_ppo.py", "skrl_ppo.py"])
def test_a_number_of_worlds_that_does_not_divide_a_batch_is_refused(tmp_path, script):
    pytest.importorskip(script.split("_")[0])
    cmd = [sys.executable, str(EXAMPLES / script), "--frames", "384", "--num-envs", "5"]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "--num-envs must divide a batch's 384 frames" in proc.stderr
