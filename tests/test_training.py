"""Training through the CLI and from Python: smoke runs of every algorithm, resume,
checkpoints, config checks, warm starts and ARS's common episodes."""

from __future__ import annotations

import inspect
import json
import sys

import gymnasium as gym
import numpy as np
import pytest

from wipcart.agents.algorithms import TrainConfigError
from wipcart.agents.config import load_config
from wipcart.agents.policies import LearnedPolicy, PolicyLoadError, read_manifest
from wipcart.agents.residual import (
    SIGNAL_NAMES,
)
from wipcart.agents.wrapper import ResidualWrapper
from wipcart.baselines import make
from wipcart.cli import main
from wipcart.core.checks import parse_yaml_values
from wipcart.core.observation import OBSERVATION_NAMES
from wipcart.evaluation.metrics import episode_metrics
from wipcart.evaluation.rollout import rollout

TRAINED_ENV = "wipcart/PushCartRamp-v1"  # the env of the module's trained runs


def _learning_curve_rms(env_id, policy):
    """The RMS of ``policy`` on the first learning-curve episode (what eval.csv scores)."""
    from wipcart.agents.callbacks import EVAL_SEED0

    env = gym.make(env_id, split="train")
    return episode_metrics(rollout(env, policy, seed=EVAL_SEED0))["rms_tracking_error_m"]


def _tiny_ppo(out, timesteps, eval_freq, checkpoint_freq, *extra):
    """A PPO run small enough for a test: 2 envs, rollouts of 2 x 64 decisions."""
    return [
        "train",
        "--env",
        "wipcart/PushCartRamp-v1",
        "--algo",
        "ppo",
        "--base",
        "lqr_dob_ff",
        "--timesteps",
        str(timesteps),
        "--out",
        str(out),
        "--n-envs",
        "2",
        "--set",
        "hyperparams.n_steps=64",
        "--set",
        "hyperparams.batch_size=64",
        "--set",
        f"eval_freq={eval_freq}",
        "--set",
        "eval_episodes=1",
        "--set",
        f"checkpoint_freq={checkpoint_freq}",
        "--no-progress",
        *extra,
    ]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    runs = {}
    for algo in ("ppo", "sac", "td3"):
        out = tmp_path_factory.mktemp(algo)
        code = main(
            [
                "train",
                "--env",
                TRAINED_ENV,
                "--algo",
                algo,
                "--base",
                "lqr_dob_ff",
                "--timesteps",
                "300",
                "--out",
                str(out),
                "--n-envs",
                "2" if algo == "ppo" else "1",
                "--set",
                "eval_freq=200",
                "--set",
                "eval_episodes=1",
                "--set",
                "checkpoint_freq=150",
                "--no-progress",
            ]
            + (
                ["--set", "hyperparams.n_steps=64", "--set", "hyperparams.batch_size=64"]
                if algo == "ppo"
                else ["--set", "hyperparams.learning_starts=100"]
            )
        )
        assert code == 0, algo
        runs[algo] = out
    return runs


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_each_algo_trains_saves_and_reloads(trained, algo):
    out = trained[algo]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["algo"] == algo
    assert manifest["timesteps"] >= 300
    assert manifest["versions"]["stable-baselines3"]
    assert (out / "vecnormalize.pkl").exists() and (out / "learning_curve.png").exists()
    # Every learning curve starts at step 0, the base (off-policy learners too), and
    # evaluates each step count once.
    steps = [int(r.split(",")[0]) for r in (out / "eval.csv").read_text().splitlines()[1:]]
    assert steps[0] == 0 and steps == sorted(set(steps))
    # The reloaded policy (model, VecNormalize statistics, residual settings) is the one
    # the final evaluation scored, bit for bit (eval_episodes=1).
    policy = LearnedPolicy.load(out / "model.zip", gym.make("wipcart/PushCartRamp-v1"))
    rms = _learning_curve_rms("wipcart/PushCartRamp-v1", policy)
    assert rms == manifest["final_eval"]["rms_tracking_error_m"]


def test_an_off_policy_run_evaluates_its_last_step_once(tmp_path):
    # eval_freq divides the budget: SB3 calls back at step 200 before its last updates,
    # and the final evaluation after them is the one that counts.
    out = _train(
        tmp_path, "sac", "hyperparams.learning_starts=100", "eval_freq=100", timesteps="200"
    )
    steps = [int(r.split(",")[0]) for r in (out / "eval.csv").read_text().splitlines()[1:]]
    assert steps == [0, 100, 200]


