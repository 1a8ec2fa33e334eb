"""Command line of afc_mj.

    afc-mj list
    afc-mj run NAME [--out DIR] [--duration S] [--no-plots] [--jobs N]
    afc-mj run --plant PLANT [--task T.toml] [--controller NAME|all|C.toml] [--out DIR]
               [--duration S] [--no-plots] [--jobs N]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import __version__, paper
from .physics.mjcf import bundled_plants
from .run import commands
from .run.loop import RunFailed
from .control.build import ENGINES
from .specs.controller import LAWS
from .specs.errors import SpecError


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="afc-mj", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"afc-mj {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the experiments, bundled plants and controllers")
    run = sub.add_parser("run", help="run an experiment headless into a folder")
    run.add_argument("name", nargs="?", help="experiment name (see `afc-mj list`), or 'paper'")
    run.add_argument("--plant", help="a plant: a bundled plant's name or a .toml path")
    run.add_argument("--task", help="with --plant: a .toml file with a [task] table (default: "
                                    "the plant file's, or the paper's for the paper's plants)")
    run.add_argument("--controller", default=None,
                     help=f"with --plant: {', '.join(LAWS)}, all, or a .toml file with a "
                          "[controller] table (default: fuzzy)")
    run.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results)")
    run.add_argument("--duration", type=_positive_seconds, default=None,
                     help="simulated seconds per run (default: the task's, 20 in the paper)")
    run.add_argument("--no-plots", action="store_true", help="skip the figures")
    run.add_argument("--jobs", type=_positive_int, default=None,
                     help="runs in parallel processes (default: number of CPUs)")
    run.add_argument("--engine", choices=ENGINES, default="compiled",
                     help="compiled (numba kernels, default) or reference (the numpy laws)")
    return parser


def _list() -> None:
    print("experiments (afc-mj run NAME):")
    for name, text in paper.EXAMPLES.items():
        print(f"  {name:10s} {text}")
        print(f"  {'':10s} cases: {', '.join(c.name for c in paper.cases(name))}")
    print(f"  {'paper':10s} every experiment above, one combined metrics table")
    print("plants (afc-mj run --plant NAME_OR_TOML):")
    for name, path in bundled_plants().items():
        print(f"  {name:16s} {path.parent.name}/{path.name}")
    print(f"controllers (--controller): {', '.join(LAWS)}, all (regressor only on plants that "
          "supply one), or a .toml file")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        _list()
        return 0
    if (args.name is None) == (args.plant is None):
        parser.error("give either an experiment NAME or --plant PLANT")
    if args.plant is None and (args.task is not None or args.controller is not None):
        parser.error("--task and --controller go with --plant (the paper's experiments fix both)")
    try:
        if args.plant is not None:
            plant, task, controllers = commands.plant_specs(args.plant, args.task, args.controller)
            commands.run_plant(plant, task, controllers, args.out, duration=args.duration,
                               plots=not args.no_plots, jobs=args.jobs, engine=args.engine)
        elif args.name == "paper":
            commands.run_paper(args.out, duration=args.duration, plots=not args.no_plots,
                               jobs=args.jobs, engine=args.engine)
        elif args.name in paper.EXAMPLES:
            commands.run_example(args.name, args.out, duration=args.duration,
                                 plots=not args.no_plots, jobs=args.jobs, engine=args.engine)
        else:
            known = ", ".join([*paper.EXAMPLES, "paper"])
            raise SpecError(f"unknown experiment {args.name!r}; known: {known}")
    except (SpecError, RunFailed) as err:
        print(f"afc-mj: error: {err}", file=sys.stderr)
        return 2
    print(f"results in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
