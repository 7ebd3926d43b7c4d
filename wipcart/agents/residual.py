"""Residual policies: ``tau = tau_baseline + s * tau_max * a`` (docs/learned.md).

:class:`ResidualComposer` is the one place where a learned action and a
baseline's torque are combined and where the learner's observation is built;
the training wrapper (:class:`wipcart.agents.wrapper.ResidualWrapper`) and the evaluation adapter
(:class:`wipcart.agents.policies.LearnedPolicy`) both use it, so a policy sees
exactly at evaluation what it saw in training.

The learner's observation is the env's observation, followed, if
``include_signals``, by the baseline's internal signals: the disturbance
estimate (two entries; the scalar observer fills the first), the reference
shift ``theta_ff`` (rad), the baseline's own action (normalised torque) and
whether its safe hold is active (0/1); then, for each look-ahead ``tau`` of
``preview_s``, how far the reference will have moved ``tau`` seconds from now,
``(x_ref(t + tau) - x_ref(t)) / r_w`` (rad, the units of the observation's reference).
The reference is planned ahead (a min-jerk move known at reset), so a learner may
see it in advance, as a preview controller would; the classical rows do not. With
``base=None`` the learner acts alone (pure RL) and ``scale`` is 1.

``residual_inputs="reference"`` gives the learner the reference alone: the
observation's reference entries (``x, v, a`` of the move, in rad, rad/s, rad/s^2) and
the preview,
none of the state nor the baseline's signals. Such a residual is a learned
feedforward: what it adds depends on the time and the planned move only, so the closed
loop's feedback, and with it its stability margins, stay the baseline's for every cart.
Its torque still adds to the baseline's: where the sum saturates the motor (a cart far
heavier than in training) it can still make the robot fall. With ``hold_zero`` the
detector's safe hold, which the state triggers, still zeroes it.

``hold_zero``: while the baseline's collision detector holds the reference (a
bump was detected), the residual is zero, so that the learner cannot undo the
safe reaction; the baseline alone acts until the hold ends.

``fade_above`` ``g`` (a fraction of the torque limit) scales the residual by
``clip((1 - |a_base|) / (1 - g), 0, 1)``: near saturation the baseline needs the motor to
keep the robot up, and a residual that extrapolates (a cart heavier than in training) must
not cancel its stabilising torque (docs/learned.md, "The fade near saturation").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from wipcart.agents import external
from wipcart.baselines import VARIANTS, PaperController
from wipcart.calibration.factory import controller
from wipcart.core.checks import check_choice, fade_fraction, preview_horizons
from wipcart.core.observation import REF_WHEEL_ACCEL, REF_WHEEL_ANGLE
from wipcart.envs.spaces import action_value

SIGNAL_NAMES: tuple[str, ...] = (
    "base_d_psi_hat_nm",
    "base_d_theta_hat_nm",
    "base_theta_ff_rad",
    "base_action",
    "base_safe_hold",
)
# Observation bounds of the signals: far beyond what a standing robot produces.
_SIGNAL_HIGH = np.array([1e3, 1e3, 1e4, 1.0, 1.0], dtype=np.float32)
_PREVIEW_HIGH = 1e4  # rad of wheel angle: far beyond any scenario's move
# What the learner sees: everything, or the reference alone (a learned feedforward).
RESIDUAL_INPUTS = ("all", "reference")
_REFERENCE = slice(REF_WHEEL_ANGLE, REF_WHEEL_ACCEL + 1)

# Policies trained before the safe-hold flag joined the signals saw the first four.
LEGACY_SIGNALS = SIGNAL_NAMES[:4]
# What a base's ``signals`` mapping must hold for the learner to see :data:`SIGNAL_NAMES`:
# the disturbance estimate (N m; a number or two), the reference shift (rad), the safe hold.
BASE_SIGNAL_KEYS = ("tau_d_hat_nm", "theta_ff_rad", "safe_hold")


def _own(base: str) -> bool:
    """``base`` names a controller of your own, not one of wipcart's baselines."""
    return base not in VARIANTS and external.is_spec(base)


def check_base(base: str | None, error: type[Exception] = ValueError) -> str | None:
    """None for no base (``None`` or ``"none"``); else the base as a policy records it: a
    baseline of :data:`~wipcart.baselines.VARIANTS`, or a controller of your own
    (:mod:`wipcart.agents.external`; a file's path made absolute). ``error`` lists both."""
    if base in (None, "none"):
        return None
    if _own(base):
        return external.absolute(base)
    hint = (
        ", or a controller of your own as package.module:make, path/to/file.py:make or an "
        f"entry point of {external.ENTRY_POINT_GROUP} (docs/controllers.md)"
    )
    return check_choice(base, ["none", *sorted(VARIANTS)], "--base", error, hint)


