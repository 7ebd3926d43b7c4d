"""The Gymnasium environment: a wheeled inverted pendulum pushing and pulling a cart.

Glue only: :mod:`~wipcart.envs.physics` simulates, :mod:`~wipcart.envs.task` sets the
reference, the pulses, the reward and the episode's end, :mod:`~wipcart.envs.sensors`
perturbs what the policy sees, :mod:`~wipcart.envs.rendering` draws frames.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from wipcart.core.checks import check_choice, check_non_negative, is_bool, refuse_unknown_kwargs
from wipcart.core.observation import OBSERVATION_NAMES
from wipcart.envs import params as params_mod
from wipcart.envs import scenarios, spaces
from wipcart.envs.geometry import check_scene
from wipcart.envs.physics import Physics
from wipcart.envs.rendering import SceneRenderer
from wipcart.envs.sensing import (
    ImuEstimator,
    check_noise_scale,
    check_sensing_range,
    draw_sensing,
    sensing_generator,
)
from wipcart.envs.sensors import ActionDelay, Sensors
from wipcart.envs.task import Reward, Task, no_events

_RESET_OPTIONS = ("params", "split")


class WipCartEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""Wheeled inverted pendulum (I-PENTAR class) tracking a wheel trajectory; cart and ramp.

    ## Description
    A planar two-wheeled inverted pendulum robot balances while its wheel displacement
    tracks a smooth reference, alone or gripping a cart that it pushes (up a ramp) or pulls,
    under randomised cart mass and friction and, in one scenario, random bumps. It
    reproduces the setting of "Control of Pushing and Pulling Motion of a Wheeled Inverted
    Pendulum Based on a Reduced Order Observer" (I-PENTAR). The physics is MuJoCo
    (:mod:`wipcart.envs.model`); the wheel rolls by contact.

    | id | scene |
    |---|---|
    | ``wipcart/ObserverTest-v2`` | robot stands; a known horizontal force steps on (Fig. 5) |
    | ``wipcart/RampTraverse-v2`` | no cart; drive 2.5 m, from flat up a 10 deg ramp |
    | ``wipcart/PushCartRamp-v2`` | push a randomised cart 2.5 m, up the ramp |
    | ``wipcart/PullCart-v2`` | pull a randomised cart 2 m backwards on flat ground |
    | ``wipcart/PushCartBump-v2`` | push a randomised cart 2.5 m on flat ground; random bumps |

    Each is also registered as ``-v1``, unchanged, for comparison with numbers published
    on it (Version History).

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: the wheel torque as a fraction of the torque limit
    (``torque_limit_nm``, the actuator's ``ctrlrange`` in the model), held for one control
    period (``dt`` = ``control_period_s``, 10 ms; MuJoCo integrates it in steps of
    ``physics_timestep_s``, 2 ms). Values outside [-1, 1] are clipped; |a| >= 1 counts as
    torque saturation; NaN, inf, a non-number or a wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(-high, high, (9,), float32)``; ``env.unwrapped.observation_names`` gives the names
    in order. The bounds are finite, far beyond the motor's reach, and values are clipped to
    them: pi and 100 rad/s for the pitch and its rate; 60 m (the ground's half-length),
    20 m/s and 100 m/s^2 for the wheel and its reference (over r_w, in rad); 120 m and 40 m/s
    for the tracking error and its rate.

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

    Indices 0-3 are what the robot senses (## Sensing): on ``-v2`` its estimates from its
    IMU and wheel encoder, with ``sensor_noise_scale=0`` (``-v1``'s default) the true
    state; ``sensor_noise_std`` and ``sensor_bias_std`` perturb them further. 7-8 follow
    from them and the reference; ``info`` holds the truth.

    ## Sensing
    ``-v2`` senses as a real wheeled pendulum does, every 10 ms (:mod:`wipcart.envs.sensing`;
    MPU-6050 figures from its product specification PS-MPU-6000A-00 rev. 3.4):

    - pitch rate: MuJoCo's ``gyro`` on the body axis 0.2 m above the axle; white noise
      0.005 deg/s/sqrt(Hz) at 100 Hz = 8.7e-4 rad/s per sample (table 6.1); the +-20 deg/s
      zero-rate offset (table 6.1) removed by a 1 s calibration at rest down to 8.7e-5
      rad/s; 131 LSB per deg/s, +-250 deg/s (table 6.1).
    - pitch: complementary filter ``psi = a (psi + gyro dt) + (1 - a) atan2(-acc_x, acc_z)``,
      ``a = 0.49 / (0.49 + dt)``, with the accelerometer at the same site, read as the mean
      specific force over the period (from MuJoCo's ``framelinvel`` of the site, as a
      MEMS part's anti-aliasing filter averages; one physics step's acceleration would
      carry contact spikes that grow as the step shrinks): 400 micro-g/sqrt(Hz), 2.8 mg for
      the 10 ms mean, zero-g offset uniform in +-50 mg (x; up to 0.05 rad of pitch) and
      +-80 mg (z) per episode, 16384 LSB per g, +-2 g (table 6.2). It feels the body's own
      acceleration:
      pushing, braking and bumps pull the estimate off (-atan(a / g) under a steady a).
    - wheel: encoder of 512 lines x 4 on the motor, ``2048 gear_ratio`` counts per wheel
      turn (7.7e-5 rad at 40:1) relative to the body, plus the pitch; its rate by
      differencing counts (7.7e-3 rad/s per count) plus the gyro.
    - one control period of computation delay (``action_delay_steps=1``).

    ``sensor_noise_scale`` scales every noise and offset (2: a poor unit); quantisation, the
    filter and the encoder stay. 0 is another model, not a noiseless IMU: the true state,
    without estimator, delay aside (``-v1``'s sensing).

    ## Rewards
    Per step::

        r = healthy_reward - tracking_weight min(e^2, tracking_cap_m^2)
            - effort_weight a^2 - tilt_weight psi^2

    (e in m, a the normalised action, psi in rad), minus ``fall_penalty`` on the step that
    ends the episode by a failure. The quadratic tracking term makes the return a (capped)
    sum of squared errors, the quantity the RMS metric measures; the effort and tilt terms
    are small regularisers (at 0.1 m of error the tracking term already outweighs them), so
    that a learner is paid for tracking, not for leaning or pushing less. With the defaults
    the costs of a step never exceed ``healthy_reward`` (0.1 x 3^2 + 0.001 + 0.01 x 0.7^2 =
    0.906 < 1), so every step upright earns > 0 and falling can never pay; keep that true
    when changing the weights. The terms are in ``info["reward_terms"]``.

    ## Starting State
    At rest, upright, at wheel displacement 0; the cart (if any) rests in front of the robot
    with the grip spring at its rest length. ``reset_noise_scale`` adds uniform noise (rad)
    to the initial pitch psi_0 (the wheel's absolute angle, and ``x / r_w``, start at psi_0).
    A scene whose wheels would start inside the ramp (``ramp_start_m`` too small for the
    robot and the cart, ``grip_reach_m`` too short) raises ``ValueError`` at ``make`` or
    ``reset``, naming the fix.

    ## Episode End
    Terminated on a failure: a fall (``|psi| > fall_pitch_rad``), a lost cart
    (``|grip force| > grip_force_limit_n`` at ``ceil(grip_slip_time_s / dt)`` consecutive
    control samples, at least one; ``-v1``: ``grip_slip_time_s`` = 0, one sample), or a
    physics blow-up (MuJoCo's warning of a bad
    position, velocity, acceleration or control, e.g. a pulse over 1e10 N;
    ``info["physics_error"]`` is True, observation and info describe the last good state
    and its time, ``info["tau_d"]`` is NaN). Truncated by the registration's ``max_episode_steps``
    (scenario length / 10 ms) and, for any control period, by the env itself when the
    scenario's length is reached (with a period under 10 ms also pass ``max_episode_steps``
    to ``gym.make``, or the registered limit cuts the episode short).

    ## Safety Events
    Flags of ``info["safety"]``, each judged on the state a step returns:

    - ``fall``: ``|psi| > fall_pitch_rad`` (rad, 0.7 = 40 deg): the body is down; ends the
      episode.
    - ``tilt_margin``: ``|psi| > tilt_margin_rad`` (rad, 0.35 = 20 deg, half the fall's):
      balance kept, but with little margin left; each entry is a safety event.
    - ``torque_saturation``: ``|a| >= 1`` (the action, before clipping): the motor at its
      torque limit, the controller without authority left; scored as a fraction of steps.
    - ``cart_lost``: ``|grip force| > grip_force_limit_n`` (N) at ``ceil(grip_slip_time_s
      / dt)`` consecutive control samples, at least one: the hand lets go; ends the
      episode. One sample (``grip_slip_time_s`` = 0, ``-v1``) also counts the grip
      damper's spike of a few ms when a cart wheel strikes the ground (docs/physics.md).
    - ``physics_error``: MuJoCo's warning of a bad state or control; ends the episode.
    - ``bump_onset``: a bump starts this step (a marker, not an event of the controller).

    ## Randomisation
    ``reset(seed=...)`` draws the episode's parameters from the split's ranges
    (:mod:`wipcart.envs.params`; cart mass and friction, the ramp slope in ``ood``, the test
    force in ObserverTest) and, in PushCartBump, the bump schedule.
    ``options={"split": "train" | "test" | "ood"}`` picks the ranges (``train`` and ``test``
    share theirs: test episodes differ by their seeds), ``options={"params": {...}}``
    pins any parameter. All draws come from ``self.np_random`` (from ``-v2`` the sensing's
    from a stream spawned from the reset's seed): the same seed gives the same trajectory
    bit for bit.

    ## Info
    Every step: ``x`` and ``x_ref`` (m), ``tracking_error`` (m), ``pitch_rad`` (the true
    pitch, free of sensor noise), ``tau_d``, ``safety`` (events of this step: ``fall``,
    ``tilt_margin``, ``torque_saturation``, ``cart_lost``, ``bump_onset``,
    ``physics_error``), ``cost`` (1.0 on a step with a safety event other than
    ``bump_onset``, else 0.0, for constrained RL as in safety-gymnasium), ``torque_nm``
    (applied), ``grip_force_n`` (+ push, - pull), ``cart_x_m`` (the cart's displacement from
    its start), ``cart_velocity_mps``, ``axle_x_m`` (horizontal; ``x`` is the distance
    rolled along the ground, longer on the ramp), ``slope_rad`` (at the wheel's contact),
    ``bump_active``, ``external_force_n`` (pulse force on robot + cart), ``time_s``,
    ``physics_error``, ``reward_terms``. At reset only (constant within an episode; copying
    them every step cost more than the rest of the info): ``params`` (every parameter of the
    episode, units in the keys), ``sensing`` (the episode's ``sensor_noise_scale`` and
    ``action_delay_steps``) and ``bump_schedule`` (list of dicts), beside every key of a
    step's (as on a step without events). Values describe the state the step returns, but
    ``torque_nm``, ``bump_active``, ``external_force_n`` and the pulses in ``tau_d`` what
    acted during the step (a force from 2 s on shows at 2.01 s). Pulses act on whole control
    periods, from the first at or after their start to the first at or after their end
    (within a period of ``duration_s``). With ``action_delay_steps``, ``torque_nm``,
    saturation, ``cost`` and the effort term follow the applied action, not the one passed.

    ``tau_d = [d_psi, d_theta]`` (N m) is the true external disturbance on the two rows of
    the paper's Eq. 3-4: the grip force at the hand, the pulses on the body and the slope's
    gravity (``-(M_g + m_w) g r_w sin alpha`` on the wheel row, with the slope at the
    wheel's contact), mapped through the rolling kinematics along the ground. It is not
    everything a disturbance observer sees: the model mismatch (the nonlinear terms, the
    tyre's compliance) adds to its estimate.

    ## Arguments
    ``gym.make(id, **kwargs)`` with:

    - ``params`` (dict): nominal parameter overrides, e.g. ``{"ramp_slope_deg": 5.0}``; the
      only way to change ``control_period_s`` / ``physics_timestep_s``. One that the split
      draws at every reset (the cart's, ``test_force_n``; the slope on ``ood``) is refused:
      pin it per episode instead, or pass ``randomize=False``.
    - ``split`` (``"train"``): default randomisation split; ``randomize`` (True): False
      keeps the nominal parameters every episode.
    - ``sensor_noise_scale`` (``-v1``: 0, ``-v2``: 1): the sensors' noise and offsets as a
      multiple of the datasheet's (## Sensing); 0 is the true state.
    - ``sensor_noise_std`` / ``sensor_bias_std`` (dict sensor name -> std, in the sensor's
      unit): white noise per step / a bias drawn per episode, on top of the sensing.
    - ``action_delay_steps`` (``-v1``: 0, ``-v2``: 1): the action takes effect this many
      steps later.
    - ``sensing_range`` (None): draw the sensing per episode, for training robust
      policies: ``{"sensor_noise_scale": (lo, hi), "action_delay_steps": (lo, hi)}``
      (uniform scale with lo > 0, whole delays), drawn after the episode's parameters and
      bumps, which therefore do not depend on it.
    - ``version`` (1 or 2): what the registered id sets; pass the id's instead.
    - ``healthy_reward`` (1.0), ``tracking_weight`` (0.1 /m^2), ``tracking_cap_m`` (3.0 m),
      ``effort_weight`` (0.001), ``tilt_weight`` (0.01 /rad^2), ``fall_penalty`` (10.0).
    - ``fall_pitch_rad`` (0.7), ``tilt_margin_rad`` (0.35): failure and safety thresholds;
      ``reset_noise_scale`` (0.0 rad).
    - ``render_mode`` (None or ``"rgb_array"``), ``render_width`` / ``render_height`` (640 x
      360).

    ## Version History
    - v2: physics that converges and real sensing (docs/physics.md, docs/sensing.md); an
      id without its version (``wipcart/PushCartRamp``) now makes ``-v2``. MuJoCo's ``Euler``
      integrator (was ``implicitfast``, whose treatment of the grip tendon's damper MuJoCo
      4.2 changed, moving every ``-v1`` figure; Euler gives the same episodes on 4.1 and
      4.2, and halving its timestep changes no headline figure); a lost cart is a grip
      force beyond the limit for 30 ms (``grip_slip_time_s`` = 0.03, three samples; one
      sample also counted the damper's spikes of a few ms when a cart wheel strikes the
      ground); the robot senses through an IMU and an encoder (## Sensing,
      ``sensor_noise_scale`` = 1) and acts one period late (``action_delay_steps`` = 1).
      Spaces, reward, scenarios and randomisation as ``-v1``.
    - v1: the cart's static-to-kinetic friction drop acts at every physics step (a
      piecewise-linear Stribeck curve), so the cart's motion no longer depends on the
      control period; pulses on the robot turn with the body within a step; 2 ms physics
      step (was 1 ms); ``tau_d``, the grip force and the slope describe the returned state
      (the slope at the wheel's contact); ``params`` and ``bump_schedule`` at reset only;
      ``cost``; scenes whose wheels would start inside the ramp are refused. Fixes under the
      same id, default scenes and finite episodes unchanged: a ``wheel_inertia_kgm2`` such
      as 0.0320615831 compiles (9-digit rounding broke its triangle inequality); a
      ``params`` override that the split draws anew at every reset is refused (it was
      lost); a blow-up's step reports the last good state's time, reference and tracking
      error (not MuJoCo's reset clock), a pulse over 1e10 N is a physics error (MuJoCo had
      zeroed every control and the episode ran on), and the reset info has ``cost``.
      Added under the same id: ``grip_slip_time_s`` (default 0, one sample, as before).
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
        sensor_noise_scale: float | None = None,
        action_delay_steps: int | None = None,
        sensing_range: Mapping[str, Any] | None = None,
        version: int = 1,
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
        refuse_unknown_kwargs(
            "WipCartEnv.__init__()",
            unknown,
            _CONSTRUCTOR_KWARGS,
            hint="Physical parameters go inside params={...}.",
        )
        self.scenario = scenarios.get(scenario)
        self.version = scenarios.get_version(version)
        v = self.version
        self.sensor_noise_scale = check_noise_scale(
            v.sensor_noise_scale if sensor_noise_scale is None else sensor_noise_scale
        )
        self.sensing_range = check_sensing_range(sensing_range)
        self.split = params_mod.check_split(split)
        params_mod.check_mapping(params, "params")
        if render_mode is not None:
            check_choice(render_mode, self.metadata["render_modes"], "render_mode")
        check_non_negative("reset_noise_scale", reset_noise_scale)
        if not is_bool(randomize):  # any object would count by its truth value
            raise ValueError(f"randomize must be True or False, got {randomize!r}")
        self.reward = Reward(
            healthy_reward=healthy_reward,
            tracking_weight=tracking_weight,
            tracking_cap_m=tracking_cap_m,
            effort_weight=effort_weight,
            tilt_weight=tilt_weight,
            fall_penalty=fall_penalty,
        )
        self.task = Task(self.scenario, fall_pitch_rad, tilt_margin_rad)
        if action_delay_steps is None:
            action_delay_steps = v.action_delay_steps
        self.delay = ActionDelay(action_delay_steps)
        self._delay_steps = self.delay.steps
        self._sensing_rng: np.random.Generator | None = None
        self.sensors = Sensors(sensor_noise_std, sensor_bias_std)

        self.nominal_params = params_mod.nominal(
            {**self.version.param_defaults, **self.scenario.param_defaults, **(params or {})}
        )
        self._check_scene(self.nominal_params)
        self.randomize = randomize
        self._overrides = frozenset(params or ())
        params_mod.check_overrides(self._overrides, self.split, self._drawable(), None)
        self.reset_noise_scale = float(reset_noise_scale)
        self.render_mode = render_mode
        self._renderer = SceneRenderer(render_width, render_height)

        self.physics = self._build_physics(self.nominal_params)
        self.action_space = spaces.action_space()
        high = spaces.observation_bounds(self.physics.model, self.nominal_params)
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self._obs_high = tuple(high.tolist())
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        # The scenario's length in control periods; an episode that ends early is scored
        # over this many steps (wipcart.evaluation.metrics).
        self.episode_steps = scenarios.default_max_episode_steps(self.scenario, self.dt)
        self._last_obs = np.zeros(len(OBSERVATION_NAMES), dtype=np.float32)

    @property
    def dt(self) -> float:
        """Control period (s): MuJoCo's timestep times the substeps per action."""
        return self.physics.control_period_s

    def _build_physics(self, p: Mapping[str, float]) -> Physics:
        """The physics of ``p`` and, when the robot senses, the estimator on its model."""
        imu = self.sensor_noise_scale > 0 or "sensor_noise_scale" in self.sensing_range
        physics = Physics(
            p,
            with_cart=self.scenario.with_cart,
            with_ramp=self.scenario.with_ramp,
            integrator=self.version.integrator,
            imu=imu,
        )
        self._imu = ImuEstimator.on(physics) if imu else None
        return physics

    def _drawable(self) -> frozenset[str]:
        return self.scenario.randomized_keys() if self.randomize else frozenset()

    def _check_scene(self, p: Mapping[str, float]) -> None:
        s = self.scenario
        check_scene(p, with_cart=s.with_cart, with_ramp=s.with_ramp)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        for key in sorted(set(options) - set(_RESET_OPTIONS)):
            check_choice(key, _RESET_OPTIONS, "reset option")
        split = options.get("split", self.split)
        pinned = params_mod.check_mapping(options.get("params"), "options['params']")
        rng = self.np_random
        keys = self._drawable()
        params_mod.check_overrides(self._overrides, split, keys, pinned)
        p = params_mod.sample(rng, self.nominal_params, split, keys, pinned)
        self._check_scene(p)
        if not self.physics.reset(p):
            self.physics = self._build_physics(p)
        physics = self.physics
        self._r_w = p["wheel_radius_m"]
        self._tau_max = physics.torque_limit_nm
        self._grip_limit = p["grip_force_limit_n"]
        # A slip time of t s needs ceil(t / dt) consecutive samples beyond the limit (one at
        # 0); the 1e-9 keeps float ratios such as 0.07 / 0.01 = 7.000000000000001 at 7.
        self._grip_samples = max(1, math.ceil(p["grip_slip_time_s"] / self.dt - 1e-9))
        self._samples_over_limit = 0
        self.task.new_episode(rng, p, self.dt, self.episode_steps)
        self._sensing_rng = sensing_rng = sensing_generator(
            self.version.number, self.np_random, self._sensing_rng, seed
        )
        self.sensors.new_episode(sensing_rng)
        if self.reset_noise_scale:
            physics.data.qpos[physics.pitch_qposadr] = rng.uniform(
                -self.reset_noise_scale, self.reset_noise_scale
            )
        scale, delay = draw_sensing(
            sensing_rng, self.sensing_range, self.sensor_noise_scale, self._delay_steps
        )
        if delay != self.delay.steps:
            self.delay = ActionDelay(delay)
        mujoco.mj_forward(physics.model, physics.data)
        self.delay.reset()
        self._step_count = 0
        self._readings = readings = physics.readings()
        self._time_s = physics.data.time
        info, ref = self.task.step_info(readings, self._time_s)
        info.update(safety=no_events(), physics_error=False, cost=0.0, reward_terms={})
        sensed = readings[:4]
        if self._imu is not None:
            sensed = self._imu.new_episode(
                sensing_rng, physics.data, readings[0], physics.wheel_joint_rad(), scale
            )
        self._last_obs = self.sensors.observe(sensing_rng, sensed, ref, self._r_w, self._obs_high)
        info["params"] = dict(p)
        info["sensing"] = {"sensor_noise_scale": scale, "action_delay_steps": delay}
        info["bump_schedule"] = [dataclasses.asdict(b) for b in self.task.bumps]
        return self._last_obs.copy(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = spaces.action_value(action)
        clipped = not (-1.0 <= a <= 1.0)
        if clipped:
            a = 1.0 if a > 1.0 else -1.0
        if self.delay.steps:
            # The clipping flag travels with the action it belongs to.
            a, clipped = self.delay.push(a, clipped)
        physics = self.physics
        k = self._step_count
        pulses = self.task.pulses(k)
        robot_f, robot_h, cart_f, _ = pulses
        physics.set_pulses(robot_f, robot_h, cart_f)
        torque = a * self._tau_max
        physics.step(torque)
        self._step_count = k + 1
        physics_error = not physics.is_finite()
        if physics_error:
            # MuJoCo reset the state and its clock to the rest pose (or zeroed a refused
            # control): report the last good state, at its time.
            readings, t = self._readings, self._time_s
        else:
            readings = self._readings = physics.readings()
            t = self._time_s = physics.data.time
        info, ref = self.task.step_info(readings, t, torque, pulses)
        if physics_error:
            obs = self._last_obs.copy()
            info["tau_d"] = np.array((math.nan, math.nan))
        else:
            rng = self._sensing_rng
            sensed = readings[:4]
            if self._imu is not None:
                sensed = self._imu.update(rng, physics.data, physics.wheel_joint_rad())
            obs = self._last_obs = self.sensors.observe(rng, sensed, ref, self._r_w, self._obs_high)
        psi = readings[0]
        if abs(readings[4]) > self._grip_limit:
            self._samples_over_limit += 1
        else:
            self._samples_over_limit = 0
        cart_lost = self._samples_over_limit >= self._grip_samples
        events, terminated, costly = self.task.events(
            psi, a, clipped=clipped, k=k, cart_lost=cart_lost, physics_error=physics_error
        )
        terms, reward = self.reward.terms(info["tracking_error"], a, psi, terminated)
        info["safety"] = events
        info["physics_error"] = physics_error
        info["cost"] = 1.0 if costly else 0.0
        info["reward_terms"] = terms
        # The scenario's length in time, whatever the control period; at the default 10 ms
        # this is the registered max_episode_steps.
        truncated = not terminated and k + 1 >= self.episode_steps
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An RGB frame (H x W x 3, uint8) from the side camera that follows the robot."""
        if self.render_mode != "rgb_array":
            return None
        return self._renderer.render(self.physics)

    def close(self) -> None:
        self._renderer.close()


_CONSTRUCTOR_KWARGS = frozenset(inspect.signature(WipCartEnv).parameters) - {"unknown"}
