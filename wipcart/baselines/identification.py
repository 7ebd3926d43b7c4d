"""The disturbance direction ``D`` of the scalar observer: fits from recorded data, and its
closed form (arrays in, arrays out).

"The values of the disturbance matrix D were obtained through experimentation"
(seed, after Eq. 7). The experiments run in the simulator
(:mod:`wipcart.calibration.identify`); this module holds only the fits, so the
controllers never need the simulator.

The paper's D (``lqr_dob_ff``): Eq. 15 cancels the steady wheel offset of a
constant disturbance ``d = [d_psi, d_theta]`` exactly when the estimate is the
*equivalent pitch torque* ``u . d``, ``u = [1, 1 - M_g g l_g / f1]`` (at rest
``tau_w = -d_theta`` and ``M_g g l_g psi = tau_w - d_psi``; solve Eq. 7 for the
offset). A scalar observer with ``L = lambda (D^T D)^-1 D^T`` settles at
``tau_hat = w . r`` with ``w = D / (D^T D)`` and ``r = x_dot - A x - B tau_w`` the
model's residual, ``r = -(A x + B tau_w)`` at rest. Each experiment ``j`` (a known
force at the hands, standing on a slope) yields a steady state, hence ``r_j``,
and the wheel offset ``dtheta_j`` that Eq. 15 must cancel, i.e. the estimate
``tau*_j = dtheta_j M_g g l_g f2 / f1`` it needs. :func:`fit_compensating_direction`
solves ``w . r_j = tau*_j`` by least squares and returns ``D = w / (w . w)``.
In closed form (:func:`compensating_direction`), ``D = G v`` with
``v = W^-1 u / (u^T W^-1 u)``, ``W = G^T G``; the two must agree (tested, 0.01 %).

Hand-force fit (``lqr_dob_ff_handforce``, an ablation): a horizontal force ``F`` steps on at
height ``h`` on the body axis; the applied disturbance torque is its moment about
the axle, ``tau_d = F h`` (N m). ``D`` is the least-squares fit of the one-step
prediction residual of the discretised linear model against ``tau_d``::

    x[k+1] - A_d x[k] - B_d tau_w[k] = D_d tau_d[k],      D = Gamma^-1 D_d,

with ``Gamma = int_0^dt exp(A s) ds`` (so ``D`` is the continuous-time column
that the observer uses) and the position rows, zero by structure, set to 0.
"""

from __future__ import annotations

import numpy as np

from wipcart.baselines.linear_model import LinearModel


def fit_disturbance_direction(
    states: np.ndarray,
    torques_nm: np.ndarray,
    disturbances_nm: np.ndarray,
    model: LinearModel,
    dt: float,
) -> np.ndarray:
    """Least-squares ``D`` (4 x 1) from a record of states, applied torques and known ``tau_d``.

    ``states`` has shape (N + 1, 4), rows ``(psi, theta_w, psi_dot, theta_w_dot)`` in rad and
    rad/s, one per control period ``dt`` (s); ``torques_nm`` and ``disturbances_nm`` shape (N,).
    """
    states = np.asarray(states, dtype=float)
    u = np.asarray(torques_nm, dtype=float).ravel()
    w = np.asarray(disturbances_nm, dtype=float).ravel()
    if states.shape != (len(u) + 1, 4) or w.shape != u.shape:
        raise ValueError(
            f"need states (N+1, 4) and N torques and disturbances; got {states.shape}, "
            f"{u.shape}, {w.shape}"
        )
    if not np.any(w):
        raise ValueError("the record has no known disturbance; D cannot be identified")
    ad, bd, gamma = model.discretize(dt)
    residual = states[1:] - states[:-1] @ ad.T - np.outer(u, bd.ravel())
    d_discrete = residual.T @ w / (w @ w)
    d = np.linalg.solve(gamma, d_discrete)
    d[:2] = 0.0
    return d.reshape(4, 1)


def fit_pooled(
    records: list[tuple[np.ndarray, np.ndarray, np.ndarray]], model: LinearModel, dt: float
) -> np.ndarray:
    """:func:`fit_disturbance_direction` over several runs ``(states, torques, tau_d)``, weighted
    by each run's disturbance energy, without letting a residual straddle two runs; ``dt`` is
    the control period (s)."""
    ds = [fit_disturbance_direction(s, u, w, model, dt) * (w @ w) for s, u, w in records]
    return sum(ds) / sum(w @ w for _, _, w in records)


def steady_residual(model: LinearModel, state: np.ndarray, torque_nm: float) -> np.ndarray:
    """``r = -(A x + B tau_w)`` (4,): what the model cannot explain of a state at rest."""
    x = np.asarray(state, dtype=float).reshape(4)
    return -(model.A @ x + model.B.ravel() * float(torque_nm))


def equivalent_pitch_row(model: LinearModel, gains: np.ndarray) -> np.ndarray:
    """``u = [1, 1 - M_g g l_g / f1]``: Eq. 15 is exact when the estimate is ``u . d``."""
    return np.array([1.0, 1.0 - model.gravity_torque_nm_per_rad / float(gains[0])])


def compensating_direction(model: LinearModel, gains: np.ndarray) -> np.ndarray:
    """The closed-form ``D`` (4 x 1) whose scalar estimate is ``u . d`` for every constant ``d``."""
    u = equivalent_pitch_row(model, gains)
    g2 = model.G[2:4, :]
    w_inv_u = np.linalg.solve(g2.T @ g2, u)
    return (model.G @ (w_inv_u / (u @ w_inv_u))).reshape(4, 1)


def fit_compensating_direction(
    residuals: np.ndarray, wheel_offsets_rad: np.ndarray, model: LinearModel, gains: np.ndarray
) -> np.ndarray:
    """Least-squares ``D`` (4 x 1) whose Eq. 15 cancels the measured steady wheel offsets.

    Parameters
    ----------
    residuals : (n, 4) array
        :func:`steady_residual` of each experiment's rest state (rad/s, rad/s^2 rows).
    wheel_offsets_rad : (n,) array
        Each experiment's uncompensated steady wheel offset ``theta_w - theta_ref`` (rad).
    model, gains
        The linear model and the LQR gains ``f`` (Eq. 7) the experiments ran with.
    """
    r = np.atleast_2d(np.asarray(residuals, dtype=float))
    offsets = np.asarray(wheel_offsets_rad, dtype=float).ravel()
    if r.shape != (len(offsets), 4) or len(offsets) < 2:
        raise ValueError(
            f"need residuals of shape (n, 4) and n >= 2 wheel offsets; got {r.shape}, "
            f"{offsets.shape}"
        )
    f1, f2 = float(gains[0]), float(gains[1])
    needed = offsets * model.gravity_torque_nm_per_rad * f2 / f1
    w, *_ = np.linalg.lstsq(r[:, 2:4], needed, rcond=None)
    d = np.zeros(4)
    d[2:] = w / (w @ w)
    return d.reshape(4, 1)