def check_residual_inputs(residual_inputs: str, base: str | None) -> None:
    """Refuse ``residual_inputs`` other than ``"all"`` for a policy acting alone (ValueError)."""
    if base in (None, "none") and residual_inputs != "all":
        raise ValueError(
            f"residual_inputs {residual_inputs!r} needs a base controller: a policy acting "
            "alone must see the state to balance; name a base or use residual_inputs 'all'"
        )


def residual_settings(
    base: str | None,
    scale: float,
    include_signals: bool,
    *,
    hold_zero: bool = False,
    preview_s: Sequence[float] | None = None,
    residual_inputs: str = "all",
    fade_above: float | None = None,
) -> dict[str, Any]:
    """What a residual really uses: without a baseline the policy acts alone (scale 1, no
    signals, no hold, no fade; a preview of the reference, ``preview_s`` look-aheads in s,
    either way); with ``residual_inputs="reference"`` it sees no signals. Training records
    these in the manifest; evaluation rebuilds from them. ValueError for a ``scale`` that is
    not a finite number > 0 (with or without a baseline) and for impossible inputs."""
    alone = base in (None, "none")
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(
            f"residual scale must be a finite number > 0 (the residual's reach, a fraction of"
            f" the torque limit, e.g. 0.3), got {scale!r}"
        )
    check_choice(residual_inputs, RESIDUAL_INPUTS, "residual_inputs")
    check_residual_inputs(residual_inputs, base)
    fade_above = fade_fraction(fade_above)
    signals = bool(include_signals) and not alone and residual_inputs == "all"
    return {
        "base": "none" if alone else base,
        "residual_scale": 1.0 if alone else float(scale),
        "include_signals": signals,
        "signals": list(SIGNAL_NAMES) if signals else [],
        "hold_zero": bool(hold_zero) and not alone,
        "preview_s": [float(tau) for tau in preview_s or ()],
        "residual_inputs": residual_inputs,
        "fade_above": None if alone else fade_above,
    }


class ReferencePreview:
    """The reference's displacement ahead of now, ``(x_ref(t + tau) - x_ref(t)) / r_w`` (rad)
    for each look-ahead ``tau`` (s) of ``horizons_s``, read once per control period.

    Parameters
    ----------
    reference : callable
        ``t_s -> (x_ref m, velocity m/s, acceleration m/s^2)``, the env's planned reference.
    dt_s : float
        Control period (s): the clock advances by it on every :meth:`next`.
    wheel_radius_m : callable
        ``() -> r_w`` (m), the episode's wheel radius: converts the displacement to the
        observation's wheel-angle units.
    horizons_s : sequence of float
        The look-aheads (s), each > 0.

    Notes
    -----
    The clock counts control periods from the reset; ``dt_s`` is the env's at construction
    (no episode may change it).
    """

    def __init__(
        self,
        reference: Callable[[float], tuple[float, float, float]],
        dt_s: float,
        wheel_radius_m: Callable[[], float],
        horizons_s: Sequence[float],
    ) -> None:
        self.horizons_s = preview_horizons(horizons_s)
        self._reference, self._dt, self._r_w = reference, float(dt_s), wheel_radius_m
        self._out = np.zeros(len(self.horizons_s), dtype=np.float32)
        self._k = 0

    def reset(self) -> None:
        """Back to t = 0 (the env's clock after a reset)."""
        self._k = 0

    def next(self) -> np.ndarray:
        """The preview at the current control step; then the clock moves one period on. The
        array is a buffer that the next call overwrites (the composer copies it at once)."""
        t = self._k * self._dt
        self._k += 1
        now = self._reference(t)[0]
        r_w = self._r_w()
        for i, tau in enumerate(self.horizons_s):
            self._out[i] = (self._reference(t + tau)[0] - now) / r_w
        return self._out


