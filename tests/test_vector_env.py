"""The batched env (wipcart.envs.vector): world k of a batch is the single env, bit for bit.

Every comparison is exact to the bit (``tobytes``: the sign of a zero and a NaN count),
against ``gym.make_vec(..., vectorization_mode="sync")``, which steps one ``gym.make(id)``
per world with the same seeds and the same autoreset (NEXT_STEP), and against separate
``gym.make`` envs. The actions are a balancing state feedback plus uniform noise, so that
episodes see the reference move, the ramp, bumps and saturation, and end both ways.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import wipcart
from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import lqr_gains
from wipcart.core import observation as names
from wipcart.envs.vector import WipCartVectorEnv

V2_IDS = [i for i in wipcart.ENV_IDS if i.endswith("-v2")]
V1_IDS = [i for i in wipcart.ENV_IDS if i.endswith("-v1")]


def assert_same(a, b, path="value"):
    """``a`` and ``b`` equal bit for bit: the same types, keys, shapes, dtypes and bytes."""
    assert type(a) is type(b), (path, type(a), type(b))
    if isinstance(a, dict):
        assert a.keys() == b.keys(), (path, sorted(set(a) ^ set(b)))
        for key in a:
            assert_same(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape), (path, a.dtype, b.dtype, a.shape, b.shape)
        if a.dtype == object:
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                assert_same(x, y, f"{path}[{i}]")
        else:
            assert a.tobytes() == b.tobytes(), (path, a, b)
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert np.array(a).tobytes() == np.array(b).tobytes(), (path, a, b)
    else:
        assert a == b, (path, a, b)


class Policy:
    """A balancing LQR on the nominal model (normalised torque) plus uniform noise."""

    def __init__(self, env, noise: float, seed: int) -> None:
        params = env.unwrapped.worlds[0].nominal_params
        self.gains = lqr_gains(LinearModel.from_params(params)) / params["torque_limit_nm"]
        self.noise = noise
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        o = obs.astype(float)
        state = np.stack(
            (
                o[:, names.PITCH],
                o[:, names.WHEEL_ANGLE] - o[:, names.REF_WHEEL_ANGLE],
                o[:, names.PITCH_RATE],
                o[:, names.WHEEL_RATE] - o[:, names.REF_WHEEL_RATE],
            ),
            axis=1,
        )
        u = state @ self.gains + self.rng.uniform(-self.noise, self.noise, len(o))
        return u[:, None].astype(np.float32)


def compare_with_sync(env_id, *, num_envs=3, steps=200, seed=7, noise=0.4, threads=1, **kwargs):
    """Step the batched env and SyncVectorEnv side by side; return the batched env's infos."""
    sync = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync", **kwargs)
    batched = gym.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        num_threads=threads,
        **kwargs,
    )
    assert isinstance(batched, WipCartVectorEnv)
    first_sync, first_batched = sync.reset(seed=seed), batched.reset(seed=seed)
    assert_same(first_sync, first_batched, "reset")
    policy = Policy(batched, noise, seed)
    obs, infos = first_batched[0], [first_batched[1]]
    for t in range(steps):
        action = policy(obs)
        expected = sync.step(action)
        got = batched.step(action)
        assert_same(expected, got, f"step {t}")
        obs = got[0]
        infos.append(got[4])
    sync.close()
    batched.close()
    return infos


def seen(infos, key: str) -> int:
    """How many (world, step) entries of ``infos`` flag safety event ``key``."""
    return sum(int(i["safety"][key].sum()) for i in infos if "safety" in i)


@pytest.mark.parametrize("env_id", V2_IDS + V1_IDS)
def test_every_world_is_the_single_env_bit_for_bit_across_autoresets(env_id):
    # 70-step time limits and the noisy feedback end episodes both ways: the worlds
    # autoreset at different steps.
    infos = compare_with_sync(env_id, steps=220, max_episode_steps=70, noise=0.8)
    assert seen(infos, "torque_saturation") > 0
    assert sum("params" in i for i in infos) >= 4  # reset infos merged on several steps


