"""A controller of your own, benchmarked beside the shipped rows (docs/controllers.md).

LQR with the paper's weights plus integral action on the wheel's tracking error (an LQI):
the classical alternative to a disturbance observer, which pushes back on the cart's
friction and the slope by integrating the error they leave. Run it against the paper's
controller on 20 test episodes::

    wipcart benchmark --env wipcart/PushCartRamp-v2 \\
        --controllers lqr_dob_ff,examples/my_controller.py:make --episodes 20 --out lqi
"""

from __future__ import annotations

import numpy as np

from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import calibrated_weights, lqr_gains
from wipcart.core.observation import (
    PITCH,
    PITCH_RATE,
    REF_WHEEL_ANGLE,
    REF_WHEEL_RATE,
    WHEEL_ANGLE,
    WHEEL_RATE,
)


class Lqi:
    """``u = f . (x - x_ref) + k_i * integral of (theta_w - theta_ref) dt``, in N m.

    Parameters
    ----------
    params : mapping
        The robot's nominal parameters (``env.unwrapped.nominal_params``).
    dt_s : float
        Control period in s.
    integral_rate_per_s : float
        ``k_i`` as a multiple of the wheel-angle gain per second.
    """

    def __init__(self, params: dict, dt_s: float, integral_rate_per_s: float = 0.5) -> None:
        model = LinearModel.from_params(params)
        self.gains_nm = lqr_gains(model, calibrated_weights(model))
        self.k_i = integral_rate_per_s * self.gains_nm[1]  # N m / (rad s)
        self.dt_s = dt_s
        self.torque_limit_nm = params["torque_limit_nm"]
        self.integral_rad_s = 0.0

    def reset(self) -> None:
        self.integral_rad_s = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)  # the env's float32, computed on in float64
        wheel_error_rad = obs[WHEEL_ANGLE] - obs[REF_WHEEL_ANGLE]
        self.integral_rad_s += wheel_error_rad * self.dt_s
        f_pitch, f_wheel, f_pitch_rate, f_wheel_rate = self.gains_nm
        torque_nm = (
            f_pitch * obs[PITCH]
            + f_wheel * wheel_error_rad
            + f_pitch_rate * obs[PITCH_RATE]
            + f_wheel_rate * (obs[WHEEL_RATE] - obs[REF_WHEEL_RATE])
            + self.k_i * self.integral_rad_s
        )
        return np.clip([torque_nm / self.torque_limit_nm], -1.0, 1.0).astype(np.float32)


def make(env) -> Lqi:
    """The factory wipcart calls: the controller for ``env``'s nominal robot."""
    return Lqi(dict(env.unwrapped.nominal_params), env.unwrapped.dt)
