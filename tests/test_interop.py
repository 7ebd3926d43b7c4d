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


# ---------------------------------------------------------------- the batched env
BATCHED_ID = "wipcart/PushCartRamp-v2"
WORLDS, LIMIT = 3, 40  # a 40-step limit ends every world's episodes inside a short run


def single_env():
    return gym.make(BATCHED_ID, max_episode_steps=LIMIT)


def batched_env(**kwargs):
    return gym.make_vec(BATCHED_ID, num_envs=WORLDS, max_episode_steps=LIMIT, **kwargs)


def test_torchrl_refuses_next_step_autoreset_so_the_batched_env_disables_it():
    pytest.importorskip("torchrl")
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    with pytest.raises(RuntimeError, match="must be one of SAME_STEP or DISABLED"):
        GymWrapper(batched_env())
    env = GymWrapper(batched_env(autoreset_mode="disabled"))
    assert env.batch_size == (WORLDS,)
    check_env_specs(env, seed=0)


def test_torchrl_collector_records_each_worlds_single_env_steps_and_no_autoreset():
    """World k of the batched env under TorchRL's Collector is ``gym.make`` seeded 3 + k,
    step for step: TorchRL resets the worlds that end (DISABLED autoreset), so every
    recorded transition is a real step and the step after an end starts a new episode."""
    pytest.importorskip("torchrl")
    import torch
    from torchrl.collectors import Collector
    from torchrl.envs import GymEnv, GymWrapper
    from torchrl.envs.utils import RandomPolicy

    env = GymWrapper(batched_env(autoreset_mode="disabled"))
    env.set_seed(3)  # TorchRL's seeding: reset(seed=3), world k seed 3 + k
    torch.manual_seed(0)
    steps = 100
    collector = Collector(
        env, RandomPolicy(env.action_spec), frames_per_batch=WORLDS * steps, total_frames=-1
    )
    data = next(iter(collector))
    collector.shutdown()
    assert data.batch_size == (WORLDS, steps)
    for k in range(WORLDS):
        alone = GymEnv(BATCHED_ID)  # the same seeding through TorchRL: the same first obs
        alone.set_seed(3 + k)
        first = alone.reset()["observation"].numpy().tobytes()
        assert first == data["observation"][k, 0].numpy().tobytes()
        replay_world(data[k], seed=3 + k)
    assert int(data["next", "done"].sum()) >= 2 * WORLDS  # the 40-step limit, and falls


def replay_world(data, seed):
    """Step ``gym.make`` with the actions of one world's ``data``; check every transition."""
    env = single_env()
    env.reset(seed=seed)
    obs, _ = env.reset()  # the Collector's first reset, unseeded (after set_seed's)
    for t in range(data.batch_size[0]):
        assert data["observation"][t].numpy().tobytes() == obs.tobytes(), t
        obs, reward, terminated, truncated, _ = env.step(data["action"][t].numpy())
        assert data["next", "observation"][t].numpy().tobytes() == obs.tobytes(), t
        assert data["next", "reward"][t].item() == np.float32(reward), t
        assert data["next", "terminated"][t].item() == terminated, t
        assert data["next", "truncated"][t].item() == truncated, t
        if terminated or truncated:
            obs, _ = env.reset()


def load_example(name: str):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_skrl_batched_worlds_restart_within_the_step_as_single_envs_do():
    """skrl never resets a vector env after its first reset: the example's SameStepResets
    restarts each world in the step its episode ends. Through skrl's wrapper, world k is
    ``gym.make`` seeded with skrl's seed + k: the same first observation, then each step's
    reward and flags, and the next episode's first observation on the step that ended."""
    pytest.importorskip("skrl")
    import torch
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.utils import set_seed

    example = load_example("skrl_ppo")
    set_seed(3)  # skrl's wrapper resets with this seed once
    log = example.SameStepResets(batched_env(autoreset_mode="disabled"))
    env = wrap_env(log, wrapper="gymnasium", verbose=False)
    assert env.num_envs == WORLDS
    singles = [single_env() for _ in range(WORLDS)]
    obs, _ = env.reset()
    for k, single in enumerate(singles):
        assert obs[k].numpy().tobytes() == single.reset(seed=3 + k)[0].tobytes()
    gen, ends = torch.Generator().manual_seed(0), 0
    for t in range(100):
        action = 2 * torch.rand((WORLDS, 1), generator=gen) - 1
        obs, reward, terminated, truncated, _ = env.step(action)
        for k, single in enumerate(singles):
            o, r, te, tr, _ = single.step(action[k].numpy())
            assert (reward[k].item(), terminated[k].item(), truncated[k].item()) == (
                np.float32(r),
                te,
                tr,
            ), (t, k)
            if te or tr:
                o, _ = single.reset()
                ends += 1
            assert obs[k].numpy().tobytes() == o.tobytes(), (t, k)
    assert ends >= 2 * WORLDS
    assert len(log.rewards) == 100 and log.rewards[0].shape == (WORLDS,)
    env.close()