class ResidualComposer:
    """Combine a baseline's action with a learned residual; build the learner's observation.

    Parameters
    ----------
    base : PaperController, ExternalBase or None
        The baseline under the residual, or None for a policy that acts alone.
    scale : float
        Residual scale ``s``: the learned action moves the normalised torque by at
        most ``s`` (``s * tau_max`` N m).
    include_signals : bool
        Append the baseline's internal signals to the learner's observation
        (ignored without a baseline).
    hold_zero : bool
        Zero the residual while the baseline's safe hold is active.
    signals : tuple of str
        Which of :data:`SIGNAL_NAMES` (a prefix) the learner sees.
    preview : ReferencePreview or None
        The reference ahead, appended after the signals (with or without a baseline).
    inputs : {"all", "reference"}
        ``"reference"``: the learner sees the observation's reference entries and the
        preview only (no state, no signals; needs a baseline).
    fade_above : float or None
        Fade the residual out as the base's ``|action|`` rises from this to 1; None: never.
    """

    def __init__(
        self,
        base: PaperController | ExternalBase | None,
        scale: float,
        include_signals: bool,
        *,
        hold_zero: bool = False,
        signals: tuple[str, ...] = SIGNAL_NAMES,
        preview: ReferencePreview | None = None,
        inputs: str = "all",
        fade_above: float | None = None,
    ) -> None:
        if tuple(signals) != SIGNAL_NAMES[: len(signals)]:
            raise ValueError(f"signals must be a prefix of {SIGNAL_NAMES}, got {signals!r}")
        self.base = base
        self._n_signals = len(signals)
        settings = residual_settings(
            None if base is None else "base",
            scale,
            include_signals,
            hold_zero=hold_zero,
            residual_inputs=inputs,
            fade_above=fade_above,
        )
        self.inputs = inputs
        self.fade_above = settings["fade_above"]
        self.scale = settings["residual_scale"]
        self.include_signals = settings["include_signals"]
        self.hold_zero = settings["hold_zero"]
        self.preview = preview
        self._base_action = 0.0
        self._extra = np.zeros(len(SIGNAL_NAMES), dtype=np.float32)

    @property
    def n_signals(self) -> int:
        """How many of the baseline's signals the learner's observation has."""
        return self._n_signals if self.include_signals else 0

    def observation_space(self, env_space: gym.spaces.Box) -> gym.spaces.Box:
        """The learner's observation space for an env with ``env_space``."""
        n_preview = 0 if self.preview is None else len(self.preview.horizons_s)
        if not (self.n_signals or n_preview) and self.inputs == "all":
            return env_space
        seen = env_space.high if self.inputs == "all" else env_space.high[_REFERENCE]
        high = np.concatenate(
            [seen, _SIGNAL_HIGH[: self.n_signals], np.full(n_preview, _PREVIEW_HIGH)]
        )
        high = high.astype(np.float32)
        return gym.spaces.Box(-high, high, dtype=np.float32)

    def reset(self) -> None:
        """Start a new episode: the baseline's observer and detector, the preview's clock."""
        if self.base is not None:
            self.base.reset()
        if self.preview is not None:
            self.preview.reset()

    @property
    def base_action(self) -> float:
        """The baseline's normalised action for the last observation (0 without a baseline)."""
        return self._base_action

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """Run the baseline on the env's ``obs`` and return the learner's view. Call it once
        per env step, after :meth:`reset` for each episode: the preview's clock counts calls."""
        parts = [obs if self.inputs == "all" else obs[_REFERENCE].copy()]
        if self.base is not None:
            self._base_action = float(self.base(obs)[0])
            if self.include_signals:
                parts.append(self._signals())
        if self.preview is not None:
            parts.append(self.preview.next())
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def _signals(self) -> np.ndarray:
        sig = self.base.signals
        d_hat = np.ravel(sig["tau_d_hat_nm"])
        extra = self._extra
        extra[0] = d_hat[0]
        extra[1] = d_hat[1] if len(d_hat) > 1 else 0.0
        extra[2] = sig["theta_ff_rad"]
        extra[3] = self._base_action
        extra[4] = float(sig["safe_hold"])
        np.clip(extra, -_SIGNAL_HIGH, _SIGNAL_HIGH, out=extra)
        return extra[: self._n_signals]

    def compose(self, action: np.ndarray) -> np.ndarray:
        """The env action for the learned ``action`` after the last :meth:`observe`."""
        a = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        if not math.isfinite(a):
            # Clipping would turn NaN into full reverse torque without a word; the env
            # refuses non-finite actions, and so does the composer.
            raise FloatingPointError(
                f"the learned policy returned a non-finite action {a!r}: its weights have "
                "probably diverged; retrain it (e.g. with a lower learning rate)"
            )
        if self.hold_zero and self.base.hold.active:
            a = 0.0
        if self.fade_above is not None:
            a *= min(1.0, max(0.0, (1.0 - abs(self._base_action)) / (1.0 - self.fade_above)))
        env_action = np.array(
            [min(1.0, max(-1.0, self._base_action + self.scale * a))], dtype=np.float32
        )
        applied = float(env_action[0])
        if self.base is not None and applied != self._base_action:
            # The baseline's observer must integrate the torque really applied, or it
            # would read the residual as a disturbance.
            self.base.applied(applied * self.base.torque_limit_nm)
        return env_action


