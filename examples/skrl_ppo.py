"""PPO on a wipcart env with skrl: a short, readable demo, not a tuned baseline.

    python examples/skrl_ppo.py --frames 20480 --out runs/skrl_ppo
    python examples/skrl_ppo.py --frames 20480 --num-envs 16   # 16 batched worlds

Writes ``policy.pt`` (the policy model's state_dict), ``obs_norm.pt`` (the running observation
statistics the policy was trained on) and ``rewards.csv`` (mean per-step reward of each batch).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from skrl.agents.torch import ExperimentCfg
from skrl.agents.torch.ppo import PPO, PPO_CFG
from skrl.envs.wrappers.torch import wrap_env
from skrl.memories.torch import RandomMemory
from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
from skrl.resources.preprocessors.torch import RunningStandardScaler
from skrl.trainers.torch import SequentialTrainer, SequentialTrainerCfg
from skrl.utils import set_seed
from torch import nn

import wipcart  # noqa: F401 - registers the wipcart/* env ids


def mlp(n_in: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(n_in, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, n_out)
    )


class Policy(GaussianMixin, Model):
    """Diagonal Gaussian policy with a state-independent log std (the env clips to [-1, 1])."""

    def __init__(self, obs_space, act_space, device):
        Model.__init__(self, observation_space=obs_space, action_space=act_space, device=device)
        GaussianMixin.__init__(self, clip_actions=False)
        self.net = mlp(self.num_observations, self.num_actions)
        self.log_std = nn.Parameter(torch.full((self.num_actions,), -0.5))

    def compute(self, inputs, role=""):
        return self.net(inputs["observations"]), {"log_std": self.log_std}


class Value(DeterministicMixin, Model):
    def __init__(self, obs_space, act_space, device):
        Model.__init__(self, observation_space=obs_space, action_space=act_space, device=device)
        DeterministicMixin.__init__(self)
        self.net = mlp(self.num_observations, 1)

    def compute(self, inputs, role=""):
        return self.net(inputs["observations"]), {}


class RewardLog(gym.Wrapper):
    """Keeps every step's reward, to report the mean of each PPO batch afterwards."""

    def __init__(self, env):
        super().__init__(env)
        self.rewards: list[float] = []

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.rewards.append(float(reward))
        return obs, reward, terminated, truncated, info


class SameStepResets(gym.vector.VectorWrapper):
    """The batched env as skrl expects a vector env: skrl never resets one after the first
    reset, each world must restart within the step its episode ends (Gymnasium's SAME_STEP;
    the batched env's own NEXT_STEP would hand skrl a reset step as a transition). So the env
    is made with ``autoreset_mode="disabled"`` and this resets the worlds that ended, returning
    their first observations beside the ending step's reward and flags. Keeps the rewards too."""

    def __init__(self, env):
        super().__init__(env)
        self.metadata = {**env.metadata, "autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
        self.rewards: list[np.ndarray] = []

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(actions)
        self.rewards.append(reward.copy())
        ended = terminated | truncated
        if ended.any():
            obs, _ = self.env.reset(options={"reset_mask": ended})
        return obs, reward, terminated, truncated, info


def make_env(env_id: str, num_envs: int):
    """The single env, or ``num_envs`` worlds of the batched env in one process."""
    if num_envs == 1:
        return RewardLog(gym.make(env_id))
    return SameStepResets(gym.make_vec(env_id, num_envs=num_envs, autoreset_mode="disabled"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="wipcart/PushCartRamp-v1")
    parser.add_argument("--frames", type=int, default=102_400, help="env steps (whole batches)")
    parser.add_argument("--seed", type=int, default=0, help="world k of a batch: seed + k")
    parser.add_argument("--num-envs", type=int, default=1, help="1: the single env; N: batched")
    parser.add_argument("--out", type=Path, default=Path("runs/skrl_ppo"))
    args = parser.parse_args()

    torch.set_num_threads(1)
    set_seed(args.seed)  # also seeds the wrapper's first env.reset
    frames_per_batch = min(1024, args.frames)  # env steps per PPO update, over all worlds
    total_frames = args.frames // frames_per_batch * frames_per_batch
    rollouts = frames_per_batch // args.num_envs  # each world's steps per update
    if frames_per_batch % args.num_envs:
        parser.error(f"--num-envs must divide a batch's {frames_per_batch} frames")

    log = make_env(args.env, args.num_envs)
    env = wrap_env(log, wrapper="gymnasium")
    device = env.device
    models = {
        "policy": Policy(env.observation_space, env.action_space, device),
        "value": Value(env.observation_space, env.action_space, device),
    }
    cfg = PPO_CFG(
        rollouts=rollouts,
        learning_epochs=4,
        mini_batches=max(1, frames_per_batch // 256),
        learning_rate=3e-4,
        entropy_loss_scale=1e-3,
        value_loss_scale=0.5,
        time_limit_bootstrap=True,  # the 1600-step limit is a truncation, not a failure
        observation_preprocessor=RunningStandardScaler,
        observation_preprocessor_kwargs={"size": env.observation_space, "device": device},
        value_preprocessor=RunningStandardScaler,
        value_preprocessor_kwargs={"size": 1, "device": device},
        experiment=ExperimentCfg(write_interval=0, checkpoint_interval=0),  # no TensorBoard
    )
    agent = PPO(
        models=models,
        memory=RandomMemory(memory_size=rollouts, num_envs=env.num_envs, device=device),
        observation_space=env.observation_space,
        action_space=env.action_space,
        device=device,
        cfg=cfg,
    )
    # disable_progressbar=None: a progress bar on a terminal only
    trainer_cfg = SequentialTrainerCfg(
        timesteps=total_frames // args.num_envs, headless=True, disable_progressbar=None
    )
    SequentialTrainer(env=env, agents=agent, cfg=trainer_cfg).train()

    args.out.mkdir(parents=True, exist_ok=True)
    torch.save(models["policy"].state_dict(), args.out / "policy.pt")
    obs_norm = agent.checkpoint_modules["observation_preprocessor"]
    torch.save(obs_norm.state_dict(), args.out / "obs_norm.pt")
    rows = [  # log.rewards: one entry a step, a float (the single env) or one per world
        (
            batch,
            (batch + 1) * frames_per_batch,
            float(np.mean(log.rewards[start : start + rollouts])),
        )
        for batch, start in enumerate(range(0, len(log.rewards) - rollouts + 1, rollouts))
    ]
    with open(args.out / "rewards.csv", "w", newline="") as f:
        csv.writer(f).writerows([("batch", "frames", "mean_reward"), *rows])
    for batch, frames, mean_reward in rows:
        print(f"batch {batch:4d}  frames {frames:7d}  mean reward {mean_reward:+.4f}")
    print(f"wrote {args.out}/policy.pt, obs_norm.pt, rewards.csv")


if __name__ == "__main__":
    main()
