"""Gymnasium's checks on the batched env (wipcart.envs.vector), and its DISABLED autoreset.

Gymnasium 1.x has no checker for a ``VectorEnv``: ``check_env`` refuses one, and the
functions it calls assume one env (a scalar ``terminated``, the env's own ``_np_random``,
which ``SyncVectorEnv`` does not set either). What it does offer runs here on the batched
env: its space checks on the single spaces and ``batch_space`` for the batched ones,
``make_vec``'s autoreset-metadata warnings, the passive checker's ``check_obs`` world by
world, ``check_returned_data_not_reused`` (one world) and its ``data_shares_objects`` over
worlds, ``data_equivalence`` for seeding determinism across two envs of one seed, and the
vector wrappers that check ``autoreset_mode``.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import (
    check_env,
    check_reset_options,
    check_reset_return_type,
    check_returned_data_not_reused,
    check_space_limit,
    data_equivalence,
)
from gymnasium.utils.passive_env_checker import (
    check_action_space,
    check_obs,
    check_observation_space,
    data_shares_objects,
)
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space, iterate

import wipcart  # noqa: F401 - registers the env ids
from wipcart.envs.vector import WipCartVectorEnv

from .test_vector_env import Policy, assert_same

ENV_ID = "wipcart/PushCartBump-v2"


def make(num_envs=3, **kwargs):
    return gym.make_vec(
        ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )


def test_check_env_refuses_a_vector_env_and_its_spaces_pass_gymnasiums_space_checks():
    env = make()
    with pytest.raises(TypeError, match=r"must inherit from the gymnasium\.Env class"):
        check_env(env)  # why the checks below are Gymnasium's parts, not check_env itself
    check_action_space(env.single_action_space)
    check_observation_space(env.single_observation_space)
    check_space_limit(env.single_action_space, "action")
    check_space_limit(env.single_observation_space, "observation")
    assert env.observation_space == batch_space(env.single_observation_space, 3)
    assert env.action_space == batch_space(env.single_action_space, 3)
    check_reset_options(env)
    check_reset_return_type(env)


@pytest.mark.parametrize(
    "mode", [None, "next_step", AutoresetMode.NEXT_STEP, "disabled", "Disabled"]
)
def test_make_vec_finds_its_autoreset_mode_and_warns_of_nothing(mode):
    kwargs = {} if mode is None else {"autoreset_mode": mode}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # make_vec warns of a missing or malformed mode
        env = make(**kwargs)
    expected = AutoresetMode.DISABLED if "isabled" in str(mode) else AutoresetMode.NEXT_STEP
    assert env.metadata["autoreset_mode"] is env.autoreset_mode is expected
    # Gymnasium's vector observation wrappers check the mode: all accept NEXT_STEP and
    # DISABLED, the stateful ones (NormalizeObservation) NEXT_STEP only.
    wrapped = gym.wrappers.vector.FlattenObservation(env)
    if expected is AutoresetMode.NEXT_STEP:
        wrapped = gym.wrappers.vector.NormalizeObservation(wrapped)
    obs, _ = wrapped.reset(seed=0)
    assert obs.shape == (3, 9) and obs.dtype == np.float32


def check_step(env, out):
    """A step's data in Gymnasium's vector layout, each world's observation as the passive
    checker wants it."""
    obs, reward, terminated, truncated, info = out
    n = env.num_envs
    assert env.observation_space.contains(obs)
    for o in iterate(env.observation_space, obs):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # check_obs warns of a wrong type or dtype
            check_obs(o, env.single_observation_space, "step")
    assert reward.shape == terminated.shape == truncated.shape == (n,)
    assert np.issubdtype(reward.dtype, np.floating) and np.isfinite(reward).all()
    assert terminated.dtype == truncated.dtype == np.bool_
    check_info_layout(info, n)


def check_info_layout(info: dict, n: int) -> None:
    """Every key has a boolean ``_key`` mask over the worlds, and its array one row a world."""
    assert isinstance(info, dict)
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info[f"_{key}"]
        assert mask.dtype == np.bool_ and mask.shape == (n,), key
        if isinstance(value, dict):
            check_info_layout(value, n)
        else:
            assert len(value) == n, key


def test_reset_and_step_data_pass_the_passive_checks_across_autoresets():
    env = make(max_episode_steps=25)
    obs, info = env.reset(seed=4)
    for o in iterate(env.observation_space, obs):
        check_obs(o, env.single_observation_space, "reset")
    check_info_layout(info, 3)
    env.action_space.seed(4)
    ends = 0
    for _ in range(60):
        out = env.step(env.action_space.sample())
        check_step(env, out)
        ends += int(np.count_nonzero(out[2] | out[3]))
    assert ends >= 3  # the 25-step limit: each world ended, then autoreset


def test_returned_data_is_never_shared_between_calls():
    check_returned_data_not_reused(make(num_envs=1))  # Gymnasium's own, for one world
    env = make()
    env.action_space.seed(0)
    calls = [env.reset(seed=0)]
    calls += [env.step(env.action_space.sample())[::4] for _ in range(3)]
    calls.append(env.reset(seed=0))
    for i, (obs_1, info_1) in enumerate(calls):
        for obs_2, info_2 in calls[i + 1 :]:
            assert not data_shares_objects(obs_1, obs_2)
            assert not data_shares_objects(info_1, info_2)


def run(env, seed, steps=80):
    """Reset with ``seed``, then step under a noisy feedback: every output."""
    out = [env.reset(seed=seed)]
    policy = Policy(env, 0.5, seed)
    for _ in range(steps):
        out.append(env.step(policy(out[-1][0])))
    return out


def test_one_seed_gives_two_envs_the_same_data_and_a_reseed_repeats_it():
    first, second = make(max_episode_steps=30), make(max_episode_steps=30)
    a, b = run(first, 9), run(second, 9)
    assert data_equivalence(a, b, exact=True)  # through autoresets (the 30-step limit)
    again = first.reset(seed=9)
    assert data_equivalence(again, a[0], exact=True)
    other = first.reset(seed=10)
    assert not data_equivalence(other[0], a[0][0])
    # seed + k: world k of seed 9 is world k - 1 of seed 10.
    assert other[0][:2].tobytes() == a[0][0][1:].tobytes()


# ---------------------------------------------------------------- DISABLED autoreset
def test_disabled_autoreset_is_sync_vector_envs_with_the_callers_resets():
    """The caller resets the worlds that ended (as TorchRL does); the batched env then runs
    the same episodes as ``SyncVectorEnv`` in DISABLED mode, bit for bit."""
    n, limit = 3, 40
    sync = gym.make_vec(
        ENV_ID,
        num_envs=n,
        vectorization_mode="sync",
        max_episode_steps=limit,
        vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED},
    )
    batched = make(n, max_episode_steps=limit, autoreset_mode="disabled")
    first = batched.reset(seed=5)
    assert_same(sync.reset(seed=5), first, "reset")
    obs, policy, resets = first[0], Policy(batched, 0.5, 5), 0
    for t in range(130):
        action = policy(obs)
        expected, got = sync.step(action), batched.step(action)
        assert_same(expected, got, f"step {t}")
        obs, ended = got[0], got[2] | got[3]
        if ended.any():
            options = {"reset_mask": ended}
            expected, got = sync.reset(options=options), batched.reset(options=options)
            assert_same(expected[0], got[0], f"reset at {t}")
            obs, resets = got[0], resets + int(ended.sum())
    assert resets >= 2 * n  # the 40-step limit: each world reset at least twice


def test_disabled_autoreset_refuses_a_step_of_a_world_that_ended():
    env = make(2, max_episode_steps=2, autoreset_mode="disabled")
    env.reset(seed=0)
    zeros = np.zeros((2, 1), dtype=np.float32)
    env.step(zeros)
    *_, truncated, _ = env.step(zeros)
    assert truncated.all()
    with pytest.raises(gym.error.ResetNeeded, match=r"worlds \[0, 1\] ended on the last step"):
        env.step(zeros)
    env.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(gym.error.ResetNeeded, match=r"worlds \[1\] ended"):
        env.step(zeros)
    env.reset(options={"reset_mask": np.array([False, True])})
    env.step(zeros)  # both reset: steps again


@pytest.mark.parametrize("mode", ["same_step", AutoresetMode.SAME_STEP, "sometimes", 3])
def test_an_autoreset_mode_the_batch_lacks_is_refused(mode):
    with pytest.raises(ValueError, match=r"autoreset_mode must be AutoresetMode\.NEXT_STEP or"):
        WipCartVectorEnv(2, "pull_cart", version=2, autoreset_mode=mode)
