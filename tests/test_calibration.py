"""Identification of D by experiment, the factory for other robots, and the tuning search."""

from __future__ import annotations

import csv
import io
import json

import gymnasium as gym
import numpy as np
import pytest

from wipcart.baselines import calibrated, make
from wipcart.baselines.identification import compensating_direction
from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import lqr_gains
from wipcart.calibration import factory, hard_sensing, identify, tune
from wipcart.calibration.factory import controller
from wipcart.cli import main
from wipcart.envs.params import nominal
from wipcart.evaluation.metrics import episode_metrics
from wipcart.evaluation.rollout import episode_seed, rollout


def test_identification_by_experiment_matches_the_closed_form_and_the_shipped_data():
    params = nominal()
    d, runs = identify.paper_direction(params)
    model = LinearModel.from_params(params)
    closed = compensating_direction(model, lqr_gains(model)).ravel()
    np.testing.assert_allclose(d.ravel()[2:], closed[2:], rtol=1e-4)  # measured 3e-5
    assert {r["height_m"] for r in runs if r["force_n"]} == set(identify.HEIGHTS_M)
    assert any(r["slope_deg"] == params["ramp_slope_deg"] for r in runs)
    # The slope experiment rests at the calibrated 0.40 m (the 16 s episode does not settle).
    slope = next(r for r in runs if r["slope_deg"])
    assert -slope["wheel_offset_rad"] * params["wheel_radius_m"] == pytest.approx(0.40, rel=0.01)
    shipped = make("lqr_dob_ff", params=params, dt=0.01).disturbance_direction
    np.testing.assert_allclose(shipped.ravel(), d.ravel(), rtol=1e-9)


def test_identify_prints_the_shipped_entry(capsys):
    assert main(["identify"]) == 0
    entry = json.loads(capsys.readouterr().out)
    shipped = calibrated.entries(calibrated.IDENTIFIED_FILE)[0]
    assert entry["robot"] == shipped["robot"]
    np.testing.assert_allclose(entry["D_identified"], shipped["D_identified"], rtol=1e-9)
    np.testing.assert_allclose(entry["D_handforce"], shipped["D_handforce"], rtol=1e-9)


@pytest.mark.parametrize(
    ("param", "message"),
    [
        # The calibration's q_theta would lie outside its search bracket.
        ("body_mass_kg=1e6", "no q_theta in [1e-3, 1e4] gives this robot"),
        # A reflected rotor inertia of 1e19 kg m^2 leaves the mass matrix no precision.
        ("gear_ratio=1e12", "the body-wheel mass matrix is singular to working precision"),
    ],
)
def test_a_robot_the_papers_design_cannot_take_is_refused_by_every_command(
    tmp_path, capsys, param, message
):
    assert main(["identify", "--param", param]) == 2
    assert message in capsys.readouterr().err
    argv = ["tune", "--env", "wipcart/RampTraverse-v1", "--param", param, "--trials", "1"]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    key, value = param.split("=")
    bench = ["benchmark", "--env", "wipcart/RampTraverse-v1", "--controllers", "lqr_dob_ff"]
    bench += ["--out", str(tmp_path / "b"), "--env-arg", f"params={{{key}: {value}}}"]
    assert main(bench) == 2
    assert f"lqr_dob_ff: {message}" in capsys.readouterr().err and not (tmp_path / "b").exists()


def test_the_factory_identifies_d_for_a_robot_without_shipped_data():
    env = gym.make("wipcart/RampTraverse-v1", params={"body_mass_kg": 36.0})
    c = controller("lqr_dob_ff", env)
    closed = compensating_direction(c.model, c.gains).ravel()
    # Measured 1.0e-3 for this heavier robot (3e-5 for the nominal one).
    np.testing.assert_allclose(c.disturbance_direction.ravel()[2:], closed[2:], rtol=3e-3)
    with pytest.raises(calibrated.NotCalibrated, match="wipcart tune"):
        controller("lqr_dob_ff_tuned", env)


