"""The ``wipcart`` command line (also ``python -m wipcart``).

Subcommands: ``envs`` (list ids), ``model`` (print a scene's MJCF), ``bench``
(throughput), ``reproduce`` (the paper's experiments), ``identify`` (D by
experiment), ``tune`` (the tuned classical row), ``benchmark`` (paired
evaluation of controllers), ``evaluate`` (one controller, optional video),
``snapshot`` (a PNG of a scene), ``train`` (learned residual or pure RL
policies), ``sweep`` (a grid of trainings and benchmarks on Ray), ``leaderboard``
(its tables across seeds), ``ship`` (a sweep's median seed as a shipped
policy), ``physics-check`` (the physics convergence study). Errors in the user's input
exit with code 2 and a message that says how to fix it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wipcart.agents.algorithms import ALGOS
from wipcart.core.checks import parse_float_values, parse_yaml_values, positive_number, seed_number
from wipcart.core.errors import EXTRA_OF_MODULE, UsageError, install_hint
from wipcart.core.files import json_text
from wipcart.core.version import __version__
from wipcart.envs.params import SPLIT_NAMES
from wipcart.envs.scenarios import ENV_IDS


def _cmd_envs(args: argparse.Namespace) -> int:
    for env_id in ENV_IDS:
        print(env_id)
    return 0


def _cmd_model(args: argparse.Namespace) -> int:
    from wipcart.envs import model, params, scenarios

    scenario = scenarios.by_env_id(args.env, UsageError)
    try:
        p = params.nominal({**scenario.param_defaults, **parse_float_values(args.param, "--param")})
    except ValueError as err:
        raise UsageError(str(err)) from err
    print(model.scene_xml(p, with_cart=scenario.with_cart, with_ramp=scenario.with_ramp))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from wipcart.experiments import bench

    report = bench.run(steps=args.steps, repeats=args.repeats)
    print(json_text(report))
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from wipcart.experiments import reproduce

    result = reproduce.run(args.out)
    print(json_text(result["summary"]))
    print(f"wrote {args.out}/reproduction.json, reproduction.md and figures", file=sys.stderr)
    return 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from wipcart.experiments import harness

    summary = harness.benchmark(
        env_ids=_split_list(args.env),
        controllers=_split_list(args.controllers),
        episodes=args.episodes,
        split=args.split,
        out_dir=args.out,
        workers=args.workers,
        seed=args.seed,
        progress=not args.no_progress,
        env_kwargs=parse_yaml_values(args.env_arg, "--env-arg"),
    )
    print(summary["markdown"])
    return 0


def _physics_chore(args: argparse.Namespace, out: Path) -> bool:
    """The single-purpose options of ``physics-check``; True if one of them was given."""
    from wipcart.experiments import physics_check, physics_runs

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


def _cmd_physics_check(args: argparse.Namespace) -> int:
    from wipcart.experiments import physics_check, physics_runs, specs

    out = Path(args.out)
    if _physics_chore(args, out):
        return 0
    controllers = _split_list(args.controllers)
    env_ids = [env_id for env_id, _ in physics_runs.EPISODE_SET]
    specs.validate(env_ids, controllers, 1, args.workers, physics_runs.SPLIT)
    settings = _split_list(args.setting) if args.setting else list(physics_runs.SETTINGS)
    bases = _split_list(args.physics)
    reference = args.reference or physics_check.REFERENCE_RELEASE
    text = physics_check.check(
        out, bases, settings, controllers, args.workers, reference, args.episode_set
    )
    print(text)
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from wipcart.experiments import evaluate

    result = evaluate.evaluate(
        args.env, args.controller, args.episodes, args.split, args.seed, args.video
    )
    print(json_text(result))
    return 0


def _cmd_snapshot(args: argparse.Namespace) -> int:
    from wipcart.experiments import evaluate

    print(
        evaluate.snapshot(
            args.env, args.out, args.controller, args.time, width=args.width, height=args.height
        )
    )
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from wipcart.agents import training
    from wipcart.experiments import plots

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
        progress=not args.no_progress,
        command=" ".join(["wipcart", *args.argv]),
    )
    plots.plot_learning_curve(Path(result["out"]))
    print(json_text(result))
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from wipcart.calibration import tune

    counts = {n: getattr(args, n) for n in ("trials", "episodes", "validation_episodes")}
    result = tune.search(
        args.env,
        seed=args.seed,
        workers=args.workers,
        params=parse_float_values(args.param, "--param"),
        **{n: v for n, v in counts.items() if not isinstance(v, _TuneDefault)},  # else its own
        log_dir=Path(args.out) if args.out else None,
    )
    if args.write:
        tune.write_entry(result["entry"])
    if args.out:
        print(f"wrote {result['trial_log']}", file=sys.stderr)
    print(json_text(result["entry"]))
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from wipcart.experiments import sweep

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


def _cmd_leaderboard(args: argparse.Namespace) -> int:
    from wipcart.experiments import leaderboard

    leaderboard.write_leaderboard(args.dir)
    print((Path(args.dir) / "leaderboard" / "leaderboard.md").read_text())
    return 0


def _cmd_ship(args: argparse.Namespace) -> int:
    from wipcart.experiments import shipping

    print(json_text(shipping.ship(args.dir, args.method, args.name)))
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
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


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults in ``--help``, but not None, a flag's False nor a required option's."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.required:
            return action.help
        return super()._get_help_string(action)


class _TuneDefault:
    """The :mod:`wipcart.calibration.tune` constant ``name`` as a default of ``wipcart tune``,
    imported only when ``--help`` shows it: every command would pay that import (seconds)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __str__(self) -> str:
        from wipcart.calibration import tune

        return str(getattr(tune, self.name))


