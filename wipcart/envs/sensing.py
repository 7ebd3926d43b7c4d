"""How the robot senses its state (``-v2``): an IMU fused by a complementary filter, and a
wheel encoder.

A real wheeled inverted pendulum does not measure its pitch; it estimates it from a gyro
and an accelerometer. This module models that chain the way such robots run it:

1. MuJoCo's sensors at the IMU's site on the body (:data:`IMU_HEIGHT_M` above the axle;
   :func:`wipcart.envs.model.scene_xml` writes them): a ``gyro`` (angular rate in the
   site's frame; the datasheet's white noise as its ``noise``, its full scale as its
   ``cutoff``, where MuJoCo clips it) and a ``framelinvel`` (the site's velocity), from
   which the accelerometer's reading follows as the *mean* specific force over the sample
   period, ``R^T ((v_k - v_k-1) / T + g z)``. A MEMS accelerometer's anti-aliasing filter
   averages the acceleration; MuJoCo's own ``accelerometer`` reports one physics step's,
   whose contact impulses (a cart wheel striking the ground) reach 0.5 rad of tilt at a
   2 ms step and scale with 1/dt, so the estimate it gave changed with the timestep.
2. :class:`ImuEstimator` adds the datasheet's noise and offsets (times
   ``sensor_noise_scale``), quantises to the converter's resolution, fuses the pitch with
   a complementary filter and reads the wheel from an incremental encoder on the motor.

The part modelled is the InvenSense MPU-6050 (product specification PS-MPU-6000A-00,
rev. 3.4, tables 6.1 and 6.2), the IMU of most hobby and many research balancing robots,
sampled once per control period (100 Hz) with its digital low-pass filter at 100 Hz.
Because the accelerometer feels every acceleration of the body, the pitch estimate is
pulled off by the robot's own acceleration when it pushes or brakes, as a real one is.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np

from wipcart.core.checks import is_number

STANDARD_GRAVITY_MPS2 = 9.80665
DEG = math.pi / 180.0

# Where the IMU sits: on the body axis, this far above the axle (m), with the electronics.
IMU_HEIGHT_M = 0.2
# Names of the IMU's site and sensors in the model.
IMU_SITE = "imu"
GYRO_SENSOR = "imu_gyro"
VELOCITY_SENSOR = "imu_velocity"


@dataclasses.dataclass(frozen=True)
class ImuDatasheet:
    """The sensor's figures, each with its unit and its row in the datasheet.

    Attributes
    ----------
    gyro_noise_density_degps_rthz : float
        Gyro rate-noise spectral density (deg/s/sqrt(Hz)); MPU-6050: 0.005 (table 6.1).
    gyro_full_scale_degps : float
        Gyro range (deg/s), +-250 at the finest setting (table 6.1, FS_SEL=0).
    gyro_lsb_per_degps : float
        Gyro sensitivity (LSB per deg/s), 131 at FS_SEL=0 (table 6.1).
    accel_noise_density_ug_rthz : float
        Accelerometer noise power spectral density (micro-g/sqrt(Hz)); 400 (table 6.2).
    accel_zero_g_offset_mg, accel_zero_g_offset_z_mg : float
        Accelerometer zero-g initial calibration tolerance (milli-g), +-50 for x and y,
        +-80 for z (table 6.2); drawn per episode, uniformly, on each axis.
    accel_full_scale_g : float
        Accelerometer range (g), +-2 at the finest setting (table 6.2, AFS_SEL=0); the
        reading is clipped there.
    accel_lsb_per_g : float
        Accelerometer sensitivity (LSB per g), 16384 at AFS_SEL=0 (table 6.2).
    bandwidth_hz : float
        The digital low-pass filter's bandwidth (Hz); the gyro's noise per sample is the
        density times its square root (0.05 deg/s at 100 Hz, the datasheet's "total RMS
        noise"). The accelerometer's reading is the mean over the sample period ``T``,
        whose noise is the density over ``sqrt(2 T)`` (a 50 Hz bandwidth at 10 ms).
    calibration_s : float
        The start-up calibration (s): the robot stands still while the gyro's readings
        are averaged, which removes its zero-rate offset (+-20 deg/s, table 6.1) up to the
        average's own noise, std / sqrt(samples).
    """

    gyro_noise_density_degps_rthz: float = 0.005
    gyro_full_scale_degps: float = 250.0
    gyro_lsb_per_degps: float = 131.0
    accel_noise_density_ug_rthz: float = 400.0
    accel_zero_g_offset_mg: float = 50.0
    accel_zero_g_offset_z_mg: float = 80.0
    accel_full_scale_g: float = 2.0
    accel_lsb_per_g: float = 16384.0
    bandwidth_hz: float = 100.0
    calibration_s: float = 1.0

    @property
    def gyro_noise_radps(self) -> float:
        """White noise per sample of the gyro (rad/s)."""
        return self.gyro_noise_density_degps_rthz * math.sqrt(self.bandwidth_hz) * DEG

    def accel_noise_mps2(self, period_s: float) -> float:
        """White noise of each accelerometer axis's mean over ``period_s`` (m/s^2)."""
        density = self.accel_noise_density_ug_rthz * 1e-6 * STANDARD_GRAVITY_MPS2
        return density / math.sqrt(2.0 * period_s)

    @property
    def gyro_range_radps(self) -> float:
        """The gyro's full scale (rad/s); MuJoCo clips the reading there (``cutoff``)."""
        return self.gyro_full_scale_degps * DEG

    @property
    def accel_range_mps2(self) -> float:
        """The accelerometer's full scale (m/s^2)."""
        return self.accel_full_scale_g * STANDARD_GRAVITY_MPS2

    @property
    def gyro_lsb_radps(self) -> float:
        """One count of the gyro's converter (rad/s)."""
        return DEG / self.gyro_lsb_per_degps

    @property
    def accel_lsb_mps2(self) -> float:
        """One count of the accelerometer's converter (m/s^2)."""
        return STANDARD_GRAVITY_MPS2 / self.accel_lsb_per_g

    @property
    def accel_offsets_mps2(self) -> tuple[float, float]:
        """Half-widths of the accelerometer's x and z offsets (m/s^2)."""
        mg = 1e-3 * STANDARD_GRAVITY_MPS2
        return self.accel_zero_g_offset_mg * mg, self.accel_zero_g_offset_z_mg * mg


MPU6050 = ImuDatasheet()

# The wheel encoder: an incremental optical encoder of 512 lines on the motor shaft, read
# in quadrature (4 counts per line), as on the geared DC motors of the robot class; through
# the gear, gear_ratio x 2048 counts per wheel revolution (81 920 at the default 40:1).
ENCODER_COUNTS_PER_MOTOR_REV = 2048
# The complementary filter's crossover (s): below it the pitch follows the accelerometer,
# above it the integrated gyro; 0.49 s is the common alpha = 0.98 at 100 Hz.
FILTER_TIME_CONSTANT_S = 0.49


def check_noise_scale(scale: float) -> float:
    """Return ``sensor_noise_scale`` as a float if it is a finite number >= 0."""
    if not (is_number(scale) and math.isfinite(scale) and scale >= 0):
        raise ValueError(
            "sensor_noise_scale must be a finite number >= 0 (0 = ideal sensing, the true "
            f"state; 1 = the datasheet's sensor; 2 = a poor one), got {scale!r}"
        )
    return float(scale)


class ImuEstimator:
    """The robot's estimate of ``(psi, theta_w, psi_dot, theta_w_dot)`` from its sensors.

    Parameters
    ----------
    model : mujoco.MjModel
        A model with the IMU (:data:`IMU_SITE`, :data:`GYRO_SENSOR`,
        :data:`VELOCITY_SENSOR`).
    dt : float
        The control period (s), the sampling period of every sensor.
    gear_ratio : float
        Motor turns per wheel turn: the encoder's counts per wheel revolution follow.
    datasheet : ImuDatasheet
        The IMU's figures (:data:`MPU6050`).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        dt: float,
        gear_ratio: float,
        datasheet: ImuDatasheet = MPU6050,
    ) -> None:
        self._gyro_adr = int(model.sensor(GYRO_SENSOR).adr[0])
        self._velocity_adr = int(model.sensor(VELOCITY_SENSOR).adr[0])
        self._site = model.site(IMU_SITE).id
        d = datasheet
        self._datasheet = d
        self._datasheet_noise = np.array(
            (d.gyro_noise_radps, d.accel_noise_mps2(dt), d.accel_noise_mps2(dt))
        )
        self._noise = self._datasheet_noise
        self._samples = max(1, round(d.calibration_s / dt))
        self._gyro_lsb, self._accel_lsb = d.gyro_lsb_radps, d.accel_lsb_mps2
        self._accel_range = d.accel_range_mps2
        self._gyro_range = d.gyro_range_radps
        self.dt = dt
        self.encoder_rad = 2.0 * math.pi / (ENCODER_COUNTS_PER_MOTOR_REV * gear_ratio)
        self._alpha = FILTER_TIME_CONSTANT_S / (FILTER_TIME_CONSTANT_S + dt)
        self.offsets = (0.0, 0.0, 0.0)
        self._velocity = (0.0, 0.0, 0.0)

    @classmethod
    def on(cls, physics: Any) -> ImuEstimator:
        """The estimator on a :class:`~wipcart.envs.physics.Physics` with the IMU: sampled at
        its control period, its encoder through the robot's ``gear_ratio``."""
        return cls(
            physics.model, dt=physics.control_period_s, gear_ratio=physics.params["gear_ratio"]
        )

    def new_episode(
        self,
        rng: np.random.Generator,
        data: mujoco.MjData,
        pitch_rad: float,
        wheel_joint_rad: float,
        noise_scale: float,
    ) -> tuple[float, float, float, float]:
        """Draw this episode's offsets and start the filter where the calibration leaves
        it; return the first estimate. ``noise_scale`` (``sensor_noise_scale``, > 0)
        scales the episode's noise and offsets.

        The robot stood still at its initial pitch ``pitch_rad`` during the calibration, so
        the filter starts at the tilt of gravity as the accelerometer saw it (its offsets
        in, its noise averaged over the calibration's samples).
        """
        self._noise = noise_scale * self._datasheet_noise
        ax_half, az_half = (noise_scale * a for a in self._datasheet.accel_offsets_mps2)
        calibrated = float(self._noise[0]) / math.sqrt(self._samples)  # the mean's noise
        self.offsets = (
            calibrated * float(rng.standard_normal()),
            float(rng.uniform(-ax_half, ax_half)),
            float(rng.uniform(-az_half, az_half)),
        )
        average = (self._noise[1:] * rng.standard_normal(2) / math.sqrt(self._samples)).tolist()
        g = STANDARD_GRAVITY_MPS2
        ax = -g * math.sin(pitch_rad) + self.offsets[1] + average[0]
        az = g * math.cos(pitch_rad) + self.offsets[2] + average[1]
        self._pitch = math.atan2(-ax, az)
        self._velocity = self._site_velocity(data)
        rate, _, _ = self._read(rng, data)
        self._counts = self._count(wheel_joint_rad)
        return self._pitch, self._pitch + self._counts * self.encoder_rad, rate, rate

    def update(
        self, rng: np.random.Generator, data: mujoco.MjData, wheel_joint_rad: float
    ) -> tuple[float, float, float, float]:
        """One control period on: read the sensors, filter, return the estimate."""
        rate, ax, az = self._read(rng, data)
        alpha = self._alpha
        pitch = alpha * (self._pitch + rate * self.dt) + (1.0 - alpha) * math.atan2(-ax, az)
        self._pitch = pitch
        counts = self._count(wheel_joint_rad)
        joint_rate = (counts - self._counts) * self.encoder_rad / self.dt
        self._counts = counts
        return pitch, pitch + counts * self.encoder_rad, rate, rate + joint_rate

    def _site_velocity(self, data: mujoco.MjData) -> tuple[float, float, float]:
        v = self._velocity_adr
        return tuple(data.sensordata[v : v + 3].tolist())

    def _specific_force(self, data: mujoco.MjData) -> tuple[float, float]:
        """The mean specific force over the period just ended (m/s^2), along the IMU's x and
        z, and the site's velocity kept for the next period."""
        velocity = self._site_velocity(data)
        (vx, vy, vz), (px, py, pz) = velocity, self._velocity
        self._velocity = velocity
        t = self.dt
        fx, fy, fz = (vx - px) / t, (vy - py) / t, (vz - pz) / t + STANDARD_GRAVITY_MPS2
        r = data.site_xmat[self._site].tolist()  # row-major: column j is the site's axis j
        return r[0] * fx + r[3] * fy + r[6] * fz, r[2] * fx + r[5] * fy + r[8] * fz

    def _read(self, rng: np.random.Generator, data: mujoco.MjData) -> tuple[float, float, float]:
        """Gyro pitch rate (rad/s) and the accelerometer's x and z (m/s^2) as converted:
        the true value plus offset and white noise, clipped to the full scale and rounded
        to the converter's count. The accelerometer's mean is centred half a period before
        the sample, the gyro read at it: a 5 ms lag of the accelerometer's part of the
        filter, which the complementary filter's 0.49 s crossover hardly sees."""
        true_x, true_z = self._specific_force(data)
        noise = (self._noise * rng.standard_normal(3)).tolist()
        bg, bx, bz = self.offsets
        gyro_lsb, accel_lsb, top = self._gyro_lsb, self._accel_lsb, self._accel_range
        spin = self._gyro_range
        rate = min(spin, max(-spin, data.sensordata[self._gyro_adr + 1] + bg + noise[0]))
        rate = round(rate / gyro_lsb) * gyro_lsb
        ax = round(min(top, max(-top, true_x + bx + noise[1])) / accel_lsb) * accel_lsb
        az = round(min(top, max(-top, true_z + bz + noise[2])) / accel_lsb) * accel_lsb
        return rate, ax, az

    def _count(self, wheel_joint_rad: float) -> int:
        """The encoder's count of the wheel's turn relative to the body (an incremental
        encoder counts edges: the floor)."""
        return math.floor(wheel_joint_rad / self.encoder_rad)


def sensing_generator(
    version: int,
    np_random: np.random.Generator,
    previous: np.random.Generator | None,
    seed: int | None,
) -> np.random.Generator:
    """The generator of an episode's sensing draws, at a reset with ``seed``.

    ``-v1`` draws them from the env's ``np_random``, as it always did. From ``-v2`` they
    have a stream of their own, spawned from the reset's seed (no draw from ``np_random``)
    and continued over unseeded resets, so that sensing never moves the world (cart,
    friction, bumps, start) of a later unseeded episode.
    """
    if version == 1:
        return np_random
    if seed is not None or previous is None:
        child = np_random.bit_generator.seed_seq.spawn(1)[0]
        return np.random.Generator(np.random.PCG64(child))
    return previous


SENSING_RANGE_KEYS = ("sensor_noise_scale", "action_delay_steps")


def check_sensing_range(ranges: Any) -> dict[str, tuple[float, float]]:
    """Return ``sensing_range`` (per-episode draws of the sensing, for training) checked.

    ``{"sensor_noise_scale": (lo, hi), "action_delay_steps": (lo, hi)}``, either key
    optional: the scale uniform in ``[lo, hi]`` with ``0 < lo <= hi`` (an ideal episode
    has no estimator to draw for), the delay a whole number of periods in ``[lo, hi]``.
    """
    if ranges is None:
        return {}
    if not isinstance(ranges, Mapping):
        raise ValueError(
            "sensing_range must map sensor_noise_scale and/or action_delay_steps to a "
            f"(low, high) pair, e.g. {{'sensor_noise_scale': [0.5, 3.0]}}, got {ranges!r}"
        )
    out = {}
    for key, pair in ranges.items():
        if key not in SENSING_RANGE_KEYS:
            raise ValueError(
                f"unknown sensing_range key {key!r}; valid ones are {list(SENSING_RANGE_KEYS)}"
            )
        listed = isinstance(pair, Sequence) and not isinstance(pair, str)
        ok = (listed or isinstance(pair, np.ndarray)) and len(pair) == 2
        lo, hi = pair if ok else (None, None)
        ok = ok and all(is_number(v) and math.isfinite(v) for v in (lo, hi)) and lo <= hi
        if key == "sensor_noise_scale":
            ok = ok and lo > 0
        else:
            ok = ok and lo >= 0 and int(lo) == lo and int(hi) == hi
        if not ok:
            need = "0 < low <= high" if key == "sensor_noise_scale" else "whole 0 <= low <= high"
            raise ValueError(f"sensing_range[{key!r}] must be a pair ({need}), got {pair!r}")
        out[key] = (float(lo), float(hi))
    return out


def draw_sensing(
    rng: np.random.Generator,
    ranges: Mapping[str, tuple[float, float]],
    noise_scale: float,
    delay_steps: int,
) -> tuple[float, int]:
    """One episode's ``(sensor_noise_scale, action_delay_steps)``: drawn where ``ranges``
    (:func:`check_sensing_range`) says, else the env's."""
    if "sensor_noise_scale" in ranges:
        noise_scale = float(rng.uniform(*ranges["sensor_noise_scale"]))
    if "action_delay_steps" in ranges:
        lo, hi = ranges["action_delay_steps"]
        delay_steps = int(rng.integers(int(lo), int(hi) + 1))
    return noise_scale, delay_steps
