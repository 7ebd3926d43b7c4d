"""What the robots of N worlds sense, as arrays: the IMU's estimate and the observation.

:class:`BatchSensing` is :class:`~wipcart.envs.sensing.ImuEstimator`'s ``update`` and
:meth:`Sensors.observe <wipcart.envs.sensors.Sensors.observe>` over worlds, with their
arithmetic in the same order (Python's ``min``/``max``/``round``/``floor`` spelt so that
NaN, ties and the sign of zero come out as Python's do), so that each world's observation
is the single env's bit for bit. Each world keeps its own sensing generator (the single
env's), from which its draws are made in the single env's order; the estimator's and the
sensors' state at a reset are taken from the world's single env, which made them.
"""

from __future__ import annotations

import math

import numpy as np

from wipcart.core.observation import N_STATE
from wipcart.envs.batch_physics import exact
from wipcart.envs.sensing import STANDARD_GRAVITY_MPS2, ImuEstimator
from wipcart.envs.sensors import Sensors

_IMU_DRAWS = 3  # gyro, accelerometer x and z: one normal each per sample
# The site matrix's entries (row-major) of its x and z axes: columns 0 and 2.
_AXES = np.array(((0, 3, 6), (2, 5, 8)))
# Steps of normal draws made at once per world: one generator call per world per block.
DRAW_BLOCK_STEPS = 64


def _python_round(x: np.ndarray) -> np.ndarray:
    """``round(x)`` (half to even) as the float of Python's int: no negative zero."""
    return np.rint(x) + 0.0


