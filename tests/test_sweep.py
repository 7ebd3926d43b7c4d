"""``wipcart sweep`` on Ray: a tiny grid end to end, kill and resume, failures, a cluster, and
bad input refused before any job starts (docs/sweeps.md)."""

from __future__ import annotations

import copy
import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

ray = pytest.importorskip("ray")

from wipcart.core.errors import UsageError  # noqa: E402
from wipcart.experiments.benchmark.results import read_csv  # noqa: E402
from wipcart.experiments.sweeps.sweep import run_sweep  # noqa: E402
from wipcart.experiments.sweeps.sweep_config import DONE, JOB_LOG, load_sweep, plan_jobs  # noqa: E402

ENV = "wipcart/PullCart-v1"
# 2 envs x 64 decisions per rollout; no learning-curve evaluation but the first and the last,
# no checkpoint but the final one (a killed job then retrains from scratch, deterministically).
TINY = [
    "hyperparams.n_steps=64",
    "hyperparams.batch_size=64",
    "eval_episodes=1",
    "eval_freq=100000",
    "checkpoint_freq=100000",
]
BASE = {
    "name": "tiny",
    "envs": [ENV],
    "seeds": [0, 1],
    "episodes": 3,
    "splits": ["test", "ood"],
    "benchmark_seed": 0,
    "classical": ["lqr_dob_ff"],
    "methods": [
        {
            "name": "residual_ppo",
            "algo": "ppo",
            "base": "lqr_dob_ff",
            "timesteps": 2048,
            "n_envs": 2,
            "set": TINY,
        }
    ],
}
SEED_JOBS = ["PullCart-v1__residual_ppo__seed0", "PullCart-v1__residual_ppo__seed1"]
CLASSICAL_JOB = "PullCart-v1__lqr_dob_ff"


def _config(path: Path, **changes) -> str:
    cfg = copy.deepcopy(BASE)
    cfg.update(changes)
    cfg = {k: v for k, v in cfg.items() if v is not None}  # None drops a key
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return str(path)


def _events(out: Path, job_id: str, kind: str | None = None) -> list[dict]:
    path = out / "jobs" / job_id / JOB_LOG
    lines = path.read_text().splitlines() if path.exists() else []
    return [e for e in map(json.loads, lines) if kind is None or e["event"] == kind]


def _done(out: Path, job_id: str) -> dict | None:
    path = out / "jobs" / job_id / DONE
    return json.loads(path.read_text()) if path.exists() else None


def _board(out: Path) -> dict:
    board = json.loads((out / "leaderboard" / "leaderboard.json").read_text())
    board.pop("command")  # names the directory
    return board


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _session_pids(sid: int) -> list[int]:
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid:  # field 6 of stat: the session id
            pids.append(int(stat.parent.name))
    return pids


def _kill_session(proc: subprocess.Popen) -> None:
    """SIGKILL every process of the session ``proc`` leads (started with start_new_session):
    the driver and the Ray it started, by process id, nothing else on the machine."""
    for _ in range(50):
        pids = _session_pids(proc.pid)
        if not pids:
            break
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if proc.poll() is None:
            proc.wait(timeout=10)
        time.sleep(0.1)
    proc.wait(timeout=10)


def _start_driver(cfg: str, out: Path, log: Path) -> subprocess.Popen:
    code = (
        "from wipcart.experiments.sweeps.sweep import run_sweep; "
        f"run_sweep({cfg!r}, {str(out)!r}, num_cpus=1, progress=False)"
    )
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    return subprocess.Popen(
        [sys.executable, "-c", code],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=log.open("w"),
        start_new_session=True,
    )


def _kill_when(proc: subprocess.Popen, ready, log: Path, timeout_s: float = 150.0) -> None:
    try:
        deadline = time.monotonic() + timeout_s
        while not ready():
            assert proc.poll() is None, f"the sweep ended before the kill: {log.read_text()}"
            assert time.monotonic() < deadline, "the sweep never reached the kill point"
            time.sleep(0.05)
    finally:
        _kill_session(proc)


