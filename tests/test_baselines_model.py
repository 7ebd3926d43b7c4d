"""The linear model against what it is derived from: the kinetic energy's mass matrix and the
equation of motion, and its zero-order hold against Van Loan's block exponential."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from wipcart.baselines import LinearModel
from wipcart.envs import params as P

PARAMS = P.nominal()
MODEL = LinearModel.from_params(PARAMS)


def _mass_matrix_from_kinetic_energy(p) -> np.ndarray:
    """``M`` of ``T = q_d^T M q_d / 2``, ``q = [psi, theta_w]``, summed body by body (kg m^2).

    At psi = 0 the body's centre of mass moves at ``r_w theta_d + l_g psi_d``; the wheel
    rolls at ``r_w theta_d``; the rotors turn at ``gear (theta_d - psi_d)`` relative to the
    body."""
    m_g, l_g, r_w = p["body_mass_kg"], p["com_height_m"], p["wheel_radius_m"]
    rotor = p["gear_ratio"] ** 2 * p["rotor_inertia_kgm2"]
    body_com, relative = np.array([l_g, r_w]), np.array([-1.0, 1.0])
    return (
        m_g * np.outer(body_com, body_com)
        + p["body_inertia_kgm2"] * np.diag([1.0, 0.0])
        + (p["wheel_mass_kg"] * r_w**2 + p["wheel_inertia_kgm2"]) * np.diag([0.0, 1.0])
        + rotor * np.outer(relative, relative)
    )


def test_every_state_torque_and_disturbance_obeys_the_equation_of_motion():
    # M q_dd = [M_g g l_g psi, 0] - c_w [[1, -1], [-1, 1]] q_d + [-1, 1] tau_w + d.
    mass = _mass_matrix_from_kinetic_energy(PARAMS)
    np.testing.assert_allclose(MODEL.mass_matrix, mass, rtol=1e-14)
    gl = PARAMS["body_mass_kg"] * 9.81 * PARAMS["com_height_m"]
    damping = PARAMS["wheel_damping_nms"] * np.array([[1.0, -1.0], [-1.0, 1.0]])
    rng = np.random.default_rng(2)
    for _ in range(5):
        x, tau, d = rng.normal(size=4), float(rng.normal()), rng.normal(size=2)
        x_dot = MODEL.A @ x + MODEL.B.ravel() * tau + MODEL.G @ d
        np.testing.assert_array_equal(x_dot[:2], x[2:])  # the rates are the rates
        rhs = np.array([gl * x[0], 0.0]) - damping @ x[2:] + np.array([-tau, tau]) + d
        np.testing.assert_allclose(mass @ x_dot[2:], rhs, rtol=1e-10, atol=1e-10)
    # The paper's tau_d acts on both rows alike.
    np.testing.assert_allclose(MODEL.D_analytic.ravel(), MODEL.G @ [1.0, 1.0], rtol=1e-15)
    assert MODEL.total_mass_kg == PARAMS["body_mass_kg"] + PARAMS["wheel_mass_kg"]


@pytest.mark.parametrize("dt", [0.001, 0.01, 0.05])
def test_the_zero_order_hold_is_van_loans_block_exponential(dt):
    # expm([[A, I], [0, 0]] dt) = [[e^(A dt), int_0^dt e^(A s) ds], [0, I]].
    block = np.zeros((8, 8))
    block[:4, :4], block[:4, 4:] = MODEL.A, np.eye(4)
    e = scipy.linalg.expm(block * dt)
    ad, bd, gamma = MODEL.discretize(dt)
    np.testing.assert_allclose(ad, e[:4, :4], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gamma, e[:4, 4:], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(bd, e[:4, 4:] @ MODEL.B, rtol=1e-12, atol=1e-15)
