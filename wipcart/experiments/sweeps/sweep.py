"""``wipcart sweep``: a grid of training and benchmark jobs on Ray, resumable, results at home.

One job per env x method x training seed (train, then benchmark ``model.zip`` on every split)
and one per env x classical controller (benchmark only); :mod:`.sweep_config` reads the grid.
Each job runs in a fresh worker process (``max_calls=1``: no policy cache, seed or thread
setting leaks from one job into the next) on one CPU, in a temporary directory of whichever
node Ray picks. A :class:`~.sweep_config.JobStore` actor pinned to the driver's node is the
only writer of ``DIR/jobs/<job_id>/``: it ships the job's folder to the worker when the job
starts (so an interrupted job resumes from its checkpoints) and writes the files the worker
sends back atomically, after every training checkpoint and benchmark split and every
``SYNC_INTERVAL_S``. Killing the driver or a worker loses at most the work since the last
file that came home; no shared filesystem is needed. ``done.json`` is written last; a re-run
skips jobs whose ``done.json`` says ``ok``, resumes the others and retries failed ones.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from wipcart.core.errors import install_hint
from wipcart.core.progress import progress_bar
from wipcart.experiments.sweeps.leaderboard import write_leaderboard
from wipcart.experiments.sweeps.sweep_config import (
    CHECKPOINT_MODEL,
    STRESS,
    JobStore,
    SweepError,
    check_connection,
    check_out_dir,
    load_sweep,
    plan_jobs,
    read_done,
    write_settings,
)

SYNC_INTERVAL_S = 20.0  # between background syncs (benchmark episodes, logs) of a running job
WORKER_RETRIES = 2  # Ray re-runs a job whose worker or node died; it resumes from home


def run_sweep(
    config_path: str,
    out_dir: str,
    address: str | None = None,
    num_cpus: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the sweep of ``config_path`` into ``out_dir``; write its leaderboard.

    Parameters
    ----------
    config_path : str
        The sweep's YAML (docs/sweeps.md).
    out_dir : str
        ``DIR``, on this machine whichever node runs a job: ``sweep.json``, ``sweep.yaml``,
        ``jobs/<job_id>/`` and ``leaderboard/``.
    address : str, optional
        ``HOST:PORT`` of a running Ray cluster (``ray start --head``) that this machine is a
        node of; default the ``RAY_ADDRESS`` environment variable, else an in-process Ray.
    num_cpus : int, optional
        CPUs of the in-process Ray (default all); a job takes one.
    progress : bool, default True
        A progress bar of the jobs on stderr (those finished before counted as done; the
        jobs running and failed beside it), and failed jobs' errors at the end.

    Returns
    -------
    dict
        ``out``, ``total``, ``ok``, ``skipped`` (finished before this call), ``failed`` (a
        list of ``{job_id, error}``), ``wall_time_s`` and ``leaderboard`` (the JSON of
        :func:`.leaderboard.write_leaderboard`, None if no job has finished).

    Raises
    ------
    SweepError
        A :class:`~wipcart.core.errors.UsageError`: a bad config or option, an unreachable
        address, or a ``DIR`` that holds another sweep; raised before any job starts.
    """
    start = time.perf_counter()
    cfg = load_sweep(config_path)
    jobs = plan_jobs(cfg)
    try:
        import ray
    except ImportError as err:
        raise SweepError(f"wipcart sweep needs Ray: {install_hint('sweep')} ({err})") from err
    address = check_connection(address, num_cpus)
    out = Path(out_dir).resolve()  # the store actor writes here from its own process
    check_out_dir(out, cfg)
    records = {j["job_id"]: read_done(out, j["job_id"]) for j in jobs}
    records = {k: r for k, r in records.items() if r is not None and r["status"] == "ok"}
    skipped = len(records)
    todo = [j for j in jobs if j["job_id"] not in records]  # failed ones are retried
    started = _connect(ray, address, num_cpus) if todo else False
    try:
        write_settings(out, cfg, Path(config_path))
        if todo:
            command = f"wipcart sweep {config_path} --out {out_dir}"
            new = _drive(ray, todo, out, command, progress=progress, total=len(jobs))
            records.update(new)
    finally:
        if started:
            ray.shutdown()
    failed = [
        {"job_id": k, "error": _last_line(r.get("error"))}
        for k, r in records.items()
        if r["status"] != "ok"
    ]
    for f in failed if progress else []:
        print(f"failed: {f['job_id']}: {f['error']}", file=sys.stderr)
    ok = len(records) - len(failed)
    return {
        "out": str(out),
        "total": len(jobs),
        "ok": ok,
        "skipped": skipped,
        "failed": failed,
        "wall_time_s": round(time.perf_counter() - start, 1),
        # As typed, so that its "Regenerate with" line reads as the user's own command.
        "leaderboard": write_leaderboard(out_dir) if ok else None,
    }