@pytest.mark.parametrize("env_id", ["wipcart/PushCartRamp-v2", "wipcart/PullCart-v2"])
def test_the_tuned_row_keeps_its_design_at_half_the_physics_step_with_d_identified(
    env_id, monkeypatch
):
    shipped = controller("lqr_dob_ff_tuned", gym.make(env_id))
    identified = []
    real = factory.paper_direction
    monkeypatch.setattr(
        factory, "paper_direction", lambda *a, **k: identified.append(a) or real(*a, **k)
    )
    half = controller("lqr_dob_ff_tuned", gym.make(env_id, params={"physics_timestep_s": 1e-3}))
    assert len(identified) == 1  # D comes from the 1 ms simulator, not the 2 ms entry
    assert half.q_diag.tolist() == shipped.q_diag.tolist()
    settings = calibrated.tuned_settings(gym.make(env_id).unwrapped.nominal_params, env_id)
    half_params = {**gym.make(env_id).unwrapped.nominal_params, "physics_timestep_s": 1e-3}
    assert calibrated.tuned_settings(half_params, env_id) == {
        k: v for k, v in settings.items() if k != "disturbance_direction"
    }
    assert half.reference_feedforward == shipped.reference_feedforward
    np.testing.assert_array_equal(half.gains, shipped.gains)  # K depends on the period only
    # Converged physics: D at half the step within 1 % of the search's (measured ~1e-6).
    d_half, d_2ms = half.disturbance_direction.ravel(), shipped.disturbance_direction.ravel()
    np.testing.assert_allclose(d_half, d_2ms, rtol=1e-2, atol=1e-9)
    other = gym.make(env_id, params={"physics_timestep_s": 1e-3, "body_mass_kg": 36.0})
    with pytest.raises(calibrated.NotCalibrated, match=r"body_mass_kg=36\.0 .*wipcart tune"):
        controller("lqr_dob_ff_tuned", other)


def test_a_tiny_search_keeps_the_papers_settings_feasible_and_ships_them(
    tmp_path, monkeypatch, bars
):
    pytest.importorskip("optuna")  # the tune extra; CI installs it
    # One best trial is validated, plus every feasible starting setting (here all three
    # trials are starting settings: the paper's with and without feedforward, STIFF_Q).
    monkeypatch.setattr(tune, "VALIDATED", 1)
    logs = tmp_path / "logs"
    result = tune.search(
        "wipcart/PullCart-v1", trials=3, episodes=2, workers=1, validation_episodes=3, log_dir=logs
    )
    assert [(b.desc, b.n, b.total) for b in bars] == [("tune", 3, 3)]  # a bar of the trials
    assert result["trial_log"] == str(logs / "trials_PullCart-v1.csv")
    assert (logs / "trials_PullCart-v1.csv").read_text() == result["trials_csv"]
    entry = result["entry"]
    search = entry["search"]
    assert search["trials"] == 3 and search["feasible_trials"] >= 1
    best = search["best"]
    ref = search["reference_lqr_dob_ff"]
    assert best["failures"] <= ref["failures"] and best["saturation"] <= tune.MAX_SATURATION
    assert best["safety_events"] <= search["reference_lqr_dob_ff"]["safety_events"]
    assert best["rms_m"] <= search["reference_lqr_dob_ff"]["rms_m"] + 1e-12  # trial 0 = paper
    # The chosen setting also met the constraints on the validation episodes.
    checked = {c["trial"]: c for c in search["validation"]["candidates"] if "trial" in c}
    assert checked[search["best_trial"]]["feasible"] and 0 in checked
    rows = list(csv.DictReader(io.StringIO(result["trials_csv"])))
    assert {int(r["trial"]) for r in rows if r["feasible"] == "1"} <= set(checked)
    assert len(result["trials_csv"].splitlines()) == 4
    assert "--validation-episodes 3" in search["command"]  # the command reproduces the entry
    monkeypatch.setattr(calibrated, "TUNED_FILE", tmp_path / "tuned.json")
    tune.write_entry(entry)
    env = gym.make("wipcart/PullCart-v1")
    c = make("lqr_dob_ff_tuned", env)
    np.testing.assert_allclose(c.q_diag, entry["q_diag"])
    assert c.reference_feedforward == entry["reference_feedforward"]
    calibrated.entries.cache_clear()