class _SignalledHold:
    """The safe hold of a base of your own: active while its signals say ``safe_hold``."""

    def __init__(self, base: ExternalBase) -> None:
        self._base = base

    @property
    def active(self) -> bool:
        return bool(self._base.signals.get("safe_hold", False))


class ExternalBase:
    """A controller of your own (:mod:`wipcart.agents.external`) as a residual's base.

    The residual adds to the controller's action, both normalised torques (the protocol's
    action), and the sum is clipped to [-1, 1]; the controller's own action is clipped to
    [-1, 1] first, as the env would. Beyond the protocol the composer uses, where the
    controller has them:

    - ``applied(action)``: called when the residual changed the action, with the action the
      env is sent (normalised, in [-1, 1]), before the next observation. A base whose state
      integrates its own output (an observer of the torque) needs it, or it reads the
      residual as a disturbance; a base without it is not told.
    - ``signals``: a mapping with :data:`BASE_SIGNAL_KEYS`, updated on every call: required
      when the learner sees the base's signals (``include_signals`` with
      ``residual_inputs`` ``"all"``, the shipped configs' default); its ``safe_hold`` (a
      truth value) zeroes the residual under ``hold_zero``. Without it the hold never comes.

    Parameters
    ----------
    spec : str
        The controller's spec.
    env : gymnasium.Env
        The env it is built for (``make(env)``).
    needs_signals : bool
        The learner sees the base's signals: refuse a controller without them
        (:class:`~wipcart.agents.external.ExternalControllerError`).
    """

    def __init__(self, spec: str, env: gym.Env, *, needs_signals: bool) -> None:
        self.spec = spec
        self.controller = external.build(spec, env)
        self.torque_limit_nm = float(env.unwrapped.nominal_params["torque_limit_nm"])
        self._applied = getattr(self.controller, "applied", None)
        self.hold = _SignalledHold(self)
        sig = getattr(self.controller, "signals", None)
        missing = [k for k in BASE_SIGNAL_KEYS if not isinstance(sig, Mapping) or k not in sig]
        if needs_signals and missing:
            raise external.ExternalControllerError(
                f"{spec}(env) returned a {type(self.controller).__name__!r} without signals "
                f"{missing}, which the learner sees with include_signals (the training configs' "
                "default); train with --set include_signals=false, or give the controller a "
                "mapping `signals` with tau_d_hat_nm (N m), theta_ff_rad (rad) and safe_hold "
                "(bool), updated on every call"
            )

    @property
    def signals(self) -> Mapping[str, Any]:
        """The controller's ``signals`` (empty without them)."""
        return getattr(self.controller, "signals", None) or {}

    def reset(self) -> None:
        self.controller.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        try:
            a = action_value(self.controller(obs))
        except ValueError as err:  # the user's action: say whose
            raise ValueError(f"base {self.spec}: {err}") from err
        return np.array([min(1.0, max(-1.0, a))], dtype=np.float32)

    def applied(self, torque_nm: float) -> None:
        """The composer's torque really applied (N m), passed on as an action."""
        if self._applied is not None:
            self._applied(torque_nm / self.torque_limit_nm)


def base_controller(
    env: gym.Env, base: str | None, *, needs_signals: bool
) -> PaperController | ExternalBase | None:
    """The base named ``base`` for ``env``: None (pure RL), a baseline of
    :data:`~wipcart.baselines.VARIANTS` or a controller of your own (:class:`ExternalBase`)."""
    if base in (None, "none"):
        return None
    if _own(base):
        return ExternalBase(base, env, needs_signals=needs_signals)
    return controller(base, env)


def make_composer(
    env: gym.Env,
    base: str | None,
    scale: float,
    include_signals: bool,
    *,
    hold_zero: bool = False,
    signals: tuple[str, ...] = SIGNAL_NAMES,
    preview_s: Sequence[float] | None = None,
    inputs: str = "all",
    fade_above: float | None = None,
) -> ResidualComposer:
    """A composer for ``env`` with the base named ``base`` (:func:`base_controller`; None for
    pure RL), a preview of ``env``'s reference if ``preview_s`` names look-aheads (s), the
    learner's ``inputs`` (:data:`RESIDUAL_INPUTS`) and the fade near saturation
    (``fade_above``)."""
    needs_signals = bool(include_signals and signals) and inputs == "all"
    base_ctrl = base_controller(env, base, needs_signals=needs_signals)
    u = env.unwrapped
    preview = (
        ReferencePreview(u.task.reference, u.dt, lambda: u.physics.wheel_radius_m, preview_s)
        if preview_s
        else None
    )
    return ResidualComposer(
        base_ctrl,
        scale,
        include_signals,
        hold_zero=hold_zero,
        signals=signals,
        preview=preview,
        inputs=inputs,
        fade_above=fade_above,
    )
