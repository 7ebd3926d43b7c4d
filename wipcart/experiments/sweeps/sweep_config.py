"""A sweep's inputs and its directory (docs/sweeps.md): the YAML grid, its jobs, the Ray
address, and the files of ``DIR`` with their one writer, :class:`JobStore`.

Everything is checked on the driver before any job starts or any file is written. The grid is
the pydantic model :class:`SweepGrid` (:mod:`wipcart.core.validation`): unknown keys, env
ids, algorithms, baselines, empty or duplicated lists, non-integer counts, clashing method
names. Then each method's training config (``load_config`` with its ``set`` overrides, and
the PPO rollout budget), the ``stress`` kwargs on every env, the address and ``DIR``. A
training YAML named by ``config`` is read here and its text travels with the job, so workers
need no shared filesystem. What only the SB3 constructor can judge (an unknown
hyperparameter name) fails its job at once.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import time
from pathlib import Path
from typing import Annotated, Any

import gymnasium as gym
import yaml
from pydantic import BeforeValidator, Field, StrictStr, model_validator

from wipcart.agents.algorithms import ALGOS
from wipcart.agents.checkpoints import CHECKPOINT_FILE, CHECKPOINT_MODEL
from wipcart.agents.config import check_combination, load_config
from wipcart.agents.policies import PRETRAINED
from wipcart.baselines import VARIANTS
from wipcart.core.checks import env_error_text, one_line
from wipcart.core.errors import UsageError
from wipcart.core.files import json_text, read_json_object, write_atomic, write_text_atomic
from wipcart.core.validation import Section, Wording, checked, choice, explained, number, validate
from wipcart.envs.params import SPLIT_NAMES
from wipcart.envs.scenarios import check_env_id

# A method's name labels its controller and names its training directory (the harness labels
# a model by that directory): it has to be a plain file name.
LABEL = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"
STRESS = "stress"  # the job's benchmark under the config's `stress` kwargs, beside its splits
DONE = "done.json"  # written last: a job is finished exactly when it exists
JOB_LOG = "log.jsonl"  # one line per attempt, training session, split and end; never shipped
CONNECT_TIMEOUT_S = 3.0


class SweepError(UsageError):
    """Bad sweep input (config, output directory, Ray address); raised before any job starts."""


def _entries(kind: Any, example: str) -> Any:
    """A non-empty list of ``kind``: an empty one is refused (leave an optional key out)."""
    return explained(
        Annotated[list[kind], Field(min_length=1)], f"a non-empty list, e.g. {example}"
    )


def _no_split(stress: dict[Any, Any]) -> None:
    if "split" in stress:
        raise ValueError("`stress` may not set 'split': the stress benchmark runs on 'test'")


Count = number(whole=True, ge=1)
Seed = number(whole=True, ge=0)
Label = explained(
    Annotated[StrictStr, Field(pattern=LABEL)], "a plain name (letters, digits, _ . -)"
)
# The --set overrides of wipcart train, applied by load_config.
Overrides = explained(list[explained(StrictStr, '"key=value" text')], 'a list of "key=value" texts')
EnvId = Annotated[explained(StrictStr, "an env id"), checked(check_env_id)]
Stress = Annotated[
    explained(
        Annotated[dict[Any, Any], Field(min_length=1)],
        "a mapping of env kwargs, e.g. {sensor_noise_scale: 2, action_delay_steps: 3}",
    ),
    checked(_no_split),
]


class Method(Section):
    """A learned method of the grid: trained once per seed and env, then benchmarked."""

    name: Label
    algo: choice(ALGOS)
    # null is pure RL, as `none` is.
    base: Annotated[
        choice(["none", *sorted(VARIANTS)]), BeforeValidator(lambda b: "none" if b is None else b)
    ]
    timesteps: Count | None = None  # None: the training config's
    n_envs: Count | None = None
    config: explained(StrictStr, "the path of a training YAML") | None = None
    set: Annotated[Overrides, BeforeValidator(lambda s: s or [])] = Field(default_factory=list)


class SweepGrid(Section):
    """The YAML grid (docs/sweeps.md, "The YAML grid")."""

    name: Label
    envs: _entries(EnvId, "[wipcart/PullCart-v2]")
    seeds: _entries(Seed, "[0, 1, 2]") = Field(default_factory=list)
    episodes: Count
    splits: _entries(choice(SPLIT_NAMES), "[test, ood]") = Field(default_factory=lambda: ["test"])
    benchmark_seed: Seed = 0
    classical: _entries(choice(sorted(VARIANTS)), "[lqr_dob_ff]") = Field(default_factory=list)
    methods: _entries(Method, "[{name: residual, algo: ars, base: lqr_dob_ff}]") = Field(
        default_factory=list
    )
    stress: Stress | None = None

    @model_validator(mode="after")
    def _runnable(self) -> SweepGrid:
        if not self.classical and not self.methods:
            raise ValueError(
                "the sweep has nothing to run; list `classical` controllers or `methods`"
            )
        if self.methods and not self.seeds:
            raise ValueError("the sweep config needs `seeds`, a non-empty list, for its methods")
        for key in ("envs", "seeds", "splits", "classical"):
            _unique(getattr(self, key), key)
        labels = [m.name for m in self.methods]
        _unique(labels, "method names")
        clash = sorted(set(labels) & (set(VARIANTS) | set(PRETRAINED)))
        if clash:
            raise ValueError(
                f"method name(s) {clash} are controller names of wipcart; rename the method(s), "
                "e.g. residual_ppo, so the leaderboard can tell them apart"
            )
        return self


def load_sweep(path: str | Path) -> dict[str, Any]:
    """Read and validate a sweep YAML; return its normalised form (stored as ``sweep.json``).

    Parameters
    ----------
    path : str or Path
        The sweep's YAML file (docs/sweeps.md, "The YAML grid").

    Returns
    -------
    dict
        Every key of :class:`SweepGrid` with defaults filled in; each method has every key of
        :class:`Method` plus ``config_text``, the text of its training YAML (or None).

    Raises
    ------
    SweepError
        If the file cannot be read or anything in it is invalid; the message names the fix.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, ValueError, yaml.YAMLError) as err:  # ValueError: not even text
        raise SweepError(f"cannot read sweep config {path}: {one_line(err)}") from err
    hint = "; see docs/sweeps.md for the format"
    wording = Wording(source=str(path), noun="sweep", unknown_hint=hint, missing_hint=hint)
    cfg = validate(SweepGrid, data, SweepError, wording).model_dump()
    cfg["methods"] = [_with_config_text(m, i, path.parent) for i, m in enumerate(cfg["methods"])]
    _check_stress(cfg["stress"], cfg["envs"])
    for method in cfg["methods"]:
        for env_id in cfg["envs"]:
            _check_training(method, env_id)
    return cfg


