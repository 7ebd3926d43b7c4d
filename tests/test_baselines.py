"""The paper's controller on hand-built data: observer, LQR, feedforward, exact shift, detector."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from wipcart.baselines import VARIANTS, LinearModel, make
from wipcart.baselines.calibrated import NotCalibrated
from wipcart.baselines.detector import SafeHold
from wipcart.baselines.identification import (
    compensating_direction,
    equivalent_pitch_row,
    fit_disturbance_direction,
)
from wipcart.baselines.lqr import (
    lqr_gains,
    sampled_loop_margins,
    static_wheel_error_m,
    static_wheel_shift_rad,
)
from wipcart.baselines.observer import DisturbanceObserver, gain_for_rate, rate_for_settling_time
from wipcart.envs import params as P

PARAMS = P.nominal()
MODEL = LinearModel.from_params(PARAMS)
# A 1 ms control period, where discretisation error would hide a rate; the shipped D is
# for 10 ms, so the tests at 1 ms pass theirs.
FAST = {**PARAMS, "control_period_s": 0.001, "physics_timestep_s": 0.001}


def _closed_loop(controller, d: np.ndarray, dt: float, seconds: float, x0=None):
    """Exact ZOH simulation of the linear model with a constant two-row disturbance ``d``."""
    ad, bd, gamma = MODEL.discretize(dt)
    gd = gamma @ MODEL.G
    x = np.zeros(4) if x0 is None else np.array(x0, dtype=float)
    xs, taus, hats = [], [], []
    obs = np.zeros(9)
    for _ in range(round(seconds / dt)):
        obs[:4] = x
        tau = controller.torque(obs)
        hats.append(np.array(controller.signals["tau_d_hat_nm"], dtype=float))
        x = ad @ x + bd.ravel() * tau + gd @ d
        xs.append(x.copy())
        taus.append(tau)
    return np.array(xs), np.array(taus), np.array(hats)


def test_linear_model_matches_the_mass_matrix_derivation():
    p = PARAMS
    rotor = p["gear_ratio"] ** 2 * p["rotor_inertia_kgm2"]
    m11 = p["body_mass_kg"] * p["com_height_m"] ** 2 + p["body_inertia_kgm2"] + rotor
    m12 = p["body_mass_kg"] * p["wheel_radius_m"] * p["com_height_m"] - rotor
    m22 = (
        (p["body_mass_kg"] + p["wheel_mass_kg"]) * p["wheel_radius_m"] ** 2
        + p["wheel_inertia_kgm2"]
        + rotor
    )
    delta = m11 * m22 - m12**2
    gl = p["body_mass_kg"] * 9.81 * p["com_height_m"]
    assert MODEL.A[2, 0] == pytest.approx(m22 * gl / delta)
    assert MODEL.A[3, 0] == pytest.approx(-m12 * gl / delta)
    assert MODEL.B[2, 0] == pytest.approx(-(m22 + m12) / delta)
    assert MODEL.B[3, 0] == pytest.approx((m11 + m12) / delta)


@pytest.mark.parametrize("two_rows", [False, True])
def test_observer_converges_to_a_constant_disturbance_at_the_designed_rate(two_rows):
    dt = FAST["control_period_s"]
    if two_rows:
        c = make("lqr_dob_ff_exact", params=FAST, dt=dt)
    else:
        c = make("lqr_dob", params=FAST, dt=dt, disturbance_direction=MODEL.D_analytic)
    d = np.array([3.0, -2.0]) if two_rows else 4.0 * np.array([1.0, 1.0])  # along D if scalar
    target = d if two_rows else np.array([4.0])
    _, _, hats = _closed_loop(c, d, dt, seconds=25.0)
    err = np.linalg.norm(hats - target, axis=1)
    rate = rate_for_settling_time(4.0)
    for t in (1.0, 2.0, 3.0):
        k = round(t / dt)
        assert err[k] / err[0] == pytest.approx(math.exp(-rate * t), rel=0.02)
    np.testing.assert_allclose(hats[-1], target, atol=1e-6)


def test_discrete_observer_matches_the_continuous_one_for_held_inputs():
    dt = 0.01
    D = MODEL.G
    L = gain_for_rate(D, 1.3)
    obs = DisturbanceObserver(MODEL.A, MODEL.B, D, L, dt)
    rng = np.random.default_rng(0)
    z = np.array([0.3, -0.2])
    obs.z = z.copy()
    F, Gx, Gu = -L @ D, -L @ D @ L - L @ MODEL.A, -L @ MODEL.B
    for _ in range(50):
        x = rng.normal(size=4)
        u = float(rng.normal())
        sol = solve_ivp(
            lambda _t, zz, x=x, u=u: F @ zz + Gx @ x + Gu.ravel() * u,
            (0, dt),
            z,
            rtol=1e-12,
            atol=1e-14,
        )
        z = sol.y[:, -1]
        obs.update(x, u)
        np.testing.assert_allclose(obs.z, z, rtol=1e-9, atol=1e-11)


def test_lqr_loop_has_the_lqr_margins_continuous_and_at_10_ms():
    f = lqr_gains(MODEL)
    loop = control.ss(MODEL.A, MODEL.B, -f.reshape(1, 4), 0)
    # Return difference of an LQR loop: |1 + L(jw)| >= 1 at every frequency.
    k = -f.reshape(1, 4)
    resp = [
        (k @ np.linalg.solve(1j * w * np.eye(4) - MODEL.A, MODEL.B)).item()
        for w in np.logspace(-3, 3, 2000)
    ]
    assert np.min(np.abs(1 + np.array(resp))) >= 1 - 1e-9
    gm, pm, *_ = control.stability_margins(loop)
    assert pm >= 60.0 and gm <= 0.5  # documented: PM 77 deg, stable down to 0.20 x gain
    ad, bd, _ = MODEL.discretize(0.01)
    gm_d, pm_d, *_ = control.stability_margins(control.ss(ad, bd, -f.reshape(1, 4), 0, 0.01))
    assert pm_d >= 60.0 and gm_d <= 0.5  # documented: PM 71 deg at 10 ms
    for k in (0.5, 1.0, 4.0):
        assert np.abs(np.linalg.eigvals(ad + k * bd @ f.reshape(1, 4))).max() < 1.0


def test_calibration_rule_gives_the_documented_uncompensated_error():
    f = lqr_gains(MODEL)
    weight = MODEL.total_mass_kg * 9.81
    err = static_wheel_error_m(MODEL, f, 10.0)
    assert err == pytest.approx(0.40, abs=1e-6)
    # The slope is a wheel-row disturbance -W r_w sin(alpha): the general statics agree.
    slope_nm = -weight * PARAMS["wheel_radius_m"] * math.sin(math.radians(10.0))
    shift = static_wheel_shift_rad(MODEL, f, 0.0, slope_nm)
    assert PARAMS["wheel_radius_m"] * shift == pytest.approx(err, rel=1e-12)
    # ... and the linear loop really settles there under the slope's wheel-row torque.
    c = make("lqr", params=PARAMS, dt=0.01)
    xs, _, _ = _closed_loop(
        c, np.array([0.0, -weight * 0.1 * math.sin(math.radians(10))]), 0.01, seconds=60.0
    )
    assert -PARAMS["wheel_radius_m"] * xs[-1, 1] == pytest.approx(0.40, rel=1e-3)


def test_exact_shift_zeroes_the_steady_wheel_error_for_any_constant_disturbance():
    c = make("lqr_dob_ff_exact", params=PARAMS, dt=0.01)
    for d in (np.array([0.0, -5.8]), np.array([12.0, 2.0]), np.array([-4.0, 3.0])):
        xs, _, _ = _closed_loop(c, d, 0.01, seconds=80.0)
        assert abs(xs[-1, 1]) < 1e-4  # wheel angle (rad) back on the zero reference
        c.reset()


def test_paper_feedforward_is_exact_for_a_pitch_row_disturbance_only():
    pitch_row = MODEL.G[:, :1]
    c = make("lqr_dob_ff", params=PARAMS, dt=0.01, disturbance_direction=pitch_row)
    xs, _, _ = _closed_loop(c, np.array([6.0, 0.0]), 0.01, seconds=80.0)
    assert abs(xs[-1, 1]) < 1e-4
    c.reset()
    xs, _, _ = _closed_loop(c, np.array([0.0, -5.8]), 0.01, seconds=80.0)
    assert abs(xs[-1, 1]) > 1.0  # a wheel-row torque is not what Eq. 12-15 assume


HAND = np.array([20.0 * 0.6, 20.0 * 0.1])  # 20 N at the hands, 0.6 m up: [F h, F r_w]
SLOPE = np.array([0.0, -MODEL.total_mass_kg * 9.81 * 0.1 * math.sin(math.radians(10))])


@pytest.mark.parametrize("source", ["shipped", "closed_form"])
@pytest.mark.parametrize("d", [HAND, SLOPE, HAND + SLOPE], ids=["hand", "slope", "both"])
def test_the_papers_controller_leaves_no_steady_wheel_error(source, d):
    direction = None
    if source == "closed_form":
        direction = compensating_direction(MODEL, lqr_gains(MODEL))
    c = make("lqr_dob_ff", params=PARAMS, dt=0.01, disturbance_direction=direction)
    xs, _, _ = _closed_loop(c, d, 0.01, seconds=100.0)
    uncompensated, _, _ = _closed_loop(make("lqr", params=PARAMS, dt=0.01), d, 0.01, 100.0)
    # Closed form: zero to numerical precision; identified by experiment: within 0.1 % of
    # the offset that the plain LQR leaves (the fit is 0.003 % off the closed form).
    tolerance = 1e-6 if source == "closed_form" else 1e-3 * abs(uncompensated[-1, 1])
    assert abs(xs[-1, 1]) < tolerance
    assert abs(uncompensated[-1, 1]) > 3.0


def test_identified_d_matches_the_closed_form_within_0_01_percent():
    shipped = make("lqr_dob_ff", params=PARAMS, dt=0.01).disturbance_direction.ravel()
    closed = compensating_direction(MODEL, lqr_gains(MODEL)).ravel()
    assert shipped[:2].tolist() == [0.0, 0.0]
    # Measured 3e-5: the identification fits simulated rests, which settle to that.
    np.testing.assert_allclose(shipped[2:], closed[2:], rtol=1e-4)
    # The closed form's defining properties: D = G v with u . v = 1 and k = (D^T D)^-1 D^T G = u.
    u = equivalent_pitch_row(MODEL, lqr_gains(MODEL))
    d = closed.reshape(4, 1)
    np.testing.assert_allclose(np.linalg.solve(d.T @ d, d.T @ MODEL.G).ravel(), u, rtol=1e-12)


def test_paper_with_the_closed_form_d_is_the_exact_two_row_compensator():
    direction = compensating_direction(MODEL, lqr_gains(MODEL))
    paper = make("lqr_dob_ff", params=PARAMS, dt=0.01, disturbance_direction=direction)
    exact = make("lqr_dob_ff_exact", params=PARAMS, dt=0.01)
    rng = np.random.default_rng(4)
    obs = np.zeros(9)
    for _ in range(500):  # any sequence of states and references, not only equilibria
        obs[:6] = rng.normal(scale=[0.05, 1.0, 0.3, 2.0, 1.0, 0.5])
        a, b = paper.torque(obs), exact.torque(obs)
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9)
        assert paper.signals["theta_ff_rad"] == pytest.approx(
            exact.signals["theta_ff_rad"], rel=1e-9, abs=1e-12
        )


def test_reference_feedforward_tracks_a_constant_acceleration_exactly():
    dt, accel = FAST["control_period_s"], 2.0  # rad/s^2: the wheel speeds up at 0.2 m/s^2
    direction = compensating_direction(MODEL, lqr_gains(MODEL))
    (_, m12), (_, m22) = MODEL.mass_matrix
    psi_ff = (m12 + m22) * accel / MODEL.gravity_torque_nm_per_rad
    ad, bd, _ = MODEL.discretize(dt)
    errors = {}
    for name in ("lqr_dob_ff", "lqr_dob_ff_2dof"):
        c = make(name, params=FAST, dt=dt, disturbance_direction=direction)
        x = np.array([psi_ff, 0.0, 0.0, 0.0])  # already leaning as the feedforward asks
        obs = np.zeros(9)
        for k in range(2000):
            t = k * dt
            obs[:4], obs[4:7] = x, (0.5 * accel * t * t, accel * t, accel)
            x = ad @ x + bd.ravel() * c.torque(obs)
        errors[name] = abs(x[1] - 0.5 * accel * (2000 * dt) ** 2)
    assert errors["lqr_dob_ff_2dof"] < 1e-3 < 0.1 < errors["lqr_dob_ff"]


def test_sampled_loop_margins_tell_robust_from_unstable_gains():
    f = lqr_gains(MODEL)
    good = sampled_loop_margins(MODEL, f, 0.01)
    assert good["robust"] and good["spectral_radius"] < 1.0
    assert not sampled_loop_margins(MODEL, -f, 0.01)["robust"]
    # Too stiff for 10 ms: fine at the nominal gain, unstable at twice it or one period late.
    stiff = lqr_gains(MODEL, [1e4, 1e6, 1.0, 1e3])
    assert not sampled_loop_margins(MODEL, stiff, 0.01)["robust"]


def test_fit_recovers_d_from_noise_free_linear_data():
    dt = 0.01
    ad, bd, gamma = MODEL.discretize(dt)
    d_true = MODEL.G @ np.array([1.0, 0.25])
    rng = np.random.default_rng(1)
    x = np.zeros(4)
    xs, us, ws = [x], [], []
    for _ in range(300):
        u, w = float(rng.normal()), float(rng.normal())
        x = ad @ x + bd.ravel() * u + gamma @ d_true * w
        xs.append(x)
        us.append(u)
        ws.append(w)
    d = fit_disturbance_direction(np.array(xs), np.array(us), np.array(ws), MODEL, dt)
    np.testing.assert_allclose(d.ravel(), d_true, rtol=1e-8, atol=1e-12)
    with pytest.raises(ValueError, match="no known disturbance"):
        fit_disturbance_direction(np.array(xs), np.array(us), np.zeros(300), MODEL, dt)


def test_identified_d_is_the_force_at_the_handle_not_the_printed_model():
    d = make("lqr_dob_ff", params=PARAMS, dt=0.01).disturbance_direction.ravel()
    force_model = MODEL.G @ np.array(
        [1.0, PARAMS["wheel_radius_m"] / PARAMS["test_force_height_m"]]
    )
    assert d[:2].tolist() == [0.0, 0.0]
    assert d[2] == pytest.approx(force_model[2], rel=0.05)
    assert np.linalg.norm(d - force_model) < 0.1 * np.linalg.norm(d - MODEL.D_analytic.ravel())


def test_factory_names_and_errors():
    assert set(VARIANTS) >= {"lqr", "lqr_dob", "lqr_dob_ff", "lqr_dob_ff_exact"}
    with pytest.raises(ValueError, match=r"valid ones are \['lqr', 'lqr_dob'"):
        make("pid", params=PARAMS, dt=0.01)
    with pytest.raises(ValueError, match="pass an env"):
        make("lqr")
    with pytest.raises(ValueError, match=r"disturbance_direction takes an array.*analytic"):
        make("lqr_dob_ff", params=PARAMS, dt=0.01, disturbance_direction="analytic")
    with pytest.raises(ValueError, match="disturbance_direction must be 4 finite numbers"):
        make("lqr_dob_ff", params=PARAMS, dt=0.01, disturbance_direction=[0.0, 1.0])
    with pytest.raises(ValueError, match="tuned per scenario"):
        make("lqr_dob_ff_tuned", params=PARAMS, dt=0.01)
    heavier = {**PARAMS, "body_mass_kg": 40.0}
    with pytest.raises(NotCalibrated, match=r"body_mass_kg=40\.0 \(shipped: 30\.0\)\);"):
        make("lqr_dob_ff", params=heavier, dt=0.01)
    with pytest.raises(NotCalibrated, match="wipcart tune"):
        make("lqr_dob_ff_tuned", params=heavier, dt=0.01, env_id="wipcart/PullCart-v1")
    c = make("lqr_dob_ff", params=PARAMS, dt=0.01)
    action = c(np.zeros(9, dtype=np.float32))
    assert action.shape == (1,) and action.dtype == np.float32
    assert set(c.signals) >= {"tau_d_hat_nm", "theta_ff_rad", "torque_raw_nm", "detector_alarm"}


@pytest.mark.parametrize(
    ("name", "kwargs", "match"),
    [
        ("lqr", {"dt": -0.01}, r"dt must be the control period, a number > 0 s, got -0\.01"),
        ("lqr", {"dt": 0.0}, r"dt must be the control period, a number > 0 s, got 0\.0"),
        ("lqr", {"dt": math.nan}, r"dt must be the control period, a number > 0 s, got nan"),
        ("lqr_dob_ff", {"dt": 0.02}, r"dt=0\.02 s is not the robot's control period .* 0\.01 s"),
        (
            "lqr_dob_ff_exact",
            {"disturbance_direction": MODEL.D_analytic},
            r"'lqr_dob_ff_exact' does not use disturbance_direction: .*\(lqr_dob, lqr_dob_ff, ",
        ),
        ("lqr", {"disturbance_direction": MODEL.D_analytic}, "'lqr' does not use disturbance_d"),
        (
            "lqr",
            {"observer_settling_s": -1.0},
            r"'lqr' does not use observer_settling_s: .* \(lqr_dob, lqr_dob_ff, .*_exact, ",
        ),
        ("lqr", {"detector_threshold_nm": -5.0}, "'lqr' does not use detector_threshold_nm"),
        ("lqr", {"hold_s": 1.0}, "'lqr' does not use hold_s: drop it, or choose a variant"),
        ("lqr", {"resume_speed_mps": 0.1}, "'lqr' does not use resume_speed_mps"),
        ("lqr_dob_ff", {"observer_settling_s": -1.0}, r"settling time must be > 0 s, got -1\.0"),
        ("lqr_dob_ff_exact", {"observer_settling_s": 0.0}, "settling time must be > 0 s"),
        ("lqr_dob_ff", {"detector_threshold_nm": -5.0}, "threshold_nm must be > 0 N m, got -5"),
        ("lqr_dob", {"detector_threshold_nm": 0.0}, "threshold_nm must be > 0 N m, got 0"),
        ("lqr_dob", {"hold_s": -1.0}, r"need hold_s >= 0 and resume_speed_mps > 0, got -1\.0"),
        ("lqr_dob", {"resume_speed_mps": 0.0}, "need hold_s >= 0 and resume_speed_mps > 0"),
    ],
)
def test_an_impossible_period_or_a_setting_the_variant_ignores_is_refused(name, kwargs, match):
    kwargs = {"dt": 0.01, **kwargs}
    with pytest.raises(ValueError, match=match):
        make(name, params=PARAMS, **kwargs)


# Written out by hand, not read from SETTINGS: what each variant is made of.
_HOLD = {"detector_threshold_nm", "hold_s", "resume_speed_mps"}
_SCALAR = {"observer_settling_s", "disturbance_direction", *_HOLD}
USED_SETTINGS = {
    "lqr": set(),
    "lqr_dob": _SCALAR,
    "lqr_dob_ff": _SCALAR,
    "lqr_dob_ff_handforce": _SCALAR,
    "lqr_dob_ff_analytic": _SCALAR,
    "lqr_dob_ff_exact": {"observer_settling_s", *_HOLD},
    "lqr_dob_ff_2dof": _SCALAR,
    "lqr_dob_ff_tuned": _SCALAR,
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_every_setting_a_variant_uses_is_accepted_and_acts(name):
    used = USED_SETTINGS[name]
    settings = {
        "observer_settling_s": 2.0,
        "disturbance_direction": MODEL.D_analytic,
        "detector_threshold_nm": 7.0,
        "hold_s": 0.5,
        "resume_speed_mps": 0.1,
    }
    c = make(
        name,
        params=PARAMS,
        dt=0.01,
        env_id="wipcart/PushCartRamp-v1",
        **{k: v for k, v in settings.items() if k in used},
    )
    if "observer_settling_s" in used:
        assert c.observer.settling_time_s == pytest.approx(2.0)
    if "disturbance_direction" in used:
        np.testing.assert_array_equal(c.disturbance_direction, MODEL.D_analytic)
    if "detector_threshold_nm" in used:
        assert c.detector.threshold_nm == 7.0 and c.hold.hold_steps == 50
        assert c.hold.max_rate_radps == pytest.approx(0.1 / PARAMS["wheel_radius_m"])
    assert used or name == "lqr"


def test_torque_is_clipped_to_the_limit_and_the_observer_sees_the_clipped_value():
    c = make("lqr_dob", params=PARAMS, dt=0.01)
    obs = np.zeros(9)
    obs[0] = 0.5  # far past what 30 N m can hold
    assert c.torque(obs) == pytest.approx(PARAMS["torque_limit_nm"])
    assert c.signals["torque_raw_nm"] > PARAMS["torque_limit_nm"]
    c.torque(np.zeros(9))  # advances the observer over the first period
    expected = DisturbanceObserver(MODEL.A, MODEL.B, c.observer.D, c.observer.L, 0.01)
    expected.update(obs[:4], PARAMS["torque_limit_nm"])
    np.testing.assert_array_equal(c.observer.z, expected.z)
    unclipped = DisturbanceObserver(MODEL.A, MODEL.B, c.observer.D, c.observer.L, 0.01)
    unclipped.update(obs[:4], 200.0)
    assert not np.allclose(unclipped.z, expected.z)


def test_safe_hold_freezes_then_rejoins_at_the_capped_speed():
    hold = SafeHold(hold_s=0.03, resume_speed_mps=0.1, wheel_radius_m=0.1, dt=0.01)
    assert hold.reference(1.0, 2.0) == (1.0, 2.0)
    hold.trigger(1.0)
    assert [hold.reference(1.0 + 0.1 * k, 2.0) for k in range(3)] == [(1.0, 0.0)] * 3
    ref, rate = hold.reference(1.5, 2.0)  # catching up: 1 rad/s cap, 0.01 rad a period
    assert ref == pytest.approx(1.01) and rate == pytest.approx(1.0)
    for _ in range(200):
        ref, rate = hold.reference(1.5, 0.0)
    assert (ref, rate) == (1.5, 0.0) and not hold.active
