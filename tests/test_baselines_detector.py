"""The collision detector and the observers it is built on, against closed forms: the
observer's error modes, the detection statistic's low-pass, the alarm's threshold and
confirmation count."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from wipcart.baselines import LinearModel
from wipcart.baselines.detector import SuddenForceDetector
from wipcart.baselines.observer import (
    DisturbanceObserver,
    gain_for_rate,
    rate_for_settling_time,
)
from wipcart.envs import params as P

MODEL = LinearModel.from_params(P.nominal())
DT = 0.01


def _state_for_estimate(detector: SuddenForceDetector, estimate) -> np.ndarray:
    """A state whose fast-observer estimate is ``estimate`` (N m) before any update.

    After a reset ``z = 0`` and ``d_hat = L x``; ``L G = rate I``, so ``x = G e / rate``."""
    rate = -detector.observer.F[0, 0]
    return MODEL.G @ np.asarray(estimate, dtype=float) / rate


@pytest.mark.parametrize("columns", [1, 2])
def test_the_gain_places_every_error_mode_at_the_rate(columns):
    D = MODEL.G if columns == 2 else MODEL.D_analytic
    L = gain_for_rate(D, 1.7)
    np.testing.assert_allclose(L @ D, 1.7 * np.eye(columns), rtol=1e-12, atol=1e-12)
    # The least-squares gain: L is rate times the pseudo-inverse of D.
    np.testing.assert_allclose(L, 1.7 * np.linalg.pinv(D), rtol=1e-9, atol=1e-12)


def test_the_settling_rate_leaves_two_percent_at_the_settling_time():
    for t in (0.16, 4.0):
        assert math.exp(-rate_for_settling_time(t) * t) == pytest.approx(0.02, rel=1e-14)


@pytest.mark.parametrize("columns", [1, 2])
def test_the_discrete_observer_is_the_exact_zero_order_hold_of_its_ode(columns):
    D = MODEL.G if columns == 2 else MODEL.D_analytic
    L = gain_for_rate(D, 1.3)
    obs = DisturbanceObserver(MODEL.A, MODEL.B, D, L, DT)
    # z' = F z + [Gx Gu] [x; u] held over dt: Van Loan's block exponential.
    F = -L @ D
    inputs = np.hstack([-L @ D @ L - L @ MODEL.A, -L @ MODEL.B])
    m = columns
    block = np.zeros((m + 5, m + 5))
    block[:m, :m], block[:m, m:] = F, inputs
    e = scipy.linalg.expm(block * DT)
    np.testing.assert_allclose(obs.Phi, e[:m, :m], rtol=1e-12, atol=1e-15)
    rng = np.random.default_rng(3)
    z = rng.normal(size=m)
    obs.z = z.copy()
    x, u = rng.normal(size=4), float(rng.normal())
    obs.update(x, u)
    np.testing.assert_allclose(obs.z, e[:m, :m] @ z + e[:m, m:] @ np.r_[x, u], rtol=1e-10)
    assert obs.settling_time_s == pytest.approx(-math.log(0.02) / 1.3, rel=1e-12)


def test_a_reset_observer_starts_from_the_given_estimate_at_the_given_state():
    L = gain_for_rate(MODEL.G, 2.0)
    obs = DisturbanceObserver(MODEL.A, MODEL.B, MODEL.G, L, DT)
    x = np.array([0.1, -2.0, 0.3, 1.5])
    obs.reset(x, np.array([4.0, -1.0]))
    np.testing.assert_allclose(obs.estimate(x), [4.0, -1.0], rtol=1e-12)
    obs.reset()
    np.testing.assert_array_equal(obs.estimate(np.zeros(4)), [0.0, 0.0])


def test_an_unstable_observer_gain_is_refused():
    L = gain_for_rate(MODEL.G, 2.0)
    with pytest.raises(ValueError, match="positive real part"):
        DisturbanceObserver(MODEL.A, MODEL.B, MODEL.G, -L, DT)


def test_the_fast_observer_error_decays_at_its_rate_per_period():
    det = SuddenForceDetector(MODEL.A, MODEL.B, MODEL.G, DT, fast_rate_radps=25.0)
    # atol: the exact zeros off the diagonal come out at 1e-15.
    phi = math.exp(-25.0 * DT) * np.eye(2)
    np.testing.assert_allclose(det.observer.Phi, phi, rtol=1e-12, atol=1e-13)


def test_the_statistic_of_a_held_estimate_decays_with_the_baseline_time_constant():
    det = SuddenForceDetector(MODEL.A, MODEL.B, MODEL.G, DT, threshold_nm=1e6, baseline_time_s=0.2)
    x = _state_for_estimate(det, [3.0, -4.0])  # |d_hat| = 5 N m
    stats = []
    for _ in range(60):
        det.observe(x)
        stats.append(det.statistic_nm)
    # The baseline is a first-order low-pass of the estimate: what is left after k
    # periods is 5 exp(-k dt / 0.2).
    expected = 5.0 * np.exp(-np.arange(60) * DT / 0.2)
    np.testing.assert_allclose(stats, expected, rtol=1e-9)
    followed = 1.0 - math.exp(-60 * DT / 0.2)  # the share of the estimate the baseline holds
    np.testing.assert_allclose(det.baseline_nm, [3.0 * followed, -4.0 * followed], rtol=1e-9)


@pytest.mark.parametrize("confirm", [1, 2, 3])
def test_the_alarm_fires_once_after_confirm_periods_above_the_threshold(confirm):
    det = SuddenForceDetector(
        MODEL.A, MODEL.B, MODEL.G, DT, threshold_nm=10.0, confirm_steps=confirm
    )
    x = _state_for_estimate(det, [0.0, 30.0])  # 30 N m: above 10 for 0.5 ln 3 = 0.55 s
    alarms = [det.observe(x) for _ in range(20)]
    assert alarms == [k == confirm - 1 for k in range(20)]
    det.reset()
    assert not det.alarm and det.statistic_nm == 0.0 and det.baseline_nm == [0.0, 0.0]


def test_a_statistic_exactly_at_the_threshold_raises_no_alarm():
    def detector(threshold_nm):
        return SuddenForceDetector(
            MODEL.A, MODEL.B, MODEL.G, DT, threshold_nm=threshold_nm, confirm_steps=1
        )

    probe = detector(1e6)
    x = _state_for_estimate(probe, [6.0, 8.0])
    probe.observe(x)
    level = probe.statistic_nm
    assert level == pytest.approx(10.0, rel=1e-12)
    assert not detector(level).observe(x)  # "exceeds": equal is not above
    assert detector(math.nextafter(level, 0.0)).observe(x)


@pytest.mark.parametrize("push_nm", [0.0, 40.0])
def test_the_papers_controller_holds_after_a_push_in_closed_loop_and_only_then(push_nm):
    """lqr_dob_ff on its own linear model (zero-order hold at 100 Hz): a 50 ms push along D
    at t = 1 s raises the detector's alarm within confirm periods and starts the safe hold;
    without the push, 2 s of regulation from rest never alarm. The detector learns the
    applied torques from the controller, period by period."""
    from wipcart.baselines import make
    from wipcart.core import observation as names

    controller = make("lqr_dob_ff", params=P.nominal(), dt=DT)
    a_d, b_d, gamma = MODEL.discretize(DT)
    x, alarms, holds = np.zeros(4), [], []
    for k in range(200):
        obs = np.zeros(len(names.OBSERVATION_NAMES))
        obs[:4] = x
        tau = controller.torque(obs)
        push = push_nm if 100 <= k < 105 else 0.0
        x = a_d @ x + b_d.ravel() * tau + (gamma @ MODEL.D_analytic).ravel() * push
        alarms.append(controller.signals["detector_alarm"])
        holds.append(controller.signals["safe_hold"])
    if push_nm == 0.0:
        assert not any(alarms) and not any(holds)
        assert controller.signals["detector_statistic_nm"] == 0.0
    else:
        first = alarms.index(True)
        assert 100 <= first <= 100 + controller.detector.confirm_steps + 2
        assert not any(holds[:first]) and all(holds[first + 1 : first + 50])