def same_sweep(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The top-level keys on which two normalised configs differ (a moved but unchanged
    training YAML does not count: its text does)."""

    def strip(cfg: dict[str, Any]) -> dict[str, Any]:
        methods = [{k: v for k, v in m.items() if k != "config"} for m in cfg.get("methods", [])]
        return {**cfg, "methods": methods}

    a, b = strip(old), strip(new)
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def env_tag(env_id: str) -> str:
    """``wipcart/PullCart-v1`` -> ``PullCart-v1``: the env's part of a job id."""
    return env_id.split("/", 1)[-1]


def plan_jobs(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    """The sweep's jobs, training jobs first (the longest go first, shortening the sweep).

    Returns
    -------
    list of dict
        Each with ``job_id``, ``kind`` (``"train"`` or ``"classical"``), ``env_id``,
        ``controller`` (its label in the leaderboard), ``seed`` (None for a classical
        controller), ``episodes``, ``splits``, ``benchmark_seed`` and, for training,
        ``method`` (the method's entry of the config).
    """
    common = {k: cfg.get(k) for k in ("episodes", "splits", "benchmark_seed", "stress")}
    envs = cfg["envs"]
    grid = [(e, m["name"], seed, m) for e in envs for m in cfg["methods"] for seed in cfg["seeds"]]
    grid += [(e, name, None, None) for e in envs for name in cfg["classical"]]
    jobs = []
    for env_id, ctrl, seed, method in grid:
        job_id = f"{env_tag(env_id)}__{ctrl}" + ("" if seed is None else f"__seed{seed}")
        kind = "classical" if method is None else "train"
        job = {"job_id": job_id, "kind": kind, "env_id": env_id, "controller": ctrl, "seed": seed}
        jobs.append({**job, **common, **({} if method is None else {"method": method})})
    return jobs


def _unique(values: list[Any], key: str) -> None:
    dups = sorted({str(v) for v in values if values.count(v) > 1})
    if dups:
        raise ValueError(f"{key} must be unique, but {dups} appear more than once; drop repeats")


def _check_stress(stress: dict[str, Any] | None, envs: list[str]) -> None:
    """The env kwargs of the stress benchmark (None: no stress column), checked as
    ``gym.make`` and a reset of every env of the sweep check them."""
    if stress is None:
        return
    for env_id in envs:
        try:
            env = gym.make(env_id, split="test", **stress)
            env.reset(seed=0)
            env.close()
        except (TypeError, ValueError) as err:
            raise SweepError(f"`stress` on {env_id}: {env_error_text(err)}") from err


def _with_config_text(method: dict[str, Any], index: int, root: Path) -> dict[str, Any]:
    """``method`` with ``config_text``, the text of its training YAML (None: the shipped one),
    read relative to the sweep YAML so that a sweep folder can be moved with its configs."""
    config, text = method["config"], None
    if config is not None:
        file = Path(config) if Path(config).is_absolute() else root / config
        try:
            text = file.read_text()
        except OSError as err:
            raise SweepError(
                f"methods[{index}] ({method['name']}): cannot read training config {file}: {err}"
            ) from err
    fields = {k: v for k, v in method.items() if k != "set"}
    return {**fields, "config_text": text, "set": method["set"]}


def _check_training(method: dict[str, Any], env_id: str) -> None:
    """The training config a job will use, checked as ``train`` checks it before any model."""
    from wipcart.agents.training import check_budget, check_env_kwargs  # train's own checks

    try:
        # The text the worker will get, not the file, under the name the user wrote.
        text = method["config_text"]
        cfg = load_config(method["algo"], env_id, method["config"], method["set"], text)
        if method["n_envs"] is not None:
            cfg["n_envs"] = method["n_envs"]
        if method["timesteps"] is not None:
            cfg["n_timesteps"] = method["timesteps"]
        check_budget(method["algo"], cfg)
        check_combination(method["algo"], None if method["base"] == "none" else method["base"], cfg)
        check_env_kwargs(env_id, cfg.get("env_kwargs", {}))
    except UsageError as err:
        raise SweepError(f"method {method['name']} on {env_id}: {err}") from err


def check_connection(address: str | None, num_cpus: int | None) -> str | None:
    """The Ray address to join (None: start one in-process), checked with a TCP connection.

    ``ray.init`` on a dead address can hang instead of failing, so a connection must open
    within ``CONNECT_TIMEOUT_S``; ``address`` defaults to the ``RAY_ADDRESS`` variable.
    """
    address = address or os.environ.get("RAY_ADDRESS") or None
    if num_cpus is not None and (isinstance(num_cpus, bool) or num_cpus < 1):
        raise SweepError(f"--num-cpus must be a whole number >= 1, got {num_cpus!r}")
    if address in (None, "local"):
        return None
    if num_cpus is not None:
        raise SweepError(
            "--num-cpus sizes the in-process Ray only; drop it with --address (a cluster's "
            "CPUs are set by `ray start --num-cpus` on each node)"
        )
    if address.startswith("ray://"):
        raise SweepError(
            f"--address {address}: Ray Client is not supported (results are written by an actor "
            "on the driver's node, which a client is not); run `wipcart sweep` on a node of the "
            "cluster with --address HEAD:6379"
        )
    if address == "auto":
        return address  # ray.init finds a cluster on this machine, or fails at once
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise SweepError(f"--address takes HOST:PORT, e.g. 10.0.0.5:6379, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise SweepError(
            f"no Ray cluster answers at {address} ({err}); start one there with "
            f"`ray start --head --port {port}`, check host, port and firewall, or drop "
            "--address (and unset RAY_ADDRESS) to run on this machine"
        ) from err
    return address


def check_out_dir(out: Path, cfg: dict[str, Any]) -> None:
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out} is a file; give a folder (e.g. --out results)")
    if (out / "sweep.json").exists():
        old = stored_config(out)
        if diff := same_sweep(old, cfg):
            raise SweepError(
                f"{out} holds sweep {old.get('name')!r} with other settings ({', '.join(diff)} "
                "differ); choose another --out, or restore that config to resume it"
            )
    elif out.exists() and any(out.iterdir()):
        raise SweepError(f"{out} is not empty and holds no sweep; choose a new or empty --out")


def stored_config(out: Path) -> dict[str, Any]:
    """The normalised config in ``out/sweep.json``; SweepError if that file is damaged."""
    try:
        cfg = read_json_object(out / "sweep.json")["config"]
        if not isinstance(cfg, dict):
            raise ValueError("its config is not a mapping")
    except (OSError, ValueError, KeyError) as err:
        raise SweepError(
            f"{out}/sweep.json is damaged ({err!r}); without it the folder's jobs cannot be "
            "read: run the sweep again into a new --out"
        ) from err
    return cfg


def write_settings(out: Path, cfg: dict[str, Any], config_path: Path) -> None:
    from wipcart.core.version import __version__

    (out / "jobs").mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "sweep.yaml", config_path.read_text())  # the user's copy, to read
    write_text_atomic(
        out / "sweep.json", json_text({"config": cfg, "wipcart_version": __version__})
    )


