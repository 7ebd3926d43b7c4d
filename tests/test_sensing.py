"""-v2's sensing: the IMU's datasheet figures, the complementary filter's closed forms, the
encoder, the knobs and the versions."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import wipcart  # noqa: F401 - registers the ids
from wipcart.baselines import make
from wipcart.envs import model as scene
from wipcart.envs import params as P
from wipcart.envs import sensing
from wipcart.envs.sensing import MPU6050, ImuEstimator

from .conftest import run_episode

G = sensing.STANDARD_GRAVITY_MPS2
TINY = 1e-12
DT = 0.01


def test_the_datasheet_figures_convert_to_si_as_the_datasheet_states_them():
    # Table 6.1: total RMS noise 0.05 deg/s at 100 Hz = 0.005 deg/s/sqrt(Hz) x 10.
    assert MPU6050.gyro_noise_radps == pytest.approx(0.05 * math.pi / 180, rel=1e-12)
    # Table 6.2: 400 micro-g/sqrt(Hz); the mean over 10 ms has a 50 Hz noise bandwidth:
    # 400e-6 g / sqrt(2 x 0.01 s) = 2.83 mg.
    assert MPU6050.accel_noise_mps2(0.01) == pytest.approx(400e-6 * G / math.sqrt(0.02), rel=1e-12)
    assert MPU6050.gyro_lsb_radps * 131 == pytest.approx(math.pi / 180, rel=1e-12)
    assert MPU6050.accel_lsb_mps2 * 16384 == pytest.approx(G, rel=1e-12)
    assert MPU6050.gyro_range_radps == pytest.approx(250 * math.pi / 180, rel=1e-12)


def test_the_model_file_carries_the_imu_with_its_noise_and_range():
    p = P.nominal()
    model = scene.build_model(p, with_cart=True, imu=True, integrator="Euler")
    gyro, velocity = model.sensor(sensing.GYRO_SENSOR), model.sensor(sensing.VELOCITY_SENSOR)
    assert gyro.noise[0] == pytest.approx(MPU6050.gyro_noise_radps, rel=1e-8)
    assert gyro.cutoff[0] == pytest.approx(MPU6050.gyro_range_radps, rel=1e-8)
    assert velocity.type[0] == mujoco.mjtSensor.mjSENS_FRAMELINVEL
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    site = model.site(sensing.IMU_SITE)
    assert model.body(site.bodyid[0]).name == "robot"
    assert site.pos[2] == pytest.approx(sensing.IMU_HEIGHT_M)
    # Without sensing the model has no sensor at all: -v1's model is unchanged.
    plain = scene.build_model(p, with_cart=True)
    assert plain.nsensor == 0 and plain.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def _estimator():
    """An estimator on the real model, fed a gyro reading and an IMU attitude written into
    ``data`` by the test (episodes at a scale of :data:`TINY` leave the converters' rounding
    alone)."""
    model = scene.build_model(P.nominal(), with_cart=False, imu=True, integrator="Euler")
    data = mujoco.MjData(model)
    est = ImuEstimator(model, dt=DT, gear_ratio=40.0)
    return est, data, model.sensor(sensing.GYRO_SENSOR).adr[0], model.site(sensing.IMU_SITE).id


def _hold(data, gyro_adr, site, pitch_rad, rate_radps=0.0):
    """The IMU at rest (its velocity unchanged), tilted by ``pitch_rad`` about +y."""
    data.sensordata[gyro_adr + 1] = rate_radps
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    data.site_xmat[site] = (c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)


def test_the_filter_forgets_its_start_as_alpha_to_the_n():
    est, data, ga, aa = _estimator()
    rng = np.random.default_rng(0)
    est.new_episode(rng, data, 0.0, 0.0, TINY)  # calibrated at 0 rad
    _hold(data, ga, aa, 0.1)  # then held still at 0.1 rad
    alpha = sensing.FILTER_TIME_CONSTANT_S / (sensing.FILTER_TIME_CONSTANT_S + DT)
    for n in range(1, 301):
        pitch = est.update(rng, data, 0.0)[0]
        # Closed form: the error decays as alpha^n; the accelerometer's rounding (one
        # count, 6e-4 m/s^2) moves the tilt by at most 6e-5 rad.
        assert pitch == pytest.approx(0.1 - 0.1 * alpha**n, abs=1e-4)


def test_a_constant_rate_offsets_the_filter_by_rate_times_tau():
    est, data, ga, aa = _estimator()
    rng = np.random.default_rng(0)
    est.new_episode(rng, data, 0.0, 0.0, TINY)
    rate = 0.01  # rad/s, as an uncalibrated gyro offset would read at rest
    _hold(data, ga, aa, 0.0, rate)
    for _ in range(2000):
        pitch = est.update(rng, data, 0.0)[0]
    # Steady state of psi = a (psi + w dt) + (1 - a) 0: psi = a w dt / (1 - a) = w tau.
    lsb = MPU6050.gyro_lsb_radps
    quantised = round(rate / lsb) * lsb
    assert pitch == pytest.approx(quantised * sensing.FILTER_TIME_CONSTANT_S, rel=1e-6)


def test_the_encoder_counts_on_the_motor_through_the_gear():
    est, data, ga, aa = _estimator()
    rng = np.random.default_rng(0)
    _hold(data, ga, aa, 0.0)
    count = 2 * math.pi / (2048 * 40)
    assert est.encoder_rad == pytest.approx(count, rel=1e-12)
    est.new_episode(rng, data, 0.0, 0.0, TINY)
    _, wheel, _, wheel_rate = est.update(rng, data, 7.5 * count)
    # An incremental encoder counts edges (the floor); its rate is counts over the period.
    assert wheel == pytest.approx(7 * count, abs=1e-5 * count)
    assert wheel_rate == pytest.approx(7 * count / DT, rel=1e-9)
    _, wheel, _, wheel_rate = est.update(rng, data, -0.5 * count)
    assert wheel == pytest.approx(-count, abs=1e-5 * count)
    assert wheel_rate == pytest.approx(-8 * count / DT, rel=1e-9)


@pytest.mark.parametrize("scale", [1.0, 2.0])
def test_noise_and_offsets_are_the_datasheet_s_times_the_scale(scale):
    est, data, ga, aa = _estimator()
    rng = np.random.default_rng(1)
    _hold(data, ga, aa, 0.0)
    offsets = []
    for _ in range(200):
        est.new_episode(rng, data, 0.0, 0.0, scale)
        offsets.append(est.offsets)
    offsets = np.array(offsets)
    # Table 6.2's zero-g tolerance: +-50 mg on x, +-80 mg on z.
    for column, mg in ((1, 50.0), (2, 80.0)):
        half = scale * mg * 1e-3 * G
        drawn = np.abs(offsets[:, column])
        assert np.all(drawn <= half) and drawn.max() > 0.9 * half
    # The calibration leaves the mean of 100 samples of noise: std / 10.
    calib = scale * MPU6050.gyro_noise_radps / 10
    assert np.std(offsets[:, 0]) == pytest.approx(calib, rel=0.2)
    rates = np.array([est.update(rng, data, 0.0)[2] for _ in range(4000)])
    # Sample std of 4000 normal draws lies within 5 % of sigma with a margin of 4 sigmas.
    assert np.std(rates) == pytest.approx(scale * MPU6050.gyro_noise_radps, rel=0.05)


def _v2_episode(steps, **kwargs):
    env = gym.make("wipcart/PushCartRamp-v2", **kwargs)
    controller = make("lqr_dob_ff", env=env)
    obs, infos, _ = run_episode(env, controller, seed=3, steps=steps)
    return env, obs, infos


def test_v2_defaults_are_euler_the_30_ms_rule_real_sensing_and_one_period_of_delay():
    env = gym.make("wipcart/PushCartRamp-v2").unwrapped
    assert env.physics.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert env.nominal_params["grip_slip_time_s"] == 0.03
    assert env.sensor_noise_scale == 1.0 and env.delay.steps == 1
    old = gym.make("wipcart/PushCartRamp-v1").unwrapped
    assert old.physics.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert old.nominal_params["grip_slip_time_s"] == 0.0
    assert old.sensor_noise_scale == 0.0 and old.delay.steps == 0
    assert old.physics.model.nsensor == 0


def test_ideal_sensing_is_the_true_state():
    env, obs, infos = _v2_episode(200, sensor_noise_scale=0)
    assert env.unwrapped.physics.model.nsensor == 0
    pitch = np.array([i["pitch_rad"] for i in infos], dtype=np.float32)
    x = np.array([i["x"] for i in infos])
    np.testing.assert_array_equal(obs[:, 0], pitch)
    np.testing.assert_allclose(obs[:, 1] * 0.1, x, atol=1e-7)


def test_the_sensed_state_follows_the_truth_with_the_signs_of_the_model():
    # Noise and offsets scaled to nothing: what is left is the chain itself (axes, signs,
    # the encoder's count, the filter and the acceleration it feels).
    _, obs, infos = _v2_episode(700, sensor_noise_scale=1e-9)
    pitch = np.array([i["pitch_rad"] for i in infos])
    rate = np.diff(pitch) / DT
    assert np.corrcoef(obs[1:, 2], rate)[0, 1] > 0.999
    # The robot's own acceleration pulls the estimate off by several hundredths of a
    # radian while it pushes; at rest before the move it reads the truth.
    error = obs[:, 0] - pitch
    assert np.abs(error[:90]).max() < 1e-3  # the contact's settling in the first steps
    assert 0.01 < np.abs(error).max() < 0.15
    x = np.array([i["x"] for i in infos])
    # The wheel: the pitch estimate plus the counted turn, so its error is the pitch's.
    np.testing.assert_allclose(obs[:, 1] * 0.1 - x, 0.1 * error, atol=0.1 * 1e-4)


def test_one_seed_one_episode_and_sensing_leaves_the_physical_episode_alone():
    _, obs_a, _ = _v2_episode(300)
    _, obs_b, _ = _v2_episode(300)
    np.testing.assert_array_equal(obs_a, obs_b)
    ideal = gym.make("wipcart/PushCartBump-v2", sensor_noise_scale=0)
    real = gym.make("wipcart/PushCartBump-v2", sensor_noise_scale=2)
    _, info_i = ideal.reset(seed=5)
    _, info_r = real.reset(seed=5)
    # The cart, the friction and the bumps are drawn before the sensors: paired episodes
    # under any sensing meet the same world.
    assert info_i["params"] == info_r["params"]
    assert info_i["bump_schedule"] == info_r["bump_schedule"]


@pytest.mark.parametrize("bad", [-0.5, math.nan, math.inf, "1", True])
def test_an_impossible_noise_scale_is_refused_naming_the_range(bad):
    with pytest.raises(ValueError, match="sensor_noise_scale must be a finite number >= 0"):
        gym.make("wipcart/PullCart-v2", sensor_noise_scale=bad)


@pytest.mark.parametrize("bad", [3, True, "2"])
def test_an_unknown_version_is_refused_listing_the_versions(bad):
    with pytest.raises(ValueError, match=r"version.*\[1, 2\]"):
        gym.make("wipcart/PullCart-v2", version=bad)


def test_a_sensing_range_draws_each_episode_s_sensing_and_leaves_its_world_alone():
    ranges = {"sensor_noise_scale": [0.5, 3.0], "action_delay_steps": [1, 3]}
    env = gym.make("wipcart/PushCartBump-v2", sensing_range=ranges)
    fixed = gym.make("wipcart/PushCartBump-v2")
    drawn = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        _, info_fixed = fixed.reset(seed=seed)
        assert info["params"] == info_fixed["params"]
        assert info["bump_schedule"] == info_fixed["bump_schedule"]
        s = info["sensing"]
        assert env.unwrapped.delay.steps == s["action_delay_steps"]
        drawn.append((s["sensor_noise_scale"], s["action_delay_steps"]))
    scales, delays = zip(*drawn, strict=True)
    assert 0.5 <= min(scales) and max(scales) <= 3.0 and max(scales) - min(scales) > 1.5
    assert set(delays) == {1, 2, 3}
    assert info_fixed["sensing"] == {"sensor_noise_scale": 1.0, "action_delay_steps": 1}
    # The same seed draws the same sensing.
    assert env.reset(seed=7)[1]["sensing"] == env.reset(seed=7)[1]["sensing"]


def test_the_sensing_never_shifts_the_world_of_a_later_unseeded_episode():
    # Training resets without a seed: the sensing's draws of one episode (three normals a
    # step) must not move the cart, friction, bumps and start pitch of the next ones.
    def worlds(**sensing):
        env = gym.make("wipcart/PushCartBump-v2", reset_noise_scale=0.05, **sensing)
        env.reset(seed=3)
        for _ in range(50):
            env.step(np.zeros(1, dtype=np.float32))
        out = []
        for _ in range(2):
            _, info = env.reset()
            out.append((info["params"], info["bump_schedule"], info["pitch_rad"]))
        return out

    ideal = worlds(sensor_noise_scale=0)
    assert worlds() == ideal
    assert (
        worlds(sensing_range={"sensor_noise_scale": [0.5, 3.0], "action_delay_steps": [1, 3]})
        == ideal
    )


@pytest.mark.parametrize(
    ("ranges", "match"),
    [
        ({"sensor_noise_scale": [0.0, 1.0]}, r"0 < low <= high"),
        ({"action_delay_steps": [1.5, 2]}, r"whole 0 <= low <= high"),
        ({"action_delay_steps": [3, 1]}, r"whole 0 <= low <= high"),
        ({"noise": [1, 2]}, r"unknown sensing_range key 'noise'"),
        ([0.5, 2.0], r"must map sensor_noise_scale"),
    ],
)
def test_an_impossible_sensing_range_is_refused_naming_the_fix(ranges, match):
    with pytest.raises(ValueError, match=match):
        gym.make("wipcart/PullCart-v2", sensing_range=ranges)


def test_a_sustained_acceleration_tilts_the_estimate_by_atan_a_over_g():
    # The accelerometer reads the mean specific force over each period, (v_k - v_k-1) / T
    # + g; under a steady forward acceleration the filter settles at -atan(a / g), the
    # error every accelerometer-fused pitch estimate makes when the robot pushes.
    est, data, ga, site = _estimator()
    rng = np.random.default_rng(0)
    _hold(data, ga, site, 0.0)
    adr = est._velocity_adr
    est.new_episode(rng, data, 0.0, 0.0, TINY)
    a = 0.8  # m/s^2
    for k in range(1, 2001):
        data.sensordata[adr] = a * DT * k
        pitch = est.update(rng, data, 0.0)[0]
    assert pitch == pytest.approx(-math.atan2(a, G), abs=1e-4)
