"""The env contract: checkers, spaces, info, seeding, randomisation and pinning."""

from __future__ import annotations

import itertools
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import wipcart
from wipcart.baselines import make
from wipcart.core import observation as O
from wipcart.core.observation import OBSERVATION_NAMES
from wipcart.envs import params as P
from wipcart.envs.disturbances import START_DECIMALS
from wipcart.envs.env import WipCartEnv
from wipcart.envs.scenarios import SCENARIOS
from wipcart.envs.task import COST_EVENTS, FAILURE_EVENTS, REWARD_TERMS, SAFETY_EVENTS, Task

from .conftest import run_episode


@pytest.mark.parametrize("env_id", wipcart.ENV_IDS)
def test_checkers_pass_without_warnings(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(env_id, render_mode="rgb_array").unwrapped, skip_render_check=False)
        sb3_check_env(gym.make(env_id).unwrapped, warn=True)
    messages = [str(w.message) for w in caught]
    if env_id.endswith("-v1"):
        # Gymnasium's own word for an id with a newer version, once per make; nothing else.
        assert all("out of date" in m and "`v2`" in m for m in messages) and len(messages) == 2
    else:
        assert messages == []


def test_both_make_forms_work_and_register_time_limits():
    env = gym.make("wipcart:wipcart/PushCartRamp-v1")
    assert env.spec.max_episode_steps == 1600
    for scenario, version in itertools.product(SCENARIOS.values(), (1, 2)):
        spec = gym.spec(scenario.env_id(version))
        period_s = P.PARAM_SPECS["control_period_s"].default
        assert spec.max_episode_steps == round(scenario.episode_s / period_s)
        assert spec.kwargs == {"scenario": scenario.name, "version": version}


def test_spaces_and_names_derive_from_the_model():
    env = gym.make("wipcart/PushCartRamp-v1", params={"torque_limit_nm": 25.0})
    base = env.unwrapped
    assert base.observation_names == OBSERVATION_NAMES
    assert env.observation_space.shape == (len(OBSERVATION_NAMES),)
    assert env.observation_space.dtype == np.float32
    assert env.action_space.dtype == np.float32
    assert base.physics.torque_limit_nm == 25.0  # the actuator ctrlrange in the model
    assert base.dt == pytest.approx(base.physics.model.opt.timestep * base.physics.n_substeps)
    _obs, info = env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
    assert info["torque_nm"] == pytest.approx(25.0)


@pytest.mark.parametrize(
    ("index", "name"),
    [
        (O.PITCH, "pitch_rad"),
        (O.WHEEL_ANGLE, "wheel_angle_rad"),
        (O.PITCH_RATE, "pitch_rate_radps"),
        (O.WHEEL_RATE, "wheel_rate_radps"),
        (O.REF_WHEEL_ANGLE, "ref_wheel_angle_rad"),
        (O.REF_WHEEL_RATE, "ref_wheel_rate_radps"),
        (O.REF_WHEEL_ACCEL, "ref_wheel_accel_radps2"),
    ],
)
def test_each_observation_index_constant_points_at_its_name(index, name):
    assert OBSERVATION_NAMES[index] == name


def test_info_contract():
    env = gym.make("wipcart/PushCartBump-v1")
    _, reset_info = env.reset(seed=3)
    assert reset_info["bump_schedule"], "PushCartBump must schedule bumps"
    assert set(reset_info["params"]) == set(P.PARAM_SPECS)  # at reset only: steps stay lean
    _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    for key in ("x", "x_ref", "tracking_error", "tau_d", "safety", "grip_force_n", "cost"):
        assert key in info
    assert "params" not in info and "bump_schedule" not in info
    # The reset info has every key a step's has, each as on a step without any event.
    assert set(info) <= set(reset_info)
    assert reset_info["cost"] == 0.0 and not any(reset_info["safety"].values())
    assert info["tau_d"].shape == (2,)
    # x is the rolled distance r_w (psi + phi) of MuJoCo's joints, not a copy of the readings.
    physics = env.unwrapped.physics
    model, qpos = physics.model, physics.data.qpos
    pitch, wheel = (qpos[model.joint(n).qposadr[0]] for n in ("pitch", "wheel"))
    assert info["x"] == pytest.approx(physics.wheel_radius_m * (pitch + wheel), rel=1e-12)
    assert info["tracking_error"] == pytest.approx(info["x_ref"] - info["x"], abs=1e-6)
    assert tuple(info["safety"]) == SAFETY_EVENTS
    manual = WipCartEnv.__doc__
    assert all(f"``{key}``" in manual for key in SAFETY_EVENTS)  # the manual lists every event


