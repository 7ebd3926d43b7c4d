"""The evaluation harness: pairing, determinism, resume, bad input, evaluate and video."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest

from wipcart.cli import main
from wipcart.core.files import json_text
from wipcart.evaluation import rollout
from wipcart.experiments.benchmark import harness
from wipcart.experiments.benchmark.specs import BenchmarkError


def _bump_args(out, workers, seed=1, controllers="lqr,lqr_dob_ff"):
    """The small PushCartBump benchmark the tests below share."""
    return [
        "benchmark",
        "--env",
        "wipcart/PushCartBump-v1",
        "--controllers",
        controllers,
        "--episodes",
        "3",
        "--out",
        str(out),
        "--workers",
        str(workers),
        "--seed",
        str(seed),
        "--no-progress",
    ]


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def bump_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    code = main(_bump_args(out, workers=2))
    assert code == 0
    return out


def test_controllers_see_identical_episodes(bump_run):
    rows = _rows(bump_run / "episodes.csv")
    assert len(rows) == 6
    by_episode = {}
    for r in rows:
        by_episode.setdefault(r["episode"], []).append(r)
    for pair in by_episode.values():
        a, b = pair
        assert a["controller"] != b["controller"]
        assert a["seed"] == b["seed"]
        assert a["bump_schedule"] == b["bump_schedule"] != "[]"
        params = [k for k in a if k.startswith("param_")]
        assert len(params) > 20
        assert all(a[k] == b[k] for k in params)
    masses = {r["param_cart_mass_kg"] for r in rows}
    assert len(masses) == 3  # but different episodes differ


def test_result_files_and_columns(bump_run):
    header = _rows(bump_run / "episodes.csv")[0].keys()
    for col in (
        "controller",
        "env_id",
        "episode",
        "seed",
        "rms_tracking_error_m",
        "max_tracking_error_m",
        "final_tracking_error_m",
        "fell",
        "safety_events",
    ):
        assert col in header
    summary = json.loads((bump_run / "summary.json").read_text())
    res = summary["envs"]["wipcart/PushCartBump-v1"]
    assert set(res["controllers"]) == {"lqr", "lqr_dob_ff"}
    assert "lqr" in res["comparisons"]
    md = (bump_run / "summary.md").read_text()
    assert "| `lqr_dob_ff` |" in md
    # The bump counts behind the safety events: means of the episodes' counts, in brackets.
    rows = [r for r in _rows(bump_run / "episodes.csv") if r["controller"] == "lqr_dob_ff"]
    ctrl = res["controllers"]["lqr_dob_ff"]
    for key in ("collisions_missed", "false_alarms"):
        assert ctrl[key]["mean"] == pytest.approx(np.mean([float(r[key]) for r in rows]))
    missed, alarms = ctrl["collisions_missed"]["mean"], ctrl["false_alarms"]["mean"]
    assert f"{ctrl['safety_events']['mean']:.2f} ({missed:.2f}, {alarms:.2f})" in md
    assert (bump_run / "PushCartBump-v1_distributions.png").stat().st_size > 10_000
    assert (bump_run / "PushCartBump-v1_episode0.png").stat().st_size > 10_000


def test_seed_fixes_the_result_file_bit_for_bit(bump_run, tmp_path):
    again = tmp_path / "again"
    main(_bump_args(again, workers=1))
    assert (again / "episodes.csv").read_bytes() == (bump_run / "episodes.csv").read_bytes()
    other = tmp_path / "other"
    main(_bump_args(other, workers=1, seed=8))
    assert (other / "episodes.csv").read_bytes() != (bump_run / "episodes.csv").read_bytes()


def test_interrupted_benchmark_resumes_to_the_same_file(bump_run, tmp_path, monkeypatch):
    out = tmp_path / "resumed"
    real = harness._run_task
    calls = {"n": 0}

    def flaky(task):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(harness, "_run_task", flaky)
    args = _bump_args(out, workers=1)
    assert main(args) == 130
    partial = _rows(out / "episodes.csv")
    assert len(partial) == 3  # what finished before the interrupt, nothing half-written
    monkeypatch.setattr(harness, "_run_task", real)
    assert main(args) == 0
    assert (out / "episodes.csv").read_bytes() == (bump_run / "episodes.csv").read_bytes()


def test_resume_refuses_a_directory_with_other_settings(bump_run, capsys):
    code = main(_bump_args(bump_run, workers=1, seed=99, controllers="lqr"))
    assert code == 2
    assert "other settings" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--controllers", "lqr,pid"], "unknown controller 'pid'"),
        (["--env", "wipcart/Flying-v1"], "unknown env id 'wipcart/Flying-v1'"),
        (["--episodes", "0"], "--episodes must be >= 1"),
        (["--controllers", "lqr,lqr"], "controller names must be unique"),
        (["--env", "wipcart/PullCart-v1,wipcart/PullCart-v1"], "env ids must be unique"),
        # Refused at reset only, on the split the benchmark runs.
        (["--split", "ood", "--env-arg", "params={ramp_slope_deg: 5}"], "split 'ood' draws"),
        (["--split", "test", "--env-arg", "params={cart_mass_kg: 5}"], "split 'test' draws"),
        (["--env-arg", "split=ood"], "--env-arg may not set 'split': use --split"),
        (["--env-arg", "render_mode=human"], "--env-arg may not set 'render_mode'"),
        (["--env-arg", "sensor_noise_std=0.1"], "sensor_noise_std must map sensor names"),
        (["--env-arg", "sensor_noise_std={pitch_rad:0.002}"], "{pitch_rad: 0.002}"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "never"
    base = [
        "benchmark",
        "--env",
        "wipcart/PushCartRamp-v1",
        "--controllers",
        "lqr",
        "--episodes",
        "2",
        "--out",
        str(out),
        "--no-progress",
    ]
    merged = base.copy()
    for flag, value in zip(args[::2], args[1::2], strict=True):
        if flag in base:  # replaced; other flags (--env-arg) add up
            merged[merged.index(flag) + 1] = value
        else:
            merged += [flag, value]
    assert main(merged) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_an_unknown_env_arg_is_told_in_the_envs_words_alone(tmp_path, capsys):
    # Gymnasium's make re-raises the constructor's TypeError with a sentence of its own
    # (the kwargs it passed); the message ends at the env's own fix.
    args = ["benchmark", "--env", "wipcart/PullCart-v2", "--controllers", "lqr", "--episodes"]
    assert main([*args, "1", "--out", str(tmp_path / "b"), "--env-arg", "frameskip=2"]) == 2
    err = capsys.readouterr().err
    assert "unexpected keyword argument 'frameskip'" in err
    assert err.endswith("Physical parameters go inside params={...}.\n")


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("benchmark.json", b"\xbd\xff", "not a wipcart benchmark's"),
        ("benchmark.json", b"[1, 2]", "benchmark.json holds list"),
        ("episodes.csv", b"a,b\n1,2\n", "not a wipcart benchmark's (KeyError"),
        ("benchmark.json/", b"", "not a wipcart benchmark's (IsADirectoryError"),
        ("manifest.json", b"{}", "holds manifest.json (a training run); choose another --out"),
    ],
)
def test_an_out_folder_of_other_files_is_refused_untouched(
    tmp_path, capsys, name, content, message
):
    out = tmp_path / "other"
    out.mkdir()
    if name.endswith("/"):
        (out / name).mkdir()
    else:
        (out / name).write_bytes(content)
    before = sorted(p.name for p in out.iterdir())
    args = ["benchmark", "--env", "wipcart/ObserverTest-v1", "--controllers", "lqr"]
    assert main([*args, "--episodes", "1", "--out", str(out), "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == before


@pytest.mark.parametrize("out", ["a_file", "a_file/below"])
def test_an_out_that_cannot_be_a_folder_exits_2(tmp_path, capsys, out):
    (tmp_path / "a_file").write_text("x")
    args = ["benchmark", "--env", "wipcart/ObserverTest-v1", "--controllers", "lqr"]
    assert main([*args, "--episodes", "1", "--out", str(tmp_path / out), "--no-progress"]) == 2
    assert "a_file" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["reproduce", "benchmark", "train", "robustness"])
def test_an_out_that_is_a_file_is_named_as_one_before_any_work(tmp_path, capsys, command):
    readme = tmp_path / "README.md"
    readme.write_text("x")
    assert main([command, "--out", str(readme)]) == 2
    assert capsys.readouterr().err.endswith(
        f"--out {readme} is a file; give a folder (e.g. --out results)\n"
    )
    assert readme.read_text() == "x"


def test_unreadable_model_file_exits_2(tmp_path, capsys):
    run = tmp_path / "broken"
    run.mkdir()
    (run / "model.zip").write_bytes(b"not a zip")
    (run / "manifest.json").write_text(
        json.dumps(
            {
                "algo": "ppo",
                "base": "lqr_dob_ff",
                "residual_scale": 0.3,
                "include_signals": True,
                "env_id": "wipcart/PushCartRamp-v1",
                "normalize": False,
            }
        )
    )
    out = tmp_path / "never"
    code = main(
        [
            "benchmark",
            "--controllers",
            f"lqr,{run / 'model.zip'}",
            "--episodes",
            "1",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 2
    assert "cannot read SB3 model" in capsys.readouterr().err
    assert not out.exists()
    (run / "manifest.json").unlink()
    assert (
        main(
            [
                "benchmark",
                "--controllers",
                str(run / "model.zip"),
                "--episodes",
                "1",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 2
    )
    assert "no manifest.json" in capsys.readouterr().err


def test_episode_seed_is_stable_and_distinct():
    a = [rollout.episode_seed(0, "wipcart/PushCartRamp-v1", i) for i in range(100)]
    assert len(set(a)) == 100
    assert a == [rollout.episode_seed(0, "wipcart/PushCartRamp-v1", i) for i in range(100)]
    assert rollout.episode_seed(0, "wipcart/PullCart-v1", 0) != a[0]


def test_python_api_accepts_a_custom_policy(tmp_path):
    def factory(env):
        return lambda obs: np.zeros(1, dtype=np.float32)  # falls: a real, bad controller

    summary = harness.benchmark(
        ["wipcart/ObserverTest-v1"],
        ["lqr", ("do_nothing", factory)],
        episodes=2,
        out_dir=tmp_path,
        workers=1,
        progress=False,
    )
    res = summary["envs"]["wipcart/ObserverTest-v1"]["controllers"]
    assert res["do_nothing"]["fell"]["mean"] == 1.0
    assert res["lqr"]["fell"]["mean"] == 0.0


def test_labels_name_the_same_controller_twice(tmp_path):
    """LABEL=SPEC: two labels of one controller are two result rows with equal episodes."""
    summary = harness.benchmark(
        ["wipcart/ObserverTest-v1"],
        ["first=lqr", "second=lqr"],
        episodes=2,
        out_dir=tmp_path,
        workers=1,
        progress=False,
    )
    res = summary["envs"]["wipcart/ObserverTest-v1"]["controllers"]
    assert set(res) == {"first", "second"}
    assert res["first"] == res["second"]


def test_evaluate_writes_a_video(tmp_path):
    video = tmp_path / "episode.mp4"
    code = main(
        [
            "evaluate",
            "--env",
            "wipcart/ObserverTest-v1",
            "--controller",
            "lqr_dob_ff",
            "--video",
            str(video),
        ]
    )
    assert code == 0
    assert video.stat().st_size > 20_000


def test_evaluate_refuses_a_video_format_it_cannot_write(tmp_path, capsys):
    video = tmp_path / "episode.avi"
    args = ["evaluate", "--env", "wipcart/ObserverTest-v1", "--controller", "lqr"]
    assert main([*args, "--video", str(video)]) == 2
    assert "--video must end in .mp4 or .gif, got" in capsys.readouterr().err
    assert not video.exists()


@pytest.mark.parametrize("command", ["reproduce", "benchmark", "train"])
def test_an_empty_out_is_refused_not_read_as_the_working_directory(
    tmp_path, capsys, monkeypatch, command
):
    monkeypatch.chdir(tmp_path)
    assert main([command, "--out", ""]) == 2
    assert "--out is empty; name a folder or file" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def _still(env):
    return lambda obs: np.zeros(1, dtype=np.float32)


def _lean(env):
    return lambda obs: np.full(1, 0.05, dtype=np.float32)


def test_another_factory_under_the_same_name_never_reuses_results(tmp_path):
    kwargs = {"episodes": 1, "workers": 1, "progress": False}
    env = ["wipcart/ObserverTest-v1"]
    first = harness.benchmark(env, [("mine", _still)], out_dir=tmp_path / "a", **kwargs)
    # Same process, same name, another factory: the policy cache must not hand back _still.
    second = harness.benchmark(env, [("mine", _lean)], out_dir=tmp_path / "b", **kwargs)
    energy = [
        s["envs"][env[0]]["controllers"]["mine"]["energy_n2m2s"]["mean"] for s in (first, second)
    ]
    # Zero torque spends nothing while it lives; both fall, and every lost step counts
    # full torque (30 N m), so _still's energy is exactly that of its lost steps.
    with open(tmp_path / "a" / "episodes.csv") as fh:
        lived = int(next(csv.DictReader(fh))["episode_steps"])
    assert energy[0] == pytest.approx((1200 - lived) * 0.01 * 30.0**2)
    assert energy[1] != energy[0]
    with pytest.raises(BenchmarkError, match="another version of \\['mine'\\]"):
        harness.benchmark(env, [("mine", _lean)], out_dir=tmp_path / "a", **kwargs)


def test_changed_source_never_reuses_results(tmp_path, monkeypatch):
    from wipcart.experiments.benchmark import specs

    kwargs = {"episodes": 1, "workers": 1, "progress": False, "out_dir": tmp_path}
    harness.benchmark(["wipcart/ObserverTest-v1"], ["lqr"], **kwargs)
    monkeypatch.setattr(specs, "source_digest", lambda: "edited")
    with pytest.raises(BenchmarkError, match="wipcart's source changed"):
        harness.benchmark(["wipcart/ObserverTest-v1"], ["lqr"], **kwargs)


def test_evaluate_prints_strict_json(capsys):
    assert main(["evaluate", "--env", "wipcart/ObserverTest-v1", "--controller", "lqr"]) == 0

    def refuse(constant):
        raise AssertionError(f"non-standard JSON constant {constant}")

    result = json.loads(capsys.readouterr().out, parse_constant=refuse)
    assert result["episodes"][0]["detection_latency_mean_s"] is None  # no detector: no latency


def test_evaluate_plays_the_benchmarks_episodes_with_its_env_args(tmp_path, capsys):
    # Episode i of `evaluate` is episode i of `benchmark` with the same seed, split and
    # --env-arg; --out keeps the JSON it prints; one summary line goes to stderr.
    common = [
        "--env",
        "wipcart/PullCart-v2",
        "--episodes",
        "2",
        "--env-arg",
        "action_delay_steps=3",
    ]
    out = tmp_path / "ev"
    assert main(["evaluate", "--controller", "lqr", *common, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert json.loads((out / "evaluate.json").read_text()) == result
    assert result["env_kwargs"] == {"action_delay_steps": 3}
    rms = [e["rms_tracking_error_m"] for e in result["episodes"]]
    assert captured.err.startswith(
        f"lqr on wipcart/PullCart-v2 (test split, 2 episodes): mean RMS {np.mean(rms):.3f} m, "
    )
    bench = tmp_path / "b"
    args = ["benchmark", "--controllers", "lqr", *common, "--workers", "1", "--no-progress"]
    assert main([*args, "--out", str(bench)]) == 0
    with open(bench / "episodes.csv", newline="") as fh:
        rows = sorted(csv.DictReader(fh), key=lambda r: int(r["episode"]))
    assert [float(r["rms_tracking_error_m"]) for r in rows] == rms


def test_snapshot_outside_the_episode_or_wider_than_gl_allows_is_refused(tmp_path, capsys):
    args = ["snapshot", "--env", "wipcart/PullCart-v1", "--out", str(tmp_path / "a.png")]
    assert main([*args, "--time", "30"]) == 2
    assert "--time must lie within the episode, 0 to 14 s" in capsys.readouterr().err
    assert main([*args, "--time", "-1"]) == 2
    assert not (tmp_path / "a.png").exists()
    new = ["snapshot", "--env", "wipcart/PullCart-v1", "--out", str(tmp_path / "new" / "a.png")]
    assert main([*new, "--time", "30"]) == 2 and not (tmp_path / "new").exists()
    text = tmp_path / "a.txt"
    assert main([*args[:-1], str(text)]) == 2  # refused before it renders
    assert "--out must end in .png, .jpg or .jpeg" in capsys.readouterr().err
    assert not text.exists()
    # Wider than any GL driver's framebuffer: MuJoCo's FatalError becomes one line, exit 2.
    assert main([*args, "--width", "100000"]) == 2
    err = capsys.readouterr().err
    assert "cannot render a 100000 x 360 frame" in err and "Traceback" not in err
    assert not (tmp_path / "a.png").exists()
    # The folders made for --out are removed when the render fails; one that held a file stays.
    deep = tmp_path / "made" / "here" / "a.png"
    assert main([*new[:-1], str(deep), "--width", "100000"]) == 2
    assert not (tmp_path / "made").exists()
    (tmp_path / "made").mkdir()
    (tmp_path / "made" / "keep.txt").write_text("mine")
    assert main([*new[:-1], str(deep), "--width", "100000"]) == 2
    assert sorted(p.name for p in (tmp_path / "made").iterdir()) == ["keep.txt"]


def test_a_frame_larger_than_the_models_offscreen_buffer_renders(tmp_path):
    env = gym.make("wipcart/PullCart-v1", render_mode="rgb_array", render_width=1600)
    env.reset(seed=0)
    assert env.render().shape == (360, 1600, 3)  # the model's buffer is 1280 x 720
    with pytest.raises(ValueError, match="render_height must be a whole number of pixels"):
        gym.make("wipcart/PullCart-v1", render_mode="rgb_array", render_height=0)


def test_a_row_written_before_a_parameter_existed_reads_back_with_its_default(tmp_path):
    """A benchmark folder extended after grip_slip_time_s was added: the old rows lack its
    column (written empty), which reads as the default they were run with."""
    from wipcart.evaluation.metrics import METRIC_COLUMNS
    from wipcart.experiments.benchmark.results import read_csv, write_csv

    old = {"controller": "a", "env_id": "e", "episode": 0, "seed": 1, "param_cart_mass_kg": 9.0}
    old.update(dict.fromkeys(METRIC_COLUMNS, 1))
    new = {**old, "controller": "b", "param_grip_slip_time_s": 0.03}
    path = tmp_path / "episodes.csv"
    write_csv(path, [old, new], ["a", "b"])
    rows = {r["controller"]: r for r in read_csv(path)}
    assert rows["a"]["param_grip_slip_time_s"] == 0.0
    assert rows["b"]["param_grip_slip_time_s"] == 0.03


def test_one_pass_builds_each_env_and_policy_once_and_keeps_its_traces(tmp_path, monkeypatch):
    """One worker builds each (env, controller)'s env and policy once, the input check
    included, and draws the example episodes from memory (no trace file is read back)."""
    monkeypatch.setattr(harness, "_CACHE", {})
    made, built = [], []
    real_make, real_build = gym.make, harness.build_policy
    monkeypatch.setattr(
        gym, "make", lambda env_id, **kw: made.append(env_id) or real_make(env_id, **kw)
    )
    monkeypatch.setattr(
        harness, "build_policy", lambda spec, env: built.append(spec) or real_build(spec, env)
    )

    def no_reading_back(*args, **kwargs):
        raise AssertionError("a trace of this run was read back from its file")

    monkeypatch.setattr(np, "load", no_reading_back)
    summary = harness.benchmark(
        ["wipcart/ObserverTest-v1"],
        ["lqr", "lqr_dob_ff"],
        episodes=3,
        out_dir=tmp_path,
        workers=1,
        progress=False,
    )
    assert made == ["wipcart/ObserverTest-v1"] * 2
    assert built == ["lqr", "lqr_dob_ff"]
    assert (tmp_path / "ObserverTest-v1_episode0.png").exists()
    assert sorted(p.name for p in (tmp_path / "traces").iterdir()) == [
        "ObserverTest-v1__lqr.npz",
        "ObserverTest-v1__lqr_dob_ff.npz",
    ]
    # What is returned is what was written, and nothing was added to it after.
    assert (tmp_path / "summary.md").read_text() == summary.pop("markdown")
    assert summary.pop("figures")
    assert json.loads((tmp_path / "summary.json").read_text()) == json.loads(json_text(summary))


def test_a_resumed_run_draws_the_earlier_runs_traces_from_their_files(tmp_path):
    """Nothing left to run: the example-episode figure comes from the saved traces and is the
    first run's, byte for byte."""
    kwargs = {"episodes": 2, "out_dir": tmp_path, "workers": 1, "progress": False}
    harness.benchmark(["wipcart/ObserverTest-v1"], ["lqr", "lqr_dob_ff"], **kwargs)
    first = (tmp_path / "ObserverTest-v1_episode0.png").read_bytes()
    (tmp_path / "ObserverTest-v1_episode0.png").unlink()
    harness.benchmark(["wipcart/ObserverTest-v1"], ["lqr", "lqr_dob_ff"], **kwargs)
    assert (tmp_path / "ObserverTest-v1_episode0.png").read_bytes() == first
