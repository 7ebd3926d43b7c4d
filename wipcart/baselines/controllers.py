"""The paper's controller and its variants, by name (seed Eq. 7-15).

| name | observer | compensation | scalar observer's ``D`` |
|---|---|---|---|
| ``lqr`` | - (no detector) | - (Eq. 7 only) | - |
| ``lqr_dob`` | scalar tau_d (Eq. 10-11) | fifth term ``f5 tau_d_hat`` (ref. [1]) | identified |
| ``lqr_dob_ff`` | scalar tau_d | reference shift theta_ff, Eq. 15 (**the paper**) | identified |
| ``lqr_dob_ff_handforce`` | scalar tau_d | Eq. 15 (ablation) | fitted to a hand force |
| ``lqr_dob_ff_analytic`` | scalar tau_d | Eq. 15 (ablation) | ``G [1, 1]`` (Eq. 3-4) |
| ``lqr_dob_ff_exact`` | both rows ``d`` | exact static shift | - (closed form) |
| ``lqr_dob_ff_2dof`` | scalar tau_d | Eq. 15 + reference feedforward | identified |
| ``lqr_dob_ff_tuned`` | scalar tau_d | Eq. 15, feedforward on/off | identified for its gains |

``lqr_dob_ff_tuned`` takes its LQR weights, observer settling time and
feedforward switch from the search of ``wipcart tune`` on the scenario's train
split (shipped in ``data/tuned.json``).

The paper's ``D`` is identified by experiment (:mod:`~wipcart.baselines.identification`):
the ``D`` whose Eq. 15 leaves no steady wheel error after a known force at the
hands at two heights and standing on a known slope. Its scalar estimate is then
the equivalent pitch torque ``u . d`` of any constant disturbance, and Eq. 15
applied to it equals the exact shift of the two-row variant: with the
closed-form ``D`` the two are the same compensator (tested to the last digits).

The fifth-term gain cancels the part of the estimated disturbance the wheel
torque reaches directly, ``f5 = -(B^T B)^-1 B^T D``. The two-degree-of-freedom
reference feedforward follows the reference's acceleration at zero pitch
acceleration: the wheel needs ``tau_ff = m22 theta_dd_ref + c_w theta_d_ref`` and
the body the lean ``psi_ff = (m12 + m22) theta_dd_ref / (M_g g l_g)``; ``tau_ff``
is added and ``psi - psi_ff`` regulated.

Controllers take the observation vector (indices in :mod:`wipcart.core.observation`)
and return torques; they do not depend on Gymnasium or MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from wipcart.baselines import calibrated
from wipcart.baselines.detector import DEFAULT_THRESHOLD_NM, SafeHold, SuddenForceDetector
from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import calibrated_weights, lqr_gains, static_wheel_shift_rad
from wipcart.baselines.observer import DisturbanceObserver, gain_for_rate, rate_for_settling_time
from wipcart.core.checks import check_choice
from wipcart.core.observation import N_STATE, REF_WHEEL_ACCEL, REF_WHEEL_ANGLE, REF_WHEEL_RATE

# The paper's Fig. 6, "settling time is approximately 4 s" (its reproduction quotes it
# from here).
OBSERVER_SETTLING_S = 4.0
DIRECTIONS = ("identified", "handforce", "analytic")  # a Variant's scalar-observer D
# What the search of ``wipcart tune`` chooses for lqr_dob_ff_tuned.
TUNED_KEYS = frozenset(
    {"q_diag", "observer_settling_s", "reference_feedforward", "disturbance_direction"}
)


@dataclasses.dataclass(frozen=True)
class Variant:
    """What a named controller is made of; ``label`` names it in the figures' legends."""

    observer: str  # "none", "scalar" or "two_row"
    compensation: str  # "none", "fifth_term", "feedforward" or "exact"
    detector: bool
    label: str
    direction: str | None = None  # the scalar observer's D, one of DIRECTIONS
    reference_feedforward: bool = False
    tuned: bool = False  # parameters from the shipped search for the env's scenario

    def __post_init__(self) -> None:
        if (self.observer == "scalar") != (self.direction in DIRECTIONS):
            raise ValueError(f"a scalar observer needs a direction of {DIRECTIONS}: {self}")


