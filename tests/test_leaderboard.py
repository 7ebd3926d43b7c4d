"""``wipcart leaderboard``: its numbers against values worked out by hand on a fixed table."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from wipcart.core.errors import UsageError
from wipcart.experiments.stats import seeds as agg
from wipcart.experiments.sweeps.leaderboard import leaderboard_markdown, write_leaderboard

A, B = "wipcart/PullCart-v1", "wipcart/PushCartRamp-v1"
CFG = {
    "name": "hand",
    "envs": [A, B],
    "seeds": [0, 1],
    "episodes": 4,
    "splits": ["test"],
    "benchmark_seed": 0,
    "classical": ["lqr_dob_ff", "lqr"],
    "methods": [{"name": "m", "algo": "ppo", "base": "lqr_dob_ff", "set": []}],
}
# (env, controller, seed) -> per episode (rms m, failed, safety events, energy N^2 m^2 s)
TABLE = {
    (A, "lqr_dob_ff", None): [(1, 0, 0, 10), (2, 0, 1, 10), (3, 0, 0, 10), (4, 0, 0, 10)],
    (A, "m", 0): [(0.5, 0, 0, 12), (1, 0, 0, 12), (1.5, 0, 0, 12), (2, 0, 0, 12)],
    (A, "m", 1): [(1, 0, 0, 14), (2, 0, 0, 14), (3, 0, 1, 14), (8, 1, 2, 14)],
    (A, "lqr", None): [(2, 0, 0, 9), (2, 0, 0, 9), (2, 0, 0, 9), (2, 0, 0, 9)],
    (B, "lqr_dob_ff", None): [(2, 0, 0, 5)] * 4,
    (B, "m", 0): [(1, 0, 0, 5)] * 4,
    (B, "m", 1): [(2, 0, 0, 5)] * 4,
}
FAILED = "PushCartRamp-v1__lqr"  # B x lqr failed: left out, reported


def _job_id(env: str, ctrl: str, seed: int | None) -> str:
    tag = env.split("/")[1]
    return f"{tag}__{ctrl}" if seed is None else f"{tag}__{ctrl}__seed{seed}"


def _write_sweep(root: Path) -> Path:
    (root / "sweep.json").write_text(json.dumps({"config": CFG}))
    for (env, ctrl, seed), episodes in TABLE.items():
        job = root / "jobs" / _job_id(env, ctrl, seed)
        (job / "bench" / "test").mkdir(parents=True)
        with open(job / "bench" / "test" / "episodes.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["controller", "env_id", "episode", "seed", "rms_tracking_error_m",
                        "failed", "safety_events", "collisions_missed", "false_alarms",
                        "energy_n2m2s"])  # fmt: skip
            # Rows out of order: the leaderboard pairs by episode index, not by position.
            # Every safety event here is a missed bump; there are no false alarms.
            for i in (3, 1, 0, 2):
                rms, failed, events, energy = episodes[i]
                w.writerow([ctrl, env, i, 100 + i, rms, failed, events, events, 0, energy])
        done = {"status": "ok", "episodes": {"test": "bench/test/episodes.csv"}}
        (job / "done.json").write_text(json.dumps(done))
    (root / "jobs" / FAILED).mkdir()
    (root / "jobs" / FAILED / "done.json").write_text(json.dumps({"status": "failed"}))
    return root


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    root = _write_sweep(tmp_path_factory.mktemp("sweep"))
    return root, write_leaderboard(root)


def _matrix(env: str, ctrl: str, col: int) -> np.ndarray:
    seeds = [s for (e, c, s) in TABLE if (e, c) == (env, ctrl)]
    return np.array([[ep[col] for ep in TABLE[(env, ctrl, s)]] for s in seeds], dtype=float)


def test_per_controller_statistics_match_the_hand_values(board):
    _, b = board
    m = b["splits"]["test"]["scenarios"][A]["m"]
    assert (m["seeds"], m["training_seeds"], m["episodes"]) == (2, [0, 1], 4)
    assert m["mean_rms_m"] == pytest.approx(19 / 8)
    assert m["iqm_rms_m"] == pytest.approx(1.625)  # middle four of 0.5 1 1 1.5 2 2 3 8
    assert m["seed_mean_rms_m"] == pytest.approx({"0": 1.25, "1": 3.5})
    assert m["failure_rate"] == pytest.approx(1 / 8)
    assert m["cvar90_rms_m"] == pytest.approx(8.0)  # worst decile of 8 episodes: the worst
    assert m["safety_events_per_episode"] == pytest.approx(3 / 8)
    assert m["missed_bumps_per_episode"] == pytest.approx(3 / 8)
    assert m["false_alarms_per_episode"] == 0.0
    assert m["energy_n2m2s"] == pytest.approx(13.0)
    ref = b["splits"]["test"]["scenarios"][A]["lqr_dob_ff"]
    assert (ref["seeds"], ref["training_seeds"], ref["seed_mean_rms_m"]) == (1, [], {"-": 2.5})
    assert "vs_reference" not in ref and ref["normalized_score_mean"] == 1.0
    # Intervals are aggregate.py's two-way bootstrap with the leaderboard's settings.
    s = agg.summarize_matrix(_matrix(A, "m", 0), n_resamples=2000, seed=0)
    assert m["mean_rms_ci_m"] == pytest.approx([s["mean_ci_low"], s["mean_ci_high"]])
    assert m["iqm_rms_ci_m"] == pytest.approx([s["iqm_ci_low"], s["iqm_ci_high"]])
    assert m["mean_rms_ci_m"][0] < m["mean_rms_m"] < m["mean_rms_ci_m"][1]
    const = b["splits"]["test"]["scenarios"][B]["lqr_dob_ff"]
    assert const["mean_rms_ci_m"] == [2.0, 2.0]  # a constant sample has a zero-width interval


def test_the_paired_comparison_with_the_reference_matches_the_hand_values(board):
    _, b = board
    vs = b["splits"]["test"]["scenarios"][A]["m"]["vs_reference"]
    # Per seed 1 - mean RMS / reference's: 1 - 1.25 / 2.5 and 1 - 3.5 / 2.5.
    assert vs["relative_improvement_per_seed"] == pytest.approx({"0": 0.5, "1": -0.4})
    assert vs["relative_improvement"] == pytest.approx(0.05)
    # The two-way interval of aggregate.py, with the episodes' spread: wider than the
    # seeds' own range here, as seed 1's last episode weighs on every draw holding it.
    # The upper end is both seeds' draws at seed 0's gain (no episode draw moves it: seed 0
    # is half the reference on every episode); the lower end was read off this table.
    assert vs["relative_improvement_ci"] == pytest.approx([-8 / 11, 0.5])
    # On B each seed scores a constant fraction of the reference on every episode (1 / 2,
    # 2 / 2): drawing episodes changes nothing, drawing two seeds gives both-equal draws
    # with probability 1/4 each, above 2.5 %: the interval is the seeds' range.
    vs_b = b["splits"]["test"]["scenarios"][B]["m"]["vs_reference"]
    assert vs_b["relative_improvement_per_seed"] == pytest.approx({"0": 0.5, "1": 0.0})
    assert vs_b["relative_improvement_ci"] == pytest.approx([0.0, 0.5])
    assert vs["energy_ratio"] == pytest.approx(1.3)
    # Seed 0 wins 4 of 4; seed 1 ties 3 (1/2 each) and loses 1: 5.5 of 8.
    assert vs["p_better"] == pytest.approx(5.5 / 8)
    lqr = b["splits"]["test"]["scenarios"][A]["lqr"]["vs_reference"]
    assert lqr["relative_improvement"] == pytest.approx(0.2)
    # One row: the episodes' spread alone (lqr scores 2 where the reference's vary).
    low, high = lqr["relative_improvement_ci"]
    assert low < 0.2 < high
    assert lqr["p_better"] == pytest.approx(2.5 / 4)
    assert lqr["energy_ratio"] == pytest.approx(0.9)


def test_a_learned_method_is_also_paired_with_its_own_base(tmp_path):
    root = _write_sweep(tmp_path)
    cfg = {**CFG, "methods": [{**CFG["methods"][0], "base": "lqr"}]}
    (root / "sweep.json").write_text(json.dumps({"config": cfg}))
    run = root / "jobs" / _job_id(A, "m", 0) / "train" / "m"
    run.mkdir(parents=True)
    (run / "eval.csv").write_text("timesteps,rms_tracking_error_m\n0,2.0\n100,1.0\n")
    written = write_leaderboard(root)
    assert "learning_curves.png" in written["figures"]  # from the one run with a curve
    scen = written["splits"]["test"]["scenarios"]
    vs = scen[A]["m"]["vs_base"]
    # lqr scores 2 on every episode of A: 1 - 1.25 / 2 and 1 - 3.5 / 2 per seed.
    assert vs["base"] == "lqr"
    assert vs["relative_improvement_per_seed"] == pytest.approx({"0": 0.375, "1": -0.75})
    assert vs["relative_improvement"] == pytest.approx(-0.1875)
    assert vs["energy_ratio"] == pytest.approx(13 / 9)
    assert vs["p_better"] == pytest.approx((3.5 + 1.5) / 8)  # seed 0: 3 wins, 1 tie
    assert "vs_base" not in scen[B]["m"]  # lqr failed on B: nothing to pair with
    assert scen[A]["m"]["vs_reference"]["relative_improvement"] == pytest.approx(0.05)
    text = (root / "leaderboard" / "leaderboard.md").read_text()
    assert "| m | `lqr` | -18.8 %" in text


def test_normalised_scores_and_their_aggregate_match_the_hand_values(board):
    _, b = board
    a, bb = (b["splits"]["test"]["scenarios"][e]["m"] for e in (A, B))
    # A: seed 0 halves every episode, seed 1 scores 1 1 1 2; B: 0.5 and 1 throughout.
    assert (a["normalized_score_mean"], a["normalized_score_iqm"]) == pytest.approx((0.875, 0.75))
    assert (bb["normalized_score_mean"], bb["normalized_score_iqm"]) == pytest.approx((0.75, 0.75))
    agg_m = b["splits"]["test"]["aggregate"]["m"]
    assert agg_m["scenarios"] == [A, B]
    assert agg_m["normalized_mean"] == pytest.approx((0.875 + 0.75) / 2)
    assert agg_m["normalized_iqm"] == pytest.approx(0.75)  # 8 x 0.5, 7 x 1, one 2 pooled
    scores = {e: _matrix(e, "m", 0) / _matrix(e, "lqr_dob_ff", 0) for e in (A, B)}
    ci = agg.stratified_bootstrap_ci(scores, agg.aggregate_iqm, n_resamples=2000, seed=0)
    assert agg_m["normalized_iqm_ci"] == pytest.approx(list(ci))
    assert b["splits"]["test"]["aggregate"]["lqr_dob_ff"]["normalized_iqm_ci"] == [1.0, 1.0]
    assert b["splits"]["test"]["aggregate"]["lqr"]["scenarios"] == [A]  # failed on B
    # Beside the IQM, which a quarter of failures would not move: m's failure rate (1 in
    # 8 episodes on A, none on B) and safety events (3 in 8 on A), means over scenarios.
    text = (board[0] / "leaderboard" / "leaderboard.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| m | 2 | 0.750"))
    assert row.endswith("| 0.062 | 0.19 |"), row


def test_the_leaderboard_reports_jobs_writes_its_files_and_is_reproducible(board):
    root, b = board
    assert b["jobs"]["failed"] == [FAILED] and b["jobs"]["not_finished"] == []
    assert len(b["jobs"]["finished"]) == len(TABLE)
    assert "lqr" not in b["splits"]["test"]["scenarios"][B]
    out = root / "leaderboard"
    assert json.loads((out / "leaderboard.json").read_text()) == b
    md = (out / "leaderboard.md").read_text()
    assert f"`wipcart leaderboard {root}`" in md
    assert "| m | 2 | 2.375 [" in md and "+5.0 % [-72.7, +50.0]" in md and FAILED in md
    assert "(a row's seeds: those finished)" in md  # a job failed: not every seed is in
    for name in ("intervals_test.png", "profiles_test.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
        assert f"]({name})" in md
    assert write_leaderboard(root) == b  # the same files give the same numbers


def test_a_directory_without_a_finished_sweep_is_refused(tmp_path):
    with pytest.raises(UsageError, match=r"no sweep\.json"):
        write_leaderboard(tmp_path)
    (tmp_path / "sweep.json").write_text(json.dumps({"config": CFG}))
    old = tmp_path / "leaderboard"
    old.mkdir()
    for name in ("leaderboard.md", "leaderboard.json", "intervals_test.png"):
        (old / name).write_text("an earlier build, of jobs no longer there")
    with pytest.raises(UsageError, match=r"no job of .* has finished yet"):
        write_leaderboard(tmp_path)
    assert list(old.iterdir()) == []


def test_a_rebuild_leaves_no_figure_it_did_not_draw(tmp_path):
    root = _write_sweep(tmp_path)
    stale = root / "leaderboard" / "learning_curves.png"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"a figure of an earlier build")  # no run of this sweep has a curve
    written = write_leaderboard(root)
    assert not stale.exists()
    assert sorted(p.name for p in stale.parent.glob("*.png")) == sorted(written["figures"])


# A committed leaderboard whose ood split has failed episodes (docs/experiments/index.md).
FEEDFORWARD_BOARD = (
    Path(__file__).parents[1] / "docs/experiments/sweeps/pullcart_feedforward/leaderboard.json"
)


def test_the_cross_scenario_table_ranks_by_the_mean_which_a_failure_cannot_hide_from():
    # The committed learned feedforward on PullCart's ood split: 12 % of its episodes failed,
    # which the IQM trims away (best IQM of the three) and the mean does not (the worst).
    board = json.loads(FEEDFORWARD_BOARD.read_text())
    aggregate = board["splits"]["ood"]["aggregate"]
    by_iqm = sorted(aggregate, key=lambda name: aggregate[name]["normalized_iqm"])
    by_mean = sorted(aggregate, key=lambda name: aggregate[name]["normalized_mean"])
    assert by_iqm[0] == by_mean[-1] == "residual_tuned_ff"
    ood = leaderboard_markdown(board).split("## Split `ood`")[1]
    table = ood.split("### Across scenarios")[1].split("## Figures")[0]
    rows = [line.split(" | ")[0].lstrip("| ") for line in table.splitlines()[6:] if line]
    assert rows == by_mean


def test_a_learned_row_missing_a_failed_seed_says_how_many_it_has():
    board = json.loads(FEEDFORWARD_BOARD.read_text())
    assert "| residual_tuned_ff | 5 |" in leaderboard_markdown(board)
    row = board["splits"]["test"]["scenarios"]["wipcart/PullCart-v1"]["residual_tuned_ff"]
    row["seeds"], row["training_seeds"] = 4, row["training_seeds"][1:]
    row["seed_mean_rms_m"].pop("0")
    assert "| residual_tuned_ff | 4 of 5 |" in leaderboard_markdown(board)


def test_the_stress_benchmark_gives_each_test_row_its_failure_rate(tmp_path):
    # Stress episodes for A's reference (1 of 4 failed) and m (seed 0: 0 of 4, seed 1: 3 of 4):
    # pooled over seeds x episodes, 3 / 8. Rows without stress episodes get no rate.
    root = _write_sweep(tmp_path)
    cfg = {**CFG, "stress": {"sensor_noise_scale": 2, "action_delay_steps": 3}}
    (root / "sweep.json").write_text(json.dumps({"config": cfg}))
    failed = {
        (A, "lqr_dob_ff", None): [0, 1, 0, 0],
        (A, "m", 0): [0] * 4,
        (A, "m", 1): [1, 1, 0, 1],
    }
    for (env, ctrl, seed), flags in failed.items():
        job = root / "jobs" / _job_id(env, ctrl, seed)
        (job / "bench" / "stress").mkdir()
        with open(job / "bench" / "stress" / "episodes.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["controller", "env_id", "episode", "seed", "rms_tracking_error_m",
                        "failed", "safety_events", "collisions_missed", "false_alarms",
                        "energy_n2m2s"])  # fmt: skip
            for i, f in enumerate(flags):
                w.writerow([ctrl, env, i, 100 + i, 9.0, f, 0, 0, 0, 1.0])
        done = json.loads((job / "done.json").read_text())
        done["episodes"]["stress"] = "bench/stress/episodes.csv"
        (job / "done.json").write_text(json.dumps(done))
    b = write_leaderboard(root)
    rows = b["splits"]["test"]["scenarios"]
    assert rows[A]["lqr_dob_ff"]["stress_failure_rate"] == 0.25
    assert rows[A]["m"]["stress_failure_rate"] == 0.375
    assert "stress_failure_rate" not in rows[A]["lqr"] and "stress_failure_rate" not in rows[B]["m"]
    assert rows[A]["m"]["failure_rate"] == 0.125  # the test split's own, unchanged
    md = (root / "leaderboard" / "leaderboard.md").read_text()
    a_table = md.split(f"### {A}")[1].split("###")[0]
    assert "| failure rate under noise x2, delay 3 periods |" in a_table
    table = a_table.split("\n\n")[1].splitlines()
    assert {line.count("|") for line in table} == {12}  # one more column on every line
    last = {line.split(" | ")[0]: line.split(" | ")[-1] for line in table[2:]}
    assert last == {"| lqr": "n/a |", "| m": "0.375 |", "| lqr_dob_ff": "0.250 |"}
    assert "failure rate under" not in md.split(f"### {B}")[1]
