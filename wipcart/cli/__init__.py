"""The ``wipcart`` command line (also ``python -m wipcart``): the parser and the error
reporting; :mod:`wipcart.cli.commands` holds each subcommand's handler.

Subcommands: ``envs`` (list ids), ``controllers`` (list controller names), ``model``
(print a scene's MJCF), ``throughput`` (env steps/s; ``bench``, its deprecated name),
``reproduce`` (the paper's experiments), ``identify`` (D by experiment), ``tune`` (the
tuned classical row), ``benchmark`` (paired evaluation of controllers), ``robustness``
(controllers over a grid of sensor noise and delay), ``evaluate`` (one controller,
optional video), ``snapshot`` (a PNG of a scene), ``train`` (learned residual or pure RL
policies), ``sweep`` (a grid of trainings and benchmarks on Ray), ``leaderboard`` (its
tables across seeds), ``ship`` (a sweep's median seed as a shipped policy),
``physics-check`` (the physics convergence study). Errors in the user's input exit with
code 2 and a message that says how to fix it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wipcart.agents.algorithms import ALGOS
from wipcart.cli import commands as c
from wipcart.cli.commands import TuneDefault
from wipcart.core.checks import positive_number, seed_number
from wipcart.core.errors import EXTRA_OF_MODULE, UsageError, install_hint
from wipcart.core.version import __version__
from wipcart.envs.params import SPLIT_NAMES

# The env a command runs without --env: the main job's scenario at its latest version.
DEFAULT_ENV = "wipcart/PushCartRamp-v2"
# Commands whose --out names a file; every other --out is a folder.
FILE_OUTPUTS = frozenset({"snapshot"})


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults in ``--help``, but not None, a flag's False nor a required option's."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.required:
            return action.help
        return super()._get_help_string(action)


def _paired_episode_options(
    p: argparse.ArgumentParser, env: str, controllers: str, out: str, episodes: int
) -> None:
    """The options of a paired benchmark's episode set, shared by its commands."""
    p.add_argument(
        "--env", default=env, help="env id(s), comma-separated; one of your own as MODULE:ID"
    )
    p.add_argument(
        "--controllers",
        default=controllers,
        help="comma-separated: baseline names, shipped policies (*_pretrained), or paths to "
        "model.zip files written by `wipcart train`; LABEL=SPEC names one in the results "
        "(e.g. seed0=runs/a/model.zip,seed1=runs/b/model.zip)",
    )
    p.add_argument("--episodes", type=int, default=episodes, help="paired episodes per env")
    p.add_argument("--split", default="test", choices=SPLIT_NAMES, help="randomisation split")
    p.add_argument("--out", default=out, help="output directory (resumable)")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--seed", type=seed_number, default=0, help="seed of the episode set")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _env_arg_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--env-arg",
        action="append",
        metavar="KEY=VALUE",
        help="gym.make keyword (YAML value), e.g. action_delay_steps=1 or "
        "'sensor_noise_std={pitch_rad: 0.002}'",
    )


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
    for add in (
        _add_envs,
        _add_controllers,
        _add_model,
        _add_throughput,
        _add_reproduce,
        _add_benchmark,
        _add_robustness,
        _add_physics_check,
        _add_evaluate,
        _add_snapshot,
        _add_sweep,
        _add_leaderboard,
        _add_ship,
        _add_identify,
        _add_tune,
        _add_train,
    ):
        add(sub)
    return parser


def _add_envs(sub: Any) -> None:
    p = _command(sub, "envs", "list wipcart's env ids and the ids of your own registered")
    p.add_argument(
        "--import",
        dest="modules",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE first (one that calls gymnasium.register); repeatable",
    )
    p.set_defaults(func=c.cmd_envs)


def _add_controllers(sub: Any) -> None:
    p = _command(sub, "controllers", "list the controllers --controllers accepts, one line each")
    p.set_defaults(func=c.cmd_controllers)


def _add_model(sub: Any) -> None:
    p = _command(sub, "model", "print the MJCF of a scenario's scene")
    p.add_argument("--env", default=DEFAULT_ENV, help="env id")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="parameter override")
    p.set_defaults(func=c.cmd_model)


