"""Shipped policies: they load, act, and are the median seeds of their sweeps."""

from __future__ import annotations

import json

import pytest

from wipcart.agents.policies import PolicyLoadError, read_manifest
from wipcart.cli import main


def test_the_shipped_residual_loads_and_acts(tmp_path):
    from wipcart.agents.policies import pretrained_path

    path = pretrained_path("wipcart/PushCartRamp-v1", "residual_handforce_pretrained")
    _, manifest = read_manifest(path)
    assert manifest["complete"] and manifest["base"] == "lqr_dob_ff_handforce"
    out = tmp_path / "bench"
    # Two workers: the forked processes run torch too (one thread each, see LearnedPolicy).
    args = [
        "benchmark",
        "--env",
        "wipcart/PushCartRamp-v1",
        "--controllers",
        "residual_handforce_pretrained",
        "--episodes",
        "2",
        "--out",
        str(out),
        "--workers",
        "2",
        "--no-progress",
    ]
    assert main(args) == 0
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 3 and all(r.startswith("residual_handforce_pretrained,") for r in rows[1:])


@pytest.mark.parametrize("scenario", ["PushCartRamp", "PullCart", "PushCartBump"])
def test_the_sweeps_shipped_policies_are_the_median_seeds_on_their_bases(scenario):

    from wipcart.agents.policies import PRETRAINED, pretrained_path, read_manifest

    env_id = f"wipcart/{scenario}-v1"
    bases = {"residual": "lqr_dob_ff", "residual_tuned": "lqr_dob_ff_tuned", "pure_rl": "none"}
    for name, base in bases.items():
        path = pretrained_path(env_id, f"{name}_pretrained")
        assert PRETRAINED[f"{name}_pretrained"] == name
        _, manifest = read_manifest(path)
        shipped = json.loads((path.parent / "shipped.json").read_text())
        assert manifest["complete"] and manifest["env_id"] == env_id
        assert manifest["base"] == base and manifest["seed"] == shipped["seed"]
        ranked = sorted(shipped["seeds"], key=lambda s: (s["score_m"], s["seed"]))
        assert ranked[(len(ranked) - 1) // 2]["seed"] == shipped["seed"]  # the median seed


def test_a_scenario_without_a_shipped_policy_says_which_are_shipped():
    from wipcart.agents.policies import pretrained_path

    shipped = r"shipped: \[.*'PushCartBump/residual_tuned'"
    with pytest.raises(PolicyLoadError, match=rf"shipped for wipcart/RampTraverse-v1; {shipped}"):
        pretrained_path("wipcart/RampTraverse-v1", "residual_pretrained")
