"""The paper's controller and its variants, by name (seed Eq. 7-15).

| name | feedback | observer | compensation | detector |
|---|---|---|---|---|
| ``lqr`` | Eq. 7 | - | - | - |
| ``lqr_dob`` | Eq. 7 | scalar tau_d (Eq. 10-11) | fifth term ``f5 tau_d_hat`` (ref. [1]) | yes |
| ``lqr_dob_ff`` | Eq. 7 | scalar tau_d | reference shift theta_ff of Eq. 15 (the paper) | yes |
| ``lqr_dob_ff_exact`` | Eq. 7 | both rows d = [d_psi, d_theta] | exact static shift | yes |

The fifth-term gain cancels the part of the estimated disturbance the wheel
torque reaches directly, ``f5 = -(B^T B)^-1 B^T D``. The exact shift zeroes the
closed loop's steady wheel error for any constant disturbance: at rest
``tau_w = -d_theta`` and ``M_g g l_g psi = tau_w - d_psi``, and Eq. 7 is solved for
the wheel offset that this needs (DESIGN.md, "Known subtlety").

Controllers take the observation vector (names in
:data:`wipcart.core.observation.OBSERVATION_NAMES`) and return torques; they do
not depend on Gymnasium.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from wipcart.baselines import calibrated
from wipcart.baselines.detector import DEFAULT_THRESHOLD_NM, SafeHold, SuddenForceDetector
from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import lqr_gains
from wipcart.baselines.observer import DisturbanceObserver, gain_for_rate, rate_for_settling_time
from wipcart.core.checks import check_choice
from wipcart.core.observation import N_STATE, REF_WHEEL_ANGLE, REF_WHEEL_RATE

OBSERVER_SETTLING_S = 4.0  # the paper's Fig. 6: "settling time is approximately 4 s"


@dataclasses.dataclass(frozen=True)
class Variant:
    """What a named controller is made of."""

    observer: str  # "none", "scalar" or "two_row"
    compensation: str  # "none", "fifth_term", "feedforward" or "exact"
    detector: bool
    doc: str


VARIANTS: dict[str, Variant] = {
    "lqr": Variant("none", "none", False, "LQR state feedback only (Eq. 7)"),
    "lqr_dob": Variant(
        "scalar", "fifth_term", True, "LQR + scalar observer, estimate as a fifth feedback term"
    ),
    "lqr_dob_ff": Variant(
        "scalar", "feedforward", True, "the paper: LQR + scalar observer + Eq. 15 feedforward"
    ),
    "lqr_dob_ff_exact": Variant(
        "two_row", "exact", True, "LQR + two-row observer + exact static reference shift"
    ),
}


class PaperController:
    """LQR + reduced-order disturbance observer + compensation + collision detector.

    Parameters
    ----------
    params : mapping
        The robot's nominal parameters (keys of :mod:`wipcart.envs.params`); the
        cart's are never used: the controller does not know the cart.
    dt : float
        Control period (s).
    name : str
        One of :data:`VARIANTS`.
    q_diag, r : optional
        LQR weights; default: the calibrated rule of :mod:`wipcart.baselines.lqr`.
    observer_settling_s : float
        2 % settling time of the observer error (s); sets ``L``.
    disturbance_direction : {"identified", "analytic"} or (4, 1) array
        The scalar observer's ``D``: fitted from the known-force experiment
        (:mod:`~wipcart.baselines.identification`, the paper's way; the shipped
        result for this robot, :mod:`~wipcart.baselines.calibrated`), Eq. 3-4's
        ``G [1, 1]``, or given.
    detector_threshold_nm : float
        Alarm level of :class:`~wipcart.baselines.detector.SuddenForceDetector`.
    hold_s, resume_speed_mps : float
        Safe reaction: reference hold time (s) and catch-up speed (m/s).
    """

    def __init__(
        self,
        params: Mapping[str, float],
        dt: float,
        name: str = "lqr_dob_ff",
        *,
        q_diag: Any = None,
        r: float = 1.0,
        observer_settling_s: float = OBSERVER_SETTLING_S,
        disturbance_direction: Any = "identified",
        detector_threshold_nm: float = DEFAULT_THRESHOLD_NM,
        hold_s: float = 1.5,
        resume_speed_mps: float = 0.25,
    ) -> None:
        self.name = check_choice(name, sorted(VARIANTS), "controller")
        self.variant = VARIANTS[name]
        self.dt = float(dt)
        self.model = LinearModel.from_params(params)
        self.gains = lqr_gains(self.model, q_diag, r)
        self._gains = tuple(float(g) for g in self.gains)
        self.torque_limit_nm = float(params["torque_limit_nm"])
        m = self.model
        rate = rate_for_settling_time(observer_settling_s)
        self.observer: DisturbanceObserver | None = None
        self.disturbance_direction: np.ndarray | None = None
        self.fifth_gain = 0.0
        if self.variant.observer == "scalar":
            d_scalar = _scalar_direction(disturbance_direction, m, params)
            self.disturbance_direction = d_scalar
            b = m.B.ravel()
            self.fifth_gain = float(-(b @ d_scalar.ravel()) / (b @ b))
        if self.variant.observer != "none":
            D = self.disturbance_direction if self.variant.observer == "scalar" else m.G
            self.observer = DisturbanceObserver(m.A, m.B, D, gain_for_rate(D, rate), self.dt)
        self.detector: SuddenForceDetector | None = None
        self.hold = SafeHold(hold_s, resume_speed_mps, m.wheel_radius_m, self.dt)
        if self.variant.detector:
            self.detector = SuddenForceDetector(
                m.A, m.B, m.G, self.dt, threshold_nm=detector_threshold_nm
            )
        self.signals: dict[str, Any] = {}
        self.reset()

    def reset(self) -> None:
        """Start a new episode: zero estimates, no alarm, follow the command."""
        if self.observer is not None:
            self.observer.reset()
        if self.detector is not None:
            self.detector.reset()
        self.hold.reset()
        self._pending: tuple[np.ndarray, float] | None = None
        self.signals = {
            "tau_d_hat_nm": np.zeros(self.observer.m if self.observer else 1),
            "theta_ff_rad": 0.0,
            "torque_raw_nm": 0.0,
            "torque_nm": 0.0,
            "detector_statistic_nm": 0.0,
            "detector_alarm": False,
            "safe_hold": False,
        }

    def compensation(self, d_hat: np.ndarray) -> tuple[float, float]:
        """``(theta_shift_rad, extra_torque_nm)`` for the estimate ``d_hat`` (N m)."""
        f1, f2 = self.gains[0], self.gains[1]
        gl = self.model.gravity_torque_nm_per_rad
        kind = self.variant.compensation
        if kind == "feedforward":
            return -float(d_hat[0]) * f1 / (gl * f2), 0.0  # Eq. 15
        if kind == "exact":
            d_psi, d_theta = float(d_hat[0]), float(d_hat[1])
            psi_rest = (-d_theta - d_psi) / gl
            return (f1 * psi_rest + d_theta) / f2, 0.0
        if kind == "fifth_term":
            return 0.0, self.fifth_gain * float(d_hat[0])
        return 0.0, 0.0

    def torque(self, obs: np.ndarray) -> float:
        """Wheel torque (N m, within the limit) for the observation vector ``obs``."""
        self._advance()
        x = np.array(obs[:N_STATE], dtype=float)
        psi, theta, dpsi, dtheta = x.tolist()
        theta_ref, rate_ref = float(obs[REF_WHEEL_ANGLE]), float(obs[REF_WHEEL_RATE])
        sig = self.signals
        if self.detector is not None:
            if self.detector.observe(x):
                self.hold.trigger(theta_ref)
            sig["detector_statistic_nm"] = self.detector.statistic_nm
            sig["detector_alarm"] = self.detector.alarm
        theta_ref, rate_ref = self.hold.reference(theta_ref, rate_ref)
        shift = extra = 0.0
        if self.observer is not None:
            d_hat = self.observer.estimate(x)
            shift, extra = self.compensation(d_hat)
            sig["tau_d_hat_nm"] = d_hat
        f1, f2, f3, f4 = self._gains
        raw = f1 * psi + f2 * (theta - theta_ref - shift) + f3 * dpsi + f4 * (dtheta - rate_ref)
        raw += extra
        if not math.isfinite(raw):
            raise FloatingPointError(f"{self.name} computed a non-finite torque from obs={obs!r}")
        tau = min(self.torque_limit_nm, max(-self.torque_limit_nm, raw))
        self._pending = (x, tau)
        sig["theta_ff_rad"] = shift
        sig["torque_raw_nm"] = raw
        sig["torque_nm"] = tau
        sig["safe_hold"] = self.hold.active
        return tau

    def applied(self, torque_nm: float) -> None:
        """Tell the observers that ``torque_nm`` (N m), not this controller's own command, was
        applied over the period just begun (a residual policy adds to the command)."""
        if self._pending is not None:
            self._pending = (self._pending[0], float(torque_nm))

    def _advance(self) -> None:
        # The observers integrate the previous period once its applied torque is final.
        if self._pending is None:
            return
        x, tau = self._pending
        if self.observer is not None:
            self.observer.update(x, tau)
        if self.detector is not None:
            self.detector.update(x, tau)
        self._pending = None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The env action: torque over the torque limit, shape (1,), float32."""
        return np.array([self.torque(obs) / self.torque_limit_nm], dtype=np.float32)


def _scalar_direction(given: Any, model: LinearModel, params: Mapping[str, float]) -> np.ndarray:
    """The scalar observer's ``D`` (4 x 1) from the ``disturbance_direction`` argument."""
    if not isinstance(given, str):
        return np.asarray(given, dtype=float).reshape(4, 1)
    if given == "identified":
        return calibrated.lookup("D_handforce", params, height_m=params["test_force_height_m"])
    if given == "analytic":
        return model.D_analytic
    raise ValueError(
        f"disturbance_direction must be 'identified', 'analytic' or a (4, 1) array, got {given!r}"
    )


def make(
    name: str,
    env: Any = None,
    *,
    params: Mapping[str, float] | None = None,
    dt: float | None = None,
    **kwargs: Any,
) -> PaperController:
    """Build the named controller for ``env`` (nominal parameters and dt) or ``params`` and ``dt``.

    ``kwargs`` go to :class:`PaperController`. Unknown names raise ``ValueError``
    listing the valid ones.
    """
    if env is not None:
        base = env.unwrapped
        params = base.nominal_params
        dt = base.dt
    if params is None or dt is None:
        raise ValueError("pass an env, or both params= and dt=")
    return PaperController(params, dt, name, **kwargs)