@pytest.fixture(autouse=True)
def _no_ray_address(monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """The uninterrupted tiny sweep: 2 seeds x PPO + lqr_dob_ff on a local 2-CPU Ray."""
    root = tmp_path_factory.mktemp("tiny")
    cfg = _config(root / "tiny.yaml")
    saved = os.environ.pop("RAY_ADDRESS", None)
    try:
        result = run_sweep(cfg, str(root / "out"), num_cpus=2, progress=False)
    finally:
        if ray.is_initialized():
            ray.shutdown()
        if saved is not None:
            os.environ["RAY_ADDRESS"] = saved
    return cfg, root / "out", result


def test_tiny_sweep_writes_a_leaderboard_with_both_seeds(tiny_sweep, monkeypatch):
    cfg, out, result = tiny_sweep
    assert (result["total"], result["ok"], result["failed"]) == (3, 3, [])
    board = result["leaderboard"]
    for split in ("test", "ood"):
        table = board["splits"][split]["scenarios"][ENV]
        ppo, ref = table["residual_ppo"], table["lqr_dob_ff"]
        assert (ppo["seeds"], ppo["training_seeds"], ref["seeds"]) == (2, [0, 1], 1)
        assert set(ppo["seed_mean_rms_m"]) == set(
            ppo["vs_reference"]["relative_improvement_per_seed"]
        )
        assert set(ppo["seed_mean_rms_m"]) == {"0", "1"}
        for seed, job in enumerate(SEED_JOBS):  # each seed's own mean is its job's episodes
            rows = read_csv(out / "jobs" / job / "bench" / split / "episodes.csv")
            assert [r["controller"] for r in rows] == ["residual_ppo"] * 3
            mean = np.mean([r["rms_tracking_error_m"] for r in rows])
            assert ppo["seed_mean_rms_m"][str(seed)] == pytest.approx(mean)
        assert "residual_ppo" in board["splits"][split]["aggregate"]
    for name in ("leaderboard.md", "intervals_test.png", "profiles_ood.png"):
        assert (out / "leaderboard" / name).stat().st_size > 0
    assert f"wipcart leaderboard {out}" in (out / "leaderboard" / "leaderboard.md").read_text()
    for job in SEED_JOBS:
        assert len(_events(out, job, "train")) == 1
        run = out / "jobs" / job / "train" / "residual_ppo"
        assert json.loads((run / "manifest.json").read_text())["timesteps"] == 2048
        assert (run / "eval.csv").exists() and (run / "model.zip").exists()
        assert (out / "jobs" / job / "bench" / "ood" / "summary.json").exists()
    assert {_done(out, j)["attempts"] for j in [*SEED_JOBS, CLASSICAL_JOB]} == {1}
    # The same command again finds everything finished: nothing runs, not even Ray.
    # Given a relative --out, the leaderboard's regenerate line names it as typed.
    monkeypatch.chdir(out.parent)
    again = run_sweep(cfg, out.name, num_cpus=2, progress=False)
    assert (again["skipped"], again["ok"]) == (3, 3)
    assert (
        f"`wipcart leaderboard {out.name}`" in (out / "leaderboard" / "leaderboard.md").read_text()
    )
    assert all(len(_events(out, j, "attempt")) == 1 for j in [*SEED_JOBS, CLASSICAL_JOB])


def test_a_stress_benchmark_reruns_the_test_episodes_under_its_env_kwargs(tmp_path):
    # PullCart-v1 has no delay by default: a stress of zero delay gives back the test
    # episodes to the last digit; a stress of 30 periods (0.3 s) makes the reference fall.
    rows = {}
    for delay in (0, 30):
        cfg = _config(
            tmp_path / f"stress{delay}.yaml",
            splits=["test"],
            methods=None,
            seeds=None,
            stress={"action_delay_steps": delay},
        )
        out = tmp_path / f"out{delay}"
        board = run_sweep(cfg, str(out), num_cpus=1, progress=False)["leaderboard"]
        job = out / "jobs" / CLASSICAL_JOB / "bench"
        rows[delay] = [read_csv(job / split / "episodes.csv") for split in ("test", "stress")]
        row = board["splits"]["test"]["scenarios"][ENV]["lqr_dob_ff"]
        assert row["stress_failure_rate"] == np.mean([r["failed"] for r in rows[delay][1]])
    (test, stress), (test30, _) = (
        [[r["rms_tracking_error_m"] for r in split] for split in rows[d]] for d in (0, 30)
    )
    assert stress == test == test30
    assert all(r["failed"] for r in rows[30][1])


def test_a_killed_sweep_finishes_on_rerun_without_training_a_job_twice(tiny_sweep, tmp_path):
    cfg, reference_out, _ = tiny_sweep
    out, log = tmp_path / "out", tmp_path / "driver.log"
    proc = _start_driver(cfg, out, log)  # one CPU: the jobs run one after the other

    def mid_run() -> bool:
        done = [j for j in SEED_JOBS if (_done(out, j) or {}).get("status") == "ok"]
        training = [
            j for j in SEED_JOBS if _events(out, j, "train") and not _events(out, j, "trained")
        ]
        return bool(done and training)

    _kill_when(proc, mid_run, log)
    finished = [j for j in SEED_JOBS if _done(out, j)]
    killed = [j for j in SEED_JOBS if j not in finished]
    assert len(finished) == len(killed) == 1
    assert not list((out / "jobs" / killed[0]).rglob("model_*_steps.zip"))  # no checkpoint yet
    run_sweep(cfg, str(out), num_cpus=2, progress=False)
    assert len(_events(out, finished[0], "train")) == 1  # not trained again
    assert len(_events(out, finished[0], "attempt")) == 1
    assert [e["from_step"] for e in _events(out, killed[0], "train")] == [0, 0]
    for job in SEED_JOBS:
        assert len(_events(out, job, "trained")) == 1  # one training session ran to its end
    assert _done(out, CLASSICAL_JOB)["status"] == "ok"
    assert _board(out) == _board(reference_out)


def test_a_finished_sweep_is_rescored_on_its_models_without_training(tiny_sweep, tmp_path):
    # docs/sweeps.md, "Re-scoring a finished sweep": without done.json and bench/, the same
    # command re-runs only the benchmarks, on the model already trained (one job, for time).
    cfg, reference_out, _ = tiny_sweep
    out, job = tmp_path / "out", SEED_JOBS[0]
    shutil.copytree(reference_out, out)
    (out / "jobs" / job / DONE).unlink()
    shutil.rmtree(out / "jobs" / job / "bench")
    result = run_sweep(cfg, str(out), num_cpus=2, progress=False)
    assert (result["skipped"], result["ok"], result["failed"]) == (2, 3, [])
    assert len(_events(out, job, "train")) == 1  # the first run's, copied: none since
    assert len(_events(out, job, "benchmarked")) == 4  # test and ood, twice
    assert _board(out) == _board(reference_out)


def test_a_lost_model_is_retrained_and_a_torn_done_json_rerun(tiny_sweep, tmp_path):
    cfg, reference_out, _ = tiny_sweep
    out = tmp_path / "out"
    shutil.copytree(reference_out, out)
    lost, torn = (out / "jobs" / job for job in SEED_JOBS)
    (lost / DONE).unlink()
    shutil.rmtree(lost / "bench")
    (lost / "train" / "residual_ppo" / "model.zip").unlink()  # complete, but its model gone
    (torn / DONE).write_text('{"status": "ok", "trunc')  # a crash mid-write
    result = run_sweep(cfg, str(out), num_cpus=2, progress=False)
    assert (result["ok"], result["failed"]) == (3, [])
    assert len(_events(out, SEED_JOBS[0], "train")) == 2  # trained afresh
    assert len(_events(out, SEED_JOBS[1], "train")) == 1  # its model was there
    assert _board(out) == _board(reference_out)  # the same seeds train the same models


def test_a_killed_worker_is_retried_and_resumes_from_its_last_checkpoint(tmp_path):
    every = [*TINY[:-1], "checkpoint_freq=256"]
    method = {**BASE["methods"][0], "set": every, "timesteps": 1024}
    cfg = _config(
        tmp_path / "ckpt.yaml", seeds=[0], classical=None, splits=["test"], episodes=2,
        methods=[method],
    )  # fmt: skip
    out, job = tmp_path / "out", "PullCart-v1__residual_ppo__seed0"
    ckpts = out / "jobs" / job / "train" / "residual_ppo" / "checkpoints"
    seen = []

    def kill_the_worker_after_a_checkpoint_came_home() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            steps = [int(p.name.split("_")[1]) for p in ckpts.glob("model_*_steps.zip")]
            if steps:
                seen.append(max(steps))
                os.kill(_events(out, job, "attempt")[0]["pid"], signal.SIGKILL)
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_the_worker_after_a_checkpoint_came_home, daemon=True)
    killer.start()
    result = run_sweep(cfg, str(out), num_cpus=1, progress=False)
    killer.join()
    assert seen and 0 < seen[0] < 1024, "the worker was not killed mid-training"
    assert result["ok"] == 1  # Ray ran the job again in a new worker
    sessions = [e["from_step"] for e in _events(out, job, "train")]
    assert len(sessions) == 2 and sessions[0] == 0 and seen[0] <= sessions[1] < 1024
    manifest = json.loads((ckpts.parent / "manifest.json").read_text())
    assert (manifest["resumed_from_step"], manifest["timesteps"]) == (sessions[1], 1024)
    done = _done(out, job)
    assert (done["attempts"], done["training"]["resumed_from_step"]) == (2, sessions[1])


