"""The paper's identification of ``D`` "through experimentation", run in the simulator.

``wipcart identify`` runs these experiments for the nominal robot (or one given
with ``--param``) and prints the entry that :mod:`wipcart.baselines.calibrated`
ships in ``wipcart/baselines/data/identified.json`` (``--write`` stores it).

The paper's ``D`` (``D_identified``): three experiments under the plain LQR of
the controller's gains, each held until the robot rests, then averaged over
the last 2 s:

1. and 2. a known horizontal force of :data:`FORCE_N` on the body axis, at each of
   :data:`HEIGHTS_M` above the axle (the observer test of Fig. 6 uses another
   height, 0.6 m, so that it checks the fit rather than repeats it);
3. standing still on the robot's ramp (``ramp_slope_deg``), after RampTraverse's drive
   up it (:data:`SLOPE_SCENE`).

Each gives a rest state and its wheel offset; the least-squares fit of
:func:`wipcart.baselines.identification.fit_compensating_direction` is the ``D``
whose Eq. 15 leaves no steady wheel error in them. The entry also carries the
closed form, which the fit must match (tests: within 0.01 %).

The ablation's ``D`` (``D_handforce``): the robot stands under LQR while forces
of :data:`HANDFORCE_FORCES_N` step on at ``test_force_height_m``; the fit of the
one-step prediction residual (:func:`~wipcart.baselines.identification.fit_pooled`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from wipcart.baselines import PaperController, calibrated
from wipcart.baselines.identification import (
    compensating_direction,
    fit_compensating_direction,
    fit_pooled,
    steady_residual,
)
from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import calibrated_weights, lqr_gains
from wipcart.core.observation import (
    N_STATE,
    OBSERVATION_NAMES,
    REF_WHEEL_ANGLE,
    REF_WHEEL_RATE,
)
from wipcart.envs.params import nominal
from wipcart.envs.physics import Physics
from wipcart.envs.scenarios import SCENARIOS, min_jerk

FORCE_N = 20.0
HEIGHTS_M: tuple[float, float] = (0.4, 0.8)
SLOPE_SCENE = SCENARIOS["ramp_traverse"]  # where the ramp starts, the move up it
REST_S = 40.0  # long enough for the slowest closed-loop mode (0.28 1/s) to settle
AVERAGE_S = 2.0
HANDFORCE_FORCES_N: tuple[float, ...] = (-30.0, -15.0, 15.0, 30.0)
QUIET_S = 1.0  # standing still before each hand force steps on
FORCE_S = 6.0  # how long each hand force acts


def _plain_lqr(
    params: Mapping[str, float], q_diag: Sequence[float] | None, dt: float
) -> Callable[..., float]:
    """Eq. 7 alone, the controller ``lqr`` of weights ``q_diag`` (default: calibrated) at
    period ``dt`` (s), as ``torque(state, ref_rad=0, ref_rate_radps=0)``: the wheel torque
    (N m, within the limit) for ``state`` ``(psi, theta_w, psi_dot, theta_w_dot)`` (rad,
    rad/s) about the wheel reference (rad) and its rate (rad/s)."""
    lqr = PaperController(params, dt, "lqr", q_diag=q_diag)
    obs = np.zeros(len(OBSERVATION_NAMES))

    def torque(state: Sequence[float], ref_rad: float = 0.0, ref_rate_radps: float = 0.0) -> float:
        obs[:N_STATE] = state
        obs[REF_WHEEL_ANGLE], obs[REF_WHEEL_RATE] = ref_rad, ref_rate_radps
        return lqr.torque(obs)

    return torque


def rest_experiment(
    params: Mapping[str, float],
    q_diag: Sequence[float] | None,
    force_n: float = 0.0,
    height_m: float = 0.0,
    on_slope: bool = False,
) -> dict[str, Any]:
    """Run one experiment under the LQR of weights ``q_diag`` (default: calibrated); its rest
    state, averaged over the last :data:`AVERAGE_S` (s).

    Returns the state ``[psi, theta_w, psi_dot, theta_w_dot]``, the wheel torque (N m),
    the wheel offset ``theta_w - theta_ref`` (rad) and the true generalised
    disturbance ``[d_psi, d_theta]`` (N m) at rest, for the record.
    """
    p = {**params, **SLOPE_SCENE.param_defaults}
    physics = Physics(p, with_cart=False, with_ramp=on_slope)
    dt, r_w = physics.control_period_s, p["wheel_radius_m"]
    lqr = _plain_lqr(p, q_diag, dt)
    s = SLOPE_SCENE
    n = round(REST_S / dt)
    n_avg = round(AVERAGE_S / dt)
    rows = []
    for k in range(n):
        t = k * dt
        pos, vel, _ = (
            min_jerk(t, s.move_start_s, s.move_duration_s, s.goal_m)
            if on_slope
            else (0.0, 0.0, 0.0)
        )
        ref, ref_rate = pos / r_w, vel / r_w
        physics.set_pulses(force_n if t >= QUIET_S else 0.0, height_m, 0.0)
        psi, theta, dpsi, dtheta = state = physics.robot_state()
        tau = lqr(state, ref, ref_rate)
        if k >= n - n_avg:
            rows.append([psi, theta, dpsi, dtheta, tau, theta - ref, *physics.disturbance_nm()])
        physics.step(tau)
    mean = np.mean(rows, axis=0)
    return {
        "force_n": force_n,
        "height_m": height_m,
        "slope_deg": p["ramp_slope_deg"] if on_slope else 0.0,
        "state": mean[:4].tolist(),
        "torque_nm": float(mean[4]),
        "wheel_offset_rad": float(mean[5]),
        "true_d_nm": mean[6:8].tolist(),
    }


def experiments(
    params: Mapping[str, float], q_diag: Sequence[float] | None
) -> list[dict[str, Any]]:
    """The three identification experiments (two hand heights, the slope) under the LQR of
    weights ``q_diag`` (default: calibrated)."""
    runs = [rest_experiment(params, q_diag, FORCE_N, h) for h in HEIGHTS_M]
    if params["ramp_slope_deg"] > 0:
        runs.append(rest_experiment(params, q_diag, on_slope=True))
    return runs


def _robot(params: Mapping[str, float]) -> tuple[tuple[str, float], ...]:
    # What the experiments depend on, and what the shipped data are keyed by: the same
    # robot under another scenario's defaults is the same identification.
    return tuple(sorted(calibrated.robot_key(params).items()))


@functools.lru_cache(maxsize=256)
def _paper(key: tuple[tuple[str, float], ...], q_diag: tuple[float, ...]) -> tuple:
    params = nominal(dict(key))
    model = LinearModel.from_params(params)
    gains = lqr_gains(model, q_diag)
    runs = experiments(params, q_diag)
    residuals = [steady_residual(model, e["state"], e["torque_nm"]) for e in runs]
    offsets = [e["wheel_offset_rad"] for e in runs]
    d = fit_compensating_direction(np.array(residuals), np.array(offsets), model, gains)
    return d, runs


def paper_direction(
    params: Mapping[str, float], q_diag: Sequence[float] | None = None
) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """The paper's ``D`` (4 x 1) identified by experiment for the LQR weights ``q_diag``
    (default: the calibrated ones), and the experiments' records."""
    model = LinearModel.from_params(params)
    q = tuple(float(v) for v in (calibrated_weights(model) if q_diag is None else q_diag))
    d, runs = _paper(_robot(params), q)
    return d.copy(), [dict(r) for r in runs]


