"""The handlers of the ``wipcart`` subcommands: each reads its parsed arguments, calls the
package and prints the result (:mod:`wipcart.cli` parses and reports errors)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from wipcart.core.checks import parse_float_values, parse_yaml_values
from wipcart.core.errors import UsageError
from wipcart.core.files import json_text, write_text_atomic
from wipcart.core.tables import text_table
from wipcart.envs.scenarios import ENV_IDS


def cmd_envs(args: argparse.Namespace) -> int:
    from wipcart.envs import scenarios

    for module in args.modules:
        scenarios.import_registering(
            module,
            UsageError,
            lambda raised, module=module: (
                f"--import {module}: importing it raised {raised} "
                "(a module of the working folder needs PYTHONPATH=.)"
            ),
        )
    for env_id in ENV_IDS:
        print(env_id)
    own = scenarios.own_env_ids(UsageError)
    rows = [(env_id, f"your own: scenario {s}, version {v}") for env_id, s, v in own]
    for line in text_table(rows):
        print(line)
    return 0


def cmd_controllers(args: argparse.Namespace) -> int:
    from wipcart.agents import external
    from wipcart.agents.policies import PRETRAINED_ABOUT
    from wipcart.baselines import VARIANTS

    rows = [(name, v.label) for name, v in VARIANTS.items()]
    rows += list(PRETRAINED_ABOUT.items())
    rows += [
        (name, f"registered by {ep.dist.name if ep.dist else 'a package'}: {ep.value}")
        for name, ep in sorted(external.registered().items())
    ]
    rows += [
        ("path/to/model.zip", "a policy saved by `wipcart train` (or its run folder)"),
        (
            "package.module:make",
            "your own controller: make(env) -> controller (docs/controllers.md)",
        ),
        ("path/to/file.py:make", "the same from a file that need not be installed"),
        ("LABEL=SPEC", "any of the above under the name LABEL in the results"),
    ]
    for line in text_table(rows):
        print(line)
    return 0


def cmd_model(args: argparse.Namespace) -> int:
    from wipcart.envs import model, params, scenarios

    scenario = scenarios.by_env_id(args.env, UsageError)
    version = scenarios.version_of(args.env)
    given = parse_float_values(args.param, "--param")
    try:
        p = params.nominal({**version.param_defaults, **scenario.param_defaults, **given})
    except ValueError as err:
        raise UsageError(str(err)) from err
    xml = model.scene_xml(
        p,
        with_cart=scenario.with_cart,
        with_ramp=scenario.with_ramp,
        integrator=version.integrator,
        imu=version.sensor_noise_scale > 0,
    )
    print(xml)
    return 0


def cmd_throughput(args: argparse.Namespace) -> int:
    from wipcart.experiments.throughput import bench

    if args.command == "bench":  # the name before `throughput`, kept working
        print("wipcart bench is deprecated: use `wipcart throughput`", file=sys.stderr)
    if args.figure and not args.num_envs:
        raise UsageError("--figure draws the batched comparison: give --num-envs N too")
    if args.figure and not args.figure.lower().endswith(".png"):
        raise UsageError(f"--figure writes a PNG; name it NAME.png, got {args.figure!r}")
    report = bench.run(steps=args.steps, repeats=args.repeats)
    if args.num_envs:
        from wipcart.experiments.throughput import vector

        report["batched"] = vector.run(num_envs=args.num_envs)
        if args.figure:
            vector.figure(report["batched"], args.figure)
    print(json_text(report))
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from wipcart.experiments.paper import reproduce

    start = time.perf_counter()
    result = reproduce.run(args.out, progress=not args.no_progress)
    print(json_text(result["summary"]))
    elapsed = time.perf_counter() - start
    print(
        f"wrote {args.out}/reproduction.json, reproduction.md and figures in {elapsed:.0f} s",
        file=sys.stderr,
    )
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    from wipcart.experiments.benchmark import harness

    summary = harness.benchmark(
        env_ids=_split_list(args.env),
        controllers=_split_list(args.controllers),
        env_kwargs=parse_yaml_values(args.env_arg, "--env-arg"),
        **_episode_set(args),
    )
    print(summary["markdown"])
    return 0


def cmd_robustness(args: argparse.Namespace) -> int:
    from wipcart.experiments.benchmark import robustness

    grid = robustness.run(
        _split_list(args.env),
        _split_list(args.controllers),
        noise_scales=[_number(v, "--noise-scales", float) for v in _split_list(args.noise_scales)],
        delays=[_number(v, "--delays", int) for v in _split_list(args.delays)],
        **_episode_set(args),
    )
    print(robustness.markdown(grid))
    return 0


def _episode_set(args: argparse.Namespace) -> dict[str, Any]:
    """The paired episode set's keywords of ``benchmark`` and ``robustness``."""
    return {
        "episodes": args.episodes,
        "split": args.split,
        "out_dir": args.out,
        "workers": args.workers,
        "seed": args.seed,
        "progress": not args.no_progress,
    }


def _number(text: str, option: str, kind: type) -> Any:
    try:
        return kind(text)
    except ValueError as err:
        raise UsageError(f"{option} takes numbers ({kind.__name__}), got {text!r}") from err


