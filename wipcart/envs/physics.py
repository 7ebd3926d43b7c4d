"""MuJoCo physics of one wipcart scene: readings in the paper's coordinates and applied forces.

This layer knows nothing about rewards, references or Gymnasium (dm_control's
physics/task split). Conventions (DESIGN.md, "Coordinates"):

- ``psi`` (rad): body pitch from the true vertical, positive leaning forward;
- ``theta_w`` (rad): absolute wheel angle = body pitch + wheel joint angle;
  the wheel displacement ``x = r_w theta_w`` (m) is what the encoder reports;
- ``tau_w`` (N m): motor torque, +tau_w on the wheel row, -tau_w on the body row;
- generalised disturbance ``d = [d_psi, d_theta]`` (N m) on the two rows of the
  paper's Eq. 3-4, computed from the external forces that really act.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping

import mujoco
import numpy as np

from wipcart.core.quantities import robot_weight_n
from wipcart.envs import model as scene


class Physics:
    """Model and data of one scene built from ``params`` (see :mod:`wipcart.envs.model`).

    Parameters
    ----------
    params : mapping
        Parameter dict keyed as in :mod:`wipcart.envs.params` (units in the keys).
    with_cart : bool
        Whether the scene has the cart and the grip.
    with_ramp : bool
        Whether the ground has the ramp (``ramp_slope_deg`` > 0 is also needed).
    """

    def __init__(self, params: Mapping[str, float], *, with_cart: bool, with_ramp: bool) -> None:
        self.with_cart = with_cart
        self.with_ramp = with_ramp
        self.model = scene.build_model(params, with_cart=with_cart, with_ramp=with_ramp)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qx = m.jnt_qposadr[m.joint("root_x").id]
        self.pitch_qposadr = m.jnt_qposadr[m.joint("pitch").id]
        self._qw = m.jnt_qposadr[m.joint("wheel").id]
        self._vp = m.jnt_dofadr[m.joint("pitch").id]
        self._vw = m.jnt_dofadr[m.joint("wheel").id]
        self._robot_body = m.body("robot").id
        if with_cart:
            self._cart_body = m.body("cart").id
            self._qcx = m.jnt_qposadr[m.joint("cart_x").id]
            self._vcx = m.jnt_dofadr[m.joint("cart_x").id]
            self._cart_wheel_dofs = [
                m.jnt_dofadr[m.joint(n).id] for n in ("cart_wheel_rear", "cart_wheel_front")
            ]
            self._hand = m.site(scene.HAND_NAME).id
            self._handle = m.site(scene.HANDLE_NAME).id
        self.torque_limit_nm = float(m.actuator_ctrlrange[0, 1])
        d = self.data
        # Views into MjData's persistent buffers: reading them costs no lookups per step.
        self._qpos, self._qvel = d.qpos, d.qvel
        self._axle_xpos = d.xpos[self._robot_body]
        if with_cart:
            self._hand_xpos = d.site_xpos[self._hand]
            self._handle_xpos = d.site_xpos[self._handle]
        self._warnings = [
            d.warning[int(w)]
            for w in (
                mujoco.mjtWarning.mjWARN_BADQACC,
                mujoco.mjtWarning.mjWARN_BADQVEL,
                mujoco.mjtWarning.mjWARN_BADQPOS,
            )
        ]
        self._set_params(params)

    def _model_params(self, params: Mapping[str, float]) -> dict[str, float]:
        return {k: v for k, v in params.items() if k not in scene.NON_MODEL_KEYS}

    def reset(self, params: Mapping[str, float]) -> bool:
        """Reset to the rest state with ``params``; False if they need a new model (build anew).

        Parameters that live outside the compiled model (the friction drop, the
        grip limit, the test force) change without recompiling.
        """
        if self._model_params(params) != self._model_params(self.params):
            return False
        if params["control_period_s"] != self.params["control_period_s"]:
            return False
        mujoco.mj_resetData(self.model, self.data)
        self._set_params(params)
        return True

    def _set_params(self, params: Mapping[str, float]) -> None:
        self.params = dict(params)
        m = self.model
        self.n_substeps = round(params["control_period_s"] / m.opt.timestep)
        self.control_period_s = self.n_substeps * m.opt.timestep
        self.wheel_radius_m = params["wheel_radius_m"]
        self._weight_n = robot_weight_n(params)
        if self.with_ramp and params["ramp_slope_deg"] > 0:
            self._slope_breaks, self._slopes = scene.slope_profile(params)
        else:
            self._slope_breaks, self._slopes = [math.inf], [0.0]
        if self.with_cart:
            self._grip_k = params["grip_stiffness_npm"]
            self._grip_c = params["grip_damping_nspm"]
            self._grip_l0 = params["grip_reach_m"]
            # Static -> kinetic drop, shared by the two wheels, as a wheel-joint torque (N m).
            self._stribeck_torque_nm = (
                0.5
                * (params["cart_static_friction_n"] - params["cart_kinetic_friction_n"])
                * scene.CART_WHEEL_RADIUS_M
            )
            self._stribeck_omega = params["cart_stribeck_velocity_mps"] / scene.CART_WHEEL_RADIUS_M
        self._pulse_on_robot = 0.0  # horizontal pulse force on the robot (N)
        self._pulse_height_m = 0.0
        mujoco.mj_forward(m, self.data)

    # ------------------------------------------------------------------ readings
    @property
    def time_s(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    def robot_state(self) -> tuple[float, float, float, float]:
        """``(psi, theta_w, psi_dot, theta_w_dot)`` in rad and rad/s."""
        q, v = self._qpos, self._qvel
        psi = float(q[self.pitch_qposadr])
        dpsi = float(v[self._vp])
        return psi, psi + float(q[self._qw]), dpsi, dpsi + float(v[self._vw])

    def axle_x_m(self) -> float:
        """Horizontal world position of the axle (m); not ``r_w theta_w`` on a slope."""
        return float(self._qpos[self._qx])

    def slope_under_robot_rad(self) -> float:
        """Ground slope under the axle (rad, uphill positive)."""
        k = bisect.bisect_right(self._slope_breaks, float(self._qpos[self._qx])) - 1
        return self._slopes[k] if k >= 0 else 0.0

    def grip_force_n(self) -> float:
        """Force the arms transmit along hand -> handle (N): positive pushes, negative pulls."""
        if not self.with_cart:
            return 0.0
        d = self.data
        stretch = float(d.ten_length[0]) - self._grip_l0
        return -self._grip_k * stretch - self._grip_c * float(d.ten_velocity[0])

    def cart_x_m(self) -> float:
        """Horizontal world position of the cart's reference point (m); 0 without a cart."""
        return float(self._qpos[self._qcx]) if self.with_cart else 0.0

    def cart_velocity_mps(self) -> float:
        """Horizontal cart velocity (m/s); 0 without a cart."""
        return float(self._qvel[self._vcx]) if self.with_cart else 0.0

    def is_finite(self) -> bool:
        """False once MuJoCo met a NaN/inf or huge position, velocity or acceleration.

        MuJoCo then resets the state to the model's rest pose and counts a
        warning; the counters are what tells a blow-up from a valid state.
        """
        w = self._warnings
        return w[0].number + w[1].number + w[2].number == 0

    def disturbance_nm(
        self, grip_force_n: float | None = None, slope_rad: float | None = None
    ) -> tuple[float, float]:
        """True generalised disturbance ``(d_psi, d_theta)`` (N m) on the rows of Eq. 3-4.

        Sums the slope's gravity along the path, the grip force at the hand and
        any force pulse on the robot, each mapped through the rolling kinematics
        ``x = r_w theta_w`` along the local ground direction. A caller that has
        already read the grip force and the slope passes them in.
        """
        psi = float(self._qpos[self.pitch_qposadr])
        alpha = self.slope_under_robot_rad() if slope_rad is None else slope_rad
        r_w = self.wheel_radius_m
        ca, sa = math.cos(alpha), math.sin(alpha)
        # Horizontal pulse on the body axis, pulse_height above the axle.
        fx = self._pulse_on_robot
        fz = 0.0
        d_psi = fx * self._pulse_height_m * math.cos(psi)
        d_theta = -self._weight_n * r_w * sa
        if self.with_cart:
            hx, _, hz = self._hand_xpos.tolist()
            cx, _, cz = self._handle_xpos.tolist()
            ax, _, az = self._axle_xpos.tolist()
            dx, dz = cx - hx, cz - hz
            grip = self.grip_force_n() if grip_force_n is None else grip_force_n
            f = grip / (math.hypot(dx, dz) or 1.0)
            gx, gz = -f * dx, -f * dz  # force of the cart on the hand
            d_psi += (hz - az) * gx - (hx - ax) * gz
            fx += gx
            fz += gz
        d_theta += r_w * (fx * ca + fz * sa)
        return d_psi, d_theta

    # ------------------------------------------------------------------ forces
    def set_pulses(self, robot_force_n: float, robot_height_m: float, cart_force_n: float) -> None:
        """Apply horizontal pulse forces (N) for the next step; zeros remove them.

        The robot force acts on the body axis ``robot_height_m`` above the axle,
        the cart force at the cart's centre of mass. MuJoCo's ``xfrc_applied``
        acts at a body's CoM, so the robot force carries the moment of its offset.
        """
        d = self.data
        self._pulse_on_robot = robot_force_n
        self._pulse_height_m = robot_height_m
        frc = d.xfrc_applied[self._robot_body]
        if robot_force_n:
            psi = float(self._qpos[self.pitch_qposadr])
            com_height = self.params["com_height_m"]
            # Moment about +y of a +x force applied (h - l_g) above the CoG along the body axis.
            frc[0] = robot_force_n
            frc[4] = robot_force_n * (robot_height_m - com_height) * math.cos(psi)
        else:
            frc[0] = 0.0
            frc[4] = 0.0
        if self.with_cart:
            d.xfrc_applied[self._cart_body, 0] = cart_force_n

    def pulse_points(self) -> list[tuple[np.ndarray, float]]:
        """``(world point, horizontal force N)`` of each pulse acting now, for drawing arrows."""
        d = self.data
        out = []
        if self._pulse_on_robot:
            psi = float(self._qpos[self.pitch_qposadr])
            h = self._pulse_height_m
            out.append(
                (
                    self._axle_xpos + h * np.array([math.sin(psi), 0.0, math.cos(psi)]),
                    self._pulse_on_robot,
                )
            )
        if self.with_cart and d.xfrc_applied[self._cart_body, 0]:
            out.append((d.xipos[self._cart_body].copy(), float(d.xfrc_applied[self._cart_body, 0])))
        return out

    def step(self, torque_nm: float) -> None:
        """Hold ``torque_nm`` (clamped to the actuator's range) for one control period."""
        d = self.data
        d.ctrl[0] = torque_nm
        if self.with_cart:
            # Friction falls from static to kinetic as the cart rolls: the wheels'
            # frictionloss holds the static level, this term gives back the
            # difference once they turn (zero-order hold over the control period).
            for dof in self._cart_wheel_dofs:
                w = float(d.qvel[dof])
                d.qfrc_applied[dof] = math.copysign(
                    self._stribeck_torque_nm * (1.0 - math.exp(-((w / self._stribeck_omega) ** 2))),
                    w,
                )
        mujoco.mj_step(self.model, d, self.n_substeps)