@pytest.mark.parametrize("env_id", ["wipcart/PushCartRamp-v2", "wipcart/PushCartBump-v2"])
def test_whole_episodes_up_the_ramp_and_through_bumps_are_the_single_envs(env_id):
    infos = compare_with_sync(env_id, num_envs=2, steps=1650, noise=0.2, seed=3)
    slopes = np.concatenate([i["slope_rad"] for i in infos[1:]])
    if env_id == "wipcart/PushCartRamp-v2":
        assert slopes.max() > 0.17  # up the 10 deg ramp, past its rounded foot
    else:
        assert seen(infos, "bump_onset") > 0
    assert sum(int(i["_params"].sum()) for i in infos if "params" in i) >= 4  # truncations


def world_info(infos: dict, w: int) -> dict:
    """World ``w``'s info out of a vector info: the keys its mask marks."""
    out = {}
    for key, value in infos.items():
        if key.startswith("_") or not infos[f"_{key}"][w]:
            continue
        if isinstance(value, dict):
            out[key] = world_info(value, w)
        elif isinstance(value, np.ndarray) and value.dtype == object:
            out[key] = value[w]
        else:
            out[key] = value[w].tolist() if value.ndim == 1 else value[w]
    return out


def plain(info: dict) -> dict:
    """A single env's info with its scalars as Python's (as ``tolist`` gives them back)."""
    return {
        k: plain(v) if isinstance(v, dict) else v.tolist() if isinstance(v, np.generic) else v
        for k, v in info.items()
    }


def test_world_k_is_gym_make_reset_with_seed_plus_k():
    env_id, seed, n = "wipcart/PullCart-v2", 11, 3
    batched = gym.make_vec(env_id, num_envs=n, max_episode_steps=60)
    singles = [gym.make(env_id, max_episode_steps=60) for _ in range(n)]
    obs, infos = batched.reset(seed=seed)
    for k, env in enumerate(singles):
        o, info = env.reset(seed=seed + k)
        assert obs[k].tobytes() == o.tobytes()
        assert_same(plain(info), world_info(infos, k), f"reset of world {k}")
    policy, ended, resets = Policy(batched, 0.5, seed), [False] * n, 0
    for t in range(150):
        action = policy(obs)
        obs, reward, terminated, truncated, infos = batched.step(action)
        for k, env in enumerate(singles):
            if ended[k]:  # NEXT_STEP: the world resets instead of stepping
                o, info = env.reset()
                r, te, tr = 0.0, False, False
                resets += 1
            else:
                o, r, te, tr, info = env.step(action[k])
            assert obs[k].tobytes() == o.tobytes(), (t, k)
            assert (reward[k], terminated[k], truncated[k]) == (r, te, tr), (t, k)
            assert_same(plain(info), world_info(infos, k), f"step {t}, world {k}")
            ended[k] = te or tr
    assert resets >= n  # every world autoreset at least once (the 60-step limit)


def test_two_threads_step_the_same_worlds_as_one():
    compare_with_sync("wipcart/PushCartRamp-v2", num_envs=4, steps=150, threads=2)


NOISE = {"sensor_noise_std": {"pitch_rad": 0.01}, "sensor_bias_std": {"wheel_rate_radps": 0.1}}


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("wipcart/PushCartRamp-v2", NOISE),
        # -v1 draws the noise from the generator that draws the next episode's cart
        ("wipcart/PushCartRamp-v1", NOISE),
        (
            "wipcart/PushCartRamp-v2",
            {"sensing_range": {"sensor_noise_scale": (0.5, 2.0), "action_delay_steps": (0, 3)}},
        ),
        (
            "wipcart/PushCartRamp-v2",
            {"sensor_noise_scale": 0.0, "action_delay_steps": 0, "reset_noise_scale": 0.05},
        ),
        # an action delayed past the episode's end never acts
        ("wipcart/PushCartRamp-v2", {"action_delay_steps": 2000}),
    ],
    ids=["noise-and-bias", "v1-noise-and-bias", "drawn-sensing", "true-state", "endless-delay"],
)
def test_sensing_noise_and_delays_are_the_single_envs(env_id, kwargs):
    compare_with_sync(env_id, steps=160, max_episode_steps=50, **kwargs)


def test_the_ood_ramp_runs_each_world_on_its_own_model():
    batched = gym.make_vec("wipcart/PushCartRamp-v2", num_envs=2, split="ood")
    _, info = batched.reset(seed=7)
    assert not batched.unwrapped.physics.shared
    slopes_deg = info["params"]["ramp_slope_deg"]
    assert slopes_deg[0] != slopes_deg[1] and ((11 <= slopes_deg) & (slopes_deg <= 13)).all()
    batched.close()
    infos = compare_with_sync(
        "wipcart/PushCartRamp-v2", num_envs=2, steps=520, split="ood", seed=7, noise=0.1
    )
    assert np.concatenate([i["slope_rad"] for i in infos[1:]]).max() > 0.0  # onto the ramp


