"""The convergence study's machinery (wipcart.experiments.physics.physics_check) and the lost-cart
rule's slip time (``grip_slip_time_s``)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from wipcart.baselines import make
from wipcart.cli import main
from wipcart.core.errors import UsageError
from wipcart.envs.params import SPLITS
from wipcart.evaluation.metrics import episode_metrics
from wipcart.evaluation.rollout import episode_seed, rollout
from wipcart.experiments.physics import physics_check as pc
from wipcart.experiments.physics import physics_runs as pr

BUMP = "wipcart/PushCartBump-v1"
# Loses the cart on one 10 ms sample beyond the limit under lqr_dob_ff (MuJoCo 4.1.0).
LOST_EPISODE = 242
DIGESTS = Path(__file__).parent / "data" / "physics_digests.json"


def _trace(slip_time_s: float):
    env = gym.make(BUMP, split="test", params={"grip_slip_time_s": slip_time_s})
    policy = make("lqr_dob_ff", env)
    return rollout(env, policy, seed=episode_seed(0, BUMP, LOST_EPISODE))


@pytest.fixture(scope="module")
def held():
    """Episode 242 played with a hand that never loses the cart."""
    return _trace(1.0e6)


def test_the_study_judges_a_rule_on_a_held_trace_as_the_env_with_that_rule_plays_it(held):
    limit = held.params["grip_force_limit_n"]
    over = (np.abs(held["grip_force_n"]) > limit).tolist()
    assert pr.first_sustained(over, 1) is not None  # the sample the v1 rule loses the cart at
    for samples, slip_time_s in ((1, 0.0), (2, 0.02), (3, 0.025)):
        played = _trace(slip_time_s)
        end = pr.first_sustained(over, samples)
        assert played.steps == (held.steps if end is None else end + 1)
        assert played.terminated == (end is not None)
        assert episode_metrics(pr.cut_trace(held, samples, limit)) == episode_metrics(played)


def _overload(force_n: float, slip_time_s: float):
    env = gym.make("wipcart/PullCart-v1", randomize=False, params={"grip_slip_time_s": slip_time_s})
    env.unwrapped.task.pulses = lambda k: (0.0, 0.0, force_n if k >= 200 else 0.0, False)
    return rollout(env, make("lqr_dob_ff", env), seed=0)


@pytest.mark.parametrize(
    ("force_n", "slip_time_s", "samples"),
    [(-400.0, 0.03, 3), (600.0, 0.03, 3), (600.0, 0.0, 1), (600.0, 0.07, 7)],
)
def test_a_sustained_overload_still_loses_the_cart_after_the_slip_time(
    force_n, slip_time_s, samples
):
    """Someone pulls the cart away (or shoves it into the robot) with a force the arms cannot
    hold: the hand lets go at the ceil(slip time / 10 ms)-th consecutive sample beyond the
    limit (0.07 s is 7 samples, though 0.07 / 0.01 is 7.000000000000001 in floats)."""
    trace = _overload(force_n, slip_time_s)
    held = _overload(force_n, 1.0e6)
    limit = trace.params["grip_force_limit_n"]
    over = np.abs(trace["grip_force_n"]) > limit
    assert trace.terminated and trace["cart_lost"][-1] and not trace["fall"].any()
    assert over[-samples:].all() and not over[:-samples].any()
    assert episode_metrics(pr.cut_trace(held, samples, limit)) == episode_metrics(trace)


def test_first_sustained_finds_the_end_of_the_first_long_enough_run():
    over = [True, False, True, True, False, True, True, True]
    assert pr.first_sustained(over, 1) == 0
    assert pr.first_sustained(over, 2) == 3
    assert pr.first_sustained(over, 3) == 7
    assert pr.first_sustained(over, 4) is None


def test_a_setting_on_a_base_keeps_the_base_where_it_is_silent():
    tight = pr.SETTINGS["solver_tight"].on(pr.BASES["euler"])
    assert tight.opt["integrator"] == "euler" and tight.opt["iterations"] == 1000
    implicit = pr.SETTINGS["implicit"].on(pr.BASES["euler"])
    assert implicit.opt == {"integrator": "implicit"}


def test_settings_write_what_they_name_into_the_model():
    env = gym.make(BUMP)
    model = env.unwrapped.physics.model
    pr.SETTINGS["solver_tight"].apply(model)
    assert (model.opt.iterations, model.opt.tolerance, model.opt.noslip_iterations) == (
        1000,
        1e-12,
        30,
    )
    pr.SETTINGS["implicit"].apply(model)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICIT
    pr.SETTINGS["contact_soft"].apply(model)
    assert np.all(model.geom_solref == (0.02, 1.0))
    assert np.all(model.geom_solimp[:, :3] == (0.9, 0.95, 0.001))


def test_failures_are_compared_episode_by_episode():
    """McNemar's exact test on the same episodes: 7 episodes failed by one run only give
    p = 2 / 2^7 = 0.0156; the same count spread as 4 against 3 gives p = 1."""
    reference = _run("default", [1.0] * 10, [0] * 10)
    worse = _run("dt_1ms", [1.0] * 10, [1] * 7 + [0] * 3)
    (row,) = pc.compare(worse, reference, "20 ms").values()
    assert row["failed"] == 7 and row["failed_p"] == pytest.approx(2 / 2**7)
    assert not row["converged"]
    swapped = _run("dt_1ms", [1.0] * 10, [0] * 3 + [1] * 4 + [0] * 3)
    other = _run("default", [1.0] * 10, [1] * 3 + [0] * 7)
    (row,) = pc.compare(swapped, other, "20 ms").values()
    assert row["failed_p"] == 1.0 and row["converged"]


def _run(setting: str, rms: list[float], failed: list[int]) -> dict:
    rule = {"rms_tracking_error_m": rms, "cart_lost": failed, "safety_events": failed}
    rule.update(fell=[0] * len(rms), physics_error=[0] * len(rms))
    row = {"peak_grip_force_n": [100.0] * len(rms), **dict.fromkeys(pr.GRIP_RULES, rule)}
    run = {"mujoco": "9.9.9", "base": "v1", "setting": setting, "env_steps_per_s": 1234.5}
    return {**run, "rows": {"a": {BUMP: row}}}


def test_the_table_flags_a_setting_that_moves_the_rms_beyond_three_percent():
    reference = _run("default", [1.0] * 10, [0] * 10)
    close = _run("dt_1ms", [1.02] * 10, [0] * 10)
    far = _run("dt_0.5ms", [1.04] * 10, [0] * 10)
    lines = pc.table_markdown([reference, close, far], "v1", "9.9.9", "20 ms").splitlines()
    assert lines[2].startswith("| 9.9.9 | default | 1,234 | 1.000 m (+0.0 %), 0 failed (p 1.00)")
    assert lines[2].endswith(" | same | yes |")
    assert "(+2.0 %)" in lines[3] and lines[3].endswith("| yes |")
    assert "(+4.0 %)" in lines[4] and lines[4].endswith("| no |")


def test_the_reference_release_is_the_one_constraints_in_pins():
    pins = (Path(__file__).parents[1] / "constraints.in").read_text().splitlines()
    assert f"mujoco=={pc.REFERENCE_RELEASE}" in pins


def test_runs_of_other_episodes_or_a_missing_reference_are_refused(tmp_path):
    run = {**_run("default", [1.0], [0]), "episode_set": [[BUMP, 1]]}
    pr.write_run(run, tmp_path)
    with pytest.raises(UsageError, match="holds runs of other episodes or controllers"):
        pc.check(tmp_path, ["v1"], ["default"], ["lqr"], episode_set="bump1000")
    missing = r"no run of 'v1' at its default setting on MuJoCo 4\.1\.0"
    with pytest.raises(UsageError, match=missing):
        pc.table_markdown(pc.read_runs(tmp_path), "v1", "4.1.0", "20 ms")


def test_an_unknown_setting_or_physics_is_refused_naming_the_valid_ones(tmp_path, capsys):
    assert main(["physics-check", "--setting", "dt_3ms", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown physics setting 'dt_3ms'" in err and "'dt_1ms'" in err
    assert main(["physics-check", "--physics", "v3", "--out", str(tmp_path)]) == 2
    assert "unknown physics base 'v3'; valid ones are ['v1', 'euler']" in capsys.readouterr().err
    assert main(["physics-check", "--rates", "--out", str(tmp_path)]) == 2
    assert "no run of the installed MuJoCo under" in capsys.readouterr().err


def test_the_drift_guard_episodes_end_as_the_committed_digests_say():
    """A MuJoCo release (or a change of the physics) that moves a headline figure of these
    episodes fails here. Before admitting such a release in pyproject.toml, run the
    convergence study on it (docs/physics.md: `wipcart physics-check`); once the study
    holds, regenerate the digests with `wipcart physics-check --digests`."""
    committed = json.loads(DIGESTS.read_text())
    now = pr.digests()
    assert committed.keys() == now.keys()  # the episodes of pr.DIGEST_EPISODES
    moved = []
    for episode, figures in committed.items():
        if not isinstance(figures, dict):
            continue
        for key, value in figures.items():
            new = now[episode][key]
            # -v2's converters round every reading to a count, so the last bits in which
            # two releases differ (Euler: 1e-9 of an RMS between MuJoCo 4.1.0 and 4.2.0)
            # can flip a count and move a figure by 1e-5; a change of the physics moves
            # them by percents (4.2.0's implicitfast: 1-20 % on -v1). -v1 senses the true
            # state and keeps the tighter guard.
            rel = 1e-6 if "-v1 " in episode else 1e-4
            tolerance = rel if key in pr.DIGEST_FLOATS else 0.0
            same = new == pytest.approx(value, rel=tolerance, abs=0.0)
            if not same:
                moved.append(f"{episode}: {key} {value} -> {new}")
    assert not moved, (
        f"MuJoCo {now['mujoco']} moves the drift guard's figures (committed with MuJoCo "
        f"{committed['mujoco']}):\n  " + "\n  ".join(moved) + "\nRun the convergence study "
        "(docs/physics.md, `wipcart physics-check`) on this release before admitting it."
    )


def test_the_lost_cart_of_episode_242_is_the_grips_damper_under_a_cart_wheels_impact(tmp_path):
    """The cause analysis (docs/physics.md) as a check: the sample that loses the cart is
    the arms' damper, not their spring, jolted by a cart wheel's impact on the ground."""
    from wipcart.experiments.physics import grip_event

    record = json.loads(grip_event.record(tmp_path).read_text())
    assert record["cart_lost"]
    _, spring, damper, normal = np.asarray(record["rows"]).T
    assert abs(spring[-1] + damper[-1]) > 250.0  # the sample the env loses the cart at
    assert abs(spring).max() < 100.0 and abs(damper[-1]) > 250.0
    weight_n = SPLITS["test"]["cart_mass_kg"][1] * 9.81  # the heaviest cart of the test split
    assert normal[-3:].max() > 10 * weight_n > normal[:-3].max()  # one impact, at the end
    assert grip_event.figure(tmp_path) == "grip_episode242.png"


def test_rates_are_measured_again_into_each_run_of_the_installed_release(tmp_path):
    run = {"mujoco": mujoco.__version__, "base": "euler", "setting": "default", "rows": {}}
    path = pr.write_run(run, tmp_path)
    other = pr.write_run({**run, "mujoco": "0.0.0"}, tmp_path)
    assert pr.measure_rates(tmp_path) == [path]
    (measured,) = pc.read_runs(tmp_path)[1:]
    assert measured["mujoco"] == mujoco.__version__ and measured["env_steps_per_s"] > 100.0
    assert "env_steps_per_s" not in pc.read_runs(tmp_path)[0] and other.exists()


def test_a_setting_holds_on_a_model_a_reset_builds_anew():
    """On the ood split every reset draws a slope, and a new slope compiles a new model."""
    env = pr.SettingEnv(gym.make("wipcart/PushCartRamp-v1", split="ood"), pr.BASES["euler"])
    models = []
    for seed in range(2):
        env.reset(seed=seed)
        models.append(env.unwrapped.physics.model)
        assert models[-1].opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert models[0] is not models[1]
