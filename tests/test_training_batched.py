"""Training on the batched env (``wipcart train --num-envs``): the residual on N worlds
equals the single env's wrapper bit for bit, PPO and ARS residuals train on it (ARS with
its candidates' episodes in parallel worlds, counting their decisions only), and the
impossible counts are refused."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from wipcart.agents import training
from wipcart.agents.config import load_config
from wipcart.agents.parallel_ars import ParallelARS
from wipcart.agents.vec_env import BatchedVecEnv
from wipcart.agents.vector_residual import ResidualVectorEnv
from wipcart.agents.wrapper import ResidualWrapper
from wipcart.cli import main

ENV_ID = "wipcart/PushCartRamp-v2"
# Penalties, a preview and an action repeat: every part of the residual's step is exercised.
RESIDUAL = {
    "scale": 1.0,
    "include_signals": True,
    "action_repeat": 5,
    "hold_zero": True,
    "residual_penalty": 0.5,
    "cost_penalty": 1.0,
    "preview_s": [0.2],
}


def _batched(n, limit):
    env = gym.make_vec(
        ENV_ID,
        num_envs=n,
        vectorization_mode="vector_entry_point",
        autoreset_mode="Disabled",
        hold_ended=True,
        max_episode_steps=limit,
    )
    return BatchedVecEnv(ResidualVectorEnv(env, "lqr_dob_ff", **RESIDUAL))


def test_each_world_of_the_batched_residual_is_the_single_envs_wrapper_bit_for_bit():
    """400 decisions (2000 env steps) of random residuals on 3 worlds against 3 single envs
    under ResidualWrapper (DummyVecEnv resets each as the adapter does). Episodes are cut at
    298 env steps, 59 blocks of 5 and 3 steps: each ends within an action's block, so the
    world waits out the block's last 2 steps, and every world resets several times."""
    n, limit = 3, 298
    batched = _batched(n, limit)

    def single():
        return ResidualWrapper(gym.make(ENV_ID, max_episode_steps=limit), "lqr_dob_ff", **RESIDUAL)

    singles = DummyVecEnv([single] * n)
    batched.seed(7)
    singles.seed(7)
    assert batched.reset().tobytes() == singles.reset().tobytes()
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(400):
        actions = rng.uniform(-1.0, 1.0, (n, 1)).astype(np.float32)
        obs_b, rew_b, done_b, info_b = batched.step(actions)
        obs_s, rew_s, done_s, info_s = singles.step(actions)
        assert obs_b.tobytes() == obs_s.tobytes()
        assert rew_b.tobytes() == rew_s.tobytes()
        assert done_b.tolist() == done_s.tolist()
        for w in np.flatnonzero(done_b).tolist():
            ended += 1
            last_b, last_s = info_b[w]["terminal_observation"], info_s[w]["terminal_observation"]
            assert last_b.tobytes() == last_s.tobytes()
            assert info_b[w]["TimeLimit.truncated"] == info_s[w]["TimeLimit.truncated"]
    assert ended >= 3 * n  # every world reset, more than once


def test_an_ended_world_waits_in_disabled_mode_and_the_residual_needs_that_mode():
    env = gym.make_vec(
        ENV_ID,
        num_envs=2,
        vectorization_mode="vector_entry_point",
        autoreset_mode="Disabled",
        hold_ended=True,
    )
    obs, _ = env.reset(seed=0)
    env.unwrapped._autoreset[0] = True  # world 0's episode ended on the last step
    stepped, reward, terminated, truncated, _ = env.step(np.zeros((2, 1), dtype=np.float32))
    assert stepped[0].tobytes() == obs[0].tobytes() and reward[0] == 0.0
    assert not terminated[0] and not truncated[0]
    assert stepped[1].tobytes() != obs[1].tobytes()  # world 1 stepped
    assert env.unwrapped._autoreset[0]  # and world 0 still waits for its reset
    with pytest.raises(ValueError, match="hold_ended=True needs autoreset_mode='disabled'"):
        gym.make_vec(ENV_ID, num_envs=2, hold_ended=True)
    with pytest.raises(ValueError, match="holding its ended worlds"):
        ResidualVectorEnv(gym.make_vec(ENV_ID, num_envs=2), "lqr_dob_ff")


def _tiny(out, algo, *extra):
    return [
        "train",
        "--env",
        ENV_ID,
        "--algo",
        algo,
        "--base",
        "lqr_dob_ff",
        "--out",
        str(out),
        "--set",
        "eval_episodes=1",
        "--no-progress",
        *extra,
    ]