def test_a_reset_into_another_model_moves_the_batch_onto_its_worlds_models():
    env_id, n = "wipcart/PullCart-v2", 2
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")
    batched = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    first = batched.reset(seed=4)
    assert_same(sync.reset(seed=4), first)
    policy, obs = Policy(batched, 0.3, 4), first[0]
    for t in range(120):
        if t == 40:
            assert batched.unwrapped.physics.shared
            options = {"params": {"body_mass_kg": 33.0}}
            expected, (obs, info) = sync.reset(options=options), batched.reset(options=options)
            assert_same(expected, (obs, info))
            assert not batched.unwrapped.physics.shared
        action = policy(obs)
        expected, got = sync.step(action), batched.step(action)
        assert_same(expected, got, f"step {t}")
        obs = got[0]


def assert_same_model(got: mujoco.MjModel, expected: mujoco.MjModel) -> None:
    for name in dir(expected):
        value = getattr(expected, name)
        if isinstance(value, np.ndarray) and not name.startswith("_"):
            assert np.array_equal(getattr(got, name), value), name
    for struct in ("opt", "stat"):
        for field in dir(getattr(expected, struct)):
            value = getattr(getattr(expected, struct), field)
            if not field.startswith("_") and not callable(value):
                assert np.array_equal(getattr(getattr(got, struct), field), value), field


@pytest.mark.parametrize("split", ["train", "ood"])
def test_each_world_steps_on_the_model_its_single_env_would_step(split):
    env = WipCartVectorEnv(3, "push_cart_ramp", version=2, split=split)
    for seed in (0, 1):
        env.reset(seed=seed)
        for w, world in enumerate(env.worlds):
            assert_same_model(env.physics.model(w), world.physics.model)
    carts = {world.physics.params["cart_mass_kg"] for world in env.worlds}
    assert len(carts) == 3  # per-world carts, not one shared