def test_resume_continues_the_step_counter(trained, capsys):
    out = trained["ppo"]
    before = json.loads((out / "manifest.json").read_text())["timesteps"]
    code = main(_tiny_ppo(out, 600, 200, 150, "--resume"))
    assert code == 0
    after = json.loads((out / "manifest.json").read_text())
    assert after["resumed_from_step"] == before
    assert 600 <= after["timesteps"] < 600 + 128  # one PPO rollout of 2 x 64 at most
    # Without --resume the run directory is protected.
    assert (
        main(
            [
                "train",
                "--env",
                "wipcart/PushCartRamp-v1",
                "--timesteps",
                "20000",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 2
    )
    assert "--resume" in capsys.readouterr().err


def test_saved_model_plugs_into_the_benchmark(trained, tmp_path):
    out = tmp_path / "bench"
    code = main(
        [
            "benchmark",
            "--env",
            "wipcart/PushCartRamp-v1",
            "--controllers",
            f"lqr_dob_ff,{trained['sac'] / 'model.zip'}",
            "--episodes",
            "1",
            "--out",
            str(out),
            "--workers",
            "1",
            "--no-progress",
        ]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["envs"]["wipcart/PushCartRamp-v1"]["controllers"]) == {
        "lqr_dob_ff",
        trained["sac"].name,
    }


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "wipcart/Nope-v1"], "unknown env id"),
        (["--base", "pid"], "unknown --base 'pid'"),
        (["--set", "learning_rat=1"], "unknown config key(s) ['learning_rat']"),
        (["--set", "hyperparams.learning_rat=1"], "bad hyperparameter for ppo"),
        (["--config", "/no/such.yaml"], "cannot read config"),
        (["--set", "hyperparams.learning_rate=abc"], "hyperparams.learning_rate must be a number"),
        (["--set", "hyperparams.batch_size=-1"], "batch_size must be a whole number >= 1, got -1"),
        (["--set", "hyperparams=[1"], "not a YAML value"),
        (["--set", "env_kwargs={action_delay_steps:1}"], "colon: {action_delay_steps: 1}"),
        (["--algo", "ars", "--set", "n_delta=8"], "e.g. --set hyperparams.n_delta=..."),
        (["--set", "hyperparams=3"], "hyperparams must be a mapping"),
        (["--timesteps", "100"], "less than one PPO rollout"),
        (["--timesteps", "-5"], "--timesteps must be >= 1, got -5"),
        (["--algo", "sac", "--timesteps", "50"], "ends within the warm-up"),
        (["--set", "eval_freq=0"], "config eval_freq must be a whole number >= 1, got 0"),
        (["--set", "n_envs=true"], "config n_envs must be a whole number >= 1, got True"),
        (["--set", "residual_scale=abc"], "config residual_scale must be a number > 0, got 'abc'"),
        (["--set", "hold_zero=3"], "config hold_zero must be true or false, got 3"),
        (["--set", "preview_s=[0.5, -1]"], "config preview_s must be a non-empty list of look"),
        (["--set", "preview_s=0.5"], "config preview_s must be a non-empty list of look-ahead"),
        (["--set", "preview_s=[]"], "config preview_s must be a non-empty list of look-ahead"),
        (["--set", "hyperparams.learning_rate=-1"], "hyperparams.learning_rate must be a number"),
        (["--set", "env_kwargs.split=test"], "env_kwargs may not set 'split'"),
        (["--set", "env_kwargs.fall_pitch_rad=0.01"], "bad env_kwargs"),
        (["--set", "env_kwargs.params={body_mass_kg: 1e6}"], "--base lqr_dob_ff: no q_theta in"),
        (["--resume"], "--resume: no checkpoint in"),
        # SB3 and sb3-contrib take these unchecked: a traceback, or ARS never ends (n_delta 0).
        (["--algo", "ars", "--set", "hyperparams.n_delta=0"], "n_delta must be a whole number"),
        (["--algo", "ars", "--set", "hyperparams.n_delta=1.5"], "n_delta must be a whole number"),
        (["--algo", "ars", "--set", "hyperparams.n_top=9"], "n_top (9) must be <="),
        (["--algo", "ars", "--set", "hyperparams.delta_std=abc"], "delta_std must be a number"),
        (["--algo", "ars", "--set", "policy_kwargs.with_bias=abc"], "with_bias must be true or"),
        (["--set", "hyperparams.n_steps=abc"], "n_steps must be a whole number >= 1"),
        (["--set", "policy_kwargs.log_std_init=abc"], "log_std_init must be a number"),
        (["--set", "hyperparams.gae_lambda=2"], "gae_lambda must be a number >= 0 and <= 1, got 2"),
        (["--set", "hyperparams.clip_range=-1"], "clip_range must be a number > 0"),
        (["--algo", "sac", "--set", "hyperparams.train_freq=0"], "train_freq must be a whole"),
        (["--set", "common_episodes=true"], "common_episodes is for ARS with n_envs 1"),
        (["--algo", "ars", "--n-envs", "2", "--set", "common_episodes=true"], "n_envs 2"),
        (["--set", "residual_inputs=state"], "unknown config residual_inputs 'state'"),
        (["--base", "none", "--set", "residual_inputs=reference"], "needs a base controller"),
        (["--set", "fade_above=1"], "config fade_above must be a fraction of the torque limit"),
        (["--base", "lqr", "--set", "detector_penalty=10"], "and base 'lqr' has none"),
        (["--set", "detector_penalty=-1"], "config detector_penalty must be a number >= 0"),
        (["--set", "grip_penalty=-1"], "config grip_penalty must be a number >= 0"),
    ],
)
def test_bad_training_input_fails_before_any_work(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    code = main(
        [
            "train",
            "--env",
            "wipcart/PushCartRamp-v1",
            "--algo",
            "ppo",  # the messages below name it; a later --algo wins
            "--timesteps",
            "4096",
            "--out",
            str(out),
            "--no-progress",
            *args,
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()  # no half-made output folder


@pytest.mark.parametrize(
    ("algo", "message"),
    [
        ("sac", "is complete"),  # a finished run
        ("td3", "holds a different run (saved, asked): {'algo': ('sac', 'td3')}"),
    ],
)
def test_a_resume_that_cannot_continue_is_refused_and_changes_nothing(
    trained, capsys, algo, message
):
    out = trained["sac"]
    before = {name: (out / name).read_text() for name in ("eval.csv", "manifest.json")}
    args = ["train", "--env", TRAINED_ENV, "--algo", algo, "--timesteps", "300", "--resume"]
    args += ["--out", str(out)]
    args += ["--set", "hyperparams.learning_starts=100", "--set", "eval_freq=200"]
    args += ["--set", "eval_episodes=1", "--set", "checkpoint_freq=150"]
    assert main([*args, "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert {name: (out / name).read_text() for name in before} == before


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (["--seed", "7"], "{'seed': (0, 7)}"),
        (["--set", "residual_scale=0.1"], "{'config residual_scale': (1.0, 0.1)}"),
    ],
)
def test_a_resume_with_another_seed_or_config_is_refused(trained, capsys, change, message):
    out = trained["ppo"]
    before = (out / "manifest.json").read_text()
    assert main([*_tiny_ppo(out, 900, 200, 150, "--resume"), *change]) == 2
    assert message in capsys.readouterr().err  # the manifest would describe another run
    assert (out / "manifest.json").read_text() == before


def test_a_broken_checkpoint_or_manifest_is_refused_by_name(trained, tmp_path, capsys):
    import shutil

    out = tmp_path / "ppo"
    shutil.copytree(trained["ppo"], out)
    latest = max((out / "checkpoints").glob("model_*_steps.zip"), key=lambda p: p.stat().st_mtime)
    latest.write_bytes(b"\xbd not a zip")
    assert main(_tiny_ppo(out, 900, 200, 150, "--resume")) == 2
    assert f"--resume: cannot load checkpoint {latest.name}" in capsys.readouterr().err
    (out / "manifest.json").write_text("[1, 2]")
    assert main(_tiny_ppo(out, 900, 200, 150, "--resume")) == 2
    assert "is not a run's manifest" in capsys.readouterr().err
    # A model whose manifest is not text, or names a scale that is no number.
    (out / "manifest.json").write_bytes(b"\xbd\xff")
    with pytest.raises(PolicyLoadError, match="is not valid JSON"):
        read_manifest(out / "model.zip")
    manifest = json.loads((trained["ppo"] / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**manifest, "residual_scale": "big"}))
    with pytest.raises(PolicyLoadError, match=r"manifest\.json: "):
        LearnedPolicy.load(out / "model.zip", gym.make("wipcart/PushCartRamp-v1"))


def test_training_into_a_benchmark_folder_is_refused_untouched(tmp_path, capsys):
    out = tmp_path / "bench"
    out.mkdir()
    (out / "benchmark.json").write_text("{}")
    assert main(_tiny_ppo(out, 300, 200, 150)) == 2
    assert "holds benchmark.json (a benchmark); choose another --out" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["benchmark.json"]


def test_a_number_with_an_exponent_is_a_number_on_the_command_line():
    # YAML 1.1 reads 1e-3 (no dot) as text; a user writing it means a number.
    cfg = load_config("ppo", "wipcart/PushCartRamp-v1", overrides=["hyperparams.ent_coef=1e-3"])
    assert cfg["hyperparams"]["ent_coef"] == 0.001
    pairs = parse_yaml_values(["params={cart_mass_kg: 1e1}", "tag=1e"], "--env-arg")
    assert pairs == {"params": {"cart_mass_kg": 10.0}, "tag": "1e"}


def test_a_config_whose_sections_are_not_mappings_is_refused(tmp_path):
    for text in ("default: 3\n", "default: {}\nwipcart/PushCartRamp-v1: [1]\n", "\xbd"):
        path = tmp_path / "c.yaml"
        path.write_bytes(text.encode("latin-1"))
        with pytest.raises(TrainConfigError, match=r"c\.yaml"):
            load_config("ppo", "wipcart/PushCartRamp-v1", str(path))


def test_a_run_recorded_with_sb3s_injected_use_sde_still_resumes(trained, tmp_path, capsys):
    import shutil

    out = tmp_path / "sac"
    shutil.copytree(trained["sac"], out)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["config"]["policy_kwargs"]["use_sde"] = False  # as runs before the copy recorded
    (out / "manifest.json").write_text(json.dumps(manifest))
    args = ["train", "--env", TRAINED_ENV, "--algo", "sac", "--timesteps", "300", "--resume"]
    args += ["--out", str(out)]
    args += ["--set", "hyperparams.learning_starts=100", "--set", "eval_freq=200"]
    args += ["--set", "eval_episodes=1", "--set", "checkpoint_freq=150", "--no-progress"]
    assert main(args) == 2
    assert "is complete" in capsys.readouterr().err  # the same run: only its budget is spent


def test_a_run_stopped_before_its_first_checkpoint_is_not_mixed_with_a_new_one(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "manifest.json").write_text('{"complete": false}')
    (out / "eval.csv").write_text("timesteps,wall_time_s,rms_tracking_error_m\n0,0.1,0.3\n")
    assert main(_tiny_ppo(out, 300, 200, 150)) == 2
    assert "stopped before its first checkpoint" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("")
    assert main(_tiny_ppo(afile, 300, 200, 150)) == 2
    assert "is a file; give a folder" in capsys.readouterr().err


def test_help_shows_the_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    assert "(default: ars)" in text and "(default: wipcart/PushCartRamp-v2)" in text
    # An option without a default says what its absence means, once; a 0 is a default.
    assert "(default: None)" not in text and "(default: False)" not in text
    assert "training seed (default: 0)" in text


def test_ars_defaults_and_whole_number_floats_pass_the_checks():
    from wipcart.agents.config import load_config

    sets = ["hyperparams.n_top=null", "hyperparams.n_delta=8.0", "hyperparams.gamma=null"]
    cfg = load_config("ars", "wipcart/PullCart-v1", overrides=sets)
    assert cfg["hyperparams"]["n_top"] is None and cfg["hyperparams"]["n_delta"] == 8
    assert isinstance(cfg["hyperparams"]["n_delta"], int)
    # YAML 1.1 reads 1e-1 as a string; a look-ahead or a rate written so in a file (the
    # command line reads it as a number) is still a number.
    text = "default:\n  preview_s: [1e-1, 0.5]\n  hyperparams: {learning_rate: 2e-2}\n"
    counts = ["n_envs=1", "n_timesteps=10", "checkpoint_freq=5", "eval_freq=5", "eval_episodes=1"]
    cfg = load_config("ars", "wipcart/PullCart-v1", "mine.yaml", counts, text)
    assert cfg["preview_s"] == [0.1, 0.5] and cfg["hyperparams"]["learning_rate"] == 0.02


def test_the_checked_config_is_the_one_written_in_its_order_and_number_types():
    """The model reorders keys (its own first) and stores a float field as a float; the
    config it returns is the file's (a manifest records it, a resume compares it)."""
    from importlib import resources

    import yaml

    text = resources.files("wipcart.agents").joinpath("configs/ppo.yaml").read_text()
    written = yaml.safe_load(text)["default"]
    cfg = load_config("ppo", "wipcart/PullCart-v1", overrides=["detector_penalty=10"])
    assert cfg == {**written, "detector_penalty": 10}
    assert list(cfg) == [*written, "detector_penalty"]
    assert list(cfg["hyperparams"]) == list(written["hyperparams"])
    assert type(cfg["detector_penalty"]) is int


@pytest.mark.parametrize("command", ["train", "evaluate", "benchmark", "tune"])
def test_a_negative_seed_is_a_usage_error(capsys, command):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--seed", "-1"])
    assert exit_info.value.code == 2
    assert "argument --seed: must be >= 0, got -1" in capsys.readouterr().err


def test_a_missing_extra_names_its_install_command(tmp_path, capsys, monkeypatch):
    import builtins

    import wipcart.agents

    real_import = builtins.__import__

    def without_torch(name, *args, **kwargs):
        if name.split(".")[0] == "torch":
            raise ModuleNotFoundError("No module named 'torch'", name="torch")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without_torch)
    monkeypatch.delitem(sys.modules, "wipcart.agents.training", raising=False)
    monkeypatch.delattr(wipcart.agents, "training", raising=False)
    assert main(["train", "--timesteps", "500", "--out", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err
    assert 'needs torch: pip install -c constraints.txt -e ".[train]"' in err
    assert "Traceback" not in err


def test_interrupted_training_resumes_without_lost_or_repeated_steps(tmp_path, monkeypatch):
    from wipcart.agents import callbacks, checkpoints

    out = tmp_path / "run"
    args = _tiny_ppo(out, 640, 100, 100)
    real = callbacks.TrainingCallback._on_step

    def interrupt(self):
        if self.model.num_timesteps >= 400:
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(callbacks.TrainingCallback, "_on_step", interrupt)
    assert main(args) == 130
    checkpoint = checkpoints.latest_checkpoint(out / "checkpoints")
    saved = checkpoints.checkpoint_steps(checkpoint)
    assert saved % 128 == 0 and 0 < saved < 400  # a rollout boundary before the interrupt
    logs = sorted((out / "monitor").glob("*.monitor.csv"))
    before = {p.name: p.read_text() for p in logs}
    monkeypatch.setattr(callbacks.TrainingCallback, "_on_step", real)
    assert main([*args, "--resume"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["resumed_from_step"] == saved and manifest["timesteps"] >= 640
    rows = [line.split(",") for line in (out / "eval.csv").read_text().splitlines()[1:]]
    steps = [int(r[0]) for r in rows]
    assert steps == sorted(set(steps))  # nothing repeated, nothing from after the checkpoint
    walls = [float(r[1]) for r in rows]
    assert walls == sorted(walls)  # the wall clock goes on across the resume
    for p in logs:  # the resumed session appended to the episode logs, it did not wipe them
        assert p.read_text().startswith(before[p.name])


@pytest.mark.parametrize("algo", ["ppo", "ars"])
def test_a_seed_trains_the_same_policy_twice(tmp_path, algo):
    # The sweeps' seeds mean something only if a seed fixes the run: two runs of one seed
    # on one machine give the same weights and the same learning curve, bit for bit.
    import torch
    from sb3_contrib import ARS
    from stable_baselines3 import PPO

    def run(name, seed):
        if algo == "ppo":
            out = tmp_path / name
            assert main(_tiny_ppo(out, 256, 128, 256, "--seed", str(seed))) == 0
        else:  # two ARS updates of a single direction: four PullCart episodes
            sets = [f"hyperparams.{k}=1" for k in ("n_delta", "n_top", "n_eval_episodes")]
            out = _train(tmp_path / name, "ars", "keep_best=false", *sets, seed=seed)
        model = (PPO if algo == "ppo" else ARS).load(out / "model.zip", device="cpu")
        curve = [r.split(",")[2] for r in (out / "eval.csv").read_text().splitlines()[1:]]
        return model.policy.state_dict(), curve

    (first, curve), (second, again) = run("first", 3), run("second", 3)
    assert first.keys() == second.keys()
    assert all(torch.equal(first[k], second[k]) for k in first)
    assert len(curve) >= 2 and curve == again
    other, _ = run("other", 4)
    assert not all(torch.equal(first[k], other[k]) for k in other)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("default:\n  hyperparams: {learning_rate: 0.001}\n", "lacks ['n_envs', 'n_timesteps'"),
        ("default:\n  hyperparams: [1\n", "expected ',' or ']', but got '<stream end>' (line 3"),
    ],
)
def test_a_config_file_lacking_keys_or_not_yaml_is_named_in_one_line(
    tmp_path, capsys, text, message
):
    config = tmp_path / "mine.yaml"
    config.write_text(text)
    out = tmp_path / "run"
    assert main(["train", "--config", str(config), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not out.exists()


def _train(tmp_path, algo, *sets, timesteps="600", n_envs="1", seed=0):
    out = tmp_path / algo
    args = ["train", "--env", "wipcart/PullCart-v1", "--algo", algo, "--timesteps", timesteps]
    args += ["--out", str(out), "--n-envs", n_envs, "--seed", str(seed), "--no-progress"]
    for item in ("eval_freq=300", "eval_episodes=1", "checkpoint_freq=300", *sets):
        args += ["--set", item]
    assert main(args) == 0
    return out


def test_ars_starts_at_the_base_and_ships_its_best_policy(tmp_path, capsys):
    out = _train(tmp_path, "ars", "keep_best=true", timesteps="2000")
    manifest = json.loads((out / "manifest.json").read_text())
    best = json.loads((out / "best" / "best.json").read_text())
    assert manifest["selected"]["timesteps"] == best["timesteps"]
    assert json.loads(capsys.readouterr().out)["selected"] == manifest["selected"]  # printed
    assert (out / "model.zip").read_bytes() == (out / "best" / "model.zip").read_bytes()
    rows = [r.split(",") for r in (out / "eval.csv").read_text().splitlines()[1:]]
    assert best["rms_tracking_error_m"] == min(float(r[2]) for r in rows)
    # Step 0 is the base itself on the learning-curve episode (eval_episodes=1), and the
    # shipped model, reloaded with its statistics, is the policy that scored best.
    env = gym.make("wipcart/PullCart-v1")
    assert rows[0][0] == "0"
    assert float(rows[0][2]) == _learning_curve_rms("wipcart/PullCart-v1", make("lqr_dob_ff", env))
    policy = LearnedPolicy.load(out / "model.zip", env)
    assert _learning_curve_rms("wipcart/PullCart-v1", policy) == best["rms_tracking_error_m"]


@pytest.mark.parametrize("inputs", ["all", "reference"])
def test_a_policy_trained_with_a_preview_reloads_with_it(tmp_path, inputs):
    sets = [f"hyperparams.{k}=1" for k in ("n_delta", "n_top", "n_eval_episodes")]
    sets += [f"residual_inputs={inputs}", "fade_above=0.5"]
    out = _train(tmp_path, "ars", "keep_best=true", "preview_s=[0.2, 0.4]", *sets)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["preview_s"] == [0.2, 0.4] and manifest["residual_inputs"] == inputs
    assert manifest["fade_above"] == 0.5
    best = json.loads((out / "best" / "best.json").read_text())
    policy = LearnedPolicy.load(out / "model.zip", gym.make("wipcart/PullCart-v1"))
    assert policy.composer.preview.horizons_s == (0.2, 0.4)
    assert policy.composer.fade_above == 0.5
    n_seen = 3 if inputs == "reference" else len(OBSERVATION_NAMES) + len(SIGNAL_NAMES)
    assert policy.model.observation_space.shape == (n_seen + 2,)
    assert _learning_curve_rms("wipcart/PullCart-v1", policy) == best["rms_tracking_error_m"]
    # A hand-edited manifest with an impossible preview is refused with its file's name.
    from wipcart.agents.policies import PolicyLoadError

    (out / "manifest.json").write_text(json.dumps({**manifest, "preview_s": [-1.0]}))
    with pytest.raises(PolicyLoadError, match=r"manifest\.json: preview_s must be"):
        LearnedPolicy.load(out / "model.zip", gym.make("wipcart/PullCart-v1"))


def test_zero_init_actor_makes_step_zero_the_base_controller(tmp_path):
    from wipcart.agents.algorithms import algo_class
    from wipcart.agents.config import load_config
    from wipcart.agents.training import _new_model, _warm_start, make_training_env

    cfg = load_config("ppo", "wipcart/PullCart-v1", None, ["n_envs=1", "zero_init_actor=true"])
    venv = make_training_env("wipcart/PullCart-v1", "ppo", "lqr_dob_ff", cfg, 0)
    model = _new_model("ppo", algo_class("ppo"), venv, cfg, seed=0, tb=None)
    _warm_start(model, "ppo", cfg, fresh=True)
    obs = venv.reset()
    for _ in range(20):
        action, _ = model.predict(obs, deterministic=True)
        assert np.all(action == 0.0)  # the residual is zero: the env acts the baseline's
        obs, *_ = venv.step(action)


def test_critic_warmup_freezes_the_actor_and_then_lets_it_learn():
    from wipcart.agents.algorithms import algo_class
    from wipcart.agents.config import load_config
    from wipcart.agents.training import _new_model, make_training_env
    from wipcart.agents.warm_start import CriticWarmup, _actor_parameters

    sets = ["n_envs=1", "hyperparams.n_steps=64", "hyperparams.batch_size=64"]
    cfg = load_config("ppo", "wipcart/PullCart-v1", None, sets)
    venv = make_training_env("wipcart/PullCart-v1", "ppo", "lqr_dob_ff", cfg, 0)
    model = _new_model("ppo", algo_class("ppo"), venv, cfg, seed=0, tb=None)

    def snapshot():
        actor = [p.detach().clone() for p in _actor_parameters(model)]
        critic = [p.detach().clone() for p in model.policy.value_net.parameters()]
        return actor, critic

    actor0, critic0 = snapshot()
    model.learn(128, callback=CriticWarmup(192))  # two rollouts, both inside the warm-up
    actor1, critic1 = snapshot()
    assert all(np.array_equal(a, b) for a, b in zip(actor0, actor1, strict=True))
    assert not all(np.array_equal(a, b) for a, b in zip(critic0, critic1, strict=True))
    model.learn(128, callback=CriticWarmup(192), reset_num_timesteps=False)  # past it
    actor2, _ = snapshot()
    assert not all(np.array_equal(a, b) for a, b in zip(actor1, actor2, strict=True))


def test_off_policy_warm_up_acts_with_a_small_residual_not_random_torque():
    from wipcart.agents.algorithms import algo_class
    from wipcart.agents.config import load_config
    from wipcart.agents.training import _new_model, _warm_start, make_training_env

    sets = ["warmup_noise_std=0.05", "hyperparams.learning_starts=200"]
    cfg = load_config("sac", "wipcart/PullCart-v1", None, sets)
    venv = make_training_env("wipcart/PullCart-v1", "sac", "lqr_dob_ff", cfg, 0)
    model = _new_model("sac", algo_class("sac"), venv, cfg, seed=0, tb=None)
    _warm_start(model, "sac", cfg, fresh=True)
    model.learn(150)  # all inside learning_starts
    actions = model.replay_buffer.actions[: model.replay_buffer.pos].ravel()
    assert len(actions) == 150
    assert 0.03 < actions.std() < 0.07  # uniform random actions would have std 0.58


def test_the_budget_checks_read_the_installed_libraries_defaults():
    from sb3_contrib import RecurrentPPO
    from stable_baselines3 import SAC

    from wipcart.agents.training import check_budget, hyperparameter

    steps = inspect.signature(RecurrentPPO).parameters["n_steps"].default
    cfg = {"hyperparams": {"n_steps": None}, "n_timesteps": steps - 1, "n_envs": 1}
    with pytest.raises(TrainConfigError, match=rf"\(n_steps x n_envs = {steps}\)"):
        check_budget("recurrent_ppo", cfg)
    warmup = inspect.signature(SAC).parameters["learning_starts"].default
    with pytest.raises(TrainConfigError, match=rf"\(learning_starts = {warmup}\)"):
        check_budget("sac", {"hyperparams": {}, "n_timesteps": warmup, "n_envs": 1})
    assert hyperparameter("ars", cfg, "gamma") is None  # ARS has none: VecNormalize's own


def test_a_recurrent_policy_carries_its_memory_through_the_episode(tmp_path):
    out = _train(
        tmp_path,
        "recurrent_ppo",
        "hyperparams.n_steps=64",
        "hyperparams.batch_size=64",
        "critic_warmup_steps=0",
        "zero_init_actor=false",  # a zero last layer would hide the memory in the actions
        timesteps="128",
    )
    env = gym.make("wipcart/PullCart-v1")
    policy = LearnedPolicy.load(out / "model.zip", env)
    predict, calls = policy.model.predict, []

    def spy(view, state=None, episode_start=None, deterministic=False):
        action, state = predict(view, state, episode_start, deterministic)
        calls.append((view.copy(), action.copy()))
        return action, state

    policy.model.predict = spy
    obs, _ = env.reset(seed=0)
    policy.reset()
    for _ in range(12):
        obs, *_ = env.step(policy(obs))
    policy.reset()
    assert policy._lstm_state is None
    # Replayed with the LSTM state passed on by hand, the same views give the same actions;
    # with the state dropped before every call, they do not: the policy used its memory.
    state, memoryless = None, []
    for i, (view, action) in enumerate(calls):
        replay, state = predict(view, state, np.array([i == 0]), True)
        assert np.array_equal(replay, action)
        memoryless.append(predict(view, None, np.array([True]), True)[0])
    assert not all(np.array_equal(m, a) for m, (_, a) in zip(memoryless, calls, strict=True))


def test_common_episodes_give_every_candidate_of_an_ars_update_the_same_carts(
    tmp_path, monkeypatch
):
    """A real ARS run (n_delta 1: 2 candidates of 2 episodes per update): each candidate's
    episodes, read from the env at every seeded reset, are its update's, the same for both
    candidates, new for the next update; SB3's reset before the first update starts none."""
    import sb3_contrib.ars.ars as ars_module

    from wipcart.agents.common_episodes import CommonEpisodes

    carts: list[float] = []
    reset = ResidualWrapper.reset

    def spy_reset(self, **kwargs):
        out = reset(self, **kwargs)
        if kwargs.get("seed") is not None:  # the schedule's resets (SB3's own are unseeded)
            carts.append(self.unwrapped.physics.params["cart_mass_kg"])
        return out

    candidates, evaluate, wrappers = [], ars_module.evaluate_policy, []

    def spy_evaluate(model, env, n_eval_episodes, **kwargs):
        wrappers.append(env.venv)
        first = len(carts)
        out = evaluate(model, env, n_eval_episodes, **kwargs)
        candidates.append(carts[first : first + n_eval_episodes])
        return out

    monkeypatch.setattr(ResidualWrapper, "reset", spy_reset)
    monkeypatch.setattr(ars_module, "evaluate_policy", spy_evaluate)
    sets = ["common_episodes=true", "hyperparams.n_delta=1", "hyperparams.n_top=1"]
    out = _train(tmp_path, "ars", *sets, "eval_freq=100000", timesteps="2000", seed=3)
    assert json.loads((out / "manifest.json").read_text())["config"]["common_episodes"] is True
    assert isinstance(wrappers[0], CommonEpisodes) and len(candidates) >= 4
    updates = [candidates[i : i + 2] for i in range(0, len(candidates) - 1, 2)]
    for u, (plus, minus) in enumerate(updates):
        assert plus == minus and len(plus) == 2 and plus[0] != plus[1]
        expected = []
        for seed in wrappers[0].update_seeds(u):
            _, info = gym.make("wipcart/PullCart-v1", split="train").reset(seed=seed)
            expected.append(info["params"]["cart_mass_kg"])
        assert plus == expected
    assert updates[0][0] != updates[1][0]


def test_after_an_episode_common_episodes_return_the_next_scheduled_one():
    """The observation returned with ``done`` is the first of the schedule's next episode,
    not of SB3's discarded automatic reset."""
    from wipcart.agents.config import load_config
    from wipcart.agents.training import make_training_env

    env_id = "wipcart/PullCart-v1"
    sets = ["common_episodes=true", "normalize=false", "hyperparams.n_delta=1"]
    cfg = load_config("ars", env_id, overrides=[*sets, "hyperparams.n_top=1"])
    venv = make_training_env(env_id, "ars", "lqr_dob_ff", cfg, seed=7, monitor_dir=None)
    venv.reset()
    dones = [False]
    while not dones[0]:
        obs, _, dones, _ = venv.step(np.zeros((1, 1), dtype=np.float32))
    fresh = ResidualWrapper(gym.make(env_id, split="train"), "lqr_dob_ff", scale=1.0)
    expected, _ = fresh.reset(seed=venv.update_seeds(0)[1])
    assert np.array_equal(obs[0], expected)
    venv.close()


def test_ars_scores_its_candidates_with_the_penalised_return():
    """SB3's evaluate_policy (ARS's scoring) reads returns from the Monitor: the training
    env's Monitor must see the residual wrapper's penalised rewards, not the env's own."""
    from stable_baselines3.common.evaluation import evaluate_policy

    from wipcart.agents.config import load_config
    from wipcart.agents.training import make_training_env

    env_id = "wipcart/PullCart-v1"

    def score(*penalties: str) -> tuple[float, float]:
        cfg = load_config("ars", env_id, overrides=["normalize=false", *penalties])
        venv = make_training_env(env_id, "ars", "lqr_dob_ff", cfg, seed=7, monitor_dir=None)
        rng = np.random.default_rng(0)
        rewards: list[float] = []

        class RandomResidual:
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                return rng.uniform(-1, 1, (1, 1)).astype(np.float32), None

        def record(local, _globals):
            rewards.append(float(local["rewards"][0]))

        returns, _ = evaluate_policy(
            RandomResidual(), venv, n_eval_episodes=1, return_episode_rewards=True, callback=record
        )
        venv.close()
        return returns[0], sum(rewards)

    scored, received = score("residual_penalty=0.5", "cost_penalty=1.0")
    assert scored == pytest.approx(received, abs=1e-3)  # the Monitor rounds each return to 1e-6
    plain, _ = score("residual_penalty=0", "cost_penalty=0")
    assert plain - scored > 10  # the same episode and actions: the penalties are in the score


def test_the_training_env_takes_the_detector_and_grip_penalties_from_the_config():
    from wipcart.agents.config import load_config
    from wipcart.agents.training import make_training_env

    env_id = "wipcart/PushCartBump-v1"
    cfg = load_config("ars", env_id, overrides=["detector_penalty=2.5", "grip_penalty=7"])
    venv = make_training_env(env_id, "ars", "lqr_dob_ff", cfg, seed=0, monitor_dir=None)
    shaping = venv.get_attr("shaping")[0]
    assert (shaping.detector_penalty, shaping.grip_penalty) == (2.5, 7.0)
    venv.close()


def test_the_progress_bar_counts_env_steps_against_the_budget_and_never_overruns(capsys):
    # 500 decisions of 5 env steps each: a total of 2500 env steps. ARS ends its last update
    # past the budget (9142 decisions): the total follows, so the bar ends full, not at 366 %.
    from wipcart.agents.callbacks import EnvStepProgress

    class Model:
        num_timesteps = 100

    progress = EnvStepProgress(500, action_repeat=5)
    progress.init_callback(Model())
    progress.on_training_start({}, {})
    assert (progress.bar.n, progress.bar.total) == (500, 2500)  # a resumed run starts where it was
    Model.num_timesteps = 300
    progress.on_step()
    assert (progress.bar.n, progress.bar.total) == (1500, 2500)
    Model.num_timesteps = 9142
    progress.on_training_end()
    assert progress.bar.n == progress.bar.total == 45710
    assert "env step" in capsys.readouterr().err