def _connect(ray: Any, address: str | None, num_cpus: int | None) -> bool:
    """Connect to Ray; return whether this call started it (and so shuts it down)."""
    if ray.is_initialized():  # e.g. a notebook's: used as it is
        if address is not None or num_cpus is not None:
            raise SweepError("Ray is already running in this process; drop address and num_cpus")
        return False
    quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
    try:
        if address is None:
            # "local" starts a fresh instance; None would join a cluster started on this machine.
            ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, **quiet)
        else:
            ray.init(address=address, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise SweepError(_connect_failure(ray, address, err)) from err
    return True


def _connect_failure(ray: Any, address: str | None, err: Exception) -> str:
    where = address or "a new local instance"
    # Ray >= 2.52; its own message is a paragraph, and the fix for a sweep is one step.
    if isinstance(err, getattr(ray.exceptions, "AuthenticationError", ())):
        return (
            f"Ray at {where} refused this machine's authentication token: copy the token the "
            "cluster was started with (`ray get-auth-token` on the head) into ~/.ray/auth_token "
            "or a file RAY_AUTH_TOKEN_PATH names, as on every node (docs/sweeps.md, On a cluster)"
        )
    return (
        f"cannot connect to Ray at {where}: {err}; this machine must be a node of the cluster "
        "(`ray start --address=HEAD:6379`)"
    )


def _last_line(text: str | None) -> str:
    lines = [line for line in (text or "").splitlines() if line.strip()]
    return lines[-1] if lines else ""


def _drive(
    ray: Any,
    todo: list[dict[str, Any]],
    out: Path,
    command: str,
    *,
    progress: bool,
    total: int,
) -> dict[str, dict[str, Any]]:
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    here = ray.get_runtime_context().get_node_id()
    sink = (
        ray.remote(num_cpus=0)(JobStore)
        .options(scheduling_strategy=NodeAffinitySchedulingStrategy(node_id=here, soft=False))
        .remote(str(out))
    )
    remote = ray.remote(num_cpus=1, max_calls=1, max_retries=WORKER_RETRIES)(_run_job)
    tag = hashlib.sha256(str(out).encode()).hexdigest()[:8]  # this sweep's, on every node
    queue, pending = list(todo), {}
    new: dict[str, dict[str, Any]] = {}
    bar = progress_bar(
        total, unit=" job", desc="sweep", enabled=progress, initial=total - len(todo)
    )
    try:
        while queue or pending:
            # No more jobs in flight than CPUs: a job blocked in ray.get (sending files home)
            # lends its CPU to Ray, which would start another job on it. Nodes may join.
            slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
            while queue and len(pending) < slots:
                job = queue.pop(0)
                pending[remote.remote(job, sink, f"{command}  # job {job['job_id']}", tag)] = job
            ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=1.0)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    record = ray.get(ref)
                except ray.exceptions.RayError as err:  # the worker died, after Ray's retries
                    record = {k: job[k] for k in ("job_id", "kind", "env_id", "controller", "seed")}
                    record.update(status="failed", error=str(err))
                    record = ray.get(sink.finish.remote(job["job_id"], record))
                new[job["job_id"]] = record
                bar.update(1)
            failed = sum(r["status"] != "ok" for r in new.values())
            bar.set_postfix_str(f"{ray.get(sink.running.remote())} running, {failed} failed")
    finally:
        bar.close()
        ray.kill(sink)
    return new


def _run_job(job: dict[str, Any], sink: Any, command: str, tag: str) -> dict[str, Any]:
    """Run one job on a worker, in a temporary directory; return its ``done.json`` record."""
    import ray

    start = time.perf_counter()
    node = socket.gethostname()
    files = ray.get(sink.begin.remote(job["job_id"], node, os.getpid()))
    # A fixed name per sweep and job: an attempt killed on this node left it; start afresh.
    work = Path(tempfile.gettempdir()) / f"wipcart-sweep-{tag}-{job['job_id']}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    record = {k: job[k] for k in ("job_id", "kind", "env_id", "controller", "seed")}
    try:
        syncer = _Syncer(work, sink, job["job_id"], files)
        try:
            record.update(_execute(job, work, syncer, command), status="ok", error=None)
        except Exception:  # reported in done.json; the other jobs go on
            record.update(status="failed", error=traceback.format_exc())
        finally:
            syncer.stop()
        syncer.sync()
        record.update(wall_time_s=round(time.perf_counter() - start, 1), node=node)
        return ray.get(sink.finish.remote(job["job_id"], record))
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _execute(job: dict[str, Any], work: Path, syncer: _Syncer, command: str) -> dict[str, Any]:
    from wipcart.experiments.benchmark.harness import benchmark

    result: dict[str, Any] = {"episodes": {}}
    spec = job["controller"]
    if job["kind"] == "train":
        # The harness labels a model by its directory: the method's name.
        run = work / "train" / job["controller"]
        result["training"] = _train(job, work, run, syncer, command)
        spec = str(run / "model.zip")
    runs = [(split, split, None) for split in job["splits"]]
    if job.get("stress"):
        # The same test episodes again, under the config's harder sensing (the leaderboard's
        # failure column); the controllers still think the robot is the nominal one.
        runs.append((STRESS, "test", job["stress"]))
    for name, split, env_kwargs in runs:
        benchmark(
            env_ids=[job["env_id"]],
            controllers=[spec],
            episodes=job["episodes"],
            split=split,
            out_dir=work / "bench" / name,
            workers=1,
            seed=job["benchmark_seed"],
            progress=False,
            env_kwargs=env_kwargs,
            figures=env_kwargs is None,
        )
        syncer.sync()
        syncer.log({"event": "benchmarked", "split": name})
        result["episodes"][name] = f"bench/{name}/episodes.csv"
    return result