VARIANTS: dict[str, Variant] = {
    "lqr": Variant("none", "none", False, "LQR only (Eq. 7)"),
    "lqr_dob": Variant("scalar", "fifth_term", True, "LQR + DOB (5th term)", "identified"),
    "lqr_dob_ff": Variant(
        "scalar", "feedforward", True, "paper: DOB + FF (identified D)", "identified"
    ),
    "lqr_dob_ff_handforce": Variant(
        "scalar", "feedforward", True, "ablation: D fitted to a hand force", "handforce"
    ),
    "lqr_dob_ff_analytic": Variant(
        "scalar", "feedforward", True, "ablation: D = G [1, 1]", "analytic"
    ),
    "lqr_dob_ff_exact": Variant("two_row", "exact", True, "exact compensation (two rows)"),
    "lqr_dob_ff_2dof": Variant(
        "scalar", "feedforward", True, "paper + reference feedforward", "identified", True
    ),
    "lqr_dob_ff_tuned": Variant(
        "scalar", "feedforward", True, "paper, tuned on the train split", "identified", tuned=True
    ),
}
# PaperController's keyword settings that only some variants read (q_diag and
# reference_feedforward act in every one): the default, and which variants use it. A
# setting the variant would ignore is refused; the safe hold only starts on an alarm.
SETTINGS: dict[str, tuple[Any, Callable[[Variant], bool]]] = {
    "observer_settling_s": (OBSERVER_SETTLING_S, lambda v: v.observer != "none"),
    "disturbance_direction": (None, lambda v: v.observer == "scalar"),  # None: the variant's
    "detector_threshold_nm": (DEFAULT_THRESHOLD_NM, lambda v: v.detector),
    "hold_s": (1.5, lambda v: v.detector),
    "resume_speed_mps": (0.25, lambda v: v.detector),
}


class PaperController:
    """LQR + reduced-order disturbance observer + compensation + collision detector.

    Parameters
    ----------
    params : mapping
        The robot's nominal parameters (keys of :mod:`wipcart.envs.params`); the
        cart's are never used: the controller does not know the cart.
    dt : float
        Control period (s): the robot's ``params["control_period_s"]``, for which its
        shipped ``D`` and the detector's threshold were chosen.
    name : str
        One of :data:`VARIANTS`.
    q_diag : sequence of 4 floats, optional
        LQR state weights (R = 1, which fixes their scale); default: the calibrated
        rule of :mod:`wipcart.baselines.lqr`.
    observer_settling_s : float, optional
        2 % settling time of the observer error (s, > 0); sets ``L``; default
        :data:`OBSERVER_SETTLING_S`.
    disturbance_direction : (4, 1) array, optional
        The scalar observer's ``D``; default: the variant's (``identified`` and
        ``handforce`` from the shipped data of :mod:`~wipcart.baselines.calibrated`,
        which raises :class:`~wipcart.baselines.calibrated.NotCalibrated` for an
        unknown robot; ``analytic`` from the model).
    reference_feedforward : bool, optional
        Add the two-degree-of-freedom reference feedforward; default: the variant's.
    detector_threshold_nm : float, optional
        Alarm level of :class:`~wipcart.baselines.detector.SuddenForceDetector` (N m, > 0);
        default :data:`~wipcart.baselines.detector.DEFAULT_THRESHOLD_NM`.
    hold_s, resume_speed_mps : float, optional
        Safe reaction: reference hold time (s, >= 0; default 1.5) and catch-up speed
        (m/s, > 0; default 0.25).

    Raises
    ------
    ValueError
        For an unknown ``name``, a ``dt`` other than the robot's control period, or a
        setting of :data:`SETTINGS` that the variant does not use.
    """

    def __init__(
        self,
        params: Mapping[str, float],
        dt: float,
        name: str = "lqr_dob_ff",
        *,
        q_diag: Any = None,
        observer_settling_s: float | None = None,
        disturbance_direction: Any = None,
        reference_feedforward: bool | None = None,
        detector_threshold_nm: float | None = None,
        hold_s: float | None = None,
        resume_speed_mps: float | None = None,
    ) -> None:
        self.name = check_choice(name, VARIANTS, "controller")
        self.variant = v = VARIANTS[name]
        given = {
            "observer_settling_s": observer_settling_s,
            "disturbance_direction": disturbance_direction,
            "detector_threshold_nm": detector_threshold_nm,
            "hold_s": hold_s,
            "resume_speed_mps": resume_speed_mps,
        }
        s = _settings(name, given)
        self.dt = _checked_period_s(dt, params)
        self.model = m = LinearModel.from_params(params)
        self.q_diag = np.asarray(calibrated_weights(m) if q_diag is None else q_diag, dtype=float)
        self.gains = lqr_gains(m, self.q_diag)
        self._gains = tuple(float(g) for g in self.gains)
        self.torque_limit_nm = float(params["torque_limit_nm"])
        self.reference_feedforward = (
            v.reference_feedforward
            if reference_feedforward is None
            else bool(reference_feedforward)
        )
        m12, m22 = m.mass_matrix[0, 1], m.mass_matrix[1, 1]
        self._ff = (m22, m.wheel_damping_nms, (m12 + m22) / m.gravity_torque_nm_per_rad)
        self.observer: DisturbanceObserver | None = None
        self.disturbance_direction: np.ndarray | None = None
        self.fifth_gain = 0.0
        if v.observer == "scalar":
            if s["disturbance_direction"] is None:
                d = self._direction(v.direction, params)
            else:
                d = _as_direction(s["disturbance_direction"])
            self.disturbance_direction = np.asarray(d, dtype=float).reshape(4, 1)
            b = m.B.ravel()
            self.fifth_gain = float(-(b @ self.disturbance_direction.ravel()) / (b @ b))
        if v.observer != "none":
            D = self.disturbance_direction if v.observer == "scalar" else m.G
            rate = rate_for_settling_time(s["observer_settling_s"])
            self.observer = DisturbanceObserver(m.A, m.B, D, gain_for_rate(D, rate), self.dt)
        self.hold = SafeHold(s["hold_s"], s["resume_speed_mps"], m.wheel_radius_m, self.dt)
        self.detector: SuddenForceDetector | None = None
        if v.detector:
            self.detector = SuddenForceDetector(
                m.A, m.B, m.G, self.dt, threshold_nm=s["detector_threshold_nm"]
            )
        self.signals: dict[str, Any] = {}
        self.reset()

    def _direction(self, kind: str, params: Mapping[str, float]) -> np.ndarray:
        if kind == "identified":
            return calibrated.identified_direction(params, self.q_diag)
        if kind == "handforce":
            return calibrated.handforce_direction(params, params["test_force_height_m"])
        return self.model.D_analytic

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
        f1, f2 = self._gains[0], self._gains[1]
        gl = self.model.gravity_torque_nm_per_rad
        kind = self.variant.compensation
        if kind == "feedforward":
            return -float(d_hat[0]) * f1 / (gl * f2), 0.0  # Eq. 15
        if kind == "exact":
            return float(static_wheel_shift_rad(self.model, self._gains, d_hat[0], d_hat[1])), 0.0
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
        psi_ff = 0.0
        if self.reference_feedforward and not self.hold.active:
            # A held or catching-up reference does not accelerate.
            accel = float(obs[REF_WHEEL_ACCEL])
            m22, c_w, lean = self._ff
            extra += m22 * accel + c_w * rate_ref
            psi_ff = lean * accel
        raw = (
            f1 * (psi - psi_ff)
            + f2 * (theta - theta_ref - shift)
            + f3 * dpsi
            + f4 * (dtheta - rate_ref)
        )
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


