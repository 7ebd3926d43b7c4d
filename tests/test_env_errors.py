"""Bad input gets a clear error; a physics blow-up ends the episode with a flag."""

from __future__ import annotations

import re
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from wipcart.envs import params as P
from wipcart.envs.disturbances import BumpConfig
from wipcart.envs.physics import BAD_STEP_WARNINGS
from wipcart.envs.scenarios import ENV_IDS, SCENARIOS, default_max_episode_steps


@pytest.fixture
def env():
    e = gym.make("wipcart/PushCartRamp-v1")
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("action", [np.zeros(2, dtype=np.float32), np.zeros((1, 1, 2))])
def test_wrong_action_shape(env, action):
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        env.unwrapped.step(action)


@pytest.mark.parametrize("action", ["0.5", np.array(["0.5"]), True, np.array([True]), None])
def test_an_action_that_is_not_a_number_is_refused(env, action):
    with pytest.raises(ValueError, match="must be a number array"):
        env.unwrapped.step(action)


@pytest.mark.parametrize("action", [[0.5], 0.5, np.float64(0.5), np.array([1], dtype=np.int64)])
def test_numeric_actions_of_any_container_are_the_same_torque(action):
    torques = []
    for a in (np.array([float(np.ravel(action)[0])], dtype=np.float32), action):
        e = gym.make("wipcart/PushCartRamp-v1")
        e.reset(seed=0)
        torques.append(e.unwrapped.step(a)[4]["torque_nm"])
    assert torques[0] == torques[1] != 0.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_rejected_before_the_physics(env, bad):
    before = env.unwrapped.physics.data.time
    with pytest.raises(ValueError, match="not finite"):
        env.unwrapped.step(np.array([bad], dtype=np.float32))
    assert env.unwrapped.physics.data.time == before


def test_out_of_range_action_is_clipped_and_counted(env):
    _, _, _, _, info = env.step(np.array([3.0], dtype=np.float32))
    assert info["torque_nm"] == pytest.approx(30.0)
    assert info["safety"]["torque_saturation"]


def test_unknown_constructor_kwarg_names_the_valid_ones():
    with pytest.raises(TypeError, match=r"valid ones are .*tracking_weight"):
        gym.make("wipcart/PushCartRamp-v1", cart_mass_kg=3.0)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"cart_mass_kg": -1.0}, "cart_mass_kg=-1.0 kg is impossible"),
        ({"body_mass_kg": 0.0}, "body_mass_kg=0.0 kg is impossible"),
        ({"ramp_slope_deg": 90.0}, "ramp_slope_deg=90.0 deg is impossible"),
        ({"cart_kinetic_friction_n": 50.0}, "must not exceed cart_static_friction_n"),
        ({"physics_timestep_s": 0.003}, "whole multiple"),
        ({"wheel_radius_m": float("nan")}, "must be finite"),
        ({"no_such_key": 1.0}, "unknown parameter"),
    ],
)
def test_impossible_parameters_are_rejected(override, message):
    with pytest.raises(ValueError, match=message):
        gym.make("wipcart/PushCartRamp-v1", params=override)


def test_impossible_pinned_parameter_at_reset(env):
    with pytest.raises(ValueError, match=r"ramp_slope_deg=95\.0 deg is impossible"):
        env.reset(seed=1, options={"params": {"ramp_slope_deg": 95.0}})
    with pytest.raises(ValueError, match="cannot be pinned per episode"):
        env.reset(seed=1, options={"params": {"control_period_s": 0.02}})


def test_unknown_split_option_and_scenario():
    e = gym.make("wipcart/PushCartRamp-v1")
    with pytest.raises(ValueError, match="unknown split 'val'"):
        e.reset(seed=0, options={"split": "val"})
    with pytest.raises(ValueError, match="unknown reset option"):
        e.reset(seed=0, options={"params": {}, "sigma": 1})
    with pytest.raises(ValueError, match="unknown split"):
        gym.make("wipcart/PushCartRamp-v1", split="val")
    with pytest.raises(ValueError, match="unknown scenario 'fly'"):
        gym.make("wipcart/PushCartRamp-v1", scenario="fly")


