"""External force pulses: random bumps (an obstacle, a person) and the known test force.

Pure data and sampling; :class:`~wipcart.envs.physics.Physics` applies the forces and
:class:`~wipcart.envs.task.Task` decides which pulse acts on which step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wipcart.envs.params import PARAM_SPECS

# Bump start times (s) are rounded to this many decimals: the default control period's grid,
# which rounding to decimals can only hit for a power of ten (10 ms).
START_DECIMALS = round(-math.log10(PARAM_SPECS["control_period_s"].default))


@dataclass(frozen=True)
class ForcePulse:
    """A horizontal force pulse: ``force_n`` (N, +x forward) on ``target`` for a while.

    ``target`` is ``"robot"`` (applied on the body axis ``height_m`` above the
    axle) or ``"cart"`` (applied at the cart's centre of mass).
    """

    start_s: float
    duration_s: float
    force_n: float
    target: str
    height_m: float = 0.0

    def steps(self, dt: float) -> tuple[int, float]:
        """``(first, end)`` control steps of the pulse at period ``dt`` (s): it acts on steps
        ``first <= k < end``. Counting steps, not comparing accumulated float time, keeps
        the onset on the step its time names."""
        first = math.ceil(self.start_s / dt - 1e-9)
        end_s = self.start_s + self.duration_s
        return first, math.ceil(end_s / dt - 1e-9) if math.isfinite(end_s) else math.inf


@dataclass(frozen=True)
class BumpConfig:
    """Random bumps (an obstacle or a person) as horizontal force pulses.

    Bump start times form a Poisson process of ``rate_hz`` after ``earliest_s``;
    each bump hits the robot (on its body axis, at a uniform height in
    ``height_range_m`` above the axle) or the cart with equal probability, from
    the front or the back, with a uniform magnitude and duration. No bump starts in the
    episode's last ``end_margin_s`` (s), longer than the default bumps last (at most 0.15
    s), so that a bump is over before the episode ends. Start times are rounded to the
    default control period (10 ms, :data:`START_DECIMALS`), so that at that period each
    onset falls on a control step.
    """

    rate_hz: float = 0.25
    earliest_s: float = 2.0
    magnitude_range_n: tuple[float, float] = (60.0, 140.0)
    duration_range_s: tuple[float, float] = (0.05, 0.15)
    height_range_m: tuple[float, float] = (0.3, 0.9)
    min_gap_s: float = 1.0
    end_margin_s: float = 0.5

    def __post_init__(self) -> None:
        # A rate of 0 would divide by zero and a pulse of 0 s acts on no control step; the
        # sign of a bump is drawn, so its magnitude is >= 0; heights are above the axle.
        for name, unit, positive in (
            ("rate_hz", "Hz", True),
            ("earliest_s", "s", False),
            ("min_gap_s", "s", False),
            ("end_margin_s", "s", False),
        ):
            _check_bound(name, getattr(self, name), unit, positive)
        for name, unit, positive in (
            ("magnitude_range_n", "N", False),
            ("duration_range_s", "s", True),
            ("height_range_m", "m", False),
        ):
            low, high = getattr(self, name)
            _check_bound(f"{name}'s low", low, unit, positive)
            if not (math.isfinite(high) and high >= low):
                raise ValueError(
                    f"BumpConfig.{name} must be (low, high) in {unit} with a finite high >= low, "
                    f"got {getattr(self, name)!r}"
                )

    def sample(self, rng: np.random.Generator, episode_s: float) -> tuple[ForcePulse, ...]:
        """Draw a bump schedule for an episode of ``episode_s`` seconds from ``rng``."""
        pulses = []
        t = self.earliest_s
        while True:
            t += max(self.min_gap_s, float(rng.exponential(1.0 / self.rate_hz)))
            if t >= episode_s - self.end_margin_s:
                break
            magnitude = float(rng.uniform(*self.magnitude_range_n))
            sign = 1.0 if rng.random() < 0.5 else -1.0
            target = "robot" if rng.random() < 0.5 else "cart"
            pulses.append(
                ForcePulse(
                    start_s=round(t, START_DECIMALS),
                    duration_s=float(rng.uniform(*self.duration_range_s)),
                    force_n=sign * magnitude,
                    target=target,
                    height_m=float(rng.uniform(*self.height_range_m)) if target == "robot" else 0.0,
                )
            )
        return tuple(pulses)


def _check_bound(name: str, value: float, unit: str, positive: bool) -> None:
    """Refuse a :class:`BumpConfig` value that is not finite or is below 0 (or at 0, if
    ``positive``)."""
    if not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"BumpConfig.{name} must be finite and {bound} (in {unit}), got {value!r}")