def test_a_job_that_raises_is_reported_and_the_others_finish(tmp_path, bars):
    broken = {**BASE["methods"][0], "name": "broken", "timesteps": 128}
    broken["set"] = [*TINY, "hyperparams.not_a_hyperparameter=1"]  # only SB3 can tell
    cfg = _config(
        tmp_path / "broken.yaml", seeds=[0], splits=["test"], episodes=2, methods=[broken]
    )
    out = tmp_path / "out"
    result = run_sweep(cfg, str(out), num_cpus=2, progress=False)
    job = "PullCart-v1__broken__seed0"
    assert [f["job_id"] for f in result["failed"]] == [job]
    assert "not_a_hyperparameter" in result["failed"][0]["error"]
    done = _done(out, job)
    assert done["status"] == "failed" and "not_a_hyperparameter" in done["error"]
    assert _done(out, CLASSICAL_JOB)["status"] == "ok"
    assert result["leaderboard"]["jobs"]["failed"] == [job]
    assert "lqr_dob_ff" in result["leaderboard"]["splits"]["test"]["scenarios"][ENV]
    assert bars == []  # progress=False
    # A re-run retries the failed job only; its bar starts at the finished one.
    again = run_sweep(cfg, str(out), num_cpus=2)
    assert (again["skipped"], len(again["failed"])) == (1, 1)
    assert [(b.desc, b.initial, b.n, b.total) for b in bars] == [("sweep", 1, 2, 2)]
    assert bars[0].postfix.endswith(", 1 failed")
    assert (_done(out, job)["attempts"], _done(out, CLASSICAL_JOB)["attempts"]) == (2, 1)