def test_same_seed_gives_bitwise_identical_trajectory():
    env = gym.make("wipcart/PushCartRamp-v1")
    recorded, _, actions = run_episode(env, make("lqr", env), seed=123, steps=1000)
    assert len(actions) == 1000
    for _ in range(2):
        replay = gym.make("wipcart/PushCartRamp-v1")
        obs, _ = replay.reset(seed=123)
        seq = [obs]
        for a in actions:
            obs, *_ = replay.step(a)
            seq.append(obs)
        assert np.array_equal(np.array(seq), recorded)
    _, other = env.reset(seed=124)
    assert other["params"]["cart_mass_kg"] != env.reset(seed=123)[1]["params"]["cart_mass_kg"]


@pytest.mark.parametrize("split", ["train", "test", "ood"])
def test_seeds_sample_cart_inside_the_split(split):
    env = gym.make("wipcart/PushCartRamp-v1")
    ranges = P.split_ranges(split)
    masses = set()
    for seed in range(20):
        _, info = env.reset(seed=seed, options={"split": split})
        p = info["params"]
        masses.add(p["cart_mass_kg"])
        for key in (
            "cart_mass_kg",
            "cart_static_friction_n",
            "cart_kinetic_friction_n",
            "cart_viscous_nspm",
        ):
            lo, hi = ranges[key]
            assert lo <= p[key] <= hi, (key, p[key], lo, hi)
        assert p["cart_kinetic_friction_n"] <= p["cart_static_friction_n"]
        if split == "ood":
            assert ranges["ramp_slope_deg"][0] <= p["ramp_slope_deg"] <= ranges["ramp_slope_deg"][1]
        else:
            assert p["ramp_slope_deg"] == 10.0
    assert len(masses) == 20


def test_pinned_params_are_honoured_and_do_not_shift_other_draws():
    env = gym.make("wipcart/PushCartRamp-v1")
    _, free = env.reset(seed=5)
    _, pinned = env.reset(seed=5, options={"params": {"cart_mass_kg": 21.5}})
    assert pinned["params"]["cart_mass_kg"] == 21.5
    assert env.unwrapped.physics.model.body("cart").mass[0] == pytest.approx(21.5 * 0.96)
    assert pinned["params"]["cart_viscous_nspm"] == free["params"]["cart_viscous_nspm"]


def test_randomize_false_keeps_nominal_values():
    env = gym.make("wipcart/PushCartRamp-v1", randomize=False)
    _, info = env.reset(seed=11)
    assert info["params"]["cart_mass_kg"] == P.PARAM_SPECS["cart_mass_kg"].default


