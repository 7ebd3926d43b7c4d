"""The wipcart envs through other RL libraries' Gymnasium wrappers: TorchRL's GymEnv and
skrl's wrap_env. (Stable-Baselines3's check_env is covered in test_env_api.py.)"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import wipcart  # noqa: F401 - registers the env ids

ENV_ID = "wipcart/PushCartRamp-v1"
STEPS = 50  # a random policy falls after ~50-300 steps; these seeds stay up for 50


# ---------------------------------------------------------------- TorchRL
def test_torchrl_gymenv_random_rollout():
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs import GymEnv

    env = GymEnv(ENV_ID)
    env.set_seed(0)
    torch.manual_seed(0)  # the random policy samples from the action spec with torch's RNG
    td = env.reset()
    assert td["observation"].shape == (9,) and td["observation"].dtype == torch.float32
    assert not td["done"].any()

    rollout = env.rollout(STEPS, break_when_any_done=False)  # no policy: random actions
    assert rollout.batch_size == torch.Size([STEPS])
    expected = {
        "observation": ((STEPS, 9), torch.float32),
        "action": ((STEPS, 1), torch.float32),
        "done": ((STEPS, 1), torch.bool),
        "terminated": ((STEPS, 1), torch.bool),
        "truncated": ((STEPS, 1), torch.bool),
        ("next", "observation"): ((STEPS, 9), torch.float32),
        ("next", "reward"): ((STEPS, 1), torch.float32),
        ("next", "done"): ((STEPS, 1), torch.bool),
        ("next", "terminated"): ((STEPS, 1), torch.bool),
        ("next", "truncated"): ((STEPS, 1), torch.bool),
    }
    assert set(expected) <= set(rollout.keys(include_nested=True, leaves_only=True))
    for key, (shape, dtype) in expected.items():
        assert rollout[key].shape == shape and rollout[key].dtype == dtype, key

    assert not rollout["next", "done"].any()  # mid-episode: no fall, far from the time limit
    assert torch.isfinite(rollout["next", "reward"]).all()
    assert torch.isfinite(rollout["next", "observation"]).all()
    assert (rollout["action"].abs() <= 1.0).all()
    # Each step starts where the previous one ended.
    torch.testing.assert_close(rollout["observation"][1:], rollout["next", "observation"][:-1])
    env.close()


def test_torchrl_check_env_specs():
    pytest.importorskip("torchrl")
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv(ENV_ID)
    env.set_seed(0)
    check_env_specs(env, seed=0)  # TorchRL's own check that data match the specs
    env.close()


def test_torchrl_frame_skip_repeats_actions():
    """GymEnv passes ``frameskip``; the env's TypeError lets GymEnv drop it and repeat itself."""
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs import GymEnv

    plain, skipped = GymEnv(ENV_ID), GymEnv(ENV_ID, frame_skip=2)
    assert skipped.wrapper_frame_skip == 2
    for env in (plain, skipped):
        env.set_seed(0)
    td_plain, td_skip = plain.reset(), skipped.reset()
    torch.testing.assert_close(td_plain["observation"], td_skip["observation"])
    for a in (0.3, -0.2, 0.1):
        action = torch.tensor([a])
        for _ in range(2):
            td_plain = plain.step(td_plain.set("action", action))["next"].clone()
        td_skip = skipped.step(td_skip.set("action", action))["next"].clone()
        torch.testing.assert_close(td_skip["observation"], td_plain["observation"])
    plain.close()
    skipped.close()


# ---------------------------------------------------------------- skrl
def test_skrl_wrap_env_reset_step():
    pytest.importorskip("skrl")
    import torch
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.envs.wrappers.torch.gymnasium_envs import GymnasiumWrapper

    env = wrap_env(gym.make(ENV_ID), wrapper="auto", verbose=False)
    assert isinstance(env, GymnasiumWrapper)  # "auto" recognises a Gymnasium env
    assert env.num_envs == 1
    assert env.observation_space.shape == (9,) and env.action_space.shape == (1,)

    obs, info = env.reset()
    assert isinstance(info, dict)
    assert obs.shape == (1, 9) and obs.dtype == torch.float32
    gen = torch.Generator().manual_seed(0)
    for _ in range(STEPS):
        action = 0.2 * (2 * torch.rand((1, 1), generator=gen) - 1)  # small random pushes
        obs, reward, terminated, truncated, info = env.step(action)
        assert obs.shape == (1, 9) and obs.dtype == torch.float32
        assert reward.shape == (1, 1) and reward.dtype == torch.float32
        assert terminated.shape == truncated.shape == (1, 1)
        assert terminated.dtype == truncated.dtype == torch.bool
        assert torch.isfinite(obs).all() and torch.isfinite(reward).all()
        assert not (terminated.any() or truncated.any())
        assert "tracking_error" in info
    env.close()


def test_skrl_wrap_vector_env():
    pytest.importorskip("skrl")
    import torch
    from skrl.envs.wrappers.torch import wrap_env

    vec = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync")
    env = wrap_env(vec, wrapper="gymnasium", verbose=False)
    assert env.num_envs == 2
    assert env.observation_space.shape == (9,) and env.action_space.shape == (1,)
    obs, _ = env.reset()
    assert obs.shape == (2, 9) and obs.dtype == torch.float32
    obs, reward, terminated, truncated, _ = env.step(torch.zeros((2, 1)))
    assert obs.shape == (2, 9) and reward.shape == (2, 1)
    assert terminated.shape == truncated.shape == (2, 1)
    assert np.isfinite(reward.numpy()).all()
    env.close()
