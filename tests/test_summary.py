"""The benchmark summary's paired failure comparison, on hand-made episode rows."""

from __future__ import annotations

from wipcart.experiments.benchmark.summary import (
    SUMMARY_METRICS,
    benchmark_summary,
    summary_markdown,
)

ENV = "wipcart/PushCartBump-v1"


def _rows(name: str, failed: list[int]) -> list[dict[str, object]]:
    return [
        {
            "controller": name,
            "env_id": ENV,
            "episode": i,
            **dict.fromkeys(SUMMARY_METRICS, 0.1 * (i + 1)),
            "failed": f,
        }
        for i, f in enumerate(failed)
    ]


def _markdown(rows: list[dict[str, object]], names: list[str]) -> tuple[dict, str]:
    summary = benchmark_summary(rows, names, [ENV])
    summary["settings"] = {"episodes": 6, "split": "test", "seed": 0}
    return summary, summary_markdown(summary)


def test_failures_are_paired_episode_by_episode():
    ref = [1, 0, 0, 0, 1, 0]
    worse = [1, 1, 1, 1, 0, 1]  # episodes 1, 2, 3, 5 only here; episode 4 only in the reference
    same = list(ref)
    rows = _rows("lqr_dob_ff", ref) + _rows("worse", worse) + _rows("same", same)
    summary, md = _markdown(rows, ["lqr_dob_ff", "worse", "same"])
    failed = summary["envs"][ENV]["comparisons"]["worse"]["failed"]
    # Binomial(5, 1/2): p = 2 (C(5,0) + C(5,1)) / 32 = 0.375.
    assert failed == {"only_candidate": 4, "only_baseline": 1, "both": 1, "p_value": 0.375}
    # Only controllers whose failures differ from the reference's are listed.
    assert "`worse` 4 / 1 (p = 0.38)." in md
    assert "`same`" not in md.split("Failures paired")[1].split("Safety against")[0]
    # The safety verdict: the same failures and events are non-inferior, but 6 episodes
    # cannot decide it.
    assert "`same` Δ events/ep +0.000 (upper +0.000), failures 2 vs 2" in md
    assert "non-inferior (indicative: 6 < 1000 episodes)" in md


def test_no_failure_line_when_every_controller_fails_on_the_same_episodes():
    rows = _rows("lqr_dob_ff", [0, 1, 0, 0, 0, 0]) + _rows("other", [0, 1, 0, 0, 0, 0])
    _, md = _markdown(rows, ["lqr_dob_ff", "other"])
    assert "| `other` |" in md
    assert "Failures paired" not in md


def test_comparisons_pair_the_same_episodes_and_skip_a_controller_without_rows():
    ref = _rows("lqr_dob_ff", [0, 0, 0, 0])
    shifted = _rows("shifted", [0, 0, 0, 0, 0])
    del shifted[3]  # episodes 0, 1, 2, 4: as many as the reference's, not the same ones
    summary, md = _markdown(ref + shifted, ["lqr_dob_ff", "shifted", "absent"])
    env = summary["envs"][ENV]
    assert "shifted" not in env["comparisons"]  # positions 0-3 would pair episode 4 with 3
    assert "absent" not in env["controllers"] and "| `shifted` |" in md