def _token_file(folder: str, name: str) -> Path:
    """A Ray authentication token as `ray get-auth-token --generate` makes one (64 hex digits),
    readable by its owner only."""
    path = Path(folder) / name
    path.write_text(secrets.token_hex(32))
    path.chmod(0o600)
    return path


def _env_with_token(token: Path) -> dict[str, str]:
    # RAY_AUTH_TOKEN would take precedence over the file; a cluster test must use the file.
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "RAY_AUTH_TOKEN")}
    return {**env, "RAY_AUTH_TOKEN_PATH": str(token)}


@pytest.fixture
def ray_cluster():
    """A one-node cluster from `ray start --head` in its own session, stopped by process id,
    under token authentication (Ray's default from 2.61): yields the address and the file of
    the token that the head was started with, as docs/sweeps.md tells a user to.

    Not `ray stop --force`: that kills every Ray process on the machine, other users' too.
    """
    port = _free_port()
    # Short: Ray's unix socket paths under the temp dir must stay below 108 characters.
    temp = tempfile.mkdtemp(prefix="rc", dir="/tmp")
    token = _token_file(temp, "auth_token")
    ray_cli = Path(sys.executable).with_name("ray")
    ports = [f"--ray-client-server-port={_free_port()}"]
    ports += [f"--dashboard-agent-listen-port={_free_port()}"]
    cmd = [str(ray_cli), "start", "--head", f"--port={port}", "--num-cpus=2"]
    cmd += ["--include-dashboard=false", f"--temp-dir={temp}", *ports, "--block"]
    log = Path(temp) / "start.log"
    proc = subprocess.Popen(
        cmd,
        env=_env_with_token(token),
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert proc.poll() is None, log.read_text()
                assert time.monotonic() < deadline, log.read_text()
                time.sleep(0.2)
        yield f"127.0.0.1:{port}", token
    finally:
        proc.send_signal(signal.SIGTERM)  # --block stops the node's processes on SIGTERM
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pass
        _kill_session(proc)
        shutil.rmtree(temp, ignore_errors=True)


def _sweep_cli(cfg: str, out: Path, address: str, token: Path) -> subprocess.CompletedProcess:
    """`wipcart sweep` as a user on a node of the cluster types it, in a process of its own
    (Ray keeps the first token it reads for the life of a process)."""
    cmd = [sys.executable, "-m", "wipcart", "sweep", cfg, "--out", str(out), "--address", address]
    return subprocess.run(
        cmd, env=_env_with_token(token), capture_output=True, text=True, timeout=300
    )


def test_a_sweep_runs_on_a_cluster_given_its_address_and_token(ray_cluster, tmp_path):
    address, token = ray_cluster
    method = {**BASE["methods"][0], "timesteps": 256}
    cfg = _config(tmp_path / "c.yaml", seeds=[0], splits=["test"], episodes=2, methods=[method])
    out = tmp_path / "out"
    done = _sweep_cli(cfg, out, address, token)
    assert done.returncode == 0, done.stderr
    job = "PullCart-v1__residual_ppo__seed0"
    assert [_done(out, j)["status"] for j in (job, CLASSICAL_JOB)] == ["ok", "ok"]
    table = _board(out)["splits"]["test"]["scenarios"][ENV]
    assert table["residual_ppo"]["training_seeds"] == [0]
    assert (out / "jobs" / job / "train" / "residual_ppo" / "model.zip").exists()
    # Resumed from Python with one job to redo: it runs on the cluster, then disconnects.
    (out / "jobs" / CLASSICAL_JOB / DONE).unlink()
    again = (
        "import ray; from wipcart.experiments.sweeps.sweep import run_sweep; "
        f"r = run_sweep({cfg!r}, {str(out)!r}, address={address!r}, progress=False); "
        "assert (r['ok'], r['skipped']) == (2, 1), r; assert not ray.is_initialized()"
    )
    resumed = subprocess.run(
        [sys.executable, "-c", again],
        env=_env_with_token(token),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert resumed.returncode == 0, resumed.stderr
    # A driver with another token is refused in one line that names the fix, before any job.
    other = _sweep_cli(cfg, tmp_path / "other", address, _token_file(str(tmp_path), "wrong"))
    assert other.returncode == 2
    ours = [line for line in other.stderr.splitlines() if line.startswith("wipcart")]
    assert len(ours) == 1, other.stderr  # above it, Ray's own log line of the refusal
    assert "authentication token" in ours[0] and "RAY_AUTH_TOKEN_PATH" in ours[0]
    assert not (tmp_path / "other" / "jobs").exists()


SWEEPS = Path(__file__).resolve().parents[1] / "sweeps"
# The configs behind the README's rows: (name, training jobs, classical jobs).
README_CONFIGS = [
    ("residuals", 30, 12),
    ("residuals_v2", 30, 12),
    ("pure_rl_v2", 15, 3),
    ("pure_rl", 9, 3),
    ("pullcart_long", 5, 2),
    ("bump_hold", 5, 1),
    ("pullcart_preview", 5, 2),
    ("pullcart_crn", 5, 2),
    ("pullcart_feedforward", 5, 2),
    ("bump_crn", 10, 2),
    ("bump_detector", 10, 2),
    ("pullcart_feedforward_fade", 5, 2),
    ("bump_feedforward", 5, 2),
    ("bump_grip", 10, 2),
]


def test_the_example_config_is_valid():
    cfg = load_sweep(SWEEPS / "smoke.yaml")
    assert [j["job_id"] for j in plan_jobs(cfg)] == [*SEED_JOBS, CLASSICAL_JOB]


@pytest.mark.parametrize(("name", "trainings", "classical"), README_CONFIGS)
def test_the_shipped_configs_of_the_readme_rows_are_valid(name, trainings, classical):
    cfg = load_sweep(SWEEPS / f"{name}.yaml")
    kinds = [j["kind"] for j in plan_jobs(cfg)]
    assert (kinds.count("train"), kinds.count("classical")) == (trainings, classical)
    assert cfg["seeds"] == list(range(len(cfg["seeds"]))) and cfg["episodes"] == 100


def test_every_shipped_sweep_config_is_validated_above_and_names_its_own_command():
    paths = sorted(SWEEPS.glob("*.yaml"))
    tested = {"smoke"} | {name for name, _, _ in README_CONFIGS}
    assert {p.stem for p in paths} == tested, "add the new config to README_CONFIGS"
    for path in paths:
        assert f"wipcart sweep sweeps/{path.name} " in path.read_text(), path.name


def test_the_hold_experiment_differs_from_the_shipped_residual_only_in_the_hold():
    shipped = next(
        m for m in load_sweep(SWEEPS / "residuals.yaml")["methods"] if m["base"] == "lqr_dob_ff"
    )
    (hold,) = load_sweep(SWEEPS / "bump_hold.yaml")["methods"]
    assert (hold["algo"], hold["base"], hold["timesteps"]) == (
        shipped["algo"],
        "lqr_dob_ff",
        shipped["timesteps"],
    )
    # The hold experiment predates the rows' common episodes (docs/experiments.md, "Tried: a
    # residual that keeps acting during the hold").
    assert hold["set"] == ["hold_zero=false"]
    assert shipped["set"] == ["common_episodes=true", "fade_above=0.5"]


def test_the_preview_experiment_differs_from_the_long_run_only_in_the_preview():
    long_cfg, preview_cfg = (
        load_sweep(SWEEPS / f"{n}.yaml") for n in ("pullcart_long", "pullcart_preview")
    )
    (long_run,), (preview,) = long_cfg["methods"], preview_cfg["methods"]
    assert preview["set"] == ["preview_s=[0.2, 0.4, 0.8]"] and not long_run["set"]

    def rest(method):
        return {k: v for k, v in method.items() if k not in ("name", "set")}

    assert rest(preview) == rest(long_run)
    assert {k: v for k, v in preview_cfg.items() if k not in ("name", "methods")} == {
        k: v for k, v in long_cfg.items() if k not in ("name", "methods")
    }


def test_the_pullcart_experiments_add_one_option_at_a_time():
    """preview -> common episodes (at 400 000 decisions) -> reference-only inputs (at the
    README rows' budget): each differs from the one before in what its ``set`` adds."""
    names = ("pullcart_preview", "pullcart_crn", "pullcart_feedforward")
    (preview,), (crn,), (ff,) = (load_sweep(SWEEPS / f"{n}.yaml")["methods"] for n in names)
    assert crn["set"] == [*preview["set"], "common_episodes=true"]
    assert sorted(ff["set"]) == sorted([*crn["set"], "residual_inputs=reference"])
    assert (preview["timesteps"], crn["timesteps"]) == (500000, 400000)
    shipped = next(
        m for m in load_sweep(SWEEPS / "residuals.yaml")["methods"] if m["name"] == "residual_tuned"
    )
    assert ff["timesteps"] == shipped["timesteps"]
    assert {m["base"] for m in (preview, crn, ff, shipped)} == {"lqr_dob_ff_tuned"}


def test_the_bump_experiment_is_the_readme_rows_recipe_on_pushcartbump():
    """bump_crn tried common episodes before the rows adopted them (and before ARS's score
    took the penalties, README): the same recipe, run on PushCartBump alone."""
    rows = {m["base"]: m for m in load_sweep(SWEEPS / "residuals.yaml")["methods"]}
    crn = load_sweep(SWEEPS / "bump_crn.yaml")
    assert crn["envs"] == ["wipcart/PushCartBump-v1"] and len(crn["methods"]) == len(rows)
    for method in crn["methods"]:
        row = rows[method["base"]]
        # ... and before the fade near saturation.
        assert method["set"] == ["common_episodes=true"]
        assert row["set"] == [*method["set"], "fade_above=0.5"]
        assert (method["algo"], method["timesteps"]) == (row["algo"], row["timesteps"])


def test_the_detector_and_fade_experiments_add_one_option_to_what_they_test():
    """bump_detector is the rows' PushCartBump recipe plus the detector penalty;
    pullcart_feedforward_fade is the learned feedforward plus the rows' fade, and
    bump_feedforward the same on PushCartBump."""
    rows = {m["base"]: m for m in load_sweep(SWEEPS / "residuals.yaml")["methods"]}
    detector = load_sweep(SWEEPS / "bump_detector.yaml")
    assert detector["envs"] == ["wipcart/PushCartBump-v1"]
    assert {m["base"] for m in detector["methods"]} == set(rows)
    for method in detector["methods"]:
        row = rows[method["base"]]
        assert method["set"] == [*row["set"], "detector_penalty=10"]
        assert (method["algo"], method["timesteps"]) == (row["algo"], row["timesteps"])
    (ff,), (faded,) = (
        load_sweep(SWEEPS / f"{n}.yaml")["methods"]
        for n in ("pullcart_feedforward", "pullcart_feedforward_fade")
    )
    assert faded["set"] == [*ff["set"], "fade_above=0.5"]
    assert {k: v for k, v in faded.items() if k != "set"} == {
        k: v for k, v in ff.items() if k != "set"
    }
    bump = load_sweep(SWEEPS / "bump_feedforward.yaml")
    assert bump["envs"] == ["wipcart/PushCartBump-v1"] and bump["methods"] == [faded]


BAD = [
    ({"envs": ["wipcart/NoSuchEnv-v1"]}, "unknown env id"),
    ({"methods": [{**BASE["methods"][0], "algo": "dqn"}]}, "unknown sweep methods[0].algo 'dqn'"),
    ({"methods": [{**BASE["methods"][0], "base": "pid"}]}, "unknown sweep methods[0].base 'pid'"),
    ({"classical": ["lqr", "mpc"]}, "unknown sweep classical[1] 'mpc'"),
    ({"colour": "red", "size": 3}, "unknown sweep key(s) ['colour', 'size'] in"),
    (
        {"methods": [{**BASE["methods"][0], "lr": 1}]},
        "unknown sweep key(s) ['lr'] in methods[0] of",
    ),
    ({"methods": [{"name": "x"}]}, "lacks ['algo', 'base']; see docs/sweeps.md"),
    ({"methods": [3]}, "sweep methods[0] must be a mapping with keys"),
    ({"methods": [{**BASE["methods"][0], "set": "x=1"}]}, 'methods[0].set must be a list of "key='),
    ({"seeds": None}, "needs `seeds`"),
    ({"seeds": []}, "sweep seeds must be a non-empty list"),
    ({"seeds": [0, 1.5]}, "sweep seeds[1] must be a whole number >= 0, got 1.5"),
    ({"seeds": [0, 0]}, "seeds must be unique"),
    ({"episodes": 0}, "sweep episodes must be a whole number >= 1, got 0"),
    ({"splits": ["validation"]}, "unknown sweep splits[0] 'validation'"),
    ({"methods": [BASE["methods"][0], BASE["methods"][0]]}, "method names must be unique"),
    ({"methods": [{**BASE["methods"][0], "name": "lqr"}]}, "rename the method"),
    ({"classical": [], "methods": []}, "sweep classical must be a non-empty list"),
    ({"methods": [{**BASE["methods"][0], "set": ["n_stepz=3"]}]}, "unknown config key"),
    ({"methods": [{**BASE["methods"][0], "timesteps": 64}]}, "less than one PPO rollout"),
    ({"methods": [{**BASE["methods"][0], "config": "missing.yaml"}]}, "cannot read training"),
    ({"methods": [{**BASE["methods"][0], "set": ["env_kwargs.split=test"]}]}, "may not set"),
    ({"methods": [{**BASE["methods"][0], "set": ["env_kwargs.foo=1"]}]}, "bad env_kwargs"),
    ({"methods": [{**BASE["methods"][0], "set": ["common_episodes=true"]}]}, "for ARS with"),
    ({"stress": [2]}, "sweep stress must be a mapping of env kwargs"),
    ({"stress": {"split": "train"}}, "`stress` may not set 'split'"),
    ({"stress": {"sensor_noise_scale": -1}}, "`stress` on wipcart/PullCart-v1"),
    (
        {"methods": [{**BASE["methods"][0], "base": None, "set": ["residual_inputs=reference"]}]},
        "needs a base controller",
    ),
]


def test_the_command_line_exits_2_on_a_bad_grid_and_an_empty_sweep_folder(tmp_path, capsys):
    from wipcart.cli import main

    cfg = _config(tmp_path / "bad.yaml", classical=[], methods=[])
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "out"), "--num-cpus", "1"]) == 2
    err = capsys.readouterr().err
    assert "sweep classical must be a non-empty list" in err and not (tmp_path / "out").exists()
    assert main(["leaderboard", str(tmp_path)]) == 2
    assert "no sweep.json" in capsys.readouterr().err


