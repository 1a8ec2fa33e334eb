"""Command line of afc_mj.

    afc-mj list
    afc-mj run NAME [--out DIR] [--duration S] [--no-plots] [--jobs N]
    afc-mj run --plant PLANT [--controller NAME] [--out DIR] [--duration S] [--no-plots]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import __version__, experiment, factory, reproduce
from .simulate import SimulationDiverged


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
    parser = argparse.ArgumentParser(prog="afc-mj", description=__doc__)
    parser.add_argument("--version", action="version", version=f"afc-mj {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the experiments and their cases")
    run = sub.add_parser("run", help="run an experiment headless into a folder")
    run.add_argument("name", nargs="?", help="experiment name (see `afc-mj list`), or 'paper'")
    run.add_argument("--plant", help="a plant description (.toml path or bundled plant name)")
    run.add_argument("--controller", default="fuzzy",
                     help=f"with --plant: {', '.join(factory.LAWS)} or 'all' (default: fuzzy)")
    run.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results)")
    run.add_argument("--duration", type=_positive_seconds, default=None,
                     help="simulated seconds per run (default: 20 as in the paper; with "
                          "--plant, the description's)")
    run.add_argument("--no-plots", action="store_true", help="skip the figures")
    run.add_argument("--jobs", type=_positive_int, default=None,
                     help="runs in parallel (default: number of CPUs)")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        print("experiments (afc-mj run NAME):")
        for exp in reproduce.EXPERIMENTS.values():
            print(f"  {exp.name:10s} {exp.description}")
            print(f"  {'':10s} cases: {', '.join(exp.cases)}")
        print(f"  {'paper':10s} every experiment above, one combined metrics table")
        print("plants (afc-mj run --plant NAME_OR_TOML):")
        for name, path in experiment.bundled_plants().items():
            print(f"  {name:16s} {path.parent.name}/{path.name}")
        print(f"controllers (--controller): {', '.join(factory.LAWS)}, all "
              "(regressor only on plants that supply one)")
        return 0
    if (args.name is None) == (args.plant is None):
        parser.error("give either an experiment NAME or --plant PLANT")
    try:
        if args.plant is not None:
            desc = experiment.resolve(args.plant)
            laws = experiment.available_laws(desc) if args.controller == "all" else [args.controller]
            experiment.run_plant(desc.source, laws, args.out, duration=args.duration,
                                 plots=not args.no_plots, report=reproduce.stderr_report)
        elif args.name == "paper":
            reproduce.run_paper(args.out, duration=args.duration or 20.0,
                                plots=not args.no_plots, jobs=args.jobs)
        else:
            reproduce.run_experiment(args.name, args.out, duration=args.duration or 20.0,
                                     plots=not args.no_plots, jobs=args.jobs)
    except (KeyError, ValueError, FileNotFoundError, SimulationDiverged) as err:
        msg = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
        print(f"afc-mj: error: {msg}", file=sys.stderr)
        return 2
    print(f"results in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
