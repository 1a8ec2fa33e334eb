"""Command line of afc_mj (``afc-mj``, or ``python -m afc_mj``).

    afc-mj list
    afc-mj run NAME [--out DIR] [--duration S] [--no-plots] [--jobs N]
    afc-mj run --plant PLANT [--task T.toml] [--controller NAME|all|C.toml] [--out DIR]
               [--duration S] [--no-plots] [--jobs N]
    afc-mj render RECORDING.npz [--out run.mp4] [--fps 30] [--camera NAME]
    afc-mj study STUDY.toml --out DIR [--workers N] [--scheduler ADDRESS]
    afc-mj evaluate CONTROLLER --suite v1 --out DIR [--jobs N] [--quick]
    afc-mj compare A/scorecard.json B/scorecard.json [--law LAW | --law-a LAW --law-b LAW]
    afc-mj tune LAW --suite v2 --trials N --out DIR [--seed K] [--jobs J] [--cells P] [--draws K]
"""

from __future__ import annotations

import argparse
import signal
import sys
import traceback
from pathlib import Path

from . import __version__, paper, render
from .cli_args import out_path, positive_int, positive_seconds
from .control.build import ENGINES
from .files import quiet_mujoco
from .physics.mjcf import bundled_plants
from .report.page import write_report
from .run import commands
from .run.runs import WorkerDied, stderr_report
from .specs.controller import LAWS
from .specs.errors import SpecError
from .study import add_study_parser, study_command
from .suite.compare import add_compare_parser, compare_command
from .suite.evaluate import add_evaluate_parser, evaluate_command
from .suite.tune import add_tune_parser, tune_command


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line, ``afc-mj: error: ...`` (status 2), like every other error."""

    def error(self, message: str):
        self.exit(2, f"afc-mj: error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="afc-mj", description=__doc__,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"afc-mj {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("list", help="list the experiments, bundled plants, controllers, studies and "
                               "suites")
    render.add_render_parser(sub)
    add_study_parser(sub)
    add_evaluate_parser(sub)
    add_tune_parser(sub)
    add_compare_parser(sub)
    run = sub.add_parser("run", help="run an experiment headless into a folder")
    run.add_argument("name", nargs="?", help="experiment name (see `afc-mj list`), or 'paper'")
    run.add_argument("--plant", help="a plant: a bundled plant's name or a .toml path")
    run.add_argument("--task", help="with --plant: a .toml file with a [task] table (default: "
                                    "the plant file's, or the paper's for the paper's plants)")
    run.add_argument("--controller", default=None,
                     help=f"with --plant: {', '.join(LAWS)}, all, or a .toml file with a "
                          "[controller] table (default: the law of the plant file's "
                          "[controller], else fuzzy)")
    run.add_argument("--out", type=out_path, default=Path("results"),
                     help="output folder (default: results)")
    run.add_argument("--duration", type=positive_seconds, default=None,
                     help="simulated seconds per run (default: the task's, 20 in the paper)")
    run.add_argument("--no-plots", action="store_true", help="skip the figures")
    run.add_argument("--jobs", type=positive_int, default=None,
                     help="runs in parallel processes (default: number of CPUs)")
    run.add_argument("--engine", choices=ENGINES, default="compiled",
                     help="compiled (numba kernels, default) or reference (the numpy laws)")
    run.add_argument("--video", action="store_true",
                     help="render each run to an .mp4 next to its recording (needs the [video] extra)")
    run.add_argument("--overwrite", action="store_true",
                     help="replace runs made with other specs, and write into a folder afc-mj "
                          "did not make (see README, 'Output folder')")
    for p in (parser, run):
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks of errors")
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
    print(f"controllers (--controller): {', '.join(LAWS)}, all (regressor and computed_torque "
          "only on plants that supply a regressor), or a .toml file")
    from .study.cli_study import bundled_studies
    from .suite.spec import bundled_suites

    print("studies (afc-mj study NAME_OR_TOML --out DIR):")
    for name, path in bundled_studies().items():
        print(f"  {name:20s} {path.parent.name}/{path.name}")
    print("suites (afc-mj evaluate CONTROLLER --suite NAME_OR_TOML --out DIR):")
    for name, path in bundled_suites().items():
        print(f"  {name:20s} {path.parent.name}/{path.name}")


class Interrupted(BaseException):
    """SIGTERM (or SIGINT) arrived: stop, leaving complete files and the manifest."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _on_signal(signum, frame):
    raise Interrupted(signum)


EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def main(argv: list[str] | None = None) -> int:
    """Exit status: 0 done; 1 a run failed (a plant fault; the others completed, see
    ``run.json``) or a worker died; 2 bad input (one line naming the file and field);
    130 / 143 interrupted by SIGINT / SIGTERM (rerun the same command to finish)."""
    quiet_mujoco()  # no MUJOCO_LOG.TXT in the working folder, from any command
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        _list()
        return 0
    if args.command == "render":
        return render.render_command(args)
    if args.command == "study":
        return study_command(args, argv)
    if args.command == "evaluate":
        return evaluate_command(args)
    if args.command == "tune":
        return tune_command(args)
    if args.command == "compare":
        return compare_command(args)
    if (args.name is None) == (args.plant is None):
        parser.error("give either an experiment NAME or --plant PLANT")
    if args.plant is None and (args.task is not None or args.controller is not None):
        parser.error("--task and --controller go with --plant (the paper's experiments fix both)")
    manifest = None
    debug = getattr(args, "debug", False)
    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        if args.plant is None and args.name != "paper" and args.name not in paper.EXAMPLES:
            known = ", ".join([*paper.EXAMPLES, "paper"])
            raise SpecError(f"{args.name}: NAME: unknown experiment; known: {known}")
        if args.plant is not None:
            plant, task, controllers = commands.plant_specs(args.plant, args.task, args.controller)
            groups = [(plant.name, commands.plant_runs(plant, task, controllers))]
        else:
            names = list(paper.EXAMPLES) if args.name == "paper" else [args.name]
            groups = [(n, commands.paper_runs(n)) for n in names]
        command = ["afc-mj", *(sys.argv[1:] if argv is None else argv)]
        manifest = commands.check_plan(groups, args.out, duration=args.duration,
                                       engine=args.engine, overwrite=args.overwrite,
                                       command=command)
        common = dict(duration=args.duration, plots=not args.no_plots, jobs=args.jobs,
                      engine=args.engine, manifest=manifest)
        if args.plant is not None:
            rows = commands.run_plant(plant, task, controllers, args.out, **common)
        elif args.name == "paper":
            rows = commands.run_paper(args.out, **common)
        else:
            rows = commands.run_example(args.name, args.out, **common)
        if args.video:
            folders = sorted({args.out / r["example"] for r in rows})
            for folder in folders:
                render.render_folder(folder, report=stderr_report)
        write_report(args.out)
        failed = [f"{r['example']}/{r['case']}" for r in rows if r["status"].startswith("failed")]
        manifest.finish("failed" if failed else "complete",
                        f"failed runs: {', '.join(failed)}" if failed else None)
        if failed:
            print(f"afc-mj: error: {len(failed)} run(s) failed: {', '.join(failed)} (recordings "
                  f"up to the fault and the causes in {args.out / 'run.json'})", file=sys.stderr)
            return EXIT_RUN_FAILED
    except Interrupted as sig:
        if manifest is not None:
            manifest.finish("interrupted", sig.args[0])
        print(f"afc-mj: interrupted by {sig.args[0]}; complete files are kept, rerun the same "
              "command to finish", file=sys.stderr)
        return 128 + sig.signum
    except (SpecError, WorkerDied, render.RenderError, OSError) as err:
        if manifest is not None:
            manifest.finish("failed", str(err))
        if debug:
            traceback.print_exc()
        text = str(err) if not isinstance(err, OSError) else (
            f"{err.filename or args.out}: cannot write: {err.strerror or err}")
        print(f"afc-mj: error: {text}", file=sys.stderr)
        return EXIT_BAD_INPUT if isinstance(err, SpecError) else EXIT_RUN_FAILED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f"results in {args.out}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