@pytest.mark.parametrize(
    ("env_id", "override"),
    [
        ("wipcart/PushCartRamp-v1", {"cart_mass_kg": 14.0}),
        ("wipcart/PullCart-v1", {"cart_kinetic_friction_n": 5.0}),  # drawn as a fraction
        ("wipcart/ObserverTest-v1", {"test_force_n": 30.0}),
    ],
)
def test_an_override_the_split_draws_over_is_refused_not_lost(env_id, override):
    (key,) = override
    with pytest.raises(ValueError, match=rf"params sets \['{key}'\], which split 'train'"):
        gym.make(env_id, params=override)
    nominal = gym.make(env_id, params=override, randomize=False)
    assert nominal.reset(seed=1)[1]["params"][key] == override[key]
    pinned = gym.make(env_id).reset(seed=1, options={"params": override})[1]["params"]
    assert pinned[key] == override[key]


def test_an_override_only_ood_draws_is_refused_on_ood_unless_pinned():
    env = gym.make("wipcart/PushCartRamp-v1", params={"ramp_slope_deg": 8.0})
    assert env.reset(seed=1)[1]["params"]["ramp_slope_deg"] == 8.0  # train keeps the slope
    with pytest.raises(ValueError, match="which split 'ood' draws anew at every reset"):
        env.reset(seed=1, options={"split": "ood"})
    pinned = {"split": "ood", "params": {"ramp_slope_deg": 8.0}}
    assert env.reset(seed=1, options=pinned)[1]["params"]["ramp_slope_deg"] == 8.0
    # Parameters no split draws are free overrides.
    free = gym.make("wipcart/PullCart-v1", params={"cart_stribeck_velocity_mps": 0.1})
    assert free.reset(seed=1)[1]["params"]["cart_stribeck_velocity_mps"] == 0.1


def test_bad_options_of_the_constructor():
    with pytest.raises(ValueError, match="unknown sensor"):
        gym.make("wipcart/ObserverTest-v1", sensor_noise_std={"cart_x": 0.1})
    with pytest.raises(ValueError, match=r"sensor_noise_std\['pitch_rad'\] must be a finite std"):
        gym.make("wipcart/ObserverTest-v1", sensor_noise_std={"pitch_rad": -0.1})
    with pytest.raises(ValueError, match=r"sensor_bias_std\['pitch_rad'\] must be a finite std"):
        gym.make("wipcart/ObserverTest-v1", sensor_bias_std={"pitch_rad": "0.1"})
    for one_for_all in (0.1, [0.1, 0.1, 0.1, 0.1]):
        with pytest.raises(ValueError, match="sensor_noise_std must map sensor names to stds"):
            gym.make("wipcart/ObserverTest-v1", sensor_noise_std=one_for_all)
    with pytest.raises(ValueError, match="tracking_weight must be a finite number >= 0"):
        gym.make("wipcart/ObserverTest-v1", tracking_weight=-1.0)
    with pytest.raises(ValueError, match="healthy_reward must be finite"):
        gym.make("wipcart/ObserverTest-v1", healthy_reward=float("nan"))
    with pytest.raises(ValueError, match="action_delay_steps"):
        gym.make("wipcart/ObserverTest-v1", action_delay_steps=-1)
    with pytest.raises(ValueError, match="reset_noise_scale must be a finite number >= 0"):
        gym.make("wipcart/ObserverTest-v1", reset_noise_scale=-0.01)
    with pytest.raises(ValueError, match="tilt_margin_rad <= fall_pitch_rad"):
        gym.make("wipcart/ObserverTest-v1", fall_pitch_rad=0.2)
    with pytest.raises(ValueError, match="render_mode"), pytest.warns(UserWarning):
        gym.make("wipcart/ObserverTest-v1", render_mode="depth_array")