def test_a_methods_training_config_is_named_as_the_sweep_yaml_names_it(tmp_path):
    (tmp_path / "part.yaml").write_text("default:\n  hyperparams: {}\n")
    cfg = _config(tmp_path / "bad.yaml", methods=[{**BASE["methods"][0], "config": "part.yaml"}])
    with pytest.raises(UsageError, match=r"residual_ppo on .*: part.yaml lacks \['n_envs'"):
        run_sweep(cfg, str(tmp_path / "out"), num_cpus=1, progress=False)


@pytest.mark.parametrize(("change", "message"), BAD, ids=[m for _, m in BAD])
def test_a_bad_grid_is_refused_before_any_job_starts(tmp_path, change, message):
    cfg = _config(tmp_path / "bad.yaml", **change)
    with pytest.raises(UsageError, match=re.escape(message)):
        run_sweep(cfg, str(tmp_path / "out"), num_cpus=1, progress=False)
    assert not (tmp_path / "out").exists()


def test_bad_options_and_addresses_are_refused_before_any_job_starts(tmp_path, monkeypatch):
    cfg, out = _config(tmp_path / "ok.yaml"), tmp_path / "out"
    dead = f"127.0.0.1:{_free_port()}"  # nothing listens there
    start = time.monotonic()
    with pytest.raises(UsageError, match=f"no Ray cluster answers at {dead}.*ray start --head"):
        run_sweep(cfg, str(out), address=dead)
    assert time.monotonic() - start < 10
    monkeypatch.setenv("RAY_ADDRESS", dead)  # the environment's address is checked as well
    with pytest.raises(UsageError, match="no Ray cluster answers"):
        run_sweep(cfg, str(out))
    monkeypatch.delenv("RAY_ADDRESS")
    with pytest.raises(UsageError, match="drop it with --address"):
        run_sweep(cfg, str(out), address=dead, num_cpus=2)
    with pytest.raises(UsageError, match="Ray Client is not supported"):
        run_sweep(cfg, str(out), address="ray://127.0.0.1:10001")
    with pytest.raises(UsageError, match="HOST:PORT"):
        run_sweep(cfg, str(out), address="localhost")
    with pytest.raises(UsageError, match="--num-cpus must be"):
        run_sweep(cfg, str(out), num_cpus=0)
    with pytest.raises(UsageError, match="cannot read sweep config"):
        run_sweep(str(tmp_path / "nope.yaml"), str(out))
    (tmp_path / "bytes.yaml").write_bytes(b"\xbd\xff")
    with pytest.raises(UsageError, match="cannot read sweep config"):
        run_sweep(str(tmp_path / "bytes.yaml"), str(out))
    assert not out.exists()
    out.write_text("")
    with pytest.raises(UsageError, match="is a file; give a folder"):
        run_sweep(cfg, str(out), num_cpus=1)


def test_a_directory_of_another_sweep_is_refused(tiny_sweep, tmp_path):
    _, out, _ = tiny_sweep
    before = sorted(p.name for p in (out / "jobs").iterdir())
    other = _config(tmp_path / "other.yaml", episodes=4)
    with pytest.raises(UsageError, match=r"episodes differ.*choose another --out"):
        run_sweep(other, str(out), num_cpus=1, progress=False)
    assert sorted(p.name for p in (out / "jobs").iterdir()) == before
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(UsageError, match="holds no sweep"):
        run_sweep(other, str(tmp_path / "busy"), num_cpus=1, progress=False)
