"""Smoke tests for the training demos in examples/: each runs a few hundred frames and writes
its policy, observation statistics and reward CSV."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FRAMES = 384  # one PPO batch: the demos use min(1024, frames) steps per batch


def run_example(script: str, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    cmd = [sys.executable, str(EXAMPLES / script), "--frames", str(FRAMES), "--seed", "1"]
    proc = subprocess.run(
        [*cmd, "--out", str(out)],
        cwd=tmp_path,  # anything written to a default path stays in tmp_path
        capture_output=True,
        text=True,
        timeout=180,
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

    with open(out / "rewards.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1
    assert int(rows[0]["batch"]) == 0
    assert int(rows[0]["frames"]) == FRAMES
    mean_reward = float(rows[0]["mean_reward"])
    # Per-step reward: at most the healthy reward (1), at least one fall penalty (-10) per step.
    assert math.isfinite(mean_reward) and -11.0 < mean_reward <= 1.0


def test_torchrl_ppo_example(tmp_path):
    pytest.importorskip("torchrl")
    check_outputs(run_example("torchrl_ppo.py", tmp_path))


def test_skrl_ppo_example(tmp_path):
    pytest.importorskip("skrl")
    check_outputs(run_example("skrl_ppo.py", tmp_path))
