"""The ``wipcart`` command line (also ``python -m wipcart``).

Subcommands: ``envs`` (list ids), ``model`` (print a scene's MJCF), ``bench``
(throughput), ``reproduce`` (the paper's experiments), ``identify`` (D by
experiment), ``benchmark`` (paired evaluation of controllers), ``evaluate`` (one
controller, optional video), ``snapshot`` (a PNG of a scene), ``train`` (learned
residual or pure RL policies). Errors in the user's input exit with code 2 and
a message that says how to fix it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from wipcart.core.checks import parse_assignments
from wipcart.core.errors import UsageError
from wipcart.core.version import __version__
from wipcart.envs.scenarios import ENV_IDS


def _cmd_envs(args: argparse.Namespace) -> int:
    for env_id in ENV_IDS:
        print(env_id)
    return 0


def _cmd_model(args: argparse.Namespace) -> int:
    from wipcart.envs import model, params, scenarios

    scenario = scenarios.by_env_id(args.env, UsageError)
    try:
        p = params.nominal({**scenario.param_defaults, **_parse_params(args.param)})
    except ValueError as err:
        raise UsageError(str(err)) from err
    print(model.scene_xml(p, with_cart=scenario.with_cart, with_ramp=scenario.with_ramp))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from wipcart.experiments import bench

    report = bench.run(steps=args.steps, repeats=args.repeats)
    print(json.dumps(report, indent=2))
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from wipcart.experiments import reproduce

    result = reproduce.run(args.out)
    print(json.dumps(result["summary"], indent=2))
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
    )
    print(summary["markdown"])
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from wipcart.experiments import evaluate

    result = evaluate.evaluate(
        env_id=args.env,
        controller=args.controller,
        episodes=args.episodes,
        split=args.split,
        seed=args.seed,
        video=args.video,
    )
    print(json.dumps(result, indent=2))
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
    print(json.dumps(result, indent=2))
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
    from wipcart.calibration import identify
    from wipcart.envs import params

    try:
        p = params.nominal(_parse_params(args.param))
    except ValueError as err:
        raise UsageError(str(err)) from err
    entry = identify.identify(p)
    if args.write:
        identify.write_entry(entry)
    print(json.dumps(entry, indent=2))
    return 0


def _split_list(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError(f"expected a comma-separated list, got {text!r}")
    return items


def _parse_params(pairs: Sequence[str] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for key, value in parse_assignments(pairs, "--param").items():
        try:
            out[key] = float(value)
        except ValueError:
            raise UsageError(f"--param {key} needs a number, got {value!r}") from None
    return out


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``wipcart`` command."""
    parser = argparse.ArgumentParser(
        prog="wipcart",
        description="Wheeled inverted pendulum pushing/pulling a cart: envs, paper baseline, "
        "benchmark and training.",
    )
    parser.add_argument("--version", action="version", version=f"wipcart {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("envs", help="list the registered env ids")
    p.set_defaults(func=_cmd_envs)

    p = sub.add_parser("model", help="print the MJCF of a scenario's scene")
    p.add_argument("--env", default="wipcart/PushCartRamp-v0", help="env id")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="parameter override")
    p.set_defaults(func=_cmd_model)

    p = sub.add_parser("bench", help="throughput: env steps/s vs a bare mj_step loop (JSON)")
    p.add_argument("--steps", type=int, default=20000, help="steps per measurement")
    p.add_argument("--repeats", type=int, default=3, help="measurements per id (medians)")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("reproduce", help="run the paper's experiments; write a report")
    p.add_argument("--out", default="reproduction", help="output directory")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("benchmark", help="paired evaluation of controllers on scenarios")
    p.add_argument("--env", default="wipcart/PushCartRamp-v0", help="env id(s), comma-separated")
    p.add_argument(
        "--controllers",
        default="lqr,lqr_dob_ff,lqr_dob_ff_exact",
        help="comma-separated: baseline names, residual_pretrained, pure_rl_pretrained, or paths "
        "to model.zip files written by `wipcart train`",
    )
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--split", default="test", choices=["train", "test", "ood"])
    p.add_argument("--out", default="benchmark", help="output directory (resumable)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_benchmark)

    p = sub.add_parser("evaluate", help="evaluate one controller; optional video")
    p.add_argument("--env", default="wipcart/PushCartRamp-v0")
    p.add_argument("--controller", default="lqr_dob_ff")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--split", default="test", choices=["train", "test", "ood"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video", default=None, help="write the first episode as .mp4 or .gif")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("snapshot", help="render a PNG of the nominal episode (seed 0) at a time")
    p.add_argument("--env", default="wipcart/PushCartRamp-v0")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--controller", default="lqr_dob_ff_exact")
    p.add_argument("--time", type=float, default=0.0, help="seconds into the episode")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=360)
    p.set_defaults(func=_cmd_snapshot)

    p = sub.add_parser(
        "identify", help="identify the disturbance direction D by experiment (the paper's way)"
    )
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="robot parameter")
    p.add_argument(
        "--write", action="store_true", help="store the result in the shipped calibration data"
    )
    p.set_defaults(func=_cmd_identify)

    p = sub.add_parser("train", help="train an SB3 policy (residual on a baseline, or pure RL)")
    p.add_argument("--env", default="wipcart/PushCartRamp-v0")
    p.add_argument("--algo", default="ppo", choices=["ppo", "sac", "td3"])
    p.add_argument("--base", default="lqr_dob_ff", help="baseline under the residual, or 'none'")
    p.add_argument("--timesteps", type=int, default=None, help="default: the config's")
    p.add_argument("--seed", type=int, default=0)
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
        return int(args.func(args))
    except UsageError as err:
        print(f"wipcart {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"wipcart {args.command}: interrupted; re-run the same command to resume",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