def handforce_record(
    params: Mapping[str, float], force_n: float, height_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(states, torques, tau_d)`` of the robot standing under the calibrated LQR while
    ``force_n`` (N) acts ``height_m`` above the axle after :data:`QUIET_S`; ``tau_d = F h``
    (N m) per period."""
    physics = Physics(params, with_cart=False, with_ramp=False)
    dt = physics.control_period_s
    n_quiet = round(QUIET_S / dt)
    n_total = n_quiet + round(FORCE_S / dt)
    lqr = _plain_lqr(params, None, dt)
    state = physics.robot_state()
    states, torques, known = [state], [], []
    for k in range(n_total):
        applied = force_n if k >= n_quiet else 0.0
        physics.set_pulses(applied, height_m, 0.0)
        tau = lqr(state)
        physics.step(tau)
        state = physics.robot_state()
        states.append(state)
        torques.append(tau)
        known.append(applied * height_m)
    return np.array(states), np.array(torques), np.array(known)


@functools.lru_cache(maxsize=32)
def _handforce(key: tuple[tuple[str, float], ...], height_m: float) -> np.ndarray:
    params = nominal(dict(key))
    model = LinearModel.from_params(params)
    records = [handforce_record(params, f, height_m) for f in HANDFORCE_FORCES_N]
    return fit_pooled(records, model, params["control_period_s"])


def handforce_direction(params: Mapping[str, float], height_m: float) -> np.ndarray:
    """``D`` (4 x 1) fitted to the acceleration signature of a hand force at ``height_m``."""
    return _handforce(_robot(params), float(height_m)).copy()


def identify(params: Mapping[str, float]) -> dict[str, Any]:
    """Run every identification experiment for the robot of ``params``; the data entry."""
    model = LinearModel.from_params(params)
    q = calibrated_weights(model)
    d, runs = paper_direction(params, q)
    height = params["test_force_height_m"]
    return {
        "robot": calibrated.robot_key(params),
        "q_diag": q.tolist(),
        "D_identified": d.ravel().tolist(),
        "D_closed_form": compensating_direction(model, lqr_gains(model, q)).ravel().tolist(),
        "experiments": runs,
        "handforce_height_m": height,
        "D_handforce": handforce_direction(params, height).ravel().tolist(),
        "command": "wipcart identify --write",
    }


def write_entry(entry: dict[str, Any]) -> None:
    """Store ``entry`` in the shipped data file, replacing one for the same robot."""
    calibrated.store(
        calibrated.IDENTIFIED_FILE,
        entry,
        "Disturbance directions D (4 x 1, 1/(kg m^2)) identified by experiment per robot; "
        "written by `wipcart identify --write`, read by wipcart.baselines.calibrated.",
        key=("robot",),
    )