class BatchSensing:
    """The sensing of ``num_worlds`` worlds of one env configuration.

    Each world's normal draws are made a block of :data:`DRAW_BLOCK_STEPS` steps at a time
    (a generator keeps no cache, so one call of ``7 b`` draws is the stream of ``b`` calls
    of 7); before the world's single env draws again (its reset), :meth:`settle` winds its
    generator back to the draws the steps used.

    Parameters
    ----------
    sensors : Sensors
        One world's sensors (their noise stds and whether they are noisy are the env's).
    imu : ImuEstimator or None
        One world's estimator (its datasheet, period and the model's addresses are the
        env's), or None when the robot reads the true state.
    num_worlds : int
        How many worlds.
    """

    def __init__(self, sensors: Sensors, imu: ImuEstimator | None, num_worlds: int) -> None:
        n = num_worlds
        self.noisy = sensors.noisy
        self.noise_std = sensors.noise_std
        self.bias = np.zeros((n, N_STATE))
        self.imu = imu is not None
        self._draws = (_IMU_DRAWS if self.imu else 0) + (N_STATE if self.noisy else 0)
        self._rows = np.arange(n)
        self._block = np.zeros((n, DRAW_BLOCK_STEPS, self._draws))
        self._used = np.full(n, DRAW_BLOCK_STEPS)  # rows of the block the steps have used
        self._block_start: list[dict | None] = [None] * n  # generator states before a block
        self._generators: list[np.random.Generator | None] = [None] * n
        if imu is not None:
            self._imu_constants(imu)
            self.noise = np.zeros((n, _IMU_DRAWS))
            self.offsets = np.zeros((n, _IMU_DRAWS))
            self.pitch = np.zeros(n)
            self.velocity = np.zeros((n, 3))
            self.counts = np.zeros(n)
            self.encoder_rad = np.zeros(n)

    def _imu_constants(self, imu: ImuEstimator) -> None:
        # The site's velocity, and the gyro's rate about the body's y axis: the pitch rate.
        self._columns = [*range(imu._velocity_adr, imu._velocity_adr + 3), imu._gyro_adr + 1]
        self._site = imu._site
        self._dt = imu.dt
        self._alpha = imu._alpha
        # Per channel (gyro rate, accelerometer x, z): the converter's count and full scale.
        self._lsb = np.array((imu._gyro_lsb, imu._accel_lsb, imu._accel_lsb))
        self._range = np.array((imu._gyro_range, imu._accel_range, imu._accel_range))
        self._bottom = -self._range

    def settle(self, w: int) -> None:
        """Wind world ``w``'s generator to the draws its steps used (before its single env
        draws from it again)."""
        rng, start = self._generators[w], self._block_start[w]
        if rng is not None and start is not None:
            rng.bit_generator.state = start
            rng.standard_normal(int(self._used[w]) * self._draws)
        self._block_start[w] = None

    def load(
        self, w: int, rng: np.random.Generator, sensors: Sensors, imu: ImuEstimator | None
    ) -> None:
        """Take world ``w``'s sensing generator and its sensors' and estimator's state after
        a reset."""
        self._generators[w] = rng
        self._used[w] = DRAW_BLOCK_STEPS  # the next step draws a new block
        self._block_start[w] = None
        self.bias[w] = sensors.bias
        if imu is not None:
            self.noise[w] = imu._noise
            self.offsets[w] = imu.offsets
            self.pitch[w] = imu._pitch
            self.velocity[w] = imu._velocity
            self.counts[w] = imu._counts
            self.encoder_rad[w] = imu.encoder_rad

    def draw(self, keep: np.ndarray | None) -> np.ndarray:
        """This step's normal draws of every world (a row each: the estimator's three, then
        the sensors' four, the single env's order); only the worlds ``keep`` (a mask; None:
        all) use theirs up, the others' rows are to be ignored."""
        if not self._draws:
            return self._block[:, 0]
        used = self._used
        spent = used >= DRAW_BLOCK_STEPS
        for w in np.flatnonzero(spent).tolist() if np.count_nonzero(spent) else ():
            rng = self._generators[w]
            if rng is not None:
                self._block_start[w] = rng.bit_generator.state
                rng.standard_normal(self._block[w].shape, out=self._block[w])
                used[w] = 0
        normals = self._block[self._rows, used]
        if keep is None:
            used += 1
        else:
            used += keep
        return normals

    def estimate(
        self,
        normals: np.ndarray,
        sensordata: np.ndarray,
        site_xmat: np.ndarray,
        wheel_joint_rad: np.ndarray,
        keep: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`ImuEstimator.update <wipcart.envs.sensing.ImuEstimator.update>` of every
        world: the estimate ``(psi, theta_w, psi_dot, theta_w_dot)``; the filter, the site's
        velocity and the encoder's count move on only where ``keep`` (a mask of the worlds
        that stepped without a physics error; None: all)."""
        rate, ax, az = self._read(normals[:, :_IMU_DRAWS], sensordata, site_xmat, keep).T
        alpha, dt = self._alpha, self._dt
        tilt = exact(math.atan2, -ax, az)
        pitch = alpha * (self.pitch + rate * dt) + (1.0 - alpha) * tilt
        enc = self.encoder_rad
        counts = np.floor(wheel_joint_rad / enc) + 0.0  # an int's float: no negative zero
        joint_rate = (counts - self.counts) * enc / dt
        if keep is None:
            self.pitch, self.counts = pitch, counts
        else:
            np.copyto(self.pitch, pitch, where=keep)
            np.copyto(self.counts, counts, where=keep)
        return pitch, pitch + counts * enc, rate, rate + joint_rate

    def _read(
        self,
        normals: np.ndarray,
        sensordata: np.ndarray,
        site_xmat: np.ndarray,
        keep: np.ndarray | None,
    ) -> np.ndarray:
        """The converted gyro rate (rad/s) and accelerometer x and z (m/s^2) of every world,
        a row each (``ImuEstimator._read``); the site's velocity is kept where ``keep``."""
        read = sensordata[:, self._columns]  # the site's velocity (m/s), the gyro (rad/s)
        velocity = read[:, :3]
        f = (velocity - self.velocity) / self._dt
        f[:, 2] += STANDARD_GRAVITY_MPS2
        if keep is None:
            self.velocity = velocity
        else:
            np.copyto(self.velocity, velocity, where=keep[:, None])
        # The site's x and z axes times f, summed in the single env's order.
        r = site_xmat[:, self._site, _AXES] * f[:, None, :]
        raw = np.empty((len(f), _IMU_DRAWS))
        raw[:, 0] = read[:, 3]
        raw[:, 1:] = r[:, :, 0] + r[:, :, 1] + r[:, :, 2]
        raw = raw + self.offsets + self.noise * normals
        # Python's min(top, max(-top, x)) is np.clip but for a NaN, which only a blow-up's
        # readings hold, and those are discarded.
        raw = np.minimum(np.maximum(raw, self._bottom), self._range)
        return _python_round(raw / self._lsb) * self._lsb

    def observe(
        self,
        normals: np.ndarray,
        state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        ref: np.ndarray,
        wheel_radius_m: np.ndarray,
        high: np.ndarray,
    ) -> np.ndarray:
        """:meth:`Sensors.observe <wipcart.envs.sensors.Sensors.observe>` of every world: the
        observations (float32, one row per world) of the estimated ``state`` and the
        reference ``ref`` (a row per world: m, m/s, m/s^2), clipped to ``[-high, high]``
        (float32)."""
        psi, thw, dpsi, dthw = state
        if self.noisy:
            n = self.bias + self.noise_std * normals[:, normals.shape[1] - N_STATE :]
            psi, thw, dpsi, dthw = psi + n[:, 0], thw + n[:, 1], dpsi + n[:, 2], dthw + n[:, 3]
        r_w = wheel_radius_m
        values = np.empty((len(psi), 9))
        values[:, 0], values[:, 1], values[:, 2], values[:, 3] = psi, thw, dpsi, dthw
        values[:, 4:7] = ref / r_w[:, None]
        values[:, 7] = ref[:, 0] - r_w * thw
        values[:, 8] = ref[:, 1] - r_w * dthw
        obs = values.astype(np.float32)
        # Clipping a value inside the bounds changes nothing (it stays inside as a float32),
        # so every row is clipped, as the single env clips the rows that need it.
        np.minimum(obs, high, out=obs)
        np.maximum(obs, -high, out=obs)
        return obs