def _monitor_rows(out):
    lines = (out / "monitor" / "monitor.csv").read_text().splitlines()[1:]  # a JSON header
    return list(csv.DictReader(lines))


def test_ppo_trains_a_residual_on_the_batched_env(tmp_path):
    out = tmp_path / "ppo"
    args = ["--timesteps", "256", "--num-envs", "2", "--num-threads", "2"]
    args += ["--set", "hyperparams.n_steps=64", "--set", "hyperparams.batch_size=64"]
    args += ["--set", "env_kwargs.max_episode_steps=100"]  # episodes end: monitor rows
    assert main(_tiny(out, "ppo", *args)) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["timesteps"] == 256
    assert manifest["config"]["num_envs"] == manifest["config"]["n_envs"] == 2
    rows = _monitor_rows(out)
    assert rows and all(int(r["l"]) == 20 for r in rows)  # 100 env steps = 20 decisions


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_learners_train_a_residual_on_the_batched_env(tmp_path, algo):
    """SAC and TD3 put every world's transitions in their replay buffer and update from it:
    200 decisions over 2 worlds (SB3 counts every world's) make at least ten episodes of
    at most 20 decisions."""
    out = tmp_path / algo
    args = ["--timesteps", "200", "--num-envs", "2"]
    args += ["--set", "hyperparams.learning_starts=50", "--set", "hyperparams.batch_size=32"]
    args += ["--set", "env_kwargs.max_episode_steps=100"]
    assert main(_tiny(out, algo, *args)) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["timesteps"] == 200
    rows = _monitor_rows(out)
    lengths = [int(r["l"]) for r in rows]  # a fall ends an episode before its 20 decisions
    assert len(lengths) >= 200 // 20 and sum(lengths) <= 200 and max(lengths) == 20


class _Steps(BaseCallback):
    """Counts the learner's steps (ARS: one per step of all the worlds)."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def _on_step(self):
        self.calls += 1
        return True


def test_ars_runs_its_candidates_episodes_in_parallel_worlds_and_counts_their_decisions():
    """4 candidates x 1 episode on 3 worlds: three episodes side by side, then the fourth;
    num_timesteps is the episodes' decisions (at most 320 each), not 3 per step of the
    worlds, and the worlds stepped together fewer times than the decisions they made."""
    cfg = load_config("ars", ENV_ID)
    training.apply_env_counts(cfg, num_envs=3)
    venv = training.make_training_env(ENV_ID, "ars", "lqr_dob_ff", cfg, seed=0)
    model = ParallelARS(
        "LinearPolicy", venv, n_delta=2, n_top=1, n_eval_episodes=1, seed=0, device="cpu"
    )
    steps = _Steps()
    model.learn(total_timesteps=1, callback=steps)  # one update
    lengths = [int(ep["l"]) for ep in model.ep_info_buffer]
    assert len(lengths) == 4 and max(lengths) <= 320
    assert model.num_timesteps == sum(lengths)
    # In parallel: the first three episodes side by side, the fourth after the first ends.
    first_three = sorted(lengths[:3])
    assert steps.calls == max(first_three[-1], first_three[0] + lengths[3])


def test_ars_residual_trains_on_the_batched_env_from_the_command_line(tmp_path):
    out = tmp_path / "ars"
    args = ["--timesteps", "100", "--num-envs", "3"]
    args += ["--set", "hyperparams.n_delta=2", "--set", "hyperparams.n_top=1"]
    args += ["--set", "hyperparams.n_eval_episodes=1"]
    assert main(_tiny(out, "ars", *args)) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    rows = _monitor_rows(out)
    assert len(rows) == 4  # the candidates' episodes only: no idle world's
    assert manifest["timesteps"] == sum(int(r["l"]) for r in rows)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--num-envs", "0"], "--num-envs must be >= 1, got 0"),
        (["--n-envs", "0"], "--n-envs must be >= 1, got 0"),
        (["--num-envs", "2", "--num-threads", "0"], "--num-threads must be >= 1, got 0"),
        (["--num-threads", "2"], "--num-threads sets the threads of the batched env"),
        (["--n-envs", "2", "--num-envs", "4"], "--n-envs 2 (DummyVecEnv copies) and --num-envs"),
        (["--set", "num_envs=4", "--n-envs", "2"], "and the config's num_envs 4"),
        (["--set", "num_envs=0"], "config num_envs must be a whole number >= 1, got 0"),
        (
            ["--num-envs", "2", "--set", "common_episodes=true"],
            "with --num-envs they run side by side",
        ),
    ],
)
def test_impossible_env_counts_are_refused_before_any_work(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    assert main(_tiny(out, "ars", "--timesteps", "100", *args)) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
