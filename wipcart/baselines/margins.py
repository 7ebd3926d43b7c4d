"""Gain and phase margins of a classical row's sampled loop, with its delay, by python-control.

The loop is broken at the plant input (the wheel torque), the classical place for a
single-input loop: the linear model sampled with zero-order hold at the control period,
``delay_steps`` periods of computation delay, and the controller as the linear system
from the measured state to its torque, its disturbance observer and compensation inside
(the observer is fed the controller's own command, as the code does). The reference, the
torque limit and the collision detector's hold are left out: they do not act on a small
perturbation about the upright equilibrium.

The sensing is ideal plus the delay: the IMU's complementary filter, which feeds the
robot's own acceleration back into its pitch estimate, is not in this linear loop (the
robustness grid, :mod:`wipcart.experiments.benchmark.robustness`, measures what it does).

The plant is open-loop unstable (the pendulum falls without feedback), so the loop is
stable for loop gains in an interval around 1: the *gain margin* reported is the smaller
of how far the gain may rise and how far it may fall before the closed loop goes unstable
(dB), the *phase margin* the smallest over the gain crossovers (deg).
"""

from __future__ import annotations

import math
from typing import Any

import control
import numpy as np

from wipcart.baselines.controllers import PaperController


def controller_system(c: PaperController) -> control.StateSpace:
    """The controller as a discrete linear system from the state ``x`` (4) to its torque
    (N m), at its control period.

    Without an observer it is the static gain ``F``; with one, its state is the observer's
    ``z`` and ``u = F x + k (z + L x)`` with ``k`` the torque per N m of estimate that the
    compensation adds (linear in the estimate; read from :meth:`PaperController.compensation`).
    """
    f = np.asarray(c.gains, dtype=float).reshape(1, 4)
    obs = c.observer
    if obs is None:
        return control.ss([], [], [], f, c.dt)
    f2 = c.gains[1]
    k = np.zeros((1, obs.m))
    for j in range(obs.m):
        unit = np.zeros(obs.m)
        unit[j] = 1.0
        shift, extra = c.compensation(unit)
        k[0, j] = -f2 * shift + extra
    feed = f + k @ obs.L
    gamma_u = obs.Gamma_u.reshape(obs.m, 1)
    a = obs.Phi + gamma_u @ k
    b = obs.Gamma_x + gamma_u @ feed
    return control.ss(a, b, k, feed, c.dt)


def loop_transfer(c: PaperController, delay_steps: int) -> control.StateSpace:
    """The loop at the plant input, negative-feedback convention: ``-C(z) P(z) z^-d``."""
    if not (isinstance(delay_steps, int) and not isinstance(delay_steps, bool)) or delay_steps < 0:
        raise ValueError(
            f"delay_steps must be a whole number of control periods >= 0, got {delay_steps!r}"
        )
    ad, bd, _ = c.model.discretize(c.dt)
    plant = control.ss(ad, bd, np.eye(4), np.zeros((4, 1)), c.dt)
    loop = -(controller_system(c) * plant)
    if delay_steps:
        den = [1.0] + [0.0] * delay_steps
        loop = loop * control.ss(control.tf([1.0], den, c.dt))
    return loop


# Frequencies of the phase margin's search (rad/s), up to the sampled loop's Nyquist
# frequency; python-control's polynomial crossover finder reports spurious crossovers on
# these loops (their observer's slow modes nearly cancel), a dense grid does not.
FREQUENCY_POINTS = 20000


def _stable(loop: control.StateSpace, gain: float) -> bool:
    """Whether the closed loop with ``gain`` times ``loop`` is stable (poles in the unit disc)."""
    return bool(np.max(np.abs(control.poles(control.feedback(gain * loop, 1)))) < 1.0)


def _gain_limit(loop: control.StateSpace, factor: float) -> float:
    """The gain (from 1 in steps of ``factor``, then bisected) at which the loop goes
    unstable; ``inf`` or 0 if it stays stable to 1e3 or 1e-3."""
    inside, k = 1.0, factor
    while _stable(loop, k):
        inside, k = k, k * factor
        if k > 1e3 or k < 1e-3:
            return math.inf if factor > 1 else 0.0
    for _ in range(40):  # bisect on the log scale to 1e-12 of the ratio
        mid = math.sqrt(inside * k)
        inside, k = (mid, k) if _stable(loop, mid) else (inside, mid)
    return math.sqrt(inside * k)


def _phase_margin_deg(loop: control.StateSpace, dt: float) -> float:
    """Smallest distance of the loop's phase from -180 deg where its gain crosses 1."""
    omega = np.geomspace(1e-3, math.pi / dt, FREQUENCY_POINTS)
    response = control.frequency_response(loop, omega)
    h = np.asarray(response.complex).ravel()
    mag = np.abs(h)
    crossings = np.flatnonzero(np.diff(np.sign(mag - 1.0)))
    if not crossings.size:
        return math.inf
    distances = []
    for i in crossings:
        t = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        point = h[i] + t * (h[i + 1] - h[i])
        distances.append(abs(math.degrees(math.pi - abs(np.angle(point)))))
    return float(min(distances))


def margins(c: PaperController, delay_steps: int = 1) -> dict[str, Any]:
    """Gain margin (dB, the smaller of up and down), phase margin (deg) and closed-loop
    stability of ``c``'s sampled loop with ``delay_steps`` periods of delay.

    Returns
    -------
    dict
        ``gain_margin_db`` (the smaller of ``gain_up_db`` and ``gain_down_db``: how far the
        loop gain may rise and fall before a closed-loop pole leaves the unit disc, by
        bisection on the poles; ``inf`` beyond 60 dB), ``phase_margin_deg`` (at the gain
        crossovers of the frequency response), ``stable`` (the closed loop at gain 1) and
        ``delay_steps``.
    """
    loop = loop_transfer(c, delay_steps)
    stable = _stable(loop, 1.0)
    up = _gain_limit(loop, 1.25) if stable else 1.0
    down = _gain_limit(loop, 0.8) if stable else 1.0
    up_db = 20.0 * math.log10(up) if math.isfinite(up) else math.inf
    down_db = -20.0 * math.log10(down) if down > 0 else math.inf
    return {
        "delay_steps": int(delay_steps),
        "stable": stable,
        "gain_up_db": up_db,
        "gain_down_db": down_db,
        "gain_margin_db": min(up_db, down_db),
        "phase_margin_deg": _phase_margin_deg(loop, c.dt) if stable else 0.0,
    }