def test_a_blow_up_reports_in_its_world_only_and_that_world_autoresets(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where MuJoCo would write its warning log
    env_id, mask = "wipcart/ObserverTest-v1", np.array([True, False])
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync")
    batched = gym.make_vec(env_id, num_envs=2)
    # World 0's known force is refused by MuJoCo (over 1e10 N) when it steps on at 2 s.
    options = {"params": {"test_force_n": 1e13}, "reset_mask": mask}
    for env in (sync, batched):
        env.reset(seed=0)
    expected, got = sync.reset(options=dict(options)), batched.reset(options=dict(options))
    assert_same(expected, got)
    errors = []
    for t in range(230):
        action = np.zeros((2, 1), dtype=np.float32)
        expected, got = sync.step(action), batched.step(action)
        assert_same(expected, got, f"step {t}")
        errors.append(got[4]["physics_error"])
        if got[4]["physics_error"].any():
            assert np.isnan(got[4]["tau_d"][0]).all() and np.isfinite(got[4]["tau_d"][1]).all()
    assert np.array(errors).sum(axis=0).tolist() == [1, 0]
    assert list(tmp_path.iterdir()) == []


def test_blow_ups_on_the_first_step_of_every_episode_are_the_single_envs():
    infos = compare_with_sync(
        "wipcart/PushCartRamp-v1", num_envs=2, steps=12, params={"grip_stiffness_npm": 1e9}
    )
    assert seen(infos, "physics_error") == 12  # a blow-up, a reset, a blow-up ...


def test_reset_mask_resets_those_worlds_only():
    env = WipCartVectorEnv(3, "pull_cart", version=2)
    obs, _ = env.reset(seed=1)
    env.step(np.zeros((3, 1), dtype=np.float32))
    mask = np.array([False, True, False])
    again, infos = env.reset(seed=[None, 1 + 1, None], options={"reset_mask": mask})
    assert again[1].tobytes() == obs[1].tobytes()  # reset with its first seed again
    assert not np.array_equal(again[0], obs[0])  # stepped once, not reset
    assert infos["_params"].tolist() == [False, True, False]


def test_episode_statistics_wrapper_counts_the_same_episodes():
    def run(mode):
        env = gym.make_vec(
            "wipcart/RampTraverse-v2",
            num_envs=2,
            vectorization_mode=mode,
            max_episode_steps=30,
        )
        env = gym.wrappers.vector.RecordEpisodeStatistics(env)
        env.reset(seed=2)
        returns = []
        for _ in range(65):
            *_, info = env.step(np.full((2, 1), 0.1, dtype=np.float32))
            if "episode" in info:
                returns.append(info["episode"]["r"][info["_episode"]].tolist())
        return returns

    batched = run("vector_entry_point")
    assert batched == run("sync") and len(batched) >= 2


def test_spaces_metadata_and_threads():
    env = gym.make_vec("wipcart/PushCartBump-v2", num_envs=4, num_threads=2)
    assert isinstance(env, WipCartVectorEnv)  # a vector entry point is make_vec's default
    assert env.observation_space.shape == (4, 9) and env.action_space.shape == (4, 1)
    assert env.single_observation_space == gym.make("wipcart/PushCartBump-v2").observation_space
    assert env.metadata["autoreset_mode"] is gym.vector.AutoresetMode.NEXT_STEP
    assert env.num_threads == 2 and env.max_episode_steps == 1600
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.action_space.seed(0)
    obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    assert (reward.dtype, terminated.dtype, truncated.dtype) == (np.float64, bool, bool)


def test_render_draws_each_worlds_scene_as_its_single_env_does():
    kwargs = {"render_mode": "rgb_array", "render_width": 64, "render_height": 48}
    sync = gym.make_vec("wipcart/PushCartRamp-v2", 2, vectorization_mode="sync", **kwargs)
    batched = gym.make_vec("wipcart/PushCartRamp-v2", 2, **kwargs)
    for env in (sync, batched):
        env.reset(seed=5)
        for _ in range(30):
            env.step(np.full((2, 1), 0.2, dtype=np.float32))
    expected, got = sync.render(), batched.render()
    assert len(got) == 2 and got[0].shape == (48, 64, 3)
    for a, b in zip(expected, got, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_envs": 0}, "num_envs must be a whole number >= 1"),
        ({"num_envs": 2, "num_threads": 1.5}, "num_threads must be a whole number >= 1"),
        ({"num_envs": 2, "max_episode_steps": 0}, "max_episode_steps must be a whole number"),
    ],
)
def test_bad_counts_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        WipCartVectorEnv(scenario="pull_cart", **kwargs)


