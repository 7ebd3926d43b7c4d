"""The Gymnasium environment: a wheeled inverted pendulum pushing and pulling a cart."""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from wipcart.envs import params as params_mod
from wipcart.envs import scenarios
from wipcart.envs.observation import OBSERVATION_NAMES, SENSOR_NAMES
from wipcart.envs.physics import ForcePulse, Physics

ARROW_M_PER_N = 0.005  # drawn length of a force arrow (0.5 m per 100 N)
_RESET_OPTIONS = frozenset({"params", "split"})


class WipCartEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""Wheeled inverted pendulum (I-PENTAR class) tracking a wheel trajectory; cart and ramp.

    ## Description
    A planar two-wheeled inverted pendulum robot balances while its wheel
    displacement tracks a smooth reference, alone or gripping a cart that it
    pushes (up a ramp) or pulls, under randomised cart mass and friction and,
    in one scenario, random bumps. It reproduces the setting of "Control of
    Pushing and Pulling Motion of a Wheeled Inverted Pendulum Based on a
    Reduced Order Observer" (I-PENTAR). The physics is MuJoCo
    (:mod:`wipcart.envs.model`); the wheel rolls by contact.

    | id | scene |
    |---|---|
    | ``wipcart/ObserverTest-v0`` | robot stands; a known horizontal force steps on (Fig. 5) |
    | ``wipcart/RampTraverse-v0`` | no cart; drive 2.5 m, from flat up a 10 deg ramp |
    | ``wipcart/PushCartRamp-v0`` | push a randomised cart 2.5 m, up the ramp |
    | ``wipcart/PullCart-v0`` | pull a randomised cart 2 m backwards on flat ground |
    | ``wipcart/PushCartBump-v0`` | push a randomised cart 2.5 m on flat ground; random bumps |

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: the wheel torque as a fraction of the torque
    limit (``torque_limit_nm``, the actuator's ``ctrlrange`` in the model),
    held for one control period (``dt`` = ``control_period_s``, 10 ms). Values
    outside [-1, 1] are clipped (and counted as torque saturation); NaN or inf
    raises ``ValueError`` so that a broken policy never reaches the physics; a
    wrong shape raises ``ValueError``.

    ## Observation Space
    ``Box(-high, high, (9,), float32)``; ``env.unwrapped.observation_names``
    gives the names in order. The bounds are finite: pi for the pitch, the
    ground plane's half-length (60 m) for displacements, 20 m/s and 100 m/s^2
    for speeds and accelerations (far beyond the motor's reach); values are
    clipped to them.

    | index | name | unit | meaning |
    |---|---|---|---|
    | 0 | ``pitch_rad`` | rad | body pitch psi from the vertical, + leaning forward |
    | 1 | ``wheel_angle_rad`` | rad | absolute wheel angle theta_w (x = r_w theta_w) |
    | 2 | ``pitch_rate_radps`` | rad/s | psi_dot |
    | 3 | ``wheel_rate_radps`` | rad/s | theta_w_dot |
    | 4 | ``ref_wheel_angle_rad`` | rad | reference wheel angle x_ref / r_w |
    | 5 | ``ref_wheel_rate_radps`` | rad/s | its rate |
    | 6 | ``ref_wheel_accel_radps2`` | rad/s^2 | its acceleration |
    | 7 | ``tracking_error_m`` | m | e = x_ref - x |
    | 8 | ``tracking_error_rate_mps`` | m/s | e_dot |

    Indices 0-3 are the sensors; ``sensor_noise_std`` and ``sensor_bias_std``
    perturb them (and hence 7-8) before the policy sees them.

    ## Rewards
    Per step::

        r = healthy_reward - tracking_weight min(e^2, tracking_cap_m^2)
            - effort_weight a^2 - tilt_weight psi^2

    (e in m, a the normalised action, psi in rad), minus ``fall_penalty`` on the
    step that ends the episode by a failure. The quadratic tracking term makes
    the return a (capped) sum of squared errors, the quantity the RMS metric
    measures; the effort and tilt terms are small regularisers (at 0.1 m of
    error the tracking term already outweighs them), so that a learner is
    paid for tracking, not for leaning or pushing less. With the defaults the
    costs of a step never exceed ``healthy_reward`` (0.1 x 3^2 + 0.001 + 0.01 x
    0.7^2 = 0.906 < 1), so every step upright earns > 0 and falling can never
    pay; keep that true when changing the weights. The terms are in
    ``info["reward_terms"]``.

    ## Starting State
    At rest, upright, at wheel displacement 0; the cart (if any) rests in front
    of the robot with the grip spring at its rest length.
    ``reset_noise_scale`` adds uniform noise (rad) to the initial pitch.

    ## Episode End
    Terminated on a failure: a fall (``|psi| > fall_pitch_rad``), a lost cart
    (``|grip force| > grip_force_limit_n``), or a physics blow-up (non-finite
    state or MuJoCo's bad-acceleration warning; ``info["physics_error"]`` is
    True and the observation is the last finite one). Truncated by the
    registration's ``max_episode_steps`` (scenario length / 10 ms) and, for any
    control period, by the env itself when the scenario's length is reached
    (with a period under 10 ms also pass ``max_episode_steps`` to ``gym.make``,
    or the registered limit cuts the episode short).

    ## Randomisation
    ``reset(seed=...)`` draws the episode's parameters from the split's ranges
    (:mod:`wipcart.envs.params`; cart mass and friction, the ramp slope in
    ``ood``, the test force in ObserverTest) and, in PushCartBump, the bump
    schedule. ``options={"split": "train" | "test" | "ood"}`` picks the ranges,
    ``options={"params": {...}}`` pins any parameter. All draws come from
    ``self.np_random``: the same seed gives the same trajectory bit for bit.

    ## Info
    ``x`` and ``x_ref`` (m), ``tracking_error`` (m), ``pitch_rad`` (the true pitch,
    free of sensor noise), ``tau_d`` (true generalised
    disturbance ``[d_psi, d_theta]``, N m, on the rows of the paper's Eq. 3-4),
    ``params`` (every parameter of the episode, units in the keys), ``safety``
    (events of this step: ``fall``, ``tilt_margin``, ``torque_saturation``,
    ``cart_lost``, ``bump_onset``, ``physics_error``), ``torque_nm`` (applied),
    ``grip_force_n`` (+ push, - pull), ``cart_x_m``, ``cart_velocity_mps``,
    ``axle_x_m``, ``slope_rad``, ``bump_active``, ``external_force_n`` (pulse
    force on robot + cart now), ``time_s``, ``reward_terms``; at reset also
    ``bump_schedule`` (list of dicts).

    ## Arguments
    ``gym.make(id, **kwargs)`` with:

    - ``params`` (dict): nominal parameter overrides, e.g. ``{"ramp_slope_deg": 5.0}``;
      the only way to change ``control_period_s`` / ``physics_timestep_s``.
    - ``split`` (``"train"``): default randomisation split; ``randomize`` (True):
      False keeps the nominal parameters every episode.
    - ``sensor_noise_std`` / ``sensor_bias_std`` (dict sensor name -> std, in
      the sensor's unit): white noise per step / a bias drawn per episode.
    - ``action_delay_steps`` (0): the action takes effect this many steps later.
    - ``healthy_reward`` (1.0), ``tracking_weight`` (0.1 /m^2), ``tracking_cap_m``
      (3.0 m), ``effort_weight`` (0.001), ``tilt_weight`` (0.01 /rad^2),
      ``fall_penalty`` (10.0).
    - ``fall_pitch_rad`` (0.7), ``tilt_margin_rad`` (0.35): failure and safety
      thresholds; ``reset_noise_scale`` (0.0 rad).
    - ``render_mode`` (None or ``"rgb_array"``), ``render_width`` / ``render_height``
      (640 x 360).

    ## Version History
    - v0: initial release.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 100}
    observation_names: tuple[str, ...] = OBSERVATION_NAMES

    def __init__(
        self,
        scenario: str = "push_cart_ramp",
        *,
        params: Mapping[str, float] | None = None,
        split: str = "train",
        randomize: bool = True,
        sensor_noise_std: Mapping[str, float] | None = None,
        sensor_bias_std: Mapping[str, float] | None = None,
        action_delay_steps: int = 0,
        healthy_reward: float = 1.0,
        tracking_weight: float = 0.1,
        tracking_cap_m: float = 3.0,
        effort_weight: float = 0.001,
        tilt_weight: float = 0.01,
        fall_penalty: float = 10.0,
        fall_pitch_rad: float = 0.7,
        tilt_margin_rad: float = 0.35,
        reset_noise_scale: float = 0.0,
        render_mode: str | None = None,
        render_width: int = 640,
        render_height: int = 360,
        **unknown: Any,
    ) -> None:
        if unknown:
            raise TypeError(
                f"WipCartEnv got unknown keyword argument(s) {sorted(unknown)}; valid ones are "
                f"{sorted(_CONSTRUCTOR_KWARGS)}. Physical parameters go inside params={{...}}."
            )
        self.scenario = scenarios.get(scenario)
        if split not in params_mod.SPLITS:
            raise ValueError(f"unknown split {split!r}; choose one of {sorted(params_mod.SPLITS)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} is not supported; use None or 'rgb_array'"
            )
        for name, value in (
            ("tracking_weight", tracking_weight),
            ("tracking_cap_m", tracking_cap_m),
            ("effort_weight", effort_weight),
            ("tilt_weight", tilt_weight),
            ("fall_penalty", fall_penalty),
            ("reset_noise_scale", reset_noise_scale),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not math.isfinite(healthy_reward):
            raise ValueError(f"healthy_reward must be finite, got {healthy_reward!r}")
        if not (0 < fall_pitch_rad < math.pi / 2 and 0 < tilt_margin_rad <= fall_pitch_rad):
            raise ValueError(
                "need 0 < tilt_margin_rad <= fall_pitch_rad < pi/2, got "
                f"tilt_margin_rad={tilt_margin_rad!r}, fall_pitch_rad={fall_pitch_rad!r}"
            )
        if int(action_delay_steps) != action_delay_steps or action_delay_steps < 0:
            raise ValueError(
                f"action_delay_steps must be an integer >= 0, got {action_delay_steps!r}"
            )
        self._noise_std = _sensor_vector(sensor_noise_std, "sensor_noise_std")
        self._bias_std = _sensor_vector(sensor_bias_std, "sensor_bias_std")

        self.nominal_params = params_mod.nominal({**self.scenario.param_defaults, **(params or {})})
        self.split = split
        self.randomize = randomize
        self.action_delay_steps = int(action_delay_steps)
        self.healthy_reward = float(healthy_reward)
        self.tracking_weight = float(tracking_weight)
        self._tracking_cap_sq = float(tracking_cap_m) ** 2
        self.effort_weight = float(effort_weight)
        self.tilt_weight = float(tilt_weight)
        self.fall_penalty = float(fall_penalty)
        self.fall_pitch_rad = float(fall_pitch_rad)
        self.tilt_margin_rad = float(tilt_margin_rad)
        self.reset_noise_scale = float(reset_noise_scale)
        self.render_mode = render_mode
        self.render_width = int(render_width)
        self.render_height = int(render_height)

        self.physics = self._build_physics(self.nominal_params)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        high = self._observation_bounds()
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self._obs_high = high
        self._obs_low = -high
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self._max_steps = scenarios.default_max_episode_steps(self.scenario, self.dt)
        self._renderer: mujoco.Renderer | None = None
        self._renderer_model: mujoco.MjModel | None = None
        self._episode_params = self.nominal_params
        self._bumps: tuple[ForcePulse, ...] = ()
        self._test_force: ForcePulse | None = None
        self._bump_onsets: set[int] = set()
        self._noisy = False
        self._bias = np.zeros(4)
        self._delay: deque[tuple[float, bool]] = deque()
        self._pulse_steps: list[tuple[int, float, ForcePulse]] = []
        self._last_obs = np.zeros(len(OBSERVATION_NAMES), dtype=np.float32)

    # ------------------------------------------------------------------ helpers
    @property
    def dt(self) -> float:
        """Control period (s): MuJoCo's timestep times the substeps per action."""
        return self.physics.control_period_s

    def _build_physics(self, p: Mapping[str, float]) -> Physics:
        return Physics(p, with_cart=self.scenario.with_cart, with_ramp=self.scenario.with_ramp)

    def _reference(self, t_s: float) -> tuple[float, float, float]:
        s = self.scenario
        return scenarios.min_jerk(t_s, s.move_start_s, s.move_duration_s, s.goal_m)

    def _observation_bounds(self) -> np.ndarray:
        """Finite bounds: the ground's length, and speeds far past what the motor can reach."""
        x_max = float(self.physics.model.geom("ground").size[0])  # m, half-length of the plane
        v_max, a_max = 20.0, 100.0  # m/s, m/s^2
        r_w = self.nominal_params["wheel_radius_m"]
        return np.array(
            (
                math.pi,
                x_max / r_w,
                100.0,
                v_max / r_w,
                x_max / r_w,
                v_max / r_w,
                a_max / r_w,
                2 * x_max,
                2 * v_max,
            ),
            dtype=np.float32,
        )

    def _observe(self, psi: float, thw: float, dpsi: float, dthw: float, t: float) -> np.ndarray:
        """The observation for the true state at time ``t`` (sensor noise and bias added)."""
        if self._noisy:
            n = (self._bias + self._noise_std * self.np_random.standard_normal(4)).tolist()
            psi, thw, dpsi, dthw = psi + n[0], thw + n[1], dpsi + n[2], dthw + n[3]
        r_w = self._r_w
        x_ref, v_ref, a_ref = self._reference(t)
        obs = np.array(
            (
                psi,
                thw,
                dpsi,
                dthw,
                x_ref / r_w,
                v_ref / r_w,
                a_ref / r_w,
                x_ref - r_w * thw,
                v_ref - r_w * dthw,
            ),
            dtype=np.float32,
        )
        # Only a state already past the fall limit or a blow-up can reach the bounds.
        np.minimum(obs, self._obs_high, out=obs)
        return np.maximum(obs, self._obs_low, out=obs)

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - _RESET_OPTIONS
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; "
                f"valid ones are {sorted(_RESET_OPTIONS)}"
            )
        split = options.get("split", self.split)
        pinned = options.get("params")
        rng = self.np_random
        keys = self.scenario.randomized_keys() if self.randomize else ()
        p = params_mod.sample(rng, self.nominal_params, split, keys, pinned)
        if not self.physics.reset(p):
            self.physics = self._build_physics(p)
        physics = self.physics
        self._episode_params = p
        self._r_w = p["wheel_radius_m"]
        self._tau_max = physics.torque_limit_nm
        self._grip_limit = p["grip_force_limit_n"]

        self._bumps = (
            self.scenario.bumps.sample(rng, self.scenario.episode_s) if self.scenario.bumps else ()
        )
        self._test_force = (
            ForcePulse(
                p["test_force_start_s"],
                math.inf,
                p["test_force_n"],
                "robot",
                p["test_force_height_m"],
            )
            if self.scenario.test_force
            else None
        )
        pulses = [*self._bumps, *(() if self._test_force is None else (self._test_force,))]
        self._pulse_steps = [(*q.steps(self.dt), q) for q in pulses]
        self._bump_onsets = {
            first for first, _, q in self._pulse_steps if q is not self._test_force
        }
        self._bias = self._bias_std * rng.standard_normal(4)
        self._noisy = bool(self._noise_std.any() or self._bias_std.any())
        if self.reset_noise_scale:
            physics.data.qpos[physics.model.joint("pitch").qposadr[0]] = rng.uniform(
                -self.reset_noise_scale, self.reset_noise_scale
            )
        mujoco.mj_forward(physics.model, physics.data)
        self._delay = deque([(0.0, False)] * self.action_delay_steps)
        self._step_count = 0
        state = physics.robot_state()
        self._last_obs = self._observe(*state, physics.data.time)
        info = self._info(state, _no_events(), 0.0, False, 0.0)
        info["bump_schedule"] = [dataclasses.asdict(b) for b in self._bumps]
        return self._last_obs.copy(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = _action_value(action)
        saturated = not (-1.0 <= a <= 1.0)
        a = min(1.0, max(-1.0, a))
        if self.action_delay_steps:
            # The clipping flag travels with the action it belongs to.
            self._delay.append((a, saturated))
            a, saturated = self._delay.popleft()
        physics = self.physics
        k = self._step_count
        robot_f = robot_h = cart_f = 0.0
        bump_on = False
        for first, end, q in self._pulse_steps:
            if first <= k < end:
                if q.target == "robot":
                    robot_f += q.force_n
                    robot_h = q.height_m
                else:
                    cart_f += q.force_n
                bump_on = bump_on or q is not self._test_force
        physics.set_pulses(robot_f, robot_h, cart_f)
        physics.step(a * self._tau_max)
        self._step_count += 1

        physics_error = not physics.is_finite()
        state = physics.robot_state()
        if physics_error:
            obs = self._last_obs.copy()
        else:
            obs = self._observe(*state, physics.data.time)
            self._last_obs = obs
        psi = state[0]
        fell = abs(psi) > self.fall_pitch_rad
        events = {
            "fall": fell,
            "tilt_margin": abs(psi) > self.tilt_margin_rad,
            "torque_saturation": saturated or abs(a) >= 1.0,
            "cart_lost": False,
            "bump_onset": k in self._bump_onsets,
            "physics_error": physics_error,
        }
        info = self._info(state, events, a * self._tau_max, bump_on, robot_f + cart_f)
        cart_lost = abs(info["grip_force_n"]) > self._grip_limit
        events["cart_lost"] = cart_lost
        terminated = fell or cart_lost or physics_error
        e = info["tracking_error"]
        terms = info["reward_terms"]
        terms["healthy"] = self.healthy_reward
        terms["tracking"] = -self.tracking_weight * min(e * e, self._tracking_cap_sq)
        terms["effort"] = -self.effort_weight * a * a
        terms["tilt"] = -self.tilt_weight * psi * psi
        terms["failure"] = -self.fall_penalty if terminated else 0.0
        reward = (
            terms["healthy"]
            + terms["tracking"]
            + terms["effort"]
            + terms["tilt"]
            + terms["failure"]
        )
        # The scenario's length in time, whatever the control period; at the default 10 ms
        # this is the registered max_episode_steps.
        truncated = not terminated and self._step_count >= self._max_steps
        return obs, reward, terminated, truncated, info

    def _info(
        self,
        state: tuple[float, float, float, float],
        events: dict[str, bool],
        torque_nm: float,
        bump_on: bool,
        external_force_n: float,
    ) -> dict[str, Any]:
        """Ground truth of this step; tracking terms use the true state, not the sensors."""
        physics = self.physics
        t = physics.data.time
        x_ref = self._reference(t)[0]
        x = self._r_w * state[1]
        grip = physics.grip_force_n()
        slope = physics.slope_under_robot_rad()
        if events["physics_error"]:
            tau_d = np.array((math.nan, math.nan))
        else:
            tau_d = np.array(physics.disturbance_nm(grip, slope))
        return {
            "x": x,
            "x_ref": x_ref,
            "tracking_error": x_ref - x,
            "pitch_rad": state[0],
            "tau_d": tau_d,
            "params": dict(self._episode_params),
            "safety": events,
            "physics_error": events["physics_error"],
            "torque_nm": torque_nm,
            "grip_force_n": grip,
            "cart_x_m": physics.cart_x_m(),
            "cart_velocity_mps": physics.cart_velocity_mps(),
            "axle_x_m": physics.axle_x_m(),
            "slope_rad": slope,
            "bump_active": bump_on,
            "external_force_n": external_force_n,
            "time_s": t,
            "reward_terms": {},  # filled by step()
        }

    def render(self) -> np.ndarray | None:
        """An RGB frame (H x W x 3, uint8) from the side camera that follows the robot."""
        if self.render_mode != "rgb_array":
            return None
        model = self.physics.model
        if self._renderer is None or self._renderer_model is not model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mujoco.Renderer(model, self.render_height, self.render_width)
            self._renderer_model = model
        self._renderer.update_scene(self.physics.data, camera="side")
        scene = self._renderer.scene
        # External forces (the known test force, bumps) as red arrows ending where they act.
        for point, force in self.physics.pulse_points():
            if scene.ngeom >= scene.maxgeom:
                break
            tail = point - np.array([force * ARROW_M_PER_N, 0.0, 0.0])
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(
                geom,
                mujoco.mjtGeom.mjGEOM_ARROW,
                np.zeros(3),
                np.zeros(3),
                np.zeros(9),
                np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32),
            )
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW, 0.02, tail, point)
            scene.ngeom += 1
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
            self._renderer_model = None


_CONSTRUCTOR_KWARGS = frozenset(
    WipCartEnv.__init__.__code__.co_varnames[
        1 : WipCartEnv.__init__.__code__.co_argcount
        + WipCartEnv.__init__.__code__.co_kwonlyargcount
    ]
)


def _no_events() -> dict[str, bool]:
    return {
        "fall": False,
        "tilt_margin": False,
        "torque_saturation": False,
        "cart_lost": False,
        "bump_onset": False,
        "physics_error": False,
    }


def _sensor_vector(values: Mapping[str, float] | None, what: str) -> np.ndarray:
    vec = np.zeros(4)
    if not values:
        return vec
    unknown = sorted(set(values) - set(SENSOR_NAMES))
    if unknown:
        raise ValueError(
            f"{what} has unknown sensor(s) {unknown}; valid ones are {list(SENSOR_NAMES)}"
        )
    for name, std in values.items():
        if not (math.isfinite(std) and std >= 0):
            raise ValueError(f"{what}[{name!r}] must be a finite std >= 0, got {std!r}")
        vec[SENSOR_NAMES.index(name)] = std
    return vec


def _action_value(action: Any) -> float:
    """The scalar of a (1,)-shaped (or scalar) action; ValueError otherwise or if not finite."""
    if type(action) is np.ndarray and action.shape == (1,):
        a = float(action[0])
    else:
        arr = np.asarray(action, dtype=np.float64)
        if arr.shape not in ((1,), ()):
            raise ValueError(
                f"action must have shape (1,) (normalised wheel torque), got shape {arr.shape}"
            )
        a = float(arr.reshape(()))
    if not math.isfinite(a):
        raise ValueError(
            f"action {a!r} is not finite; wipcart rejects NaN/inf actions instead of passing them "
            "to the physics. Check the policy's output."
        )
    return a
