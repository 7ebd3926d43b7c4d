"""The paper's two-DOF wheeled inverted pendulum model, linearised (seed Eq. 1-6).

State ``x = [psi, theta_w, psi_dot, theta_w_dot]`` (rad, rad, rad/s, rad/s):
body pitch from the vertical (positive leaning forward) and absolute wheel
angle. Input: the total wheel torque ``tau_w`` (N m), acting +tau_w on the
wheel row and -tau_w on the body row. The paper's printed coefficients are
garbled (its ``a31 = M_g l_g / Delta`` is not even dimensionally right), so
they are derived here from the mass matrix (docs/design.md, "The linear model")::

    M [psi_dd, theta_dd]^T = [M_g g l_g psi, 0]^T - C [psi_d, theta_d]^T + [-1, 1]^T tau_w + d

with ``M = [[m11, m12], [m12, m22]]`` at psi = 0 and ``C = c_w [[1, -1], [-1, 1]]``.
``d = [d_psi, d_theta]`` is the generalised disturbance torque (N m) on the two
rows; the paper lumps it into one scalar ``tau_d`` along ``D``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
from scipy.signal import cont2discrete

from wipcart.core.quantities import (
    gravity_torque_nm_per_rad,
    reflected_rotor_inertia_kgm2,
    robot_mass_kg,
)


@dataclasses.dataclass(frozen=True)
class LinearModel:
    """Continuous-time linear model ``x_dot = A x + B tau_w + G d`` of the robot alone.

    Attributes
    ----------
    A : (4, 4) ndarray
        State matrix (1/s, 1/s^2 entries).
    B : (4, 1) ndarray
        Torque input matrix (1/(kg m^2)).
    G : (4, 2) ndarray
        Input matrix of the two-row generalised disturbance ``d = [d_psi, d_theta]`` (N m).
    D_analytic : (4, 1) ndarray
        The paper's Eq. 3-4 disturbance direction: ``tau_d`` on both rows, same sign,
        i.e. ``G @ [1, 1]``.
    mass_matrix : (2, 2) ndarray
        ``M`` at psi = 0 (kg m^2).
    gravity_torque_nm_per_rad : float
        ``M_g g l_g`` (N m / rad), the body's toppling stiffness.
    wheel_radius_m : float
        ``r_w`` (m).
    total_mass_kg : float
        ``M_g + m_w`` (kg), the mass a slope pulls back along the path.
    wheel_damping_nms : float
        ``c_w`` (N m s/rad), viscous friction between body and wheel.
    """

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    D_analytic: np.ndarray
    mass_matrix: np.ndarray
    gravity_torque_nm_per_rad: float
    wheel_radius_m: float
    total_mass_kg: float
    wheel_damping_nms: float

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> LinearModel:
        """Build the model from a parameter dict keyed as in :mod:`wipcart.envs.params`."""
        m_g = params["body_mass_kg"]
        m_w = params["wheel_mass_kg"]
        r_w = params["wheel_radius_m"]
        l_g = params["com_height_m"]
        rotor = reflected_rotor_inertia_kgm2(params)
        c_w = params["wheel_damping_nms"]
        m11 = m_g * l_g**2 + params["body_inertia_kgm2"] + rotor
        m12 = m_g * r_w * l_g - rotor
        m22 = (m_g + m_w) * r_w**2 + params["wheel_inertia_kgm2"] + rotor
        mass = np.array([[m11, m12], [m12, m22]])
        if not np.linalg.cond(mass) < 1e12:  # NaN too
            raise ValueError(
                f"the body-wheel mass matrix is singular to working precision for these "
                f"parameters (reflected rotor inertia {rotor:.3g} kg m^2, body {m11:.3g}, "
                f"wheel {m22:.3g}); choose physical values"
            )
        minv = np.linalg.inv(mass)
        gl = gravity_torque_nm_per_rad(params)
        stiffness = np.array([[gl, 0.0], [0.0, 0.0]])
        damping = c_w * np.array([[1.0, -1.0], [-1.0, 1.0]])
        a = np.zeros((4, 4))
        a[0:2, 2:4] = np.eye(2)
        a[2:4, 0:2] = minv @ stiffness
        a[2:4, 2:4] = -minv @ damping
        b = np.zeros((4, 1))
        b[2:4, 0] = minv @ np.array([-1.0, 1.0])
        g = np.zeros((4, 2))
        g[2:4, :] = minv
        return cls(
            A=a,
            B=b,
            G=g,
            D_analytic=g @ np.array([[1.0], [1.0]]),
            mass_matrix=mass,
            gravity_torque_nm_per_rad=gl,
            wheel_radius_m=r_w,
            total_mass_kg=robot_mass_kg(params),
            wheel_damping_nms=c_w,
        )

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Zero-order-hold ``(A_d, B_d, Gamma)`` at period ``dt`` (s), ``B_d = Gamma B``."""
        ad, gamma = zero_order_hold(self.A, dt)
        return ad, gamma @ self.B, gamma


def zero_order_hold(a: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gamma)`` of ``x_dot = a x + u`` with ``u`` held over ``dt`` (s): ``Phi = e^(a dt)``
    and ``Gamma = int_0^dt e^(a s) ds``, so ``x[k+1] = Phi x[k] + Gamma u[k]`` exactly.

    Any input matrix ``b`` of ``x_dot = a x + b u`` enters as ``Gamma @ b``.
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    n = a.shape[0]
    eye = np.eye(n)
    phi, gamma, *_ = cont2discrete((a, eye, eye, np.zeros((n, n))), dt, method="zoh")
    return phi, gamma
