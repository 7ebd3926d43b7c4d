"""LQR state feedback (seed Eq. 7) and the rule that calibrates its weights.

The paper computes ``tau_w = f1 psi + f2 theta_w + f3 psi_dot + f4 theta_w_dot``
by LQR but gives no weights. wipcart fixes them by a written rule (docs/paper.md,
"The paper's controller"):

    Q = diag(100 /rad^2, q_theta /rad^2, 1 /(rad/s)^2, 10 /(rad/s)^2),  R = 1 /(N m)^2,

with ``q_theta`` solved so that the *nominal linear model*'s steady wheel error
on a 10 deg slope, without any compensation, is 0.40 m: the paper's Fig. 10
value. The solve uses the model only, never the simulation, so the simulated
error is a prediction that the tests check (0.3-0.5 m).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import control
import numpy as np
from scipy.optimize import brentq

from wipcart.baselines.linear_model import LinearModel
from wipcart.core.quantities import GRAVITY_MPS2

PITCH_WEIGHT = 100.0
PITCH_RATE_WEIGHT = 1.0
WHEEL_RATE_WEIGHT = 10.0
TORQUE_WEIGHT = 1.0
CALIBRATION_SLOPE_DEG = 10.0
CALIBRATION_ERROR_M = 0.40  # the paper's Fig. 10; its reproduction quotes it from here


def lqr_gains(
    model: LinearModel,
    q_diag: Sequence[float] | None = None,
    r: float = TORQUE_WEIGHT,
) -> np.ndarray:
    """Feedback gains ``f = -K`` of Eq. 7 (N m/rad, N m/rad, N m s/rad, N m s/rad).

    Parameters
    ----------
    model : LinearModel
        The nominal linear model.
    q_diag : sequence of 4 floats, optional
        State weights for ``[psi, theta_w, psi_dot, theta_w_dot]``; by default the
        calibrated weights of :func:`calibrated_weights`.
    r : float
        Torque weight (1/(N m)^2).

    Returns
    -------
    ndarray, shape (4,)
        ``f`` such that ``tau_w = f @ x`` (the reference is subtracted from the wheel terms).
    """
    q = np.asarray(calibrated_weights(model) if q_diag is None else q_diag, dtype=float)
    if q.shape != (4,) or (q < 0).any() or not np.isfinite(q).all():
        raise ValueError(f"q_diag must be 4 finite weights >= 0, got {q_diag!r}")
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"r must be a finite weight > 0, got {r!r}")
    k, _, _ = control.lqr(model.A, model.B, np.diag(q), np.array([[r]]))
    return -np.asarray(k).ravel()


def static_wheel_shift_rad(
    model: LinearModel, gains: np.ndarray, d_psi_nm: float, d_theta_nm: float
) -> float:
    """Wheel angle (rad) by which Eq. 7 rests off its reference under a constant ``d``.

    At rest the body leans ``psi = -(d_psi + d_theta) / (M_g g l_g)`` (the two rows'
    torques balance gravity) and the wheel row leaves ``(f1 psi + d_theta) / f2``: the
    reference shift that cancels ``d`` exactly (``lqr_dob_ff_exact``).
    """
    psi_rest = (-d_theta_nm - d_psi_nm) / model.gravity_torque_nm_per_rad
    return (gains[0] * psi_rest + d_theta_nm) / gains[1]


def static_wheel_error_m(model: LinearModel, gains: np.ndarray, slope_deg: float) -> float:
    """Steady wheel error ``x_ref - x`` (m) of the uncompensated loop on a slope, from Eq. 3-4, 7.

    At rest on slope alpha the wheel row needs ``tau_w = W r_w sin(alpha)``, the
    body leans ``psi = tau_w / (M_g g l_g)`` and Eq. 7 leaves the wheel
    ``(tau_w - f1 psi) / f2`` off its reference: :func:`static_wheel_shift_rad` of the
    slope's wheel-row disturbance ``-tau_w``, times ``r_w`` (the calibration's q_theta was
    solved with this order of operations; keep it to the last bit).
    """
    r_w = model.wheel_radius_m
    tau = model.total_mass_kg * GRAVITY_MPS2 * r_w * math.sin(math.radians(slope_deg))
    psi = tau / model.gravity_torque_nm_per_rad
    return -r_w * (tau - gains[0] * psi) / gains[1]


def calibrated_weights(model: LinearModel) -> np.ndarray:
    """The documented LQR weights with ``q_theta`` solved for a 0.40 m uncompensated error."""

    def error(log_q: float) -> float:
        q = [PITCH_WEIGHT, math.exp(log_q), PITCH_RATE_WEIGHT, WHEEL_RATE_WEIGHT]
        gains = lqr_gains(model, q)
        return static_wheel_error_m(model, gains, CALIBRATION_SLOPE_DEG) - CALIBRATION_ERROR_M

    bracket = (math.log(1e-3), math.log(1e4))
    if error(bracket[0]) * error(bracket[1]) > 0:  # brentq would say only "different signs"
        raise ValueError(
            f"no q_theta in [1e-3, 1e4] gives this robot the calibration's "
            f"{CALIBRATION_ERROR_M} m error on a {CALIBRATION_SLOPE_DEG:g} deg slope: its "
            "parameters lie outside what the paper's weights cover (from Python, lqr_gains "
            "takes its own q_diag)"
        )
    log_q = brentq(error, *bracket, xtol=1e-10)
    return np.array([PITCH_WEIGHT, math.exp(log_q), PITCH_RATE_WEIGHT, WHEEL_RATE_WEIGHT])


MARGIN_GAIN_RANGE = (0.5, 2.0)  # 6 dB either way


def sampled_loop_margins(model: LinearModel, gains: np.ndarray, dt: float) -> dict[str, Any]:
    """Robustness of Eq. 7 sampled at ``dt`` (s) with zero-order hold, on the linear model.

    Returns the closed loop's spectral radius at the nominal gain, the largest one over
    gains scaled by every factor in :data:`MARGIN_GAIN_RANGE` (0.5-2, 6 dB either way, on
    a log grid), and with one extra control period of delay in the loop; ``robust`` is
    True when all three are below 1.
    """
    ad, bd, _ = model.discretize(dt)
    f = np.asarray(gains, dtype=float).reshape(1, 4)

    def radius(a: np.ndarray) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(a))))

    nominal = radius(ad + bd @ f)
    scaled = max(radius(ad + bd @ (k * f)) for k in np.geomspace(*MARGIN_GAIN_RANGE, 25))
    # One period late: the torque computed from x[k] acts over [k+1, k+2).
    delayed = radius(np.block([[ad, bd], [f, np.zeros((1, 1))]]))
    return {
        "spectral_radius": nominal,
        "spectral_radius_gain_0_5_to_2": scaled,
        "spectral_radius_one_period_delay": delayed,
        "robust": max(nominal, scaled, delayed) < 1.0,
    }