def _add_throughput(sub: Any) -> None:
    summary = "env steps/s against a bare replay of its episodes (JSON); `bench` is an old name"
    p = sub.add_parser(
        "throughput",
        aliases=["bench"],
        help=summary,
        description=summary,
        formatter_class=_HelpFormatter,
    )
    p.add_argument("--steps", type=int, default=20000, help="steps per measurement")
    p.add_argument("--repeats", type=int, default=3, help="measurements per id (medians)")
    p.add_argument(
        "--num-envs",
        type=int,
        default=0,
        help="also run the batched env against SyncVectorEnv, AsyncVectorEnv and a bare "
        "replay at this many worlds, 1000 steps each (0: not)",
    )
    p.add_argument(
        "--figure",
        default=None,
        metavar="PNG",
        help="draw the batched comparison (needs --num-envs) to this PNG",
    )
    p.set_defaults(func=c.cmd_throughput)


def _add_reproduce(sub: Any) -> None:
    p = _command(sub, "reproduce", "run the paper's experiments; write a report")
    p.add_argument("--out", default="reproduction", help="output directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=c.cmd_reproduce)


def _add_benchmark(sub: Any) -> None:
    p = _command(sub, "benchmark", "paired evaluation of controllers on scenarios")
    _paired_episode_options(p, DEFAULT_ENV, "lqr,lqr_dob_ff,lqr_dob_ff_exact", "benchmark", 100)
    _env_arg_option(p)
    p.set_defaults(func=c.cmd_benchmark)


def _add_robustness(sub: Any) -> None:
    p = _command(sub, "robustness", "controllers over a grid of sensor noise and delay")
    _paired_episode_options(p, DEFAULT_ENV, "lqr_dob_ff", "robustness", 20)
    p.add_argument(
        "--noise-scales", default="0,0.5,1,2,4", help="sensor_noise_scale values, comma-separated"
    )
    p.add_argument("--delays", default="0,1,2,3", help="action_delay_steps values, comma-separated")
    p.set_defaults(func=c.cmd_robustness)


def _add_physics_check(sub: Any) -> None:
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
    p.add_argument(
        "--out", default="docs/results/physics", help="folder of the runs and the tables"
    )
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
    p.set_defaults(func=c.cmd_physics_check)


def _add_evaluate(sub: Any) -> None:
    p = _command(sub, "evaluate", "evaluate one controller; optional video")
    p.add_argument("--env", default=DEFAULT_ENV, help="env id")
    p.add_argument("--controller", default="lqr_dob_ff", help="controller spec (see benchmark)")
    p.add_argument("--episodes", type=int, default=1, help="episodes of the benchmark's set")
    p.add_argument("--split", default="test", choices=SPLIT_NAMES, help="randomisation split")
    p.add_argument("--seed", type=seed_number, default=0, help="seed of the episode set")
    p.add_argument("--video", default=None, help="write the first episode as .mp4 or .gif")
    p.add_argument(
        "--video-window",
        default=None,
        metavar="START:END",
        help="seconds of the episode to film, e.g. 1:7 (default: all of it)",
    )
    p.add_argument(
        "--video-fps",
        type=float,
        default=None,
        help="frames per second of episode time, dividing the steps per second (100 at 10 ms) "
        "into whole steps (default: 25 for .mp4, 12.5 for .gif)",
    )
    p.add_argument(
        "--video-size",
        default=None,
        metavar="WIDTHxHEIGHT",
        help="frame size in pixels, e.g. 400x300 (default: 480x272; an .mp4's multiples of 8)",
    )
    _env_arg_option(p)
    p.add_argument("--out", default=None, help="folder for evaluate.json (default: stdout only)")
    p.set_defaults(func=c.cmd_evaluate)


def _add_snapshot(sub: Any) -> None:
    p = _command(sub, "snapshot", "render a PNG (or JPEG) of the nominal episode at a time")
    p.add_argument("--env", default=DEFAULT_ENV, help="env id")
    p.add_argument("--out", required=True, help="image file to write: .png, .jpg or .jpeg")
    p.add_argument("--controller", default="lqr_dob_ff", help="controller spec (see benchmark)")
    p.add_argument("--time", type=float, default=0.0, help="seconds into the episode")
    p.add_argument("--width", type=positive_number, default=640, help="pixels")
    p.add_argument("--height", type=positive_number, default=360, help="pixels")
    p.set_defaults(func=c.cmd_snapshot)


def _add_sweep(sub: Any) -> None:
    p = _command(
        sub, "sweep", "train and benchmark a YAML grid of jobs on Ray (local or a cluster)"
    )
    p.add_argument("config", help="sweep YAML (see docs/sweeps.md)")
    p.add_argument("--out", required=True, help="output directory (resumable)")
    p.add_argument(
        "--address", default=None, help="Ray cluster address (default: RAY_ADDRESS or local)"
    )
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray (default: all)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=c.cmd_sweep)


