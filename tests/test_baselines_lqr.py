"""The LQR gains and the sampled loop's robustness, each against an independent computation:
scipy's Riccati solver for the gains, eigenvalues for the spectral radii."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from wipcart.baselines import LinearModel
from wipcart.baselines.lqr import calibrated_weights, lqr_gains, sampled_loop_margins
from wipcart.envs import params as P

MODEL = LinearModel.from_params(P.nominal())


@pytest.mark.parametrize(
    ("q_diag", "r"), [([100.0, 3.0, 1.0, 10.0], 1.0), ([50.0, 0.5, 2.0, 4.0], 0.3)]
)
def test_the_gains_are_the_riccati_solution(q_diag, r):
    # K = R^-1 B^T P with P the stabilising solution of A^T P + P A - P B R^-1 B^T P + Q = 0.
    p = scipy.linalg.solve_continuous_are(MODEL.A, MODEL.B, np.diag(q_diag), [[r]])
    k = (MODEL.B.T @ p / r).ravel()
    np.testing.assert_allclose(lqr_gains(MODEL, q_diag, r), -k, rtol=1e-8)


def test_the_default_gains_are_those_of_the_calibrated_weights():
    q = calibrated_weights(MODEL)
    np.testing.assert_array_equal(lqr_gains(MODEL), lqr_gains(MODEL, q))
    p = scipy.linalg.solve_continuous_are(MODEL.A, MODEL.B, np.diag(q), [[1.0]])
    np.testing.assert_allclose(lqr_gains(MODEL), -(MODEL.B.T @ p).ravel(), rtol=1e-8)


def _radius(a: np.ndarray) -> float:
    return float(np.max(np.abs(scipy.linalg.eigvals(a))))


def _delayed(ad: np.ndarray, bd: np.ndarray, f: np.ndarray) -> np.ndarray:
    """One period late: x[k+1] = Ad x[k] + Bd u[k], u[k+1] = f x[k]."""
    a = np.zeros((5, 5))
    a[:4, :4], a[:4, 4], a[4, :4] = ad, bd.ravel(), f
    return a


def test_the_sampled_loop_radii_are_the_closed_loop_eigenvalues():
    f = lqr_gains(MODEL)
    ad, bd, _ = MODEL.discretize(0.01)
    m = sampled_loop_margins(MODEL, f, 0.01)
    assert m["spectral_radius"] == pytest.approx(_radius(ad + np.outer(bd, f)), rel=1e-12)
    delayed = _radius(_delayed(ad, bd, f))
    assert m["spectral_radius_one_period_delay"] == pytest.approx(delayed, rel=1e-12)
    # The worst over gains 0.5-2 is at least what either end of that range gives.
    ends = max(_radius(ad + k * np.outer(bd, f)) for k in (0.5, 2.0))
    assert m["spectral_radius_gain_0_5_to_2"] >= ends * (1 - 1e-12)
    assert m["robust"]


# Gains that fail exactly one of the three checks (the others' radii stay below 1):
# 0.3 x the calibrated gains fall at half of it (the LQR loop holds down to 0.2 x);
# 0.53 x stiff gains hold from 0.5 to 2 x without delay but not one period late.
WEAK = 0.3 * lqr_gains(MODEL)
LATE = 0.53 * lqr_gains(MODEL, [1e4, 1e5, 1.0, 1e3])


@pytest.mark.parametrize(
    ("gains", "failing"),
    [(WEAK, "spectral_radius_gain_0_5_to_2"), (LATE, "spectral_radius_one_period_delay")],
)
def test_a_loop_is_robust_only_if_every_radius_is_below_one(gains, failing):
    ad, bd, _ = MODEL.discretize(0.01)
    m = sampled_loop_margins(MODEL, gains, 0.01)
    radii = [k for k in m if k.startswith("spectral_radius")]
    assert [m[k] >= 1.0 for k in radii] == [k == failing for k in radii]
    assert not m["robust"]
    # The failing radius, computed here from the eigenvalues.
    independent = {
        "spectral_radius_gain_0_5_to_2": _radius(ad + 0.5 * np.outer(bd, gains)),
        "spectral_radius_one_period_delay": _radius(_delayed(ad, bd, gains)),
    }
    assert independent[failing] > 1.0
