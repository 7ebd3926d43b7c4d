"""The task of an episode: its reference move, which pulses act when, its reward and its end.

dm_control's split: :mod:`~wipcart.envs.physics` knows the robot and the forces,
this module knows what the robot is asked to do and how it is judged, and
:mod:`~wipcart.envs.env` glues both to Gymnasium.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from wipcart.core.checks import check_non_negative, is_number
from wipcart.envs import scenarios
from wipcart.envs.disturbances import ForcePulse

# Keys of info["safety"], one flag per step; the episode metrics count them.
SAFETY_EVENTS: tuple[str, ...] = (
    "fall",
    "tilt_margin",
    "torque_saturation",
    "cart_lost",
    "bump_onset",
    "physics_error",
)
# The events that end an episode (terminated=True).
FAILURE_EVENTS: tuple[str, ...] = ("fall", "cart_lost", "physics_error")
# The events that make info["cost"] 1 (constrained RL): all but bump_onset, which marks an
# external bump, not something the policy did.
COST_EVENTS: tuple[str, ...] = tuple(e for e in SAFETY_EVENTS if e != "bump_onset")
REWARD_TERMS: tuple[str, ...] = ("healthy", "tracking", "effort", "tilt", "failure")


def no_events() -> dict[str, bool]:
    """A step without any safety event."""
    return dict.fromkeys(SAFETY_EVENTS, False)


# (robot force N, its height m, cart force N, a bump acts) when no pulse acts.
NO_PULSES = (0.0, 0.0, 0.0, False)


@dataclasses.dataclass(frozen=True)
class Reward:
    """Reward weights (see the env's manual, "Rewards"); validated on construction."""

    healthy_reward: float = 1.0
    tracking_weight: float = 0.1  # 1/m^2
    tracking_cap_m: float = 3.0
    effort_weight: float = 0.001
    tilt_weight: float = 0.01  # 1/rad^2
    fall_penalty: float = 10.0

    def __post_init__(self) -> None:
        for name in ("tracking_weight", "tracking_cap_m", "effort_weight", "tilt_weight"):
            check_non_negative(name, getattr(self, name))
        check_non_negative("fall_penalty", self.fall_penalty)
        # Any sign is a reward design; only a non-number (a bool, True counting as 1) or NaN/inf
        # is a mistake.
        if not is_number(self.healthy_reward) or not math.isfinite(self.healthy_reward):
            raise ValueError(
                f"healthy_reward must be finite (a number of any sign), got {self.healthy_reward!r}"
            )

    def terms(
        self, e_m: float, action: float, psi_rad: float, failed: bool
    ) -> tuple[dict[str, float], float]:
        """The reward's terms (:data:`REWARD_TERMS`) for tracking error ``e_m``, normalised
        ``action`` and pitch, and the reward, their sum."""
        healthy = self.healthy_reward
        tracking = -self.tracking_weight * min(e_m * e_m, self.tracking_cap_m**2)
        effort = -self.effort_weight * action * action
        tilt = -self.tilt_weight * psi_rad * psi_rad
        failure = -self.fall_penalty if failed else 0.0
        terms = {
            "healthy": healthy,
            "tracking": tracking,
            "effort": effort,
            "tilt": tilt,
            "failure": failure,
        }
        return terms, healthy + tracking + effort + tilt + failure


class Task:
    """Reference, pulse schedule and judgement of the episodes of one scenario.

    Parameters
    ----------
    scenario : Scenario
        What the scene holds and the reference move.
    fall_pitch_rad, tilt_margin_rad : float
        Pitch beyond which the robot has fallen, and the safety margin before it (rad).
    """

    def __init__(
        self, scenario: scenarios.Scenario, fall_pitch_rad: float, tilt_margin_rad: float
    ) -> None:
        given = is_number(fall_pitch_rad) and is_number(tilt_margin_rad)
        if not given or not (
            0 < fall_pitch_rad < math.pi / 2 and 0 < tilt_margin_rad <= fall_pitch_rad
        ):
            raise ValueError(
                "need numbers 0 < tilt_margin_rad <= fall_pitch_rad < pi/2 (rad), got "
                f"tilt_margin_rad={tilt_margin_rad!r}, fall_pitch_rad={fall_pitch_rad!r}"
            )
        self.scenario = scenario
        self.fall_pitch_rad = float(fall_pitch_rad)
        self.tilt_margin_rad = float(tilt_margin_rad)
        self.bumps: tuple[ForcePulse, ...] = ()
        self.test_force: ForcePulse | None = None
        self._per_step: list[tuple[float, float, float, bool]] = [(0.0, 0.0, 0.0, False)]
        self._bump_onsets: set[int] = set()

    def reference(self, t_s: float) -> tuple[float, float, float]:
        """Reference wheel displacement (m), velocity (m/s) and acceleration (m/s^2) at ``t_s``."""
        s = self.scenario
        return scenarios.min_jerk(t_s, s.move_start_s, s.move_duration_s, s.goal_m)

    def step_info(
        self,
        readings: tuple[float, ...],
        t: float,
        torque_nm: float = 0.0,
        pulses: tuple[float, float, float, bool] = NO_PULSES,
    ) -> tuple[dict[str, Any], tuple[float, float, float]]:
        """Ground truth of a step from the physics' readings at time ``t`` (s) after
        ``torque_nm`` acted under ``pulses`` (:meth:`pulses` of the step; none at a reset),
        and the reference then; tracking terms use the true state, not the sensors."""
        psi, theta, _, _, grip, slope, d_psi, d_theta, cart_x, cart_v, axle_x = readings
        robot_f, _, cart_f, bump_on = pulses
        ref = self.reference(t)
        x = self._wheel_radius_m * theta
        info = {
            "x": x,
            "x_ref": ref[0],
            "tracking_error": ref[0] - x,
            "pitch_rad": psi,
            "tau_d": np.array((d_psi, d_theta)),
            "torque_nm": torque_nm,
            "grip_force_n": grip,
            "cart_x_m": cart_x,
            "cart_velocity_mps": cart_v,
            "axle_x_m": axle_x,
            "slope_rad": slope,
            "bump_active": bump_on,
            "external_force_n": robot_f + cart_f,
            "time_s": t,
        }
        return info, ref

    def new_episode(
        self, rng: np.random.Generator, params: Mapping[str, float], dt: float, steps: int
    ) -> None:
        """Draw the bump schedule from ``rng``; tabulate every pulse on its control steps of
        ``dt`` (s), ``steps`` of them."""
        s = self.scenario
        self._wheel_radius_m = params["wheel_radius_m"]
        self.bumps = s.bumps.sample(rng, s.episode_s) if s.bumps else ()
        self.test_force = (
            ForcePulse(
                params["test_force_start_s"],
                math.inf,
                params["test_force_n"],
                "robot",
                params["test_force_height_m"],
            )
            if s.test_force
            else None
        )
        pulses = [*self.bumps, *(() if self.test_force is None else (self.test_force,))]
        spans = [(*q.steps(dt), q) for q in pulses]
        self._bump_onsets = {first for first, _, q in spans if q is not self.test_force}
        # Between two pulse edges the same pulses act: one entry per stretch of steps.
        last = steps + 1
        edges = {0, last} | {k for first, end, _ in spans for k in (first, end) if 0 <= k <= last}
        table: list[tuple[float, float, float, bool]] = []
        for k, next_edge in itertools.pairwise(sorted(edges)):
            table += [self._acting(k, spans)] * (next_edge - k)
        self._per_step = table

    def _acting(
        self, k: int, spans: list[tuple[int, float, ForcePulse]]
    ) -> tuple[float, float, float, bool]:
        """``(robot force N, its height m, cart force N, a bump acts)`` of the pulses whose
        span of steps ``[first, end)`` holds step ``k``."""
        robot_f = robot_h = cart_f = 0.0
        bump_on = False
        for first, end, q in spans:
            if first <= k < end:
                if q.target == "robot":
                    robot_f += q.force_n
                    robot_h = q.height_m
                else:
                    cart_f += q.force_n
                bump_on = bump_on or q is not self.test_force
        return robot_f, robot_h, cart_f, bump_on

    def pulses(self, k: int) -> tuple[float, float, float, bool]:
        """``(robot force N, its height m, cart force N, a bump acts)`` on control step ``k``
        (after the scenario's end, the last step's: only the test force lasts)."""
        return self._per_step[min(k, len(self._per_step) - 1)]

    def events(
        self,
        psi_rad: float,
        action: float,
        *,
        clipped: bool,
        k: int,
        cart_lost: bool,
        physics_error: bool,
    ) -> tuple[dict[str, bool], bool, bool]:
        """The safety events of step ``k`` (:data:`SAFETY_EVENTS`), whether one of them ends
        the episode (:data:`FAILURE_EVENTS`) and whether one costs (:data:`COST_EVENTS`).

        The two flags are spelt out rather than looked up by name: this runs every step.
        """
        tilted = abs(psi_rad) > self.tilt_margin_rad
        fell = abs(psi_rad) > self.fall_pitch_rad
        saturated = clipped or abs(action) >= 1.0
        failed = fell or cart_lost or physics_error
        events = {
            "fall": fell,
            "tilt_margin": tilted,
            "torque_saturation": saturated,
            "cart_lost": cart_lost,
            "bump_onset": k in self._bump_onsets,
            "physics_error": physics_error,
        }
        return events, failed, failed or tilted or saturated
