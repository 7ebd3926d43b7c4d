"""``wipcart throughput``: what it reports and the input it refuses (rates are measured, never
asserted: speed is the benchmark command's job, not a test's)."""

from __future__ import annotations

import json

import pytest

from wipcart.cli import main
from wipcart.experiments.throughput import bench


def test_report_pairs_each_rate_with_its_bare_loop_and_the_reference():
    report = bench.run(steps=200, env_ids=(bench.PAIRED_ID,), repeats=1)
    row = report["envs"][bench.PAIRED_ID]
    # One repeat: the ratio is exactly the two rates' quotient (up to the rounding).
    assert row["ratio_env_to_bare"] == pytest.approx(
        row["env_steps_per_s"] / row["bare_mj_step_loops_per_s"], abs=2e-3
    )
    assert row["ratio_range"][0] == row["ratio_range"][1] == row["ratio_env_to_bare"]
    assert row["substeps_per_env_step"] * row["physics_timestep_s"] == pytest.approx(0.01)
    ref = report["reference"]
    rate = ref[f"{bench.REFERENCE_ID}_steps_per_s"]
    assert ref[f"{bench.REFERENCE_ID}_range"] == [rate, rate]
    paired = ref[f"PushCartRamp-v1_to_{bench.REFERENCE_ID}"]
    assert paired == pytest.approx(row["env_steps_per_s"] / rate, abs=2e-3)
    cost = report["baseline_controllers_on_RampTraverse-v1"]["lqr_dob_ff"]
    assert cost["controller_to_env_ratio"] == pytest.approx(
        cost["controller_us_per_step"] / cost["env_us_per_step"], abs=2e-3
    )


def test_the_bare_loop_replays_the_env_episodes_bit_for_bit_pulses_and_resets_included():
    # 1700 steps of PushCartBump (1600 per episode): past the first episode's end (a reset,
    # a new cart) and, with seed 1, through bumps on the robot (pulse actuators) and on the
    # cart (an applied force).
    _, env, episodes = bench.env_rate("wipcart/PushCartBump-v1", 1700, seed=1, record=True)
    env.close()
    assert len(episodes) >= 2
    assert episodes[0].model.body_mass.tolist() != episodes[1].model.body_mass.tolist()
    pulses = [(c[1:], f) for e in episodes for c, f in e.inputs]
    assert any(any(c) for c, _ in pulses) and any(any(f) for _, f in pulses)
    assert all(bench.replay(e)[1] for e in episodes)
    # The check can fail: without one step's cart push the replay ends elsewhere, and so
    # does a replay from a start one nanoradian off in pitch.
    episode = next(e for e in episodes if any(any(f) for _, f in e.inputs))
    k = next(i for i, (_, f) in enumerate(episode.inputs) if any(f))
    controls, forces = episode.inputs[k]
    episode.inputs[k] = (controls, [0.0] * len(forces))
    assert bench.replay(episode)[1] is False
    episode.inputs[k] = (controls, forces)
    assert bench.replay(episode)[1] is True
    episode.state[1 + env.unwrapped.physics.pitch_qposadr] += 1e-9  # state: time, qpos, ...
    assert bench.replay(episode)[1] is False


def test_the_loops_alternate_every_episode_on_the_recorded_episodes(monkeypatch):
    env_id, steps = "wipcart/PushCartBump-v1", 1700  # two episodes, the second cut short
    _, recorder, episodes = bench.env_rate(env_id, steps, record=True)
    recorder.close()
    ended = []
    bench.env_rate(env_id, steps, between=ended.append)[1].close()
    assert ended == list(range(len(episodes) - 1)) and len(episodes) == 2
    replayed, reference_steps = [], []
    monkeypatch.setattr(bench, "replay", lambda e: replayed.append(e) or (0.5, True))
    _, bare, reference, identical, env = bench.alternating_rates(
        env_id, steps, episodes, lambda n: reference_steps.append(n) or 0.25
    )
    env.close()
    assert [id(e) for e in replayed] == [id(e) for e in episodes]
    assert reference_steps == [len(e.inputs) for e in episodes] and sum(reference_steps) == steps
    # The rates are the replays' and the reference's own seconds, not the env's.
    assert (bare, reference, identical) == (steps / 1.0, steps / 0.5, True)


def test_a_replay_that_leaves_the_env_episodes_is_refused(monkeypatch):
    monkeypatch.setattr(bench, "replay", lambda episode: (1e-3, False))
    with pytest.raises(RuntimeError, match="replay of wipcart/ObserverTest-v1 left the env"):
        bench.run(steps=100, env_ids=("wipcart/ObserverTest-v1",), repeats=1)


def test_reference_is_measured_without_the_paired_env(monkeypatch):
    calls = []
    monkeypatch.setattr(bench, "reference_rate", lambda steps: calls.append(steps) or 1000.0)
    report = bench.run(steps=100, env_ids=("wipcart/ObserverTest-v1",), repeats=2)
    assert calls == [100, 100]
    assert report["reference"] == {
        f"{bench.REFERENCE_ID}_steps_per_s": 1000.0,
        f"{bench.REFERENCE_ID}_range": [1000.0, 1000.0],
    }


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--steps", "50"], "--steps must be >= 100"), (["--repeats", "0"], "--repeats must be >= 1")],
)
def test_bad_input_exits_2(capsys, args, message):
    assert main(["throughput", *args]) == 2
    captured = capsys.readouterr()
    assert message in captured.err
    with pytest.raises(json.JSONDecodeError):
        json.loads(captured.out or "-")  # nothing measured, nothing printed


def test_bench_is_the_old_name_of_throughput_and_says_so(capsys):
    assert main(["bench", "--steps", "50"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wipcart bench is deprecated: use `wipcart throughput`\n")
    assert "--steps must be >= 100" in err  # the same command under its old name


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--figure", "x.png"], "--figure draws the batched comparison: give --num-envs N too"),
        (["--num-envs", "2", "--figure", "x.svg"], "--figure writes a PNG; name it NAME.png"),
    ],
)
def test_a_figure_without_its_comparison_or_not_a_png_exits_2(
    capsys, monkeypatch, tmp_path, args, message
):
    monkeypatch.chdir(tmp_path)
    assert main(["throughput", "--steps", "100", *args]) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_the_throughput_figure_draws_every_loops_measured_rate(monkeypatch, tmp_path):
    from wipcart.experiments.throughput import vector

    report = vector.run(env_ids=("wipcart/PushCartBump-v2",), num_envs=2, steps=40, rounds=2)
    assert len(report["machine"]["load_average_1min"]) == 2
    drawn = []
    monkeypatch.setattr(vector, "save_figure", lambda fig, path: drawn.append(fig) or path.name)
    assert vector.figure(report, tmp_path / "vector.png") == "vector.png"
    rates = report["envs"]["wipcart/PushCartBump-v2"]["world_steps_per_s"]
    bars = [p.get_width() for p in drawn[0].axes[0].patches]
    assert bars == [rates[k] for k in vector._LABELS if k in rates]
    assert len(bars) >= len(vector.LOOPS)