@pytest.mark.parametrize("randomize", ["no", 0, None])
def test_randomize_must_be_a_bool(randomize):
    with pytest.raises(ValueError, match="randomize must be True or False"):
        gym.make("wipcart/ObserverTest-v1", randomize=randomize)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"action_delay_steps": True}, "action_delay_steps must be a whole number"),
        ({"sensor_noise_std": {"pitch_rad": True}}, r"sensor_noise_std\['pitch_rad'\] must"),
        ({"sensor_bias_std": {"pitch_rad": np.True_}}, r"sensor_bias_std\['pitch_rad'\] must"),
        ({"reset_noise_scale": True}, "reset_noise_scale must be a finite number >= 0"),
        ({"tracking_weight": True}, "tracking_weight must be a finite number >= 0"),
        ({"healthy_reward": True}, "healthy_reward must be finite"),
        ({"fall_pitch_rad": True}, "tilt_margin_rad <= fall_pitch_rad"),
        ({"params": {"grip_reach_m": True}}, "parameter grip_reach_m must be a number in m"),
    ],
)
def test_a_bool_is_no_number_for_a_numeric_setting(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("wipcart/ObserverTest-v1", **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        # float() would read "3" as 3.0; math.isfinite would raise a TypeError naming nothing.
        ({"params": {"grip_reach_m": "0.3"}}, "parameter grip_reach_m must be a number in m"),
        ({"params": 3}, "params must map parameter names to values"),
        ({"tracking_weight": "0.1"}, "tracking_weight must be a finite number >= 0, got '0.1'"),
        ({"tracking_cap_m": None}, "tracking_cap_m must be a finite number >= 0, got None"),
        ({"healthy_reward": "1"}, "healthy_reward must be finite"),
        ({"fall_pitch_rad": "0.5"}, "tilt_margin_rad <= fall_pitch_rad"),
        ({"action_delay_steps": [1]}, "action_delay_steps must be a whole number"),
        ({"action_delay_steps": float("nan")}, "action_delay_steps must be a whole number"),
    ],
)
def test_a_string_or_container_is_no_number_either(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        gym.make("wipcart/ObserverTest-v1", randomize=False, **kwargs)


def test_pinned_parameters_must_be_a_mapping_of_numbers(env):
    with pytest.raises(ValueError, match=r"options\['params'\] must map parameter names"):
        env.reset(seed=0, options={"params": [("cart_mass_kg", 3.0)]})
    with pytest.raises(ValueError, match="pinned parameter cart_mass_kg must be a number in kg"):
        env.reset(seed=0, options={"params": {"cart_mass_kg": "3"}})


def test_a_bool_is_no_number_for_a_pinned_parameter(env):
    with pytest.raises(ValueError, match="pinned parameter cart_mass_kg must be a number in kg"):
        env.reset(seed=0, options={"params": {"cart_mass_kg": True}})


def test_a_negative_healthy_reward_is_a_reward_design_not_an_error():
    env = gym.make("wipcart/ObserverTest-v1", healthy_reward=-1.0)
    env.reset(seed=0)
    assert env.step(np.zeros(1, dtype=np.float32))[4]["reward_terms"]["healthy"] == -1.0


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("rate_hz", -1.0, r"rate_hz must be finite and > 0 \(in Hz\)"),
        ("rate_hz", 0.0, r"rate_hz must be finite and > 0"),
        ("earliest_s", -1.0, r"earliest_s must be finite and >= 0 \(in s\)"),
        ("min_gap_s", -3, r"min_gap_s must be finite and >= 0 \(in s\)"),
        ("end_margin_s", float("nan"), r"end_margin_s must be finite and >= 0"),
        ("magnitude_range_n", (-60.0, 140.0), r"magnitude_range_n's low must be finite and >= 0"),
        ("duration_range_s", (0.0, 0.15), r"duration_range_s's low must be finite and > 0"),
        ("duration_range_s", (0.15, 0.05), r"duration_range_s must be \(low, high\) in s"),
        ("height_range_m", (0.3, float("inf")), r"height_range_m must be \(low, high\) in m"),
    ],
)
def test_bump_config_outside_its_physical_range_is_refused(field, value, message):
    with pytest.raises(ValueError, match=message):
        BumpConfig(**{field: value})


@pytest.mark.parametrize("period_s", [-0.01, 0.0, float("nan"), float("inf")])
def test_episode_steps_need_a_finite_positive_control_period(period_s):
    with pytest.raises(ValueError, match="control_period_s must be a finite period > 0"):
        default_max_episode_steps(SCENARIOS["pull_cart"], period_s)