def _physics_chore(args: argparse.Namespace, out: Path) -> bool:
    """The single-purpose options of ``physics-check``; True if one of them was given."""
    from wipcart.experiments.physics import physics_check, physics_runs

    if args.rates:
        paths = physics_runs.measure_rates(out)
        if not paths:
            raise UsageError(f"no run of the installed MuJoCo under {out} to time")
        print(f"measured {len(paths)} runs under {out}", file=sys.stderr)
    elif args.digests:
        Path(args.digests).write_text(json_text(physics_runs.digests()))
        print(f"wrote {args.digests}", file=sys.stderr)
    elif args.grip_event:
        print(f"wrote {out / physics_check.grip_figure(out)}", file=sys.stderr)
    else:
        return False
    return True


def cmd_physics_check(args: argparse.Namespace) -> int:
    from wipcart.experiments.benchmark import specs
    from wipcart.experiments.physics import physics_check, physics_runs

    out = Path(args.out)
    if _physics_chore(args, out):
        return 0
    controllers = _split_list(args.controllers)
    env_ids = [env_id for env_id, _ in physics_runs.EPISODE_SET]
    specs.validate(env_ids, controllers, episodes=1, workers=args.workers, split=physics_runs.SPLIT)
    settings = _split_list(args.setting) if args.setting else list(physics_runs.SETTINGS)
    bases = _split_list(args.physics)
    reference = args.reference or physics_check.REFERENCE_RELEASE
    text = physics_check.check(
        out,
        bases,
        settings,
        controllers,
        workers=args.workers,
        reference_release=reference,
        episode_set=args.episode_set,
    )
    print(text)
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from wipcart.experiments.benchmark import evaluate, video

    film = video.from_options(
        args.video, window=args.video_window, fps=args.video_fps, size=args.video_size
    )
    if args.out:  # made before the episodes: a folder that cannot be one fails in seconds
        Path(args.out).mkdir(parents=True, exist_ok=True)
    result = evaluate.evaluate(
        args.env,
        args.controller,
        episodes=args.episodes,
        split=args.split,
        seed=args.seed,
        video=film,
        env_kwargs=parse_yaml_values(args.env_arg, "--env-arg"),
    )
    text = json_text(result)
    print(text)
    if args.out:
        write_text_atomic(Path(args.out) / "evaluate.json", text)
    print(evaluate.summary_line(result), file=sys.stderr)
    return 0


def cmd_snapshot(args: argparse.Namespace) -> int:
    from wipcart.experiments.benchmark import evaluate

    print(
        evaluate.snapshot(
            args.env,
            args.out,
            controller=args.controller,
            time_s=args.time,
            width=args.width,
            height=args.height,
        )
    )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from wipcart.agents import training
    from wipcart.experiments.benchmark import plots

    result = training.train(
        env_id=args.env,
        algo=args.algo,
        base=args.base,
        timesteps=args.timesteps,
        seed=args.seed,
        out_dir=args.out,
        config=args.config,
        overrides=args.set,
        resume=args.resume,
        n_envs=args.n_envs,
        num_envs=args.num_envs,
        num_threads=args.num_threads,
        progress=not args.no_progress,
        command=" ".join(["wipcart", *args.argv]),
    )
    plots.plot_learning_curve(Path(result["out"]))
    print(json_text(result))
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from wipcart.calibration import tune

    counts = {n: getattr(args, n) for n in ("trials", "episodes", "validation_episodes")}
    result = tune.search(
        args.env,
        seed=args.seed,
        workers=args.workers,
        params=parse_float_values(args.param, "--param"),
        **{n: v for n, v in counts.items() if not isinstance(v, TuneDefault)},  # else its own
        log_dir=Path(args.out) if args.out else None,
        progress=not args.no_progress,
    )
    if args.write:
        tune.write_entry(result["entry"])
    if args.out:
        print(f"wrote {result['trial_log']}", file=sys.stderr)
    print(json_text(result["entry"]))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from wipcart.experiments.sweeps import sweep

    result = sweep.run_sweep(
        args.config,
        args.out,
        address=args.address,
        num_cpus=args.num_cpus,
        progress=not args.no_progress,
    )
    print(json_text({k: v for k, v in result.items() if k != "leaderboard"}))
    print(f"leaderboard: {Path(args.out) / 'leaderboard' / 'leaderboard.md'}", file=sys.stderr)
    return 1 if result.get("failed") else 0


def cmd_leaderboard(args: argparse.Namespace) -> int:
    from wipcart.experiments.sweeps import leaderboard

    leaderboard.write_leaderboard(args.dir)
    print((Path(args.dir) / "leaderboard" / "leaderboard.md").read_text())
    return 0


def cmd_ship(args: argparse.Namespace) -> int:
    from wipcart.experiments.sweeps import shipping

    print(json_text(shipping.ship(args.dir, args.method, args.name)))
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    from wipcart.calibration import identify
    from wipcart.envs import params

    try:  # a robot the baseline's design cannot take says why, too
        p = params.nominal(parse_float_values(args.param, "--param"))
        entry = {**identify.identify(p), "command": " ".join(["wipcart", *args.argv])}
    except ValueError as err:
        raise UsageError(str(err)) from err
    if args.write:
        identify.write_entry(entry)
    print(json_text(entry))
    return 0


def _split_list(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError(f"expected a comma-separated list, got {text!r}")
    return items


class TuneDefault:
    """The :mod:`wipcart.calibration.tune` constant ``name`` as a default of ``wipcart tune``,
    imported only when ``--help`` shows it: every command would pay that import (seconds)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __str__(self) -> str:
        from wipcart.calibration import tune

        return str(getattr(tune, self.name))