def test_sensor_noise_bias_and_action_delay():
    clean = gym.make("wipcart/ObserverTest-v1", randomize=False)
    noisy = gym.make(
        "wipcart/ObserverTest-v1",
        randomize=False,
        sensor_noise_std={"pitch_rad": 0.01},
        sensor_bias_std={"wheel_angle_rad": 0.1},
    )
    # The same actions on the same episode: the physics is the same, so the difference of
    # the observations is the sensors' alone.
    diffs = {}
    for seed in (0, 1):
        rows = [np.subtract(noisy.reset(seed=seed)[0], clean.reset(seed=seed)[0])]
        for _ in range(150):
            a = np.array([0.02], dtype=np.float32)
            rows.append(np.subtract(noisy.step(a)[0], clean.step(a)[0]))
        diffs[seed] = np.array(rows, dtype=float)
    for d in diffs.values():
        assert np.std(d[:, 0]) == pytest.approx(0.01, rel=0.2)  # white noise on the pitch
        assert np.ptp(d[:, 1]) < 1e-5 and abs(d[0, 1]) > 1e-3  # one bias per episode
        assert not d[:, 2:4].any()  # rates unperturbed
    assert abs(diffs[0][0, 1] - diffs[1][0, 1]) > 1e-3  # drawn anew for each episode

    delayed = gym.make("wipcart/ObserverTest-v1", randomize=False, action_delay_steps=3)
    delayed.reset(seed=0)
    torques = [delayed.step(np.array([0.5], dtype=np.float32))[4]["torque_nm"] for _ in range(4)]
    assert torques == [0.0, 0.0, 0.0, pytest.approx(15.0)]
    delayed.reset(seed=0)  # a new episode starts with the delay's zeros again, in order after
    actions = [0.1, 0.2, 0.3, 0.4, 0.5]
    torques = [delayed.step(np.array([a], dtype=np.float32))[4]["torque_nm"] for a in actions]
    assert torques == [0.0, 0.0, 0.0, pytest.approx(3.0), pytest.approx(6.0)]
    # Longer than any episode: nothing ever acts, and the reset allocates no 1e12 zeros.
    never = gym.make("wipcart/ObserverTest-v1", randomize=False, action_delay_steps=10**12)
    never.reset(seed=0)
    assert all(never.step(np.ones(1, dtype=np.float32))[4]["torque_nm"] == 0 for _ in range(5))


def test_reset_noise_tilts_the_start_within_its_scale():
    env = gym.make("wipcart/ObserverTest-v1", randomize=False, reset_noise_scale=0.05)
    starts = []
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        psi0 = float(obs[O.PITCH])
        # The wheel's absolute angle starts at psi_0 (the wheel joint at rest), x at r_w psi_0.
        assert obs[O.WHEEL_ANGLE] == psi0 and obs[O.PITCH_RATE] == obs[O.WHEEL_RATE] == 0.0
        assert info["x"] == pytest.approx(info["params"]["wheel_radius_m"] * psi0)
        starts.append(psi0)
    assert max(np.abs(starts)) <= 0.05 and np.ptp(starts) > 0.05  # uniform in [-0.05, 0.05]
    still = gym.make("wipcart/ObserverTest-v1", randomize=False)
    assert not still.reset(seed=0)[0][:4].any() and not still.reset(seed=1)[0][:4].any()