def _command(sub: Any, name: str, summary: str) -> argparse.ArgumentParser:
    return sub.add_parser(name, help=summary, description=summary, formatter_class=_HelpFormatter)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``wipcart`` command."""
    parser = argparse.ArgumentParser(
        prog="wipcart",
        description="Wheeled inverted pendulum pushing/pulling a cart: envs, paper baseline, "
        "benchmark and training.",
    )
    parser.add_argument("--version", action="version", version=f"wipcart {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _command(sub, "envs", "list the registered env ids")
    p.set_defaults(func=_cmd_envs)

    p = _command(sub, "model", "print the MJCF of a scenario's scene")
    p.add_argument("--env", default="wipcart/PushCartRamp-v1", help="env id")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="parameter override")
    p.set_defaults(func=_cmd_model)

    p = _command(sub, "bench", "throughput: env steps/s vs a bare replay of its episodes (JSON)")
    p.add_argument("--steps", type=int, default=20000, help="steps per measurement")
    p.add_argument("--repeats", type=int, default=3, help="measurements per id (medians)")
    p.set_defaults(func=_cmd_bench)

    p = _command(sub, "reproduce", "run the paper's experiments; write a report")
    p.add_argument("--out", default="reproduction", help="output directory")
    p.set_defaults(func=_cmd_reproduce)

    p = _command(sub, "benchmark", "paired evaluation of controllers on scenarios")
    p.add_argument("--env", default="wipcart/PushCartRamp-v1", help="env id(s), comma-separated")
    p.add_argument(
        "--controllers",
        default="lqr,lqr_dob_ff,lqr_dob_ff_exact",
        help="comma-separated: baseline names, shipped policies (*_pretrained), or paths to "
        "model.zip files written by `wipcart train`; LABEL=SPEC names one in the results "
        "(e.g. seed0=runs/a/model.zip,seed1=runs/b/model.zip)",
    )
    p.add_argument("--episodes", type=int, default=100, help="paired episodes per env")
    p.add_argument("--split", default="test", choices=SPLIT_NAMES, help="randomisation split")
    p.add_argument("--out", default="benchmark", help="output directory (resumable)")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--seed", type=seed_number, default=0, help="seed of the episode set")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--env-arg",
        action="append",
        metavar="KEY=VALUE",
        help="gym.make keyword (YAML value), e.g. action_delay_steps=1 or "
        "'sensor_noise_std={pitch_rad: 0.002}'",
    )
    p.set_defaults(func=_cmd_benchmark)

    p = _command(
        sub, "physics-check", "the convergence study: headline figures per physics setting"
    )
    p.add_argument(
        "--physics", default="v1,euler", help="comma-separated physics the settings perturb"
    )
    p.add_argument(
        "--setting", default=None, help="comma-separated settings (default: all, docs/physics.md)"
    )
    p.add_argument(
        "--controllers",
        default="lqr_dob_ff,lqr_dob_ff_tuned,residual_pretrained,residual_tuned_pretrained",
        help="comma-separated controller specs (see benchmark)",
    )
    p.add_argument(
        "--episode-set",
        default="canonical",
        choices=["canonical", "bump1000"],
        help="canonical: 400 PushCartBump + 100 PullCart + 100 PushCartRamp test episodes; "
        "bump1000: 1000 PushCartBump test episodes",
    )
    p.add_argument("--out", default="docs/physics", help="folder of the runs and the tables")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument(
        "--reference",
        default=None,
        help="MuJoCo release whose default setting is the reference (default: the release "
        "constraints.in pins)",
    )
    p.add_argument(
        "--digests", default=None, metavar="JSON", help="only write the drift guard's digests"
    )
    p.add_argument(
        "--grip-event",
        action="store_true",
        help="only record and draw the grip force of docs/physics.md's figure (10 s)",
    )
    p.add_argument(
        "--rates",
        action="store_true",
        help="only measure again the steps/s of the installed release's runs, one at a time",
    )
    p.set_defaults(func=_cmd_physics_check)

    p = _command(sub, "evaluate", "evaluate one controller; optional video")
    p.add_argument("--env", default="wipcart/PushCartRamp-v1", help="env id")
    p.add_argument("--controller", default="lqr_dob_ff", help="controller spec (see benchmark)")
    p.add_argument("--episodes", type=int, default=1, help="episodes of the benchmark's set")
    p.add_argument("--split", default="test", choices=SPLIT_NAMES, help="randomisation split")
    p.add_argument("--seed", type=seed_number, default=0, help="seed of the episode set")
    p.add_argument("--video", default=None, help="write the first episode as .mp4 or .gif")
    p.set_defaults(func=_cmd_evaluate)

    p = _command(sub, "snapshot", "render a PNG (or JPEG) of the nominal episode at a time")
    p.add_argument("--env", default="wipcart/PushCartRamp-v1", help="env id")
    p.add_argument("--out", required=True, help="image file to write: .png, .jpg or .jpeg")
    p.add_argument("--controller", default="lqr_dob_ff", help="controller spec (see benchmark)")
    p.add_argument("--time", type=float, default=0.0, help="seconds into the episode")
    p.add_argument("--width", type=positive_number, default=640, help="pixels")
    p.add_argument("--height", type=positive_number, default=360, help="pixels")
    p.set_defaults(func=_cmd_snapshot)

    p = _command(
        sub, "sweep", "train and benchmark a YAML grid of jobs on Ray (local or a cluster)"
    )
    p.add_argument("config", help="sweep YAML (see docs/sweeps.md)")
    p.add_argument("--out", required=True, help="output directory (resumable)")
    p.add_argument(
        "--address", default=None, help="Ray cluster address (default: RAY_ADDRESS or local)"
    )
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray (default: all)")
    p.add_argument("--no-progress", action="store_true", help="no progress line")
    p.set_defaults(func=_cmd_sweep)

    p = _command(sub, "leaderboard", "tables and figures of a sweep directory, across seeds")
    p.add_argument("dir", help="a directory written by `wipcart sweep`")
    p.set_defaults(func=_cmd_leaderboard)

    p = _command(sub, "ship", "ship a sweep's median training seed per env as a pretrained policy")
    p.add_argument("dir", help="a directory written by `wipcart sweep`")
    p.add_argument("--method", required=True, help="a learned method of the sweep")
    p.add_argument(
        "--name", required=True, help="pretrained directory: residual, residual_tuned, pure_rl"
    )
    p.set_defaults(func=_cmd_ship)

    p = _command(
        sub, "identify", "identify the disturbance direction D by experiment (the paper's way)"
    )
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="robot parameter")
    p.add_argument(
        "--write", action="store_true", help="store the result in the shipped calibration data"
    )
    p.set_defaults(func=_cmd_identify)

    p = _command(
        sub, "tune", "search lqr_dob_ff_tuned's gains, observer and feedforward (train split)"
    )
    p.add_argument("--env", default="wipcart/PushCartRamp-v1", help="env id")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="nominal parameter")
    p.add_argument("--trials", type=int, default=_TuneDefault("TRIALS"), help="Optuna trials")
    episodes = _TuneDefault("TUNING_EPISODES")
    p.add_argument("--episodes", type=int, default=episodes, help="train episodes per trial")
    p.add_argument("--seed", type=seed_number, default=0, help="sampler seed")
    p.add_argument("--workers", type=int, default=2, help="processes running episodes")
    p.add_argument(
        "--validation-episodes",
        type=int,
        default=_TuneDefault("VALIDATION_EPISODES"),
        help="other train episodes on which the best trials and the starting settings are checked",
    )
    p.add_argument("--out", default=None, help="directory for the trial log (CSV)")
    p.add_argument("--write", action="store_true", help="store the result in the shipped data")
    p.set_defaults(func=_cmd_tune)

    p = _command(sub, "train", "train an SB3 policy (residual on a baseline, or pure RL)")
    p.add_argument("--env", default="wipcart/PushCartRamp-v1", help="env id")
    p.add_argument(
        "--algo", default="ars", choices=sorted(ALGOS), help="learning algorithm (ars: shipped)"
    )
    p.add_argument("--base", default="lqr_dob_ff", help="baseline under the residual, or 'none'")
    p.add_argument("--timesteps", type=int, default=None, help="default: the config's")
    p.add_argument("--seed", type=seed_number, default=0, help="training seed")
    p.add_argument("--out", default="runs/train", help="output directory")
    p.add_argument("--config", default=None, help="YAML config (default: the shipped one)")
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="config override (YAML value)"
    )
    p.add_argument(
        "--resume", action="store_true", help="continue from the last checkpoint in --out"
    )
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (default: the config's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wipcart`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if getattr(args, "out", None) == "":  # Path("") is the working directory
            raise UsageError("--out is empty; name a folder or file, e.g. --out results")
        return int(args.func(args))
    except (UsageError, OSError) as err:  # OSError: a path given is a file, or not writable
        hint = " (check the paths given: each --out a folder it can make)"
        fix = hint if isinstance(err, OSError) else ""
        print(f"wipcart {args.command}: error: {err}{fix}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as err:
        extra = EXTRA_OF_MODULE.get((err.name or "").split(".")[0])
        if extra is None:
            raise
        print(
            f"wipcart {args.command}: error: needs {err.name}: {install_hint(extra)}",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        again = "it with --resume" if args.command == "train" else "the same command"
        print(f"wipcart {args.command}: interrupted; re-run {again} to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