def _settings(name: str, given: dict[str, Any]) -> dict[str, Any]:
    """``given`` (None: not given) with the defaults filled in; refuses one ``name`` ignores."""
    for key, value in given.items():
        uses = SETTINGS[key][1]
        if value is not None and not uses(VARIANTS[name]):
            users = [n for n, v in VARIANTS.items() if uses(v)]
            raise ValueError(
                f"controller {name!r} does not use {key}: drop it, or choose a variant that "
                f"does ({', '.join(users)})"
            )
    return {k: SETTINGS[k][0] if value is None else value for k, value in given.items()}


def _checked_period_s(dt: float, params: Mapping[str, float]) -> float:
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be the control period, a number > 0 s, got {dt!r}")
    period_s = float(params["control_period_s"])
    # An env's dt is its MuJoCo timestep times the substeps: equal up to rounding.
    if not math.isclose(dt, period_s, rel_tol=1e-9):
        raise ValueError(
            f"dt={dt!r} s is not the robot's control period (params['control_period_s'] = "
            f"{period_s!r} s) that its shipped D and detector threshold are for: pass "
            "dt=params['control_period_s'], or set control_period_s in params"
        )
    return dt


def _as_direction(value: Any) -> np.ndarray:
    if isinstance(value, str):
        variants: dict[str, str] = {}
        for n, v in VARIANTS.items():
            if v.direction and not (v.tuned or v.reference_feedforward):
                variants.setdefault(v.direction, n)
        raise ValueError(
            f"disturbance_direction takes an array; for the named directions use the variants "
            f"{variants}, or pass e.g. LinearModel.from_params(params).D_analytic"
        )
    try:
        d = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        d = np.zeros(0)
    if d.size != 4 or not np.isfinite(d).all() or not d.any():
        raise ValueError(
            "disturbance_direction must be 4 finite numbers, not all zero (a (4, 1) D of "
            f"Eq. 5, 1/(kg m^2)); got {value!r}"
        )
    return d.reshape(4, 1)


def make(
    name: str,
    env: Any = None,
    *,
    params: Mapping[str, float] | None = None,
    dt: float | None = None,
    env_id: str | None = None,
    **kwargs: Any,
) -> PaperController:
    """Build the named controller for ``env`` (nominal parameters, dt and id) or for
    ``params``, ``dt`` and (for ``lqr_dob_ff_tuned``) ``env_id``.

    ``kwargs`` go to :class:`PaperController` and win over a tuned variant's shipped
    settings. Unknown names raise ``ValueError`` listing the valid ones.
    """
    if env is not None:
        base = env.unwrapped
        params, dt = base.nominal_params, base.dt
        env_id = base.spec.id if base.spec is not None else env_id
    if params is None or dt is None:
        raise ValueError("pass an env, or both params= and dt=")
    check_choice(name, VARIANTS, "controller")
    if VARIANTS[name].tuned and not TUNED_KEYS <= set(kwargs):
        if env_id is None:
            raise ValueError(
                "lqr_dob_ff_tuned is tuned per scenario: pass env_id= (or an env made with "
                "gym.make, whose spec names it)"
            )
        shipped = calibrated.tuned_settings(params, env_id)
        if "q_diag" in kwargs and "disturbance_direction" not in kwargs:
            del shipped["disturbance_direction"]  # identified for the shipped gains, not these
        kwargs = {**shipped, **kwargs}
    return PaperController(params, dt, name, **kwargs)