def _train(
    job: dict[str, Any], work: Path, run: Path, syncer: _Syncer, command: str
) -> dict[str, Any]:
    from wipcart.agents.checkpoints import checkpoint_steps, latest_checkpoint
    from wipcart.agents.training import train

    method = job["method"]
    manifest = run / "manifest.json"
    complete = manifest.exists() and json.loads(manifest.read_text()).get("complete", False)
    if not (complete and (run / "model.zip").exists()):  # else an earlier attempt trained it
        latest = latest_checkpoint(run / "checkpoints")
        if run.exists() and (latest is None or complete):
            # Never checkpointed (train would append to its learning curve), or complete but
            # its model is gone (a complete run does not resume): train afresh.
            syncer.remove(run.relative_to(work).as_posix())
            latest, complete = None, False
        steps = 0 if latest is None else checkpoint_steps(latest)
        syncer.log({"event": "train", "from_step": steps})
        config = None
        if method["config_text"] is not None:
            config = work / "train_config.yaml"
            config.write_text(method["config_text"])
        train(
            job["env_id"],
            algo=method["algo"],
            base=method["base"],
            timesteps=method["timesteps"],
            seed=job["seed"],
            out_dir=str(run),
            config=None if config is None else str(config),
            overrides=method["set"],
            resume=latest is not None,
            n_envs=method["n_envs"],
            progress=False,
            command=command,
            on_checkpoint=lambda _run: syncer.sync(),
        )
        syncer.sync()
    done = json.loads(manifest.read_text())
    record = {
        "run_dir": run.relative_to(work).as_posix(),
        "timesteps": done["timesteps"],
        "resumed_from_step": done["resumed_from_step"],
        "final_eval_rms_m": done["final_eval"]["rms_tracking_error_m"],
    }
    if not complete:
        syncer.log({"event": "trained", "timesteps": record["timesteps"]})
    return record


class _Syncer:
    """Sends a worker's changed job files home through the sink (from any thread)."""

    def __init__(self, root: Path, sink: Any, job_id: str, files: dict[str, bytes]) -> None:
        self.root, self.sink, self.job_id = root, sink, job_id
        self.lock = threading.Lock()
        self.seen: dict[str, tuple[int, int]] = {}
        for rel, data in files.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_bytes(data)
            self.seen[rel] = _key(root / rel)
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        # Benchmark episodes and TensorBoard logs between checkpoints; a failure here shows
        # up again in the next sync of the job's own thread.
        while not self.stopping.wait(SYNC_INTERVAL_S):
            try:
                self.sync()
            except Exception:
                pass

    def stop(self) -> None:
        """End the background syncs (the caller syncs once more)."""
        self.stopping.set()
        self.thread.join()

    def sync(self) -> None:
        """Send every file changed since the last sync, and wait until the sink wrote them."""
        import ray

        with self.lock:
            changed = []
            for path in sorted(self.root.rglob("*")):
                rel = path.relative_to(self.root).as_posix()
                # ".tmp" files are write_atomic's, about to be renamed.
                if ".tmp" in path.name or not path.is_file():
                    continue
                try:
                    key = _key(path)
                    if self.seen.get(rel) == key:
                        continue
                    data = path.read_bytes()
                except FileNotFoundError:  # renamed away meanwhile; its successor is sent
                    continue
                if path.suffix == ".csv":  # a row may be half appended: send whole rows
                    data = data[: data.rfind(b"\n") + 1]
                changed.append((rel, data, key))
            if not changed:
                return
            # A checkpoint counts once its model file exists, so that file goes last.
            changed.sort(key=lambda c: bool(CHECKPOINT_MODEL.search(c[0])))
            ray.get(self.sink.put.remote(self.job_id, [(rel, data) for rel, data, _ in changed]))
            self.seen.update({rel: key for rel, _, key in changed})

    def remove(self, rel: str) -> None:
        """Delete the folder ``rel`` here and at home."""
        import ray

        with self.lock:  # not while a background sync lists it
            shutil.rmtree(self.root / rel)
            ray.get(self.sink.remove.remote(self.job_id, rel))
            self.seen = {k: v for k, v in self.seen.items() if not k.startswith(rel + "/")}

    def log(self, event: dict[str, Any]) -> None:
        """Append an event to the job's log at home."""
        import ray

        ray.get(self.sink.log.remote(self.job_id, event))


def _key(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_size, st.st_mtime_ns
