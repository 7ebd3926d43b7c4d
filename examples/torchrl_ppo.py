"""PPO on a wipcart env with TorchRL: a short, readable demo, not a tuned baseline.

    python examples/torchrl_ppo.py --frames 20480 --out runs/torchrl_ppo
    python examples/torchrl_ppo.py --frames 20480 --num-envs 16   # 16 batched worlds

Writes ``policy.pt`` (the actor's state_dict), ``obs_norm.pt`` (the running observation
statistics the actor was trained on) and ``rewards.csv`` (mean per-step reward of each batch).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import gymnasium as gym
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import ClipTransform, Compose, GymEnv, GymWrapper, TransformedEnv, VecNormV2
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

import wipcart  # noqa: F401 - registers the wipcart/* env ids


def make_env(env_id: str, num_envs: int):
    """The single env, or ``num_envs`` worlds of the batched env in one process. TorchRL
    resets ended worlds itself (``reset`` with a ``_reset`` mask), so the batched env is
    made with ``autoreset_mode="disabled"``: every transition TorchRL records is a real step,
    none is an autoreset."""
    if num_envs == 1:
        return GymEnv(env_id, device="cpu")
    batched = gym.make_vec(env_id, num_envs=num_envs, autoreset_mode="disabled")
    return GymWrapper(batched, device="cpu")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="wipcart/PushCartRamp-v1")
    parser.add_argument("--frames", type=int, default=102_400, help="env steps (whole batches)")
    parser.add_argument("--seed", type=int, default=0, help="world k of a batch: seed + k")
    parser.add_argument("--num-envs", type=int, default=1, help="1: the single env; N: batched")
    parser.add_argument("--out", type=Path, default=Path("runs/torchrl_ppo"))
    args = parser.parse_args()

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    frames_per_batch = min(1024, args.frames)
    total_frames = args.frames // frames_per_batch * frames_per_batch
    if frames_per_batch % args.num_envs:
        parser.error(f"--num-envs must divide a batch's {frames_per_batch} frames")
    minibatch, epochs = min(256, frames_per_batch), 4

    # Running (not fixed) observation statistics: under a random policy episodes end before the
    # reference trajectory starts to move, so stats taken once at the start would be degenerate.
    # reduce_batch_dims: one set of statistics over the worlds of a batch.
    env = TransformedEnv(
        make_env(args.env, args.num_envs),
        Compose(
            VecNormV2(in_keys=["observation"], reduce_batch_dims=True),
            ClipTransform(in_keys=["observation"], low=-10.0, high=10.0),
        ),
    )
    env.set_seed(args.seed)
    n_obs = env.observation_spec["observation"].shape[-1]
    n_act = env.action_spec.shape[-1]

    hidden = {"num_cells": [64, 64], "activation_class": nn.Tanh}
    actor_net = nn.Sequential(
        MLP(in_features=n_obs, out_features=2 * n_act, **hidden),
        NormalParamExtractor(),  # splits the output into loc and a positive scale
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=env.action_spec,
        distribution_class=TanhNormal,  # squashes samples into the action box [-1, 1]
        distribution_kwargs={"low": env.action_spec.space.low, "high": env.action_spec.space.high},
        return_log_prob=True,
    )
    critic = ValueOperator(
        MLP(in_features=n_obs, out_features=1, **hidden),
        in_keys=["observation"],
    )

    collector = Collector(
        env,
        actor,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        device="cpu",
        auto_register_policy_transforms=False,  # a feed-forward policy needs no InitTracker
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch), sampler=SamplerWithoutReplacement()
    )
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True)
    loss_fn = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=1e-3, critic_coeff=0.5)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=3e-4)

    args.out.mkdir(parents=True, exist_ok=True)
    rows, frames = [], 0
    for batch, data in enumerate(collector):
        frames += data.numel()
        for _ in range(epochs):
            with torch.no_grad():
                advantage(data)  # recomputed each epoch with the current critic
            buffer.extend(data.reshape(-1))
            for _ in range(frames_per_batch // minibatch):
                losses = loss_fn(buffer.sample(minibatch))
                loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                optim.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(loss_fn.parameters(), 1.0)
                optim.step()
        collector.update_policy_weights_()
        mean_reward = data["next", "reward"].mean().item()
        rows.append((batch, frames, mean_reward))
        print(f"batch {batch:4d}  frames {frames:7d}  mean reward {mean_reward:+.4f}", flush=True)
    collector.shutdown()

    torch.save(actor.state_dict(), args.out / "policy.pt")
    torch.save(env.transform[0].state_dict(), args.out / "obs_norm.pt")
    with open(args.out / "rewards.csv", "w", newline="") as f:
        csv.writer(f).writerows([("batch", "frames", "mean_reward"), *rows])
    print(f"wrote {args.out}/policy.pt, obs_norm.pt, rewards.csv")


if __name__ == "__main__":
    main()