def test_the_command_line_defaults_are_the_searchs(capsys):
    with pytest.raises(SystemExit):
        main(["tune", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"Optuna trials (default: {tune.TRIALS})" in text
    assert f"train episodes per trial (default: {tune.TUNING_EPISODES})" in text
    assert f"settings are checked (default: {tune.VALIDATION_EPISODES})" in text


def test_tune_refuses_an_unusable_out_before_any_episode_and_makes_none_when_refused(
    tmp_path, capsys, monkeypatch
):
    pytest.importorskip("optuna")

    def no_episode(*args, **kwargs):
        raise AssertionError("an episode ran before --out was checked")

    monkeypatch.setattr(tune, "_episode", no_episode)
    (tmp_path / "file").write_text("")
    argv = ["tune", "--env", "wipcart/PullCart-v1", "--workers", "1", "--out"]
    assert main([*argv, str(tmp_path / "file" / "log")]) == 2
    assert "check the paths given" in capsys.readouterr().err
    assert main([*argv, str(tmp_path / "never"), "--trials", "0"]) == 2  # refused input
    assert (
        "tune setting trials must be a whole number >= 1, got 0" in capsys.readouterr().err
        and not (tmp_path / "never").exists()
    )


def test_a_search_for_a_robot_without_shipped_data_identifies_its_reference(capsys):
    pytest.importorskip("optuna")
    # lqr_dob_ff has no shipped D for a heavier body: the reference row is run with the D
    # identified for that robot, as the factory does everywhere (it used to crash here).
    argv = ["tune", "--env", "wipcart/RampTraverse-v1", "--param", "body_mass_kg=31"]
    argv += ["--trials", "1", "--episodes", "1", "--validation-episodes", "1", "--workers", "1"]
    assert main([*argv, "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""  # no bar
    entry = json.loads(captured.out)
    env = gym.make("wipcart/RampTraverse-v1", params={"body_mass_kg": 31.0})
    d, _ = identify.paper_direction(env.unwrapped.nominal_params, None)
    np.testing.assert_allclose(entry["D_identified"], np.ravel(d))
    ref = controller("lqr_dob_ff", env)
    seed = episode_seed(tune.TUNING_SEED, "wipcart/RampTraverse-v1", 0)
    rms = episode_metrics(rollout(env, ref, seed=seed, options={"split": "train"}))
    assert entry["search"]["reference_lqr_dob_ff"]["rms_m"] == rms["rms_tracking_error_m"]


def test_an_empty_validation_set_is_refused(capsys):
    assert main(["tune", "--env", "wipcart/PullCart-v1", "--validation-episodes", "0"]) == 2
    err = capsys.readouterr().err
    assert "tune setting validation_episodes must be a whole number >= 1, got 0" in err


def test_store_replaces_the_entry_with_the_same_key_and_the_next_lookup_sees_it(tmp_path):
    path = tmp_path / "data.json"
    a = {"robot": {"m": 1.0}, "env_id": "b", "value": 1}
    b = {"robot": {"m": 2.0}, "env_id": "a", "value": 2}
    calibrated.store(path, a, "about v1", key=("robot",))
    assert calibrated.entries(path) == (a,)
    calibrated.store(path, b, "about v1", key=("robot",))
    new_a = {**a, "value": 3}
    calibrated.store(path, new_a, "about v2", key=("robot",))
    assert calibrated.entries(path) == (b, new_a)  # replaced, appended last
    assert json.loads(path.read_text())["about"] == "about v2"
    other_env = {**new_a, "env_id": "c"}
    calibrated.store(path, other_env, "about v2", key=("robot", "env_id"), sort_by="env_id")
    assert [e["env_id"] for e in calibrated.entries(path)] == ["a", "b", "c"]
    calibrated.entries.cache_clear()


def test_on_v2_robustness_is_a_constraint_of_the_search(monkeypatch):
    pytest.importorskip("optuna")
    from wipcart.baselines import margins
    from wipcart.calibration.factory import controller as make_controller

    monkeypatch.setattr(tune, "VALIDATED", 1)
    seen = []
    real = tune._sensing_constraints

    def spy(trial, hard, run):
        values = real(trial, hard, run)
        seen.append((trial, values))
        return values

    monkeypatch.setattr(tune, "_sensing_constraints", spy)
    result = tune.search(
        "wipcart/PullCart-v2", trials=2, episodes=1, workers=1, validation_episodes=1
    )
    assert (
        "gain margin >= 6 dB and phase margin >= 30 deg with 1 period(s)"
        in result["entry"]["search"]["constraints"]
    )
    assert len(seen) == 2  # both trials' loops were robust enough to be run
    trial, values = seen[0]
    # The margins constraint is the margins of the trial's controller, with -v2's delay.
    env = gym.make("wipcart/PullCart-v2")
    settings = tune._settings(trial)
    c = make_controller(settings.pop("name"), env, **settings)
    m = margins.margins(c, 1)
    assert values[:2] == [6.0 - m["gain_margin_db"], 30.0 - m["phase_margin_deg"]]
    assert trial.user_attrs["failures_at_2_extra_periods"] == values[2] >= 0
    assert len(trial.user_attrs["constraints"]) == 4 + len(hard_sensing.CONSTRAINTS) == 12
    # Trial 0 is the paper's settings, i.e. lqr_dob_ff itself: under each harder sensing it
    # tracks and fails exactly as the reference it is held to.
    assert values[2:] == [0.0] * 6
    # Trial 1 is held to the same reference: its RMS excess at twice the noise is its own
    # RMS on the tuning episode minus lqr_dob_ff's there.
    noisy = gym.make("wipcart/PullCart-v2", sensor_noise_scale=2)
    seed = episode_seed(tune.TUNING_SEED, "wipcart/PullCart-v2", 0)
    settings = tune._settings(seen[1][0])
    rms = [
        episode_metrics(rollout(noisy, c, seed=seed, options={"split": "train"}))[
            "rms_tracking_error_m"
        ]
        for c in (
            make_controller(settings.pop("name"), noisy, **settings),
            make("lqr_dob_ff", noisy),
        )
    ]
    assert seen[1][1][hard_sensing.CONSTRAINTS.index("rms_over_reference_at_2x_noise_m")] == (
        rms[0] - rms[1]
    )
