"""``wipcart ship``: the shipped policy is the median training seed by a train-split score."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from wipcart.cli import main
from wipcart.core.errors import UsageError
from wipcart.experiments.sweeps import shipping

A, B = "wipcart/PullCart-v1", "wipcart/PushCartRamp-v1"
CFG = {
    "name": "hand",
    "envs": [A, B],
    "seeds": [0, 1, 2, 3, 4],
    "episodes": 4,
    "splits": ["test"],
    "benchmark_seed": 0,
    "classical": ["lqr_dob_ff"],
    "methods": [{"name": "res", "algo": "ars", "base": "lqr_dob_ff", "set": []}],
}
# Learning-curve scores of the kept policies (m) per env and seed; B's seed 4 failed.
SCORES = {A: [0.30, 0.10, 0.50, 0.20, 0.40], B: [0.7, 0.7, 0.1, 0.9]}


def _sweep(root: Path) -> Path:
    root.mkdir()
    (root / "sweep.json").write_text(json.dumps({"config": CFG}))
    for env, scores in SCORES.items():
        for seed in CFG["seeds"]:
            job = root / "jobs" / f"{env.split('/')[1]}__res__seed{seed}"
            run = job / "train" / "res"
            run.mkdir(parents=True)
            if seed >= len(scores):
                (job / "done.json").write_text(json.dumps({"status": "failed"}))
                continue
            manifest = {
                "selected": {"rms_tracking_error_m": scores[seed]},
                "final_eval": {"rms_tracking_error_m": 9.0},  # the kept policy's score wins
            }
            (run / "manifest.json").write_text(json.dumps(manifest))
            (run / "model.zip").write_bytes(f"model {env} {seed}".encode())
            (job / "done.json").write_text(json.dumps({"status": "ok"}))
    return root


def test_the_median_seed_is_shipped_with_its_record(tmp_path):
    root = _sweep(tmp_path / "sweep")
    dest = tmp_path / "pretrained"
    records = {r["env_id"]: r for r in shipping.ship(root, "res", "residual", dest=dest)}
    # A: scores sorted 0.10 (1), 0.20 (3), 0.30 (0), 0.40 (4), 0.50 (2): the median is seed 0.
    assert records[A]["seed"] == 0
    # B: four finished seeds, 0.1 (2), 0.7 (0), 0.7 (1), 0.9 (3): the lower median, the tie
    # broken by the smaller seed, is seed 0.
    assert records[B]["seed"] == 0 and len(records[B]["seeds"]) == 4
    model = dest / "PullCart" / "residual" / "model.zip"
    assert model.read_bytes() == f"model {A} 0".encode()
    shipped = json.loads((dest / "PushCartRamp" / "residual" / "shipped.json").read_text())
    assert shipped["rule"] == shipping.RULE and shipped["seed"] == 0


def test_bad_ship_requests_say_what_to_pass(tmp_path, capsys):
    root = _sweep(tmp_path / "sweep")
    with pytest.raises(UsageError, match="unknown method of this sweep 'nope'"):
        shipping.ship(root, "nope", "residual", dest=tmp_path)
    with pytest.raises(UsageError, match="unknown pretrained directory 'best'"):
        shipping.ship(root, "res", "best", dest=tmp_path)
    assert main(["ship", str(tmp_path), "--method", "res", "--name", "residual"]) == 2
    assert "holds no sweep" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "why"),
    [("{not json", "JSONDecodeError"), ("[1]", "holds list"), ('{"config": 3}', "not a mapping")],
)
def test_a_damaged_sweep_json_is_one_line_exit_2_for_ship_leaderboard_and_sweep(
    tmp_path, capsys, text, why
):
    root = _sweep(tmp_path / "sweep")
    (root / "sweep.json").write_text(text)
    assert main(["ship", str(root), "--method", "res", "--name", "residual"]) == 2
    err = capsys.readouterr().err
    assert "sweep.json is damaged" in err and why in err and "Traceback" not in err
    assert main(["leaderboard", str(root)]) == 2
    assert "sweep.json is damaged" in capsys.readouterr().err
    config = tmp_path / "grid.yaml"  # a valid grid, resumed into the damaged folder
    config.write_text(json.dumps({k: v for k, v in CFG.items() if k not in ("methods", "seeds")}))
    assert main(["sweep", str(config), "--out", str(root), "--num-cpus", "1"]) == 2
    assert "sweep.json is damaged" in capsys.readouterr().err


def test_a_damaged_manifest_of_a_finished_seed_says_how_to_retrain_it(tmp_path):
    root = _sweep(tmp_path / "sweep")
    job = root / "jobs" / "PullCart-v1__res__seed2"
    # A job whose done.json exists is never run again: the fix deletes the job's folder.
    fix = f"; delete {job} and run the sweep again to retrain that job"
    (job / "train" / "res" / "manifest.json").write_text("{")
    with pytest.raises(UsageError, match=r"seed2/train/res/manifest.json is damaged .*") as err:
        shipping.ship(root, "res", "residual", dest=tmp_path / "pretrained")
    assert str(err.value).endswith(fix)
    (job / "train" / "res" / "manifest.json").write_text('{"selected": {}}')
    with pytest.raises(UsageError, match=r"manifest.json has no score \(KeyError\('final_eval"):
        shipping.ship(root, "res", "residual", dest=tmp_path / "pretrained")


def test_ship_refuses_an_unfinished_sweep_too_few_seeds_and_a_run_without_its_model(tmp_path):
    root = _sweep(tmp_path / "sweep")
    dest = tmp_path / "pretrained"
    shipped = dest / "PullCart" / "residual"
    shipped.mkdir(parents=True)
    (shipped / "vecnormalize.pkl").write_bytes(b"an older policy's statistics")
    job = root / "jobs" / "PullCart-v1__res__seed0"
    (job / "train" / "res" / "model.zip").unlink()  # seed 0 is A's median
    with pytest.raises(UsageError, match=r"lacks \['model.zip'\]; delete .*seed0 and run the"):
        shipping.ship(root, "res", "residual", dest=dest)
    assert not (shipped / "model.zip").exists()  # nothing shipped from a refused sweep
    (job / "train" / "res" / "model.zip").write_bytes(f"model {A} 0".encode())
    shipping.ship(root, "res", "residual", dest=dest)
    assert sorted(p.name for p in shipped.iterdir()) == [
        "manifest.json",
        "model.zip",
        "shipped.json",
    ]
    for seed in (1, 2):  # B keeps seeds 0 and 3: the lower median of two is the best
        (root / "jobs" / f"PushCartRamp-v1__res__seed{seed}" / "done.json").write_text(
            json.dumps({"status": "failed"})
        )
    with pytest.raises(UsageError, match=r"2 finished seed.* at least 3"):
        shipping.ship(root, "res", "residual", dest=dest)
    for seed in (0, 3):  # none of B's seeds succeeded: B is not left out silently
        (root / "jobs" / f"PushCartRamp-v1__res__seed{seed}" / "done.json").write_text(
            json.dumps({"status": "failed"})
        )
    with pytest.raises(UsageError, match=f"{B}: 0 finished seed"):
        shipping.ship(root, "res", "residual", dest=dest)
    (job / "done.json").unlink()  # a job not finished yet
    with pytest.raises(UsageError, match=r"1 job.* have not finished .*PullCart-v1__res__seed0"):
        shipping.ship(root, "res", "residual", dest=dest)


def test_each_version_ships_into_its_own_folder():
    from wipcart.agents.policies import (
        PRETRAINED_DIR,
        PolicyLoadError,
        pretrained_path,
        scenario_dir,
    )

    assert scenario_dir("wipcart/PullCart-v1") == PRETRAINED_DIR / "PullCart"
    assert scenario_dir("wipcart/PullCart-v2") == PRETRAINED_DIR / "PullCart-v2"
    # -v1's shipped policies are not -v2's: a -v2 policy must be trained and shipped.
    v1, v2 = (
        pretrained_path(f"wipcart/PullCart-{v}", "pure_rl_pretrained") for v in "v1 v2".split()
    )
    assert v1.is_file() and v2.is_file() and v1.read_bytes() != v2.read_bytes()
    with pytest.raises(PolicyLoadError, match="no residual_handforce_pretrained policy is ship"):
        pretrained_path("wipcart/PullCart-v2", "residual_handforce_pretrained")


@pytest.mark.parametrize("scenario", ["PushCartRamp", "PullCart", "PushCartBump"])
@pytest.mark.parametrize(
    ("name", "base", "sweep"),
    [
        ("residual_pretrained", "lqr_dob_ff", "residuals_v2"),
        ("residual_tuned_pretrained", "lqr_dob_ff_tuned", "residuals_v2"),
        ("pure_rl_pretrained", "none", "pure_rl_v2"),
    ],
)
def test_the_shipped_v2_policies_trained_through_randomised_sensing(scenario, name, base, sweep):
    from wipcart.agents.policies import pretrained_path

    model = pretrained_path(f"wipcart/{scenario}-v2", name)
    manifest = json.loads((model.parent / "manifest.json").read_text())
    assert manifest["env_id"] == f"wipcart/{scenario}-v2" and manifest["base"] == base
    # What it observes went through the IMU, the filter and the encoder, at sensings that
    # cover the default (scale 1, one period) and beyond: no noiseless channel to exploit.
    ranges = manifest["env_kwargs"]["sensing_range"]
    low, high = ranges["sensor_noise_scale"]
    assert low < 1.0 < high and high >= 2.0
    assert ranges["action_delay_steps"][0] <= 1 < ranges["action_delay_steps"][1]
    shipped = json.loads((model.parent / "shipped.json").read_text())
    assert len(shipped["seeds"]) == 5 and shipped["sweep"] == f"runs/sweeps/{sweep}"
