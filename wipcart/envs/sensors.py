"""What stands between the true state and the policy: sensor noise and bias, and action delay."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping

import numpy as np

from wipcart.core.checks import check_choice, is_number
from wipcart.core.observation import N_STATE, SENSOR_NAMES


def sensor_vector(values: Mapping[str, float] | None, what: str) -> np.ndarray:
    """Standard deviations per sensor (each in its sensor's unit) as a vector in sensor order."""
    if values is not None and not isinstance(values, Mapping):
        # One number for all four would mix rad and rad/s: each sensor is named.
        raise ValueError(
            f"{what} must map sensor names to stds, e.g. {{{SENSOR_NAMES[0]!r}: 0.002}} "
            f"(sensors: {list(SENSOR_NAMES)}), got {values!r}"
        )
    vec = np.zeros(N_STATE)
    for name, std in (values or {}).items():
        check_choice(name, SENSOR_NAMES, f"sensor in {what}")
        if not (is_number(std) and math.isfinite(std) and std >= 0):
            raise ValueError(
                f"{what}[{name!r}] must be a finite std >= 0 in the sensor's unit, got {std!r}"
            )
        vec[SENSOR_NAMES.index(name)] = std
    return vec


class Sensors:
    """White noise per reading and a bias drawn per episode, on the four sensors.

    Parameters
    ----------
    noise_std, bias_std : mapping of sensor name to std, optional
        In each sensor's unit (rad, rad/s).
    """

    def __init__(
        self, noise_std: Mapping[str, float] | None, bias_std: Mapping[str, float] | None
    ) -> None:
        self.noise_std = sensor_vector(noise_std, "sensor_noise_std")
        self.bias_std = sensor_vector(bias_std, "sensor_bias_std")
        self.noisy = bool(self.noise_std.any() or self.bias_std.any())
        self.bias = np.zeros(N_STATE)

    def new_episode(self, rng: np.random.Generator) -> None:
        """Draw this episode's bias (the draw is made even without bias, so that switching
        bias on does not shift the episode's other random numbers)."""
        self.bias = self.bias_std * rng.standard_normal(N_STATE)

    def _noisy(
        self, rng: np.random.Generator, state: tuple[float, float, float, float]
    ) -> tuple[float, float, float, float]:
        """The noisy sensors' readings of the true ``state`` (only when :attr:`noisy`: the
        draw would shift the episode's random numbers otherwise)."""
        n = (self.bias + self.noise_std * rng.standard_normal(N_STATE)).tolist()
        return state[0] + n[0], state[1] + n[1], state[2] + n[2], state[3] + n[3]

    def observe(
        self,
        rng: np.random.Generator,
        state: tuple[float, float, float, float],
        ref: tuple[float, float, float],
        wheel_radius_m: float,
        high: tuple[float, ...],
    ) -> np.ndarray:
        """The observation (float32, in :data:`~wipcart.core.observation.OBSERVATION_NAMES`
        order) of the true ``state`` ``(psi, theta_w, psi_dot, theta_w_dot)`` (rad, rad/s)
        and the reference ``(x, v, a)`` (m, m/s, m/s^2),
        clipped to ``[-high, high]`` (the space's float32 bounds, as Python floats)."""
        psi, thw, dpsi, dthw = self._noisy(rng, state) if self.noisy else state
        x_ref, v_ref, a_ref = ref
        r_w = wheel_radius_m
        values = (
            psi,
            thw,
            dpsi,
            dthw,
            x_ref / r_w,
            v_ref / r_w,
            a_ref / r_w,
            x_ref - r_w * thw,
            v_ref - r_w * dthw,
        )
        obs = np.array(values, dtype=np.float32)
        # Only a state already past the fall limit or a blow-up can reach the bounds: the
        # check in floats is cheaper than clipping every step (a float inside a float32 bound
        # stays inside when rounded to float32).
        if not _inside(values, high):
            bound = np.array(high, dtype=np.float32)
            np.minimum(obs, bound, out=obs)
            np.maximum(obs, -bound, out=obs)
        return obs


def _inside(values: tuple[float, ...], high: tuple[float, ...]) -> bool:
    """Whether each of the nine values lies in ``[-high, high]`` (False for NaN); unrolled,
    as it runs every step."""
    v0, v1, v2, v3, v4, v5, v6, v7, v8 = values
    h0, h1, h2, h3, h4, h5, h6, h7, h8 = high
    return (
        abs(v0) <= h0
        and abs(v1) <= h1
        and abs(v2) <= h2
        and abs(v3) <= h3
        and abs(v4) <= h4
        and abs(v5) <= h5
        and abs(v6) <= h6
        and abs(v7) <= h7
        and abs(v8) <= h8
    )


class ActionDelay:
    """A queue that makes each action act ``steps`` control periods after it was given."""

    def __init__(self, steps: int) -> None:
        whole = is_number(steps) and math.isfinite(steps) and int(steps) == steps
        if not whole or steps < 0:
            raise ValueError(
                f"action_delay_steps must be a whole number of control steps >= 0, got {steps!r}"
            )
        self.steps = int(steps)
        self._queue: deque[tuple[float, bool]] = deque()
        self._zeros = 0

    def reset(self) -> None:
        """Start the episode with ``steps`` zero actions in flight. They are counted, not
        queued: a delay longer than the episode (no action ever acts) costs no memory."""
        self._queue.clear()
        self._zeros = self.steps

    def push(self, action: float, clipped: bool) -> tuple[float, bool]:
        """Queue ``action`` (with its clipping flag); return the one that acts now (with no
        delay, ``action`` itself: the queue is empty)."""
        self._queue.append((action, clipped))
        if self._zeros:
            self._zeros -= 1
            return 0.0, False
        return self._queue.popleft()