def read_done(out: Path, job_id: str) -> dict[str, Any] | None:
    """The job's ``done.json``; None if it is missing or unreadable (the job runs again)."""
    try:
        record = read_json_object(out / "jobs" / job_id / DONE)
    except (OSError, ValueError):
        return None
    return record if "status" in record else None


class JobStore:
    """The one writer of ``DIR/jobs/``: :mod:`.sweep` runs it as an actor on the driver's node."""

    def __init__(self, out: str) -> None:
        self.jobs = Path(out) / "jobs"
        self.active: set[str] = set()

    def begin(self, job_id: str, node: str, pid: int) -> dict[str, bytes]:
        """Start an attempt (by worker ``pid`` on ``node``): drop ``done.json``, log the
        attempt; return the job's files to resume from."""
        folder = self.jobs / job_id
        folder.mkdir(parents=True, exist_ok=True)
        (folder / DONE).unlink(missing_ok=True)
        self.active.add(job_id)
        n = self._attempts(job_id) + 1
        self.log(job_id, {"event": "attempt", "attempt": n, "node": node, "pid": pid})
        return _pack(folder)

    def put(self, job_id: str, files: list[tuple[str, bytes]]) -> None:
        """Write files, in the order given (a checkpoint's model file comes last)."""
        folder = (self.jobs / job_id).resolve()
        for rel, data in files:
            path = (folder / rel).resolve()
            if not path.is_relative_to(folder):
                raise ValueError(f"refusing to write {rel!r} outside {folder}")
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, lambda tmp, data=data: Path(tmp).write_bytes(data))

    def remove(self, job_id: str, rel: str) -> None:
        """Delete a subfolder (a training run restarted from scratch)."""
        shutil.rmtree(self.jobs / job_id / rel, ignore_errors=True)

    def log(self, job_id: str, event: dict[str, Any]) -> None:
        """Append one event to the job's ``log.jsonl``."""
        line = json.dumps({"time": time.strftime("%Y-%m-%dT%H:%M:%S"), **event})
        with open(self.jobs / job_id / JOB_LOG, "a") as fh:
            fh.write(line + "\n")

    def finish(self, job_id: str, record: dict[str, Any]) -> dict[str, Any]:
        """Write ``done.json`` (last) with the number of attempts; return it."""
        record = {**record, "attempts": self._attempts(job_id)}
        self.log(job_id, {"event": "done", "status": record["status"]})
        write_text_atomic(self.jobs / job_id / DONE, json_text(record))
        self.active.discard(job_id)
        return record

    def running(self) -> int:
        """Jobs between ``begin`` and ``finish``."""
        return len(self.active)

    def _attempts(self, job_id: str) -> int:
        path = self.jobs / job_id / JOB_LOG
        lines = path.read_text().splitlines() if path.exists() else []
        return sum('"event": "attempt"' in line for line in lines)  # a torn last line too


def _pack(folder: Path) -> dict[str, bytes]:
    """A job's files for its worker: all but the logs and checkpoints older than the newest."""
    files = [p for p in folder.rglob("*") if p.is_file() and ".tmp" not in p.name]
    steps = [int(m.group(1)) for p in files if (m := CHECKPOINT_MODEL.search(p.name))]
    newest = max(steps, default=None)
    out = {}
    for p in files:
        rel = p.relative_to(folder).as_posix()
        m = CHECKPOINT_FILE.search(p.name)
        if rel in (DONE, JOB_LOG) or (m and int(m.group(1)) != newest):
            continue
        out[rel] = p.read_bytes()
    return out