def test_render_shows_the_scene():
    env = gym.make(
        "wipcart/PushCartRamp-v1", render_mode="rgb_array", render_width=160, render_height=90
    )
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (90, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # not a blank image
    env.close()


def test_a_missing_gl_backend_names_the_setting_to_change(monkeypatch):
    def no_context(*args, **kwargs):
        raise AttributeError("'NoneType' object has no attribute 'eglQueryString'")

    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setattr(mujoco, "Renderer", no_context)
    env = gym.make("wipcart/ObserverTest-v1", render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match=r"MUJOCO_GL='osmesa'.*needs MUJOCO_GL=egl"):
        env.render()
    env.close()


def test_reward_is_its_terms_and_staying_up_never_costs_more_than_it_earns():
    env = gym.make("wipcart/PushCartRamp-v1", randomize=False)
    controller = make("lqr_dob_ff_handforce", env)  # runs metres past the goal: large errors
    obs, _ = env.reset(seed=0)
    controller.reset()
    worst_error = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(controller(obs))
        terms = info["reward_terms"]
        assert tuple(terms) == REWARD_TERMS  # the documented names, in order
        # Each term is the manual's formula of the step's ground truth, at the default weights.
        e, a = info["tracking_error"], info["torque_nm"] / 30.0
        assert terms["healthy"] == 1.0
        assert terms["tracking"] == pytest.approx(-0.1 * min(e * e, 3.0**2), rel=1e-12)
        assert terms["effort"] == pytest.approx(-0.001 * a * a, rel=1e-12, abs=1e-15)
        assert terms["tilt"] == pytest.approx(-0.01 * info["pitch_rad"] ** 2, rel=1e-12)
        assert terms["failure"] == (-10.0 if terminated else 0.0)
        assert reward == pytest.approx(sum(terms.values()))
        worst_error = max(worst_error, abs(info["tracking_error"]))
        if terminated or truncated:
            break
        assert reward >= 0.0
    assert worst_error > 3.0


def test_bumps_start_on_the_step_their_time_names():
    env = gym.make("wipcart/PushCartBump-v1")
    _, info = env.reset(seed=2)
    bump = info["bump_schedule"][0]
    first = round(bump["start_s"] / env.unwrapped.dt)
    flags = []
    for _ in range(first + 3):
        _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
        flags.append((info["bump_active"], info["safety"]["bump_onset"]))
    assert flags[first - 1] == (False, False)
    assert flags[first] == (True, True)  # the step that starts at start_s
    assert flags[first + 1] == (True, False)
    # Start times are rounded to decimals: only a power-of-ten default period is their grid.
    assert 10.0**-START_DECIMALS == P.PARAM_SPECS["control_period_s"].default


def test_a_longer_control_period_keeps_the_scenario_length():
    env = gym.make("wipcart/ObserverTest-v1", params={"control_period_s": 0.02})
    assert env.unwrapped.dt == pytest.approx(0.02)
    _, infos, _ = run_episode(env, make("lqr", env), seed=0)
    assert len(infos) - 1 == 600  # 12 s at 20 ms, not the 1200 steps registered for 10 ms
    assert infos[-1]["time_s"] == pytest.approx(12.0)


def test_cost_flags_the_steps_with_a_safety_event_the_policy_caused():
    env = gym.make("wipcart/PushCartBump-v1")
    env.reset(seed=1)
    costs = []
    for _ in range(600):
        _, _, terminated, _, info = env.step(np.array([0.6], dtype=np.float32))  # falls
        costs.append(info["cost"])
        assert info["cost"] == float(any(info["safety"][e] for e in COST_EVENTS))
        if terminated:
            break
    assert costs[-1] == 1.0 and costs[0] == 0.0
    assert "bump_onset" not in COST_EVENTS


def test_a_new_cart_needs_no_recompilation_and_gives_the_fresh_models_trajectory():
    env = gym.make("wipcart/PushCartRamp-v1", render_mode="rgb_array", render_width=64)
    env.reset(seed=5)
    env.render()
    model, renderer = env.unwrapped.physics.model, env.unwrapped._renderer._renderer
    run_episode(env, make("lqr", env), seed=6, steps=200)  # other carts first
    after, _, _ = run_episode(env, make("lqr", env), seed=7, steps=300)
    assert env.unwrapped.physics.model is model  # written in place, not recompiled
    env.render()
    assert env.unwrapped._renderer._renderer is renderer  # the GL context is kept
    fresh_env = gym.make("wipcart/PushCartRamp-v1")
    fresh, _, _ = run_episode(fresh_env, make("lqr", fresh_env), seed=7, steps=300)
    assert np.array_equal(after, fresh)


def test_the_events_flags_are_those_of_the_failure_and_cost_events():
    """Task.events spells out which events end the episode and which cost (it runs every
    step): for every combination of events, the flags are those the event lists define."""
    task = Task(SCENARIOS["push_cart_bump"], fall_pitch_rad=0.7, tilt_margin_rad=0.35)
    task._bump_onsets = {3}
    for psi, action, clipped, k, cart_lost, physics_error in itertools.product(
        (0.0, 0.5, -0.5, 0.8, -0.8), (0.3, 1.0, -1.0), (False, True), (2, 3), *[(False, True)] * 2
    ):
        events, failed, costly = task.events(
            psi, action, clipped=clipped, k=k, cart_lost=cart_lost, physics_error=physics_error
        )
        assert tuple(events) == SAFETY_EVENTS
        assert events == {  # each event by its documented definition
            "fall": abs(psi) > 0.7,
            "tilt_margin": abs(psi) > 0.35,
            "torque_saturation": clipped or abs(action) >= 1.0,  # |a| = 1 saturates too
            "cart_lost": cart_lost,
            "bump_onset": k == 3,
            "physics_error": physics_error,
        }
        assert failed is any(events[e] for e in FAILURE_EVENTS)
        assert costly is any(events[e] for e in COST_EVENTS)