def test_physics_blow_up_ends_the_episode_with_a_flag(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where MuJoCo would write its warning log
    e = gym.make("wipcart/PushCartRamp-v1", params={"grip_stiffness_npm": 1e9})
    obs0, _ = e.reset(seed=0)
    obs, reward, terminated, truncated, info = e.step(np.array([1.0], dtype=np.float32))
    assert terminated and not truncated
    assert info["physics_error"] and info["safety"]["physics_error"]
    assert np.isfinite(obs).all() and np.array_equal(obs, obs0)
    assert reward == pytest.approx(1.0 - 0.001 - 10.0, abs=1e-4)  # healthy - effort - penalty
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT: the warning went to the console


@pytest.mark.parametrize(
    "force_n",
    [1e9, 1e13],  # the state blows up; a control MuJoCo refuses (beyond 1e10) and zeroes
    ids=["bad-state", "bad-control"],
)
def test_a_blow_up_reports_the_last_good_state_at_its_time(tmp_path, monkeypatch, force_n):
    monkeypatch.chdir(tmp_path)  # where MuJoCo would write its warning log
    env = gym.make("wipcart/ObserverTest-v1", params={"test_force_n": force_n}, randomize=False)
    env.reset(seed=0)
    action = np.zeros(1, dtype=np.float32)
    terminated, previous = False, None
    while not terminated:  # the force steps on at 2 s
        info = previous
        _, _, terminated, truncated, previous = env.step(action)
        assert not truncated
    assert previous["physics_error"] and info is not None and not info["physics_error"]
    assert previous["time_s"] == info["time_s"] == pytest.approx(2.0)
    for key in ("x", "x_ref", "tracking_error", "pitch_rad", "grip_force_n", "slope_rad"):
        assert previous[key] == info[key], key


def test_the_blow_up_check_reads_the_warnings_of_a_bad_step_and_only_those():
    first, last = BAD_STEP_WARNINGS
    w = mujoco.mjtWarning
    assert set(range(first, last + 1)) == {
        w.mjWARN_BADQPOS,
        w.mjWARN_BADQVEL,
        w.mjWARN_BADQACC,
        w.mjWARN_BADCTRL,
    }


def test_validate_lists_units_for_each_error():
    with pytest.raises(ValueError, match=r"must lie in \(0.0, inf\)"):
        P.nominal({"grip_height_m": -0.1})


@pytest.mark.parametrize(
    ("env_id", "params", "message"),
    [
        ("wipcart/PushCartRamp-v1", {"ramp_start_m": 0.5}, "the cart's rear wheel .* inside"),
        ("wipcart/RampTraverse-v1", {"ramp_start_m": -1.0}, "the robot's wheel would start"),
        ("wipcart/PushCartRamp-v1", {"grip_reach_m": 0.05}, "inside the robot's wheel"),
    ],
)
def test_a_scene_that_cannot_start_is_refused_at_make(env_id, params, message):
    with pytest.raises(ValueError, match=message) as err:
        gym.make(env_id, params=params)
    assert ">=" in str(err.value) or "at least" in str(err.value)  # it names the fix


def test_a_scene_that_cannot_start_is_refused_at_reset():
    env = gym.make("wipcart/PushCartRamp-v1")
    with pytest.raises(ValueError, match="set ramp_start_m >="):
        env.reset(seed=0, options={"params": {"ramp_start_m": 0.9}})
    obs, _ = env.reset(seed=0)  # the env is still usable
    assert env.observation_space.contains(obs)


OWN = "wipcart.envs.env:WipCartEnv"


@pytest.mark.parametrize(
    ("env_id", "entry_point", "kwargs", "message"),
    [
        ("own/Nope-v2", None, None, "unknown env id 'own/Nope-v2'; valid ones are ['wipcart/"),
        ("own/Nope-v2", None, None, "given as MODULE:ID, so that wipcart imports the MODULE"),
        ("no_such_module_xyz:own/Nope-v2", None, None, "importing 'no_such_module_xyz', which"),
        ("own/Pole-v2", "gymnasium.envs.classic_control.cartpole:CartPoleEnv", {}, "not wipcart"),
        ("own/Gone-v2", "no_such_module_xyz:Env", {}, "its entry point 'no_such_module_xyz:Env'"),
        ("own/Odd-v2", OWN, {"scenario": "odd"}, "registered with unknown scenario 'odd'"),
        ("own/Odd-v2", OWN, {"version": 7}, "registered with unknown version 7; valid ones"),
    ],
)
def test_an_id_of_your_own_that_makes_no_wipcart_env_is_refused(
    monkeypatch, env_id, entry_point, kwargs, message
):
    from gymnasium.envs.registration import EnvSpec

    from wipcart.envs.scenarios import check_env_id

    if entry_point is not None:
        monkeypatch.setitem(gym.registry, env_id, EnvSpec(env_id, entry_point, kwargs=kwargs))
    with pytest.raises(ValueError, match=re.escape(message)):
        check_env_id(env_id)


def test_an_id_of_your_own_is_a_wipcart_id_of_its_scenario_and_version(tmp_path, monkeypatch):
    from wipcart.envs.scenarios import by_env_id, check_env_id, version_of

    (tmp_path / "own_envs.py").write_text(
        "import gymnasium as gym\n"
        f"gym.register('own/Steep-v2', entry_point={OWN!r}, kwargs={{'scenario': 'pull_cart',"
        " 'version': 2, 'params': {'ramp_slope_deg': 12.0}})\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        assert check_env_id("own_envs:own/Steep-v2") == "own_envs:own/Steep-v2"  # imported
        for env_id in ("own_envs:own/Steep-v2", "own/Steep-v2"):
            assert by_env_id(env_id) is SCENARIOS["pull_cart"]
            assert version_of(env_id).number == 2
    finally:
        gym.registry.pop("own/Steep-v2", None)
        sys.modules.pop("own_envs", None)
    # Gymnasium's own form for wipcart's ids, too; a bare class defaults as the class does.
    assert by_env_id("wipcart:wipcart/PullCart-v2") is SCENARIOS["pull_cart"]
    spec = gym.envs.registration.EnvSpec("own/Bare-v1", OWN)
    monkeypatch.setitem(gym.registry, "own/Bare-v1", spec)
    assert by_env_id("own/Bare-v1") is SCENARIOS["push_cart_ramp"]
    assert version_of("own/Bare-v1").number == 1


def _package_registers(monkeypatch, tmp_path, module: str, code: str) -> None:
    """As if an installed package named ``module`` under wipcart.envs's entry points."""
    import importlib.metadata

    (tmp_path / f"{module}.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    group = "wipcart.envs"
    ep = importlib.metadata.EntryPoint(name="mylab", value=module, group=group)
    real = importlib.metadata.entry_points
    monkeypatch.setattr(
        importlib.metadata,
        "entry_points",
        lambda **kw: (ep,) if kw.get("group") == group else real(**kw),
    )


def test_an_installed_packages_ids_work_bare_and_are_listed(tmp_path, monkeypatch, capsys):
    from wipcart.cli import main
    from wipcart.envs.scenarios import by_env_id

    code = (
        "import gymnasium as gym\n"
        f"gym.register('pkg/Pull-v2', entry_point={OWN!r}, kwargs={{'scenario': 'pull_cart',"
        " 'version': 2})\n"
    )
    _package_registers(monkeypatch, tmp_path, "pkg_envs_xyz", code)
    try:
        assert "pkg/Pull-v2" not in gym.registry  # not imported yet: the bare id finds it
        assert by_env_id("pkg/Pull-v2") is SCENARIOS["pull_cart"]
        assert main(["envs"]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert lines[: len(ENV_IDS)] == list(ENV_IDS)
        assert lines[len(ENV_IDS) :] == ["pkg/Pull-v2  your own: scenario pull_cart, version 2"]
    finally:
        gym.registry.pop("pkg/Pull-v2", None)
        sys.modules.pop("pkg_envs_xyz", None)


def test_a_package_whose_env_module_fails_is_named(tmp_path, monkeypatch, capsys):
    from wipcart.cli import main

    _package_registers(monkeypatch, tmp_path, "pkg_broken_xyz", "raise RuntimeError('no')\n")
    try:
        assert main(["envs"]) == 2
        err = capsys.readouterr().err
        assert "names the module 'pkg_broken_xyz', whose import raised RuntimeError: no" in err
    finally:
        sys.modules.pop("pkg_broken_xyz", None)


def test_envs_imports_a_module_first_or_says_why_not(tmp_path, monkeypatch, capsys):
    from wipcart.cli import main

    (tmp_path / "mine_xyz.py").write_text(
        f"import gymnasium as gym\ngym.register('mine/A-v1', entry_point={OWN!r})\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    # Another env class imported is looked at and left out; one not imported is not loaded.
    monkeypatch.setitem(
        gym.registry, "mine/Pole-v1", gym.envs.registration.EnvSpec("mine/Pole-v1", "x_y_z:E")
    )
    try:
        assert main(["envs", "--import", "mine_xyz"]) == 0
        own = capsys.readouterr().out.splitlines()[len(ENV_IDS) :]
        assert own == ["mine/A-v1  your own: scenario push_cart_ramp, version 1"]
        assert "x_y_z" not in sys.modules
    finally:
        gym.registry.pop("mine/A-v1", None)
        sys.modules.pop("mine_xyz", None)
    assert main(["envs", "--import", "no_such_module_xyz"]) == 2
    assert "--import no_such_module_xyz: importing it raised ModuleNotFoundError" in (
        capsys.readouterr().err
    )
