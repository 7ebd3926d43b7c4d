"""The MuJoCo model against the paper's analytic model, statics, friction and disturbances."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import lqr_gains
from wipcart.core.quantities import GRAVITY_MPS2
from wipcart.envs import params as P
from wipcart.envs.physics import Physics


def _settled_upright(physics: Physics) -> None:
    """Let the tyre settle into its contact while pitch and wheel are held at zero."""
    m, d = physics.model, physics.data
    held = [m.joint(n).qposadr[0] for n in ("root_x", "pitch", "wheel")]
    for _ in range(3000):
        d.qpos[held] = 0.0
        d.qvel[:] = 0.0
        mujoco.mj_step(m, d)
    d.qpos[held] = 0.0
    d.qvel[:] = 0.0


def test_finite_difference_linearisation_matches_analytic_model():
    """mjd_transitionFD of the robot alone, in the paper's coordinates, vs A and B (3 %)."""
    p = P.nominal()
    physics = Physics(p, with_cart=False, with_ramp=False)
    _settled_upright(physics)
    m, d = physics.model, physics.data
    a_full = np.zeros((2 * m.nv, 2 * m.nv))
    b_full = np.zeros((2 * m.nv, m.nu))
    mujoco.mjd_transitionFD(m, d, 1e-6, True, a_full, b_full, None, None)
    # Tangent state [x, z, pitch, wheel, vx, vz, vpitch, vwheel]; rolling x = r_w theta_w and
    # theta_w = pitch + wheel map the paper's [psi, theta_w, psi_dot, theta_w_dot] in and out.
    r_w = p["wheel_radius_m"]
    embed = np.zeros((8, 4))
    embed[0, 1] = embed[4, 3] = r_w
    embed[2, 0] = embed[6, 2] = 1.0
    embed[3, 0] = embed[7, 2] = -1.0
    embed[3, 1] = embed[7, 3] = 1.0
    reduce = np.zeros((4, 8))
    reduce[0, 2] = reduce[1, 2] = reduce[1, 3] = 1.0
    reduce[2, 6] = reduce[3, 6] = reduce[3, 7] = 1.0
    a_d = reduce @ a_full @ embed
    b_d = reduce @ b_full
    h = m.opt.timestep
    # MuJoCo's semi-implicit Euler: v+ = v + h a(q, v), so the continuous-time rows of the
    # accelerations are (A_d - [0 I]) / h exactly (a matrix logarithm would add O(h) terms).
    a_c = (a_d[2:] - np.hstack([np.zeros((2, 2)), np.eye(2)])) / h
    b_c = b_d[2:] / h
    model = LinearModel.from_params(p)
    ref_a, ref_b = model.A[2:], model.B[2:]
    nonzero = ref_a != 0
    assert nonzero.sum() == 6  # theta_w never enters: structural zeros stay out of the check
    np.testing.assert_allclose(a_c[nonzero], ref_a[nonzero], rtol=0.03)
    np.testing.assert_allclose(a_c[~nonzero], 0.0, atol=1e-6)
    np.testing.assert_allclose(b_c, ref_b, rtol=0.03)


@pytest.mark.parametrize("slope_deg", [5.0, 10.0])
def test_standing_on_a_slope_leans_as_statics_predict(slope_deg):
    p = P.nominal({"ramp_slope_deg": slope_deg, "ramp_start_m": -3.0})
    physics = Physics(p, with_cart=False, with_ramp=True)
    d = physics.data
    m = physics.model
    # Start on the ramp: lift the axle onto the slope, where its contact height is r_w / cos a.
    alpha = math.radians(slope_deg)
    d.qpos[m.joint("root_z").qposadr[0]] = 3.0 * math.tan(alpha) + p["wheel_radius_m"] * (
        1 / math.cos(alpha) - 1
    )
    mujoco.mj_forward(m, d)
    # A stiff holder settles in a few seconds; the lean at rest does not depend on the gains.
    gains = lqr_gains(LinearModel.from_params(p), q_diag=[100.0, 100.0, 1.0, 1.0])
    x0 = np.array(physics.robot_state())
    for _ in range(1000):
        x = np.array(physics.robot_state()) - np.array([0, x0[1], 0, 0])
        physics.step(float(gains @ x))
    psi, _, dpsi, dthw = physics.robot_state()
    assert abs(dpsi) < 1e-4 and abs(dthw) < 1e-3  # at rest
    predicted = math.asin(
        (p["body_mass_kg"] + p["wheel_mass_kg"])
        * p["wheel_radius_m"]
        * math.sin(alpha)
        / (p["body_mass_kg"] * p["com_height_m"])
    )
    assert psi == pytest.approx(predicted, rel=0.02)
    # The true generalised disturbance on a slope is the wheel row only.
    d_psi, d_theta = physics.disturbance_nm()
    weight = (p["body_mass_kg"] + p["wheel_mass_kg"]) * GRAVITY_MPS2
    assert d_psi == 0.0
    assert d_theta == pytest.approx(-weight * p["wheel_radius_m"] * math.sin(alpha))


