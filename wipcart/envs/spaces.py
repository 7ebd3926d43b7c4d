"""The env's spaces, derived from the compiled model, and the check every action passes."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

V_MAX_MPS = 20.0  # speed bound, far beyond what the motor can reach
A_MAX_MPS2 = 100.0  # acceleration bound
PITCH_RATE_MAX_RADPS = 100.0  # pitch-rate bound, far beyond a falling body's


def action_space() -> gym.spaces.Box:
    """Normalised wheel torque in [-1, 1] (times the actuator's ``ctrlrange``)."""
    return gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


def observation_bounds(model: mujoco.MjModel, params: Mapping[str, float]) -> np.ndarray:
    """Finite bounds in observation order: the ground's length, and speeds far past what the
    motor can reach (Gymnasium warns on infinite bounds)."""
    x_max = float(model.geom("ground").size[0])  # m, half-length of the plane
    r_w = params["wheel_radius_m"]
    return np.array(
        (
            math.pi,
            x_max / r_w,
            PITCH_RATE_MAX_RADPS,
            V_MAX_MPS / r_w,
            x_max / r_w,
            V_MAX_MPS / r_w,
            A_MAX_MPS2 / r_w,
            2 * x_max,
            2 * V_MAX_MPS,
        ),
        dtype=np.float32,
    )


def action_value(action: Any) -> float:
    """The scalar of a (1,)-shaped (or scalar) numeric action; ValueError otherwise or if not
    finite."""
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind in "fiu":
        a = float(action[0])
    else:
        arr = np.asarray(action)
        if arr.dtype.kind not in "fiu":
            # np.asarray(..., float) would read "0.5" or True as a torque.
            raise ValueError(
                f"action must be a number array (normalised wheel torque), got {action!r} of "
                f"dtype {arr.dtype}"
            )
        if arr.shape not in ((1,), ()):
            raise ValueError(
                f"action must have shape (1,) (normalised wheel torque), got shape {arr.shape}"
            )
        a = float(arr.reshape(()))
    if not math.isfinite(a):
        raise ValueError(
            f"action {a!r} is not finite; wipcart rejects NaN/inf actions instead of passing them "
            "to the physics. Check the policy's output."
        )
    return a