def test_an_unknown_argument_is_refused_naming_the_valid_ones():
    with pytest.raises(TypeError, match="unexpected keyword argument 'nope'; valid ones are"):
        WipCartVectorEnv(2, "pull_cart", nope=1)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.array([["a"], ["b"]]), r"actions must be a number array of shape \(2, 1\)"),
        (np.zeros((2, 2)), r"actions must have shape \(2, 1\) or \(2,\)"),
        (np.array([[0.0], [np.nan]]), r"the actions of worlds \[1\] are not finite"),
    ],
)
def test_bad_actions_are_refused_before_any_world_steps(action, message):
    env = WipCartVectorEnv(2, "pull_cart", version=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    assert (env._k == 0).all()


def test_a_step_before_the_first_reset_is_refused():
    env = WipCartVectorEnv(2, "pull_cart", version=2)
    with pytest.raises(gym.error.ResetNeeded, match="before calling reset"):
        env.step(np.zeros((2, 1)))


def test_bad_seeds_and_reset_masks_are_refused():
    env = WipCartVectorEnv(2, "pull_cart", version=2)
    with pytest.raises(ValueError, match="a list of 2 seeds"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(TypeError, match="reset_mask'] must be a NumPy array of dtype bool"):
        env.reset(options={"reset_mask": [True, False]})
    with pytest.raises(ValueError, match=r"must have shape \(2,\) and at least one True"):
        env.reset(options={"reset_mask": np.zeros(2, dtype=bool)})


def test_a_model_of_another_layout_cannot_join_the_batch():
    env = WipCartVectorEnv(2, "ramp_traverse", version=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="one layout; ramp_slope_deg pinned to 0 removes"):
        env.reset(options={"params": {"ramp_slope_deg": 0.0}})


def test_the_throughput_feedback_over_worlds_is_the_benchs_per_world_action():
    from wipcart.experiments.throughput import bench, vector

    env = WipCartVectorEnv(4, "push_cart_bump", version=2)
    obs, _ = env.reset(seed=0)
    obs = obs + np.linspace(-0.3, 0.3, 9, dtype=np.float32)  # off the rest state
    f1, f2, f3, f4 = bench._feedback_gains(env.worlds[0].nominal_params)
    for row, got in zip(obs, vector.feedback(env.worlds[0].nominal_params)(obs), strict=True):
        o = row.tolist()
        expected = np.float32(
            f1 * o[names.PITCH]
            + f2 * (o[names.WHEEL_ANGLE] - o[names.REF_WHEEL_ANGLE])
            + f3 * o[names.PITCH_RATE]
            + f4 * (o[names.WHEEL_RATE] - o[names.REF_WHEEL_RATE])
        )
        assert got.tobytes() == expected.tobytes()


def test_the_throughput_comparison_runs_every_loop_on_the_same_episodes():
    from wipcart.experiments.throughput import vector

    report = vector.measure("wipcart/PushCartBump-v2", num_envs=2, steps=40, rounds=2)
    rates = report["world_steps_per_s"]
    assert set(vector.LOOPS) <= set(rates) and all(r > 0 for r in rates.values())
    assert report["steps_per_world"] == 40
    assert report["batched_1_to_bare"] == round(rates["batched_1"] / rates["bare"], 3)


def test_the_sb3_adapter_steps_as_dummy_vec_env_on_the_same_worlds():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from wipcart.agents.vec_env import BatchedVecEnv

    env_id, n = "wipcart/PushCartBump-v2", 3
    dummy = DummyVecEnv([lambda: gym.make(env_id, max_episode_steps=40) for _ in range(n)])
    adapted = BatchedVecEnv(gym.make_vec(env_id, num_envs=n, max_episode_steps=40), ["cost"])
    for venv in (dummy, adapted):
        venv.seed(9)
    obs_d, obs_a = dummy.reset(), adapted.reset()
    assert obs_d.tobytes() == obs_a.tobytes()
    rng, ended = np.random.default_rng(9), 0
    for t in range(130):
        action = rng.uniform(-1.2, 1.2, (n, 1)).astype(np.float32)
        (obs_d, rew_d, done_d, info_d), (obs_a, rew_a, done_a, info_a) = (
            dummy.step(action),
            adapted.step(action),
        )
        assert obs_d.tobytes() == obs_a.tobytes(), t
        assert rew_d.tobytes() == rew_a.tobytes() and (done_d == done_a).all(), t
        for d, a in zip(info_d, info_a, strict=True):
            assert a["TimeLimit.truncated"] == d["TimeLimit.truncated"]
            assert a["cost"] == d["cost"]
            if "terminal_observation" in d:
                assert d["terminal_observation"].tobytes() == a["terminal_observation"].tobytes()
                ended += 1
    assert ended >= n  # every world's episode ended at least once (falls, 40-step limits)


def test_sb3_ppo_trains_a_few_hundred_steps_on_the_batched_env():
    from stable_baselines3 import PPO

    from wipcart.agents.vec_env import BatchedVecEnv

    venv = BatchedVecEnv(gym.make_vec("wipcart/RampTraverse-v2", num_envs=4))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps == 512
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (4, 1)


def test_the_sb3_adapter_refuses_another_vector_env():
    from wipcart.agents.vec_env import BatchedVecEnv

    sync = gym.make_vec("wipcart/PullCart-v2", num_envs=2, vectorization_mode="sync")
    with pytest.raises(ValueError, match="BatchedVecEnv needs wipcart's batched env"):
        BatchedVecEnv(sync)


def test_each_world_carries_its_ids_spec_as_gym_make_gives_it():
    """make_vec sets the batched env's spec once it is built; its worlds get the id's, so that
    a controller that looks its robot up by id (the tuned row) is built for the right one."""
    from wipcart.baselines import make

    env = gym.make_vec("wipcart/PullCart-v2", num_envs=2)
    assert env.spec.id == "wipcart/PullCart-v2"
    assert [w.spec.id for w in env.unwrapped.worlds] == ["wipcart/PullCart-v2"] * 2
    single = gym.make("wipcart/PullCart-v2")
    for world in env.unwrapped.worlds:
        tuned = make("lqr_dob_ff_tuned", world)
        assert tuned.gains.tobytes() == make("lqr_dob_ff_tuned", single).gains.tobytes()
    assert WipCartVectorEnv(2, "pull_cart", version=2).spec is None
