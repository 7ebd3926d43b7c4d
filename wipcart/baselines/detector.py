"""Sudden large force (collision) detector built on the disturbance observer, and its safe reaction.

The paper adds "a large and sudden force estimator based on the disturbance
observer" for the case "an obstacle bumps the robot as it is pushing the cart"
but gives no design. wipcart's: a second, fast reduced-order observer
(rate ``fast_rate_radps``, 25 1/s: 0.16 s to 2 %) tracks sudden changes that
the 4-s observer of the controller cannot; the norm of its estimate minus a
low-pass of itself (time constant ``baseline_time_s``) is the detection
statistic. An alarm is raised when the statistic exceeds ``threshold_nm`` for
``confirm_steps`` consecutive control periods.

The fast observer estimates both rows ``d = [d_psi, d_theta]`` (N m), whatever
the controller's own observer does. A scalar observer explains the wheel-row
torque of a 10 deg slope (5.8 N m) along its ``D``: along the hand-force ``D``
(a force at the handle, mostly the pitch row) as a 38 N m pitch disturbance, so
driving onto the ramp looked like a bump; with both rows the slope stays 5.8 N m,
while a bump on the body at height h is ``F h`` on the pitch row.

Safe reaction (:class:`SafeHold`): on an alarm the reference stops where it
is and is held for ``hold_s``; it then rejoins the commanded reference at no
more than ``resume_speed_mps``.
"""

from __future__ import annotations

import math

import numpy as np

from wipcart.baselines.observer import DisturbanceObserver, gain_for_rate

# Chosen on train-split episodes, seeds 0-29 (and 40 ood episodes per scenario), never on
# the test episodes it is measured on (`wipcart reproduce`, detector section): in
# bump-free episodes of RampTraverse, PushCartRamp and PullCart the statistic peaked at
# 7.4 N m (train) and 8.8 N m (ood) under the paper's controller with its identified D,
# as under the exact compensation (docs/design.md, "The collision detector's threshold",
# with the command that measures them). 20 N m clears every bump-free peak of the paper's
# controller; the weakest bumps of PushCartBump (60 N at 0.3 m, 18 N m) lie below it and
# may be missed, which the missed-bump count reports.
DEFAULT_THRESHOLD_NM = 20.0


class SuddenForceDetector:
    """Raise an alarm when the fast disturbance estimate departs from its own recent past.

    Parameters
    ----------
    A, B, G : arrays
        Linear model and the input matrix of the two-row disturbance (4 x 2).
    dt : float
        Control period (s).
    threshold_nm : float
        Alarm level of the statistic (N m of estimated disturbance torque).
    fast_rate_radps : float
        Error rate of the fast observer (1/s).
    baseline_time_s : float
        Time constant (s) of the low-pass that gives the slowly varying baseline.
    confirm_steps : int
        Consecutive periods above the threshold before an alarm.
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        G: np.ndarray,
        dt: float,
        *,
        threshold_nm: float = DEFAULT_THRESHOLD_NM,
        fast_rate_radps: float = 25.0,
        baseline_time_s: float = 0.5,
        confirm_steps: int = 2,
    ) -> None:
        if not (math.isfinite(threshold_nm) and threshold_nm > 0):
            raise ValueError(f"threshold_nm must be > 0 N m, got {threshold_nm!r}")
        if not (math.isfinite(baseline_time_s) and baseline_time_s > 0):
            raise ValueError(f"baseline_time_s must be > 0 s, got {baseline_time_s!r}")
        if int(confirm_steps) != confirm_steps or confirm_steps < 1:
            raise ValueError(f"confirm_steps must be an integer >= 1, got {confirm_steps!r}")
        G = np.asarray(G, dtype=float).reshape(4, 2)
        self.observer = DisturbanceObserver(A, B, G, gain_for_rate(G, fast_rate_radps), dt)
        self.threshold_nm = float(threshold_nm)
        self.baseline_time_s = float(baseline_time_s)
        self.confirm_steps = int(confirm_steps)
        self._alpha = 1.0 - math.exp(-dt / baseline_time_s)
        self.reset()

    def reset(self, x: np.ndarray | None = None) -> None:
        """Forget the past: estimate and baseline start at zero."""
        self.observer.reset(x)
        self.baseline_nm = [0.0, 0.0]
        self.statistic_nm = 0.0
        self._above = 0
        self.alarm = False

    def observe(self, x: np.ndarray) -> bool:
        """Read the state ``x`` of this period; True on the period the alarm fires (rising edge)."""
        e_psi, e_theta = self.observer.estimate(x).tolist()
        b = self.baseline_nm
        d_psi, d_theta = e_psi - b[0], e_theta - b[1]
        b[0] += self._alpha * d_psi
        b[1] += self._alpha * d_theta
        self.statistic_nm = math.hypot(d_psi, d_theta)
        self._above = self._above + 1 if self.statistic_nm > self.threshold_nm else 0
        self.alarm = self._above == self.confirm_steps
        return self.alarm

    def update(self, x: np.ndarray, torque_nm: float) -> None:
        """Advance the fast observer over the period with ``x`` and the applied ``torque_nm``."""
        self.observer.update(x, torque_nm)


class SafeHold:
    """Reference that stops on an alarm, holds, then rejoins the commanded one at a capped speed.

    Parameters
    ----------
    hold_s : float
        How long the reference stays frozen after the last alarm (s).
    resume_speed_mps : float
        Speed cap (m/s) while the held reference catches up with the command.
    wheel_radius_m : float
        Converts the speed cap to a wheel rate.
    dt : float
        Control period (s).
    """

    def __init__(
        self, hold_s: float, resume_speed_mps: float, wheel_radius_m: float, dt: float
    ) -> None:
        if not (hold_s >= 0 and resume_speed_mps > 0):
            raise ValueError(
                f"need hold_s >= 0 and resume_speed_mps > 0, got {hold_s!r}, {resume_speed_mps!r}"
            )
        self.hold_steps = round(hold_s / dt)
        self.max_step_rad = resume_speed_mps / wheel_radius_m * dt
        self.max_rate_radps = resume_speed_mps / wheel_radius_m
        self.reset()

    def reset(self) -> None:
        """Follow the command again."""
        self.active = False
        self.held_rad = 0.0
        self._remaining = 0

    def trigger(self, reference_rad: float) -> None:
        """Freeze the reference at ``reference_rad`` (or keep it frozen) and restart the hold."""
        if not self.active:
            self.held_rad = reference_rad
        self.active = True
        self._remaining = self.hold_steps

    def reference(self, reference_rad: float, rate_radps: float) -> tuple[float, float]:
        """The reference (rad, rad/s) to track this period, given the commanded one."""
        if not self.active:
            return reference_rad, rate_radps
        if self._remaining > 0:
            self._remaining -= 1
            return self.held_rad, 0.0
        gap = reference_rad - self.held_rad
        if abs(gap) <= self.max_step_rad:
            self.active = False
            return reference_rad, rate_radps
        self.held_rad += math.copysign(self.max_step_rad, gap)
        return self.held_rad, math.copysign(self.max_rate_radps, gap)
