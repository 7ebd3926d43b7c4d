"""What each named controller is made of: the scalar observer's D of each variant, the fifth
term's gain, and the env action as the torque over its limit."""

from __future__ import annotations

import numpy as np
import pytest

from wipcart.baselines import LinearModel, calibrated, make
from wipcart.baselines.identification import compensating_direction, fit_disturbance_direction
from wipcart.baselines.lqr import lqr_gains
from wipcart.envs import params as P

PARAMS = P.nominal()
MODEL = LinearModel.from_params(PARAMS)


def test_each_ablation_observes_along_its_own_direction():
    directions = {
        name: make(name, params=PARAMS, dt=0.01).disturbance_direction
        for name in ("lqr_dob_ff", "lqr_dob_ff_handforce", "lqr_dob_ff_analytic")
    }
    q = make("lqr_dob_ff", params=PARAMS, dt=0.01).q_diag
    identified = calibrated.identified_direction(PARAMS, q)
    handforce = calibrated.handforce_direction(PARAMS, PARAMS["test_force_height_m"])
    np.testing.assert_array_equal(directions["lqr_dob_ff"], identified.reshape(4, 1))
    np.testing.assert_array_equal(directions["lqr_dob_ff_handforce"], handforce.reshape(4, 1))
    np.testing.assert_array_equal(directions["lqr_dob_ff_analytic"], MODEL.D_analytic)
    # Three different experiments, three different directions.
    flat = [d.ravel() for d in directions.values()]
    assert all(not np.allclose(a, b, rtol=1e-3) for i, a in enumerate(flat) for b in flat[i + 1 :])


def test_a_fitted_or_closed_form_d_is_a_column_and_a_short_record_is_refused():
    states, torques = np.zeros((11, 4)), np.ones(10)
    states[1:, 2] = 0.01
    assert fit_disturbance_direction(states, torques, np.ones(10), MODEL, 0.01).shape == (4, 1)
    assert compensating_direction(MODEL, lqr_gains(MODEL)).shape == (4, 1)
    with pytest.raises(ValueError, match=r"need states \(N\+1, 4\) .*\(10,\), \(9,\)"):
        fit_disturbance_direction(states, torques, np.ones(9), MODEL, 0.01)


def test_the_fifth_term_cancels_what_the_torque_reaches_of_the_estimate():
    # f5 = -(B^T B)^-1 B^T D: the torque f5 tau_d leaves B f5 + D orthogonal to B.
    c = make("lqr_dob", params=PARAMS, dt=0.01)
    b, d = MODEL.B.ravel(), c.disturbance_direction.ravel()
    residual = b * c.fifth_gain + d
    assert residual @ b == pytest.approx(0.0, abs=1e-12 * np.linalg.norm(b) * np.linalg.norm(d))
    assert c.compensation(np.array([2.0])) == (0.0, 2.0 * c.fifth_gain)


@pytest.mark.parametrize("pitch_rad", [0.01, -0.02, 0.5])
def test_the_action_is_the_clipped_torque_over_its_limit(pitch_rad):
    c = make("lqr", params=PARAMS, dt=0.01)
    obs = np.zeros(9, dtype=np.float32)
    obs[0] = pitch_rad
    action = c(obs)
    limit = PARAMS["torque_limit_nm"]
    assert action[0] == np.float32(c.signals["torque_nm"] / limit)
    assert -1.0 <= action[0] <= 1.0
    assert abs(c.signals["torque_raw_nm"]) < limit or abs(action[0]) == 1.0


@pytest.mark.parametrize(
    ("base", "with_ff_name", "with_ff_kwargs"),
    [
        ("lqr_dob_ff", "lqr_dob_ff_2dof", {}),
        ("lqr_dob", "lqr_dob", {"reference_feedforward": True}),
    ],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_the_reference_feedforward_adds_its_closed_form_to_the_torque(
    base, with_ff_name, with_ff_kwargs, seed
):
    """On one observation (both observers fresh, so equal), the torque with the reference
    feedforward is the one without plus tau_ff = m22 theta_dd_ref + c_w theta_d_ref less
    the lean's share f1 (m12 + m22) theta_dd_ref / (M g l), beside either compensation of
    the estimate (Eq. 15's wheel shift, the fifth term's torque)."""
    from wipcart.core import observation as names

    rng = np.random.default_rng(seed)
    obs = np.zeros(len(names.OBSERVATION_NAMES))
    obs[:4] = rng.normal(0.0, [0.01, 0.05, 0.05, 0.2])
    obs[names.REF_WHEEL_ANGLE] = rng.normal(0.0, 0.05)
    obs[names.REF_WHEEL_RATE] = rate = rng.normal(0.0, 0.2)
    obs[names.REF_WHEEL_ACCEL] = accel = rng.normal(0.0, 0.5)
    without = make(base, params=PARAMS, dt=0.01)
    with_ff = make(with_ff_name, params=PARAMS, dt=0.01, **with_ff_kwargs)
    difference = with_ff.torque(obs) - without.torque(obs)
    assert abs(without.signals["tau_d_hat_nm"]).max() > 0.01  # the compensation is at work
    m12, m22 = MODEL.mass_matrix[0, 1], MODEL.mass_matrix[1, 1]
    lean = (m12 + m22) * accel / MODEL.gravity_torque_nm_per_rad
    expected = m22 * accel + MODEL.wheel_damping_nms * rate - with_ff.gains.ravel()[0] * lean
    assert difference == pytest.approx(expected, rel=1e-12, abs=1e-12)
