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
from wipcart.envs.batch_physics import BatchPhysics, exact
from wipcart.envs.sensing import STANDARD_GRAVITY_MPS2, ImuEstimator
from wipcart.envs.sensors import Sensors

_IMU_DRAWS = 3  # gyro, accelerometer x and z: one normal each per sample
# The site matrix's entries (row-major) of its x and z axes: columns 0 and 2.
_AXES = np.array((0, 3, 6, 2, 5, 8))
# Steps of normal draws made at once per world: one generator call per world per block.
DRAW_BLOCK_STEPS = 64


class BatchSensing:
    """The sensing of ``num_worlds`` worlds of one env configuration.

    Its arrays hold a row per channel and a column per world (a step's arithmetic is then
    one operation per quantity on contiguous rows), the constants as full arrays (NumPy
    costs less on two arrays of one shape than on an array and a broadcast scalar).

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
        self.noise_std = np.repeat(np.asarray(sensors.noise_std, dtype=float)[:, None], n, 1)
        self.bias = np.zeros((N_STATE, n))
        self.imu = imu is not None
        self._draws = draws = (_IMU_DRAWS if self.imu else 0) + (N_STATE if self.noisy else 0)
        self._block = np.zeros((n, DRAW_BLOCK_STEPS, draws))
        # Where each world's draws of the step are in the flat block: its block's start, and
        # the position of its next step's first draw (past the block: a new one is due).
        self._flat_block = self._block.reshape(-1)
        self._start = np.arange(n) * (DRAW_BLOCK_STEPS * draws)
        self._at = self._start + DRAW_BLOCK_STEPS * draws
        self._channels = np.arange(draws)[:, None]
        self._step = np.full(n, draws)
        self._countdown = 0  # steps every world can draw before one needs a new block
        self._block_start: list[dict | None] = [None] * n  # generator states before a block
        self._generators: list[np.random.Generator | None] = [None] * n
        if imu is not None:
            self._imu_constants(imu, n)
            self.noise = np.zeros((_IMU_DRAWS, n))
            self.offsets = np.zeros((_IMU_DRAWS, n))
            self.pitch = np.zeros(n)
            self.velocity = np.zeros((3, n))
            self.counts = np.zeros(n)
            self.encoder_rad = np.zeros(n)

    def _imu_constants(self, imu: ImuEstimator, n: int) -> None:
        # The site's velocity, and the gyro's rate about the body's y axis: the pitch rate.
        self._columns = np.array(
            (*range(imu._velocity_adr, imu._velocity_adr + 3), imu._gyro_adr + 1)
        )
        self._axes = 9 * imu._site + _AXES  # in a world's row of site_xmat

        def full(*values: float) -> np.ndarray:
            return np.repeat(np.array(values, dtype=float)[:, None], n, 1)

        self._dt = full(imu.dt)[0]
        self._dt3 = full(imu.dt, imu.dt, imu.dt)
        self._alpha = full(imu._alpha)[0]
        self._beta = full(1.0 - imu._alpha)[0]
        self._gravity = full(STANDARD_GRAVITY_MPS2)[0]
        self._zeros = np.zeros((_IMU_DRAWS, n))
        # Per channel (gyro rate, accelerometer x, z): the converter's count and full scale.
        self._lsb = full(imu._gyro_lsb, imu._accel_lsb, imu._accel_lsb)
        self._range = full(imu._gyro_range, imu._accel_range, imu._accel_range)
        self._bottom = -self._range

    def settle(self, w: int) -> None:
        """Wind world ``w``'s generator to the draws its steps used (before its single env
        draws from it again)."""
        rng, start = self._generators[w], self._block_start[w]
        if rng is not None and start is not None:
            rng.bit_generator.state = start
            rng.standard_normal(int(self._at[w] - self._start[w]))
        self._block_start[w] = None

    def load(
        self, w: int, rng: np.random.Generator, sensors: Sensors, imu: ImuEstimator | None
    ) -> None:
        """Take world ``w``'s sensing generator and its sensors' and estimator's state after
        a reset."""
        self._generators[w] = rng
        self._at[w] = self._start[w] + DRAW_BLOCK_STEPS * self._draws  # a new block is due
        self._countdown = 0
        self._block_start[w] = None
        self.bias[:, w] = sensors.bias
        if imu is not None:
            self.noise[:, w] = imu._noise
            self.offsets[:, w] = imu.offsets
            self.pitch[w] = imu._pitch
            self.velocity[:, w] = imu._velocity
            self.counts[w] = imu._counts
            self.encoder_rad[w] = imu.encoder_rad

    def draw(self, keep: np.ndarray | None) -> np.ndarray:
        """This step's normal draws of every world (a column each: the estimator's three,
        then the sensors' four, the single env's order); only the worlds ``keep`` (a mask;
        None: all) use theirs up, the others' are to be ignored."""
        if not self._draws:
            return self._block[:, 0].T
        if self._countdown <= 0:
            self._new_blocks()
        normals = self._flat_block.take(self._at + self._channels)
        self._countdown -= 1
        if keep is None:
            self._at += self._step
        else:
            self._at += self._step * keep
        return normals

    def _new_blocks(self) -> None:
        """Draw a new block for each world that has used its block up."""
        full = DRAW_BLOCK_STEPS * self._draws
        used = self._at - self._start
        for w in np.flatnonzero(used >= full).tolist():
            rng = self._generators[w]
            if rng is not None:
                self._block_start[w] = rng.bit_generator.state
                rng.standard_normal(self._block[w].shape, out=self._block[w])
                self._at[w] = self._start[w]
        self._countdown = DRAW_BLOCK_STEPS - int((self._at - self._start).max()) // self._draws

    def estimate(
        self,
        normals: np.ndarray,
        physics: BatchPhysics,
        keep: np.ndarray | None,
        out: np.ndarray,
    ) -> None:
        """:meth:`ImuEstimator.update <wipcart.envs.sensing.ImuEstimator.update>` of every
        world from ``physics``' returned state: the estimate ``(psi, theta_w, psi_dot,
        theta_w_dot)`` written into ``out``'s rows 0 to 3; the filter, the site's velocity
        and the encoder's count move on only where ``keep`` (a mask of the worlds that
        stepped without a physics error; None: all)."""
        rate, ax, az = self._read(normals[:_IMU_DRAWS], physics, keep)
        dt = self._dt
        tilt = exact(math.atan2, -ax, az)
        pitch = self.pitch + rate * dt
        pitch *= self._alpha
        pitch += self._beta * tilt
        enc = self.encoder_rad
        counts = np.floor(physics.qpos[:, physics.wheel_qposadr] / enc)
        counts += self._zeros[0]  # an int's float: no negative zero
        joint_rate = counts - self.counts
        joint_rate *= enc
        joint_rate /= dt
        out[0] = pitch
        np.add(pitch, counts * enc, out[1])
        out[2] = rate
        np.add(rate, joint_rate, out[3])
        if keep is None:
            self.pitch, self.counts = pitch, counts
        else:
            np.copyto(self.pitch, pitch, where=keep)
            np.copyto(self.counts, counts, where=keep)

    def _read(
        self, normals: np.ndarray, physics: BatchPhysics, keep: np.ndarray | None
    ) -> np.ndarray:
        """The converted gyro rate (rad/s) and accelerometer x and z (m/s^2) of every world,
        a row each (``ImuEstimator._read``); the site's velocity is kept where ``keep``."""
        n = len(self.pitch)
        # The site's velocity (m/s) and the gyro (rad/s), a row each.
        read = physics.sensordata.take(self._columns, axis=1).T
        velocity = read[:3]
        f = velocity - self.velocity
        f /= self._dt3
        f[2] += self._gravity
        if keep is None:
            self.velocity = velocity
        else:
            np.copyto(self.velocity, velocity, where=keep)
        # The site's x and z axes (rows of 3) times f, summed in the single env's order.
        r = physics.site_xmat.reshape(n, -1).take(self._axes, axis=1).T.reshape(2, 3, n)
        r *= f
        raw = np.empty((_IMU_DRAWS, n))
        raw[0] = read[3]
        np.add(r[:, 0], r[:, 1], raw[1:])
        raw[1:] += r[:, 2]
        raw += self.offsets
        raw += self.noise * normals
        # Python's min(top, max(-top, x)) is np.clip but for a NaN, which only a blow-up's
        # readings hold, and those are discarded.
        np.maximum(raw, self._bottom, out=raw)
        np.minimum(raw, self._range, out=raw)
        # round(x / lsb) * lsb: half to even, as the float of Python's int (no negative zero).
        raw /= self._lsb
        np.rint(raw, raw)
        raw += self._zeros
        raw *= self._lsb
        return raw

    def observe(
        self,
        normals: np.ndarray,
        values: np.ndarray,
        ref: np.ndarray,
        wheel_radius_m: np.ndarray,
        high: tuple[np.ndarray, np.ndarray],
    ) -> np.ndarray:
        """:meth:`Sensors.observe <wipcart.envs.sensors.Sensors.observe>` of every world: the
        observations (float32, one row per world) of the estimated state in ``values``'
        rows 0 to 3 (a ``(9, num_worlds)`` array, its other rows filled here) and the
        reference ``ref`` (a column per world: m, m/s, m/s^2), clipped to ``high``
        (float32 ``-high`` and ``high``, a row per world)."""
        state = values[:N_STATE]
        if self.noisy:
            n = self.noise_std * normals[len(normals) - N_STATE :]
            state += self.bias + n
        r_w = wheel_radius_m
        np.divide(ref, r_w, values[N_STATE:7])
        # x_ref - r_w theta_w and v_ref - r_w theta_w_dot, on the noisy state.
        np.subtract(ref[:2], r_w * state[1::2], values[7:])
        obs = values.T.astype(np.float32, order="C")
        # Clipping a value inside the bounds changes nothing (it stays inside as a float32),
        # so every row is clipped, as the single env clips the rows that need it.
        low, top = high
        np.minimum(obs, top, out=obs)
        np.maximum(obs, low, out=obs)
        return obs
