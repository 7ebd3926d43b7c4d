"""Residual composition, training smoke runs through the CLI, resume, reload and evaluate."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from wipcart.agents.policies import LearnedPolicy
from wipcart.agents.residual import SIGNAL_NAMES, ResidualWrapper
from wipcart.baselines import make
from wipcart.cli import main
from wipcart.envs.observation import OBSERVATION_NAMES

from .conftest import run_episode


def test_zero_residual_reproduces_the_baseline_exactly():
    env = gym.make("wipcart/PushCartRamp-v0")
    baseline_obs, _, _ = run_episode(env, make("lqr_dob_ff", env), seed=3, steps=600)
    wrapped = ResidualWrapper(gym.make("wipcart/PushCartRamp-v0"), "lqr_dob_ff", scale=0.3)
    obs, _ = wrapped.reset(seed=3)
    seq = [obs[: len(OBSERVATION_NAMES)]]
    for _ in range(600):
        obs, *_ = wrapped.step(np.zeros(1, dtype=np.float32))
        seq.append(obs[: len(OBSERVATION_NAMES)])
    assert np.array_equal(np.array(seq), baseline_obs)


def test_residual_adds_scaled_torque_and_the_observer_sees_it():
    env = ResidualWrapper(
        gym.make("wipcart/ObserverTest-v0", randomize=False), "lqr_dob", scale=0.3
    )
    obs, _ = env.reset(seed=0)
    assert obs.shape == (len(OBSERVATION_NAMES) + len(SIGNAL_NAMES),)
    assert env.observation_space.contains(obs)
    for _ in range(150):  # before the known force (2 s): no disturbance at all
        obs, _, _, _, info = env.step(np.array([0.2], dtype=np.float32))
        assert info["residual_action"] == pytest.approx(0.3 * 0.2, abs=1e-6)
    # The baseline's observer integrates the applied torque, so 1.8 N m of residual
    # is not mistaken for a disturbance.
    assert abs(env.composer.base.signals["tau_d_hat_nm"][0]) < 0.1


def test_pure_rl_acts_alone():
    env = ResidualWrapper(gym.make("wipcart/ObserverTest-v0"), None)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.5], dtype=np.float32))
    assert info["torque_nm"] == pytest.approx(15.0)
    assert env.observation_space.shape == (len(OBSERVATION_NAMES),)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    runs = {}
    for algo in ("ppo", "sac", "td3"):
        out = tmp_path_factory.mktemp(algo)
        code = main(
            [
                "train",
                "--env",
                "wipcart/PushCartRamp-v0",
                "--algo",
                algo,
                "--base",
                "lqr_dob_ff",
                "--timesteps",
                "300",
                "--out",
                str(out),
                "--n-envs",
                "2" if algo == "ppo" else "1",
                "--set",
                "eval_freq=200",
                "--set",
                "eval_episodes=1",
                "--set",
                "checkpoint_freq=150",
                "--no-progress",
            ]
            + (
                ["--set", "hyperparams.n_steps=64", "--set", "hyperparams.batch_size=64"]
                if algo == "ppo"
                else ["--set", "hyperparams.learning_starts=100"]
            )
        )
        assert code == 0, algo
        runs[algo] = out
    return runs


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_each_algo_trains_saves_and_reloads(trained, algo):
    out = trained[algo]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["algo"] == algo
    assert manifest["timesteps"] >= 300
    assert manifest["versions"]["stable-baselines3"]
    assert (out / "vecnormalize.pkl").exists() and (out / "learning_curve.png").exists()
    env = gym.make("wipcart/PushCartRamp-v0")
    policy = LearnedPolicy.load(out / "model.zip", env)
    obs, _ = env.reset(seed=0)
    policy.reset()
    action = policy(obs)
    assert action.shape == (1,) and -1.0 <= action[0] <= 1.0


def test_resume_continues_the_step_counter(trained, capsys):
    out = trained["ppo"]
    before = json.loads((out / "manifest.json").read_text())["timesteps"]
    code = main(
        [
            "train",
            "--env",
            "wipcart/PushCartRamp-v0",
            "--algo",
            "ppo",
            "--base",
            "lqr_dob_ff",
            "--timesteps",
            "600",
            "--out",
            str(out),
            "--n-envs",
            "2",
            "--set",
            "hyperparams.n_steps=64",
            "--set",
            "hyperparams.batch_size=64",
            "--set",
            "eval_freq=200",
            "--set",
            "eval_episodes=1",
            "--set",
            "checkpoint_freq=150",
            "--resume",
            "--no-progress",
        ]
    )
    assert code == 0
    after = json.loads((out / "manifest.json").read_text())
    assert after["resumed_from_step"] == before
    assert 600 <= after["timesteps"] < 600 + 128  # one PPO rollout of 2 x 64 at most
    # Without --resume the run directory is protected.
    assert (
        main(
            [
                "train",
                "--env",
                "wipcart/PushCartRamp-v0",
                "--timesteps",
                "10",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 2
    )
    assert "--resume" in capsys.readouterr().err


def test_saved_model_plugs_into_the_benchmark(trained, tmp_path):
    out = tmp_path / "bench"
    code = main(
        [
            "benchmark",
            "--env",
            "wipcart/PushCartRamp-v0",
            "--controllers",
            f"lqr_dob_ff,{trained['sac'] / 'model.zip'}",
            "--episodes",
            "1",
            "--out",
            str(out),
            "--workers",
            "1",
            "--no-progress",
        ]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["envs"]["wipcart/PushCartRamp-v0"]["controllers"]) == {
        "lqr_dob_ff",
        trained["sac"].name,
    }


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "wipcart/Nope-v0"], "unknown env id"),
        (["--base", "pid"], "unknown --base 'pid'"),
        (["--set", "learning_rat=1"], "unknown config key(s) ['learning_rat']"),
        (["--set", "hyperparams.learning_rat=1"], "bad hyperparameter for ppo"),
        (["--config", "/no/such.yaml"], "cannot read config"),
    ],
)
def test_bad_training_input_fails_before_any_work(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    code = main(
        [
            "train",
            "--env",
            "wipcart/PushCartRamp-v0",
            "--timesteps",
            "100",
            "--out",
            str(out),
            "--no-progress",
            *args,
        ]
    )
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (out / "model.zip").exists() and not (out / "checkpoints").exists()


def test_the_shipped_residual_loads_and_acts(tmp_path):
    from wipcart.agents.policies import pretrained_path, read_manifest

    path = pretrained_path("wipcart/PushCartRamp-v0")
    _, manifest = read_manifest(path)
    assert manifest["complete"] and manifest["base"] == "lqr_dob_ff"
    out = tmp_path / "bench"
    assert (
        main(
            [
                "benchmark",
                "--controllers",
                "residual_pretrained",
                "--episodes",
                "1",
                "--out",
                str(out),
                "--workers",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("residual_pretrained,")
