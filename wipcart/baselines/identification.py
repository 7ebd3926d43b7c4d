"""Least-squares fits of the disturbance direction ``D`` from recorded data (arrays in, arrays out).

"The values of the disturbance matrix D were obtained through experimentation"
(seed, after Eq. 7). The experiments run in the simulator
(:mod:`wipcart.calibration.identify`); this module holds only the fits, so the
controllers never need the simulator.

Hand-force fit (``lqr_dob_ff_handforce``): a horizontal force ``F`` steps on at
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

    ``states`` has shape (N + 1, 4); ``torques_nm`` and ``disturbances_nm`` shape (N,).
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
    by each run's disturbance energy, without letting a residual straddle two runs."""
    ds = [fit_disturbance_direction(s, u, w, model, dt) * (w @ w) for s, u, w in records]
    return sum(ds) / sum(w @ w for _, _, w in records)
