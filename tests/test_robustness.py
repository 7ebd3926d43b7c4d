"""The robustness grid: each cell is the benchmark of its sensing, on the same episodes."""

from __future__ import annotations

import json

import gymnasium as gym
import pytest

from wipcart.cli import main
from wipcart.evaluation.metrics import episode_metrics
from wipcart.evaluation.rollout import episode_seed, rollout
from wipcart.experiments.benchmark import robustness
from wipcart.experiments.benchmark.specs import build_policy

ENV = "wipcart/PullCart-v2"


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    code = main(
        [
            "robustness",
            "--env",
            ENV,
            "--controllers",
            "lqr,lqr_dob_ff",
            "--episodes",
            "2",
            "--noise-scales",
            "0,2",
            "--delays",
            "0,3",
            "--out",
            str(out),
            "--workers",
            "1",
            "--no-progress",
        ]
    )
    assert code == 0
    return out


@pytest.mark.parametrize(("scale", "delay"), [(0.0, 0), (2.0, 3)])
def test_a_cell_is_the_mean_of_its_episodes_under_its_sensing(grid, scale, delay):
    cells = json.loads((grid / "robustness.json").read_text())["envs"][ENV]
    cell = cells[robustness.cell_name(scale, delay)]["lqr_dob_ff"]
    env = gym.make(ENV, split="test", sensor_noise_scale=scale, action_delay_steps=delay)
    policy = build_policy("lqr_dob_ff", env)
    rms = [
        episode_metrics(rollout(env, policy, seed=episode_seed(0, ENV, i)))["rms_tracking_error_m"]
        for i in range(2)
    ]
    assert cell["rms_tracking_error_m"] == pytest.approx(sum(rms) / 2, rel=1e-12)


def test_the_grid_writes_its_table_and_a_figure_per_scenario(grid):
    text = (grid / "robustness.md").read_text()
    assert "### wipcart/PullCart-v2: `lqr`" in text and "| 2 |" in text
    assert "delay 3" in text
    assert (grid / "PullCart-v2_robustness.png").stat().st_size > 10_000
    # The cells are benchmarks of their own, resumable, without the per-run figures.
    cell = grid / "PullCart-v2" / "noise2_delay3"
    settings = json.loads((cell / "benchmark.json").read_text())
    assert settings["env_kwargs"] == {"sensor_noise_scale": 2.0, "action_delay_steps": 3}
    assert not list(cell.glob("*.png"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--noise-scales", "0,a"], "--noise-scales takes numbers (float), got 'a'"),
        (["--delays", "1.5"], "--delays takes numbers (int), got '1.5'"),
        (["--delays", "-1"], "action_delay_steps must be a whole number"),
    ],
)
def test_a_grid_of_impossible_values_exits_2_naming_it(tmp_path, capsys, args, message):
    code = main(["robustness", "--env", ENV, "--episodes", "1", "--out", str(tmp_path), *args])
    assert code == 2
    assert message in capsys.readouterr().err
