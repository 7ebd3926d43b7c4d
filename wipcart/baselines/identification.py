"""Identify the disturbance direction ``D`` the way the paper did: a known force at a known point.

"The values of the disturbance matrix D were obtained through experimentation"
(seed, after Eq. 7); the test "involved applying a known force onto a
predefined location on the robot making calculation of the applied
disturbance torque simple" (Fig. 5). wipcart repeats that in simulation:
the robot stands under LQR; a horizontal force ``F`` steps on at height ``h``
on the body axis; the applied disturbance torque is its moment about the
axle, ``tau_d = F h`` (N m). ``D`` is the least-squares fit of the one-step
prediction residual of the discretised linear model against ``tau_d``::

    x[k+1] - A_d x[k] - B_d tau_w[k] = D_d tau_d[k],      D = Gamma^-1 D_d,

with ``Gamma = int_0^dt exp(A s) ds`` (so ``D`` is the continuous-time column
that the observer uses) and the position rows, zero by structure, set to 0.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.linalg import expm

from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import lqr_gains

IDENTIFICATION_FORCES_N: tuple[float, ...] = (-30.0, -15.0, 15.0, 30.0)


def discretize(model: LinearModel, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero-order-hold ``(A_d, B_d, Gamma)`` of the model at period ``dt`` (s)."""
    aug = np.zeros((8, 8))
    aug[:4, :4] = model.A * dt
    aug[:4, 4:] = np.eye(4) * dt
    e = expm(aug)
    gamma = e[:4, 4:]
    return e[:4, :4], gamma @ model.B, gamma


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
    ad, bd, gamma = discretize(model, dt)
    residual = states[1:] - states[:-1] @ ad.T - np.outer(u, bd.ravel())
    d_discrete = residual.T @ w / (w @ w)
    d = np.linalg.solve(gamma, d_discrete)
    d[:2] = 0.0
    return d.reshape(4, 1)


def identify_disturbance_direction(
    params: Mapping[str, float],
    forces_n: Sequence[float] = IDENTIFICATION_FORCES_N,
    height_m: float | None = None,
    duration_s: float = 6.0,
) -> np.ndarray:
    """Run the known-force experiment on the MuJoCo model of ``params`` and fit ``D`` (4 x 1).

    ``height_m`` defaults to ``params["test_force_height_m"]``; each force acts
    for ``duration_s`` after one second of standing.
    """
    key = tuple(sorted(params.items()))
    return _identify(key, tuple(float(f) for f in forces_n), height_m, float(duration_s)).copy()


@functools.lru_cache(maxsize=32)
def _identify(
    key: tuple[tuple[str, float], ...],
    forces_n: tuple[float, ...],
    height_m: float | None,
    duration_s: float,
) -> np.ndarray:
    # Imported here: the physics layer pulls in MuJoCo, which the rest of the
    # controller code does not need.
    from wipcart.envs.physics import Physics

    params = dict(key)
    h = params["test_force_height_m"] if height_m is None else height_m
    model = LinearModel.from_params(params)
    gains = lqr_gains(model)
    states, torques, known = [], [], []
    dt = None
    for force in forces_n:
        physics = Physics(params, with_cart=False, with_ramp=False)
        dt = physics.control_period_s
        n_quiet = round(1.0 / dt)
        n_total = n_quiet + round(duration_s / dt)
        x = np.array(physics.robot_state())
        run_states, run_u, run_w = [x], [], []
        for k in range(n_total):
            applied = force if k >= n_quiet else 0.0
            physics.set_pulses(applied, h, 0.0)
            tau = float(np.clip(gains @ x, -physics.torque_limit_nm, physics.torque_limit_nm))
            physics.step(tau)
            x = np.array(physics.robot_state())
            run_states.append(x)
            run_u.append(tau)
            run_w.append(applied * h)
        states.append(np.array(run_states))
        torques.append(np.array(run_u))
        known.append(np.array(run_w))
    # Stack runs without letting a residual straddle two of them.
    ds = [
        fit_disturbance_direction(s, u, w, model, dt) * (w @ w)
        for s, u, w in zip(states, torques, known, strict=True)
    ]
    weight = sum(w @ w for w in known)
    return sum(ds) / weight
