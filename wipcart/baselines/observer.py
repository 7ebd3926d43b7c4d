"""Reduced-order disturbance observer (seed Eq. 8-11), discretised exactly at the control period.

With the disturbance as a constant state (``d_dot = 0``) and the full state
measured, the observer is (Eq. 10-11)::

    z_dot = -L D z + (-L D L - L A) x - L B tau_w,      d_hat = z + L x,

so that ``d_hat_dot = -L D d_hat + L (x_dot - A x - B tau_w)`` and the error
obeys ``e_dot = -L D e``. Choosing ``L = lambda (D^T D)^-1 D^T`` gives
``L D = lambda I``: every disturbance component converges at the rate
``lambda`` (1/s), and the 2 % settling time is ``-ln(0.02) / lambda``; the
controllers set lambda = 0.978 1/s for 4.0 s, the paper's "approximately 4 s".

``D`` has one column for the paper's scalar ``tau_d`` and two (``G``, the two
rows of Eq. 3-4) for the exact variant; the code is the same. The ODE is
discretised for inputs held over the control period (zero-order hold, the
way ``x`` and ``tau_w`` reach a 100 Hz controller) with the matrix
exponential, not forward Euler.
"""

from __future__ import annotations

import math

import numpy as np

from wipcart.baselines.linear_model import zero_order_hold

SETTLING_FRACTION = 0.02


def gain_for_rate(D: np.ndarray, rate_radps: float) -> np.ndarray:
    """Observer gain ``L = rate (D^T D)^-1 D^T`` so that ``L D = rate I`` (shape m x 4)."""
    if not (math.isfinite(rate_radps) and rate_radps > 0):
        raise ValueError(f"observer rate must be a finite rate > 0 in 1/s, got {rate_radps!r}")
    D = np.atleast_2d(np.asarray(D, dtype=float).reshape(4, -1))
    return rate_radps * np.linalg.solve(D.T @ D, D.T)


def rate_for_settling_time(settling_time_s: float) -> float:
    """Error rate (1/s) whose 2 % settling time is ``settling_time_s``."""
    if not (math.isfinite(settling_time_s) and settling_time_s > 0):
        raise ValueError(f"settling time must be > 0 s, got {settling_time_s!r}")
    return -math.log(SETTLING_FRACTION) / settling_time_s


class DisturbanceObserver:
    """Discrete reduced-order observer of an ``m``-vector disturbance entering along ``D``.

    Parameters
    ----------
    A : (4, 4) array
        Continuous state matrix.
    B : (4, 1) array
        Torque input matrix.
    D : (4, m) array
        Disturbance input matrix (m = 1: the paper's scalar tau_d; m = 2: both rows).
    L : (m, 4) array
        Observer gain; ``L D`` must be positive definite for the error to decay.
    dt : float
        Control period (s) over which ``x`` and ``tau_w`` are held.
    """

    def __init__(
        self, A: np.ndarray, B: np.ndarray, D: np.ndarray, L: np.ndarray, dt: float
    ) -> None:
        D = np.asarray(D, dtype=float).reshape(4, -1)
        L = np.atleast_2d(np.asarray(L, dtype=float))
        m = D.shape[1]
        if L.shape != (m, 4):
            raise ValueError(f"L must have shape ({m}, 4) for D of shape {D.shape}, got {L.shape}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        F = -L @ D
        if np.linalg.eigvals(F).real.max() >= 0:
            raise ValueError(
                "L D must have eigenvalues with positive real part (a stable observer)"
            )
        self.D, self.L, self.dt, self.m = D, L, dt, m
        self.F = F
        self.Gx = -L @ D @ L - L @ A
        self.Gu = -L @ np.asarray(B, dtype=float).reshape(4, 1)
        self.Phi, gamma = zero_order_hold(F, dt)
        self.Gamma_x = gamma @ self.Gx
        self.Gamma_u = (gamma @ self.Gu).ravel()
        # One product per update: z+ = [Gamma_x | Gamma_u | Phi] @ [x, tau, z].
        self._step_matrix = np.hstack([self.Gamma_x, self.Gamma_u[:, None], self.Phi])
        self._inputs = np.zeros(5 + m)
        self.z = np.zeros(m)

    def reset(self, x: np.ndarray | None = None, estimate: np.ndarray | None = None) -> None:
        """Start from ``estimate`` (default 0) at state ``x`` (default 0)."""
        x = np.zeros(4) if x is None else np.asarray(x, dtype=float)
        d0 = np.zeros(self.m) if estimate is None else np.asarray(estimate, dtype=float)
        self.z = d0 - self.L @ x

    def estimate(self, x: np.ndarray) -> np.ndarray:
        """``d_hat = z + L x`` (N m) at the measured state ``x``."""
        return self.z + self.L @ x

    def update(self, x: np.ndarray, torque_nm: float) -> None:
        """Advance one control period with ``x`` and the applied ``torque_nm`` held over it."""
        v = self._inputs
        v[:4] = x
        v[4] = torque_nm
        v[5:] = self.z
        self.z = self._step_matrix @ v

    @property
    def settling_time_s(self) -> float:
        """2 % settling time of the slowest error mode (s)."""
        slowest = -np.linalg.eigvals(self.F).real.max()
        return -math.log(SETTLING_FRACTION) / slowest