def _push_cart(force_n: float, steps: int = 300) -> tuple[np.ndarray, np.ndarray, dict]:
    """Push the cart alone (grip spring removed) with ``force_n`` from step 50 on."""
    p = P.nominal({"ramp_slope_deg": 0.0})
    physics = Physics(p, with_cart=True, with_ramp=False)
    physics.model.tendon_stiffness[0] = 0.0
    physics.model.tendon_damping[0] = 0.0
    xs, vs = [], []
    for k in range(steps):
        physics.set_pulses(0.0, 0.0, force_n if k >= 50 else 0.0)
        physics.step(0.0)
        xs.append(physics.cart_x_m())
        vs.append(physics.cart_velocity_mps())
    return np.array(xs), np.array(vs), p


def test_cart_sticks_below_static_friction():
    p = P.nominal()
    xs, _, _ = _push_cart(0.95 * p["cart_static_friction_n"])
    assert abs(xs[-1] - xs[49]) < 5e-4  # < 0.5 mm in 2.5 s


def test_cart_breaks_away_above_static_friction_and_resistance_drops():
    p = P.nominal()
    force = 1.1 * p["cart_static_friction_n"]
    xs, vs, p = _push_cart(force)
    assert xs[-1] - xs[49] > 0.5
    accel = np.gradient(vs, 0.01)
    mass = p["cart_mass_kg"]
    resistance = force - mass * accel[-50:]
    expected = p["cart_kinetic_friction_n"] + p["cart_viscous_nspm"] * vs[-50:]
    assert resistance.mean() < 0.9 * p["cart_static_friction_n"]
    np.testing.assert_allclose(resistance.mean(), expected.mean(), rtol=0.05)


def test_pulse_maps_to_the_generalised_disturbance():
    """At a tilted pose, the pulse's xfrc_applied equals MuJoCo's own force-at-a-point, and
    disturbance_nm maps it onto the paper's rows through the rolling kinematics."""
    p = P.nominal()
    physics = Physics(p, with_cart=False, with_ramp=False)
    m, d = physics.model, physics.data
    psi, force, height = 0.2, 50.0, 0.7
    d.qpos[m.joint("pitch").qposadr[0]] = psi
    mujoco.mj_forward(m, d)
    physics.set_pulses(force, height, 0.0)
    body = m.body("robot").id
    qfrc_pulse = np.zeros(m.nv)
    mujoco.mj_applyFT(
        m,
        d,
        d.xfrc_applied[body, :3].copy(),
        d.xfrc_applied[body, 3:].copy(),
        d.xipos[body].copy(),
        body,
        qfrc_pulse,
    )
    point = d.xpos[body] + height * np.array([np.sin(psi), 0.0, np.cos(psi)])
    qfrc_point = np.zeros(m.nv)
    mujoco.mj_applyFT(m, d, np.array([force, 0.0, 0.0]), np.zeros(3), point, body, qfrc_point)
    np.testing.assert_allclose(qfrc_pulse, qfrc_point, atol=1e-12)
    # Rows of Eq. 3-4 on flat ground: d_psi = Q_pitch - Q_wheel, d_theta = r_w Q_x + Q_wheel.
    qx, qp, qw = (m.joint(n).dofadr[0] for n in ("root_x", "pitch", "wheel"))
    d_psi, d_theta = physics.disturbance_nm()
    assert d_psi == pytest.approx(qfrc_point[qp] - qfrc_point[qw])
    assert d_theta == pytest.approx(p["wheel_radius_m"] * qfrc_point[qx] + qfrc_point[qw])
    assert d_psi == pytest.approx(force * height * np.cos(psi))