def _add_leaderboard(sub: Any) -> None:
    p = _command(sub, "leaderboard", "tables and figures of a sweep directory, across seeds")
    p.add_argument("dir", help="a directory written by `wipcart sweep`")
    p.set_defaults(func=c.cmd_leaderboard)


def _add_ship(sub: Any) -> None:
    p = _command(sub, "ship", "ship a sweep's median training seed per env as a pretrained policy")
    p.add_argument("dir", help="a directory written by `wipcart sweep`")
    p.add_argument("--method", required=True, help="a learned method of the sweep")
    p.add_argument(
        "--name", required=True, help="pretrained directory: residual, residual_tuned, pure_rl"
    )
    p.set_defaults(func=c.cmd_ship)


def _add_identify(sub: Any) -> None:
    p = _command(
        sub, "identify", "identify the disturbance direction D by experiment (the paper's way)"
    )
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="robot parameter")
    p.add_argument(
        "--write", action="store_true", help="store the result in the shipped calibration data"
    )
    p.set_defaults(func=c.cmd_identify)


def _add_tune(sub: Any) -> None:
    p = _command(
        sub, "tune", "search lqr_dob_ff_tuned's gains, observer and feedforward (train split)"
    )
    p.add_argument("--env", default=DEFAULT_ENV, help="env id")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="nominal parameter")
    p.add_argument("--trials", type=int, default=TuneDefault("TRIALS"), help="Optuna trials")
    episodes = TuneDefault("TUNING_EPISODES")
    p.add_argument("--episodes", type=int, default=episodes, help="train episodes per trial")
    p.add_argument("--seed", type=seed_number, default=0, help="sampler seed")
    p.add_argument("--workers", type=int, default=2, help="processes running episodes")
    p.add_argument(
        "--validation-episodes",
        type=int,
        default=TuneDefault("VALIDATION_EPISODES"),
        help="other train episodes on which the best trials and the starting settings are checked",
    )
    p.add_argument("--out", default=None, help="directory for the trial log (CSV)")
    p.add_argument("--write", action="store_true", help="store the result in the shipped data")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=c.cmd_tune)


def _add_train(sub: Any) -> None:
    p = _command(sub, "train", "train an SB3 policy (residual on a baseline, or pure RL)")
    p.add_argument("--env", default=DEFAULT_ENV, help="env id")
    p.add_argument(
        "--algo", default="ars", choices=sorted(ALGOS), help="learning algorithm (ars: shipped)"
    )
    p.add_argument(
        "--base",
        default="lqr_dob_ff",
        help="controller under the residual: a baseline name, your own as module:make or "
        "file.py:make (docs/controllers.md), or 'none'",
    )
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
    p.add_argument(
        "--n-envs",
        type=int,
        default=None,
        help="copies of the env in SB3's DummyVecEnv, stepped one after another on one thread "
        "(default: the config's n_envs)",
    )
    p.add_argument(
        "--num-envs",
        type=int,
        default=None,
        help="train on N worlds of the batched env instead (wipcart.envs.vector, MuJoCo's "
        "batch stepping, as gym.make_vec's num_envs; each world with its own base "
        "controller); ARS then runs its candidates' episodes in parallel worlds "
        "(docs/vector.md, 'Training on the batched env')",
    )
    p.add_argument(
        "--num-threads",
        type=int,
        default=None,
        help="threads stepping the batched env's worlds, the caller's included (needs "
        "--num-envs; default 1; threads beyond the worlds are not used)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=c.cmd_train)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wipcart`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        out = getattr(args, "out", None)
        if out == "":  # Path("") is the working directory
            raise UsageError("--out is empty; name a folder or file, e.g. --out results")
        if out and args.command not in FILE_OUTPUTS and Path(out).is_file():
            raise UsageError(f"--out {out} is a file; give a folder (e.g. --out results)")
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
