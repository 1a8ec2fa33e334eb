"""``afc-mj study STUDY.toml --out DIR [--workers N] [--scheduler ADDRESS] [--chunk K] [--format F]``.

:func:`add_study_parser` adds the subcommand to the main parser's subparsers and
:func:`study_command` runs it; exit statuses as the main CLI: 0 every run complete (or
flagged), 1 some runs failed (or a worker died), 2 bad input (one line naming the file and
the field), 130 / 143 interrupted by SIGINT / SIGTERM (rerun the same command to finish).
"""

from __future__ import annotations

import argparse
import signal
import sys
import traceback
from pathlib import Path

from ..cli_args import out_path, positive_int, positive_seconds
from ..files import is_path
from ..specs.errors import SpecError

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def bundled_studies() -> dict[str, Path]:
    """The bundled study files by name (``studies/*.toml``)."""
    here = Path(__file__).resolve()
    for folder in (here.parents[2] / "studies", here.parents[1] / "studies"):
        if folder.is_dir():
            return {p.stem: p for p in sorted(folder.glob("*.toml"))}
    return {}


def resolve_study(text: str) -> Path:
    """A path (ends in ``.toml`` or contains ``/``) or a bundled study's name."""
    if is_path(text):
        return Path(text)
    found = bundled_studies()
    if text not in found:
        raise SpecError(f"{text}: STUDY: no bundled study of that name (give a .toml path, or one of "
                        f"{', '.join(found) or 'none'})")
    return found[text]


def _formats(text: str) -> tuple[str, ...]:
    from .summary import FORMATS

    got = tuple(dict.fromkeys(f.strip().lower() for f in text.split(",") if f.strip()))
    bad = [f for f in got if f not in FORMATS]
    if not got or bad:
        raise argparse.ArgumentTypeError(f"expected formats among {', '.join(FORMATS)}, got {text!r}")
    return got


def add_study_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``study`` to the main parser's ``subparsers``; returns the new parser."""
    p = subparsers.add_parser(
        "study", help="run a study (sweeps, Monte Carlo) into a folder",
        description="Run a study file: every run of its grids and draws, one row each in "
                    "DIR/results.csv, then DIR/summary.md and DIR/figures. Rerunning the same "
                    "command resumes.")
    p.add_argument("study", help="a study file (.toml) or a bundled study's name "
                                 f"({', '.join(bundled_studies()) or 'none'})")
    p.add_argument("--out", type=out_path, required=True, help="output folder")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="local processes (default: one per CPU); with --scheduler local, Dask workers")
    p.add_argument("--scheduler", default=None,
                   help="a Dask scheduler address (tcp://host:port), or 'local' for a new Dask "
                        "LocalCluster (needs afc_mj[dask]); default: local processes")
    p.add_argument("--chunk", type=positive_int, default=None,
                   help="runs per chunk (default: the study's, else about four chunks per worker)")
    p.add_argument("--limit", type=positive_int, default=None,
                   help="run only N runs, spread evenly over the study's groups")
    p.add_argument("--duration", type=positive_seconds, default=None,
                   help="simulated seconds of every run (default: the study's or the task's)")
    p.add_argument("--quick", action="store_true",
                   help="a scaled-down study: the study's [quick] limit and duration (default 6 runs of 1 s)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--format", type=_formats, default=("png",), metavar="F[,F]",
                   help="figure formats, comma-separated, of png, pdf, svg (default: png; with "
                        "pdf or svg the PNGs are drawn at 300 dpi for print)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar or lines on stderr")
    p.add_argument("--overwrite", action="store_true",
                   help="discard the results in DIR (another study's, or files afc-mj did not write)")
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks of errors")
    return p


class Interrupted(BaseException):
    """SIGTERM or SIGINT arrived: stop, keeping every finished chunk."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _on_signal(signum, frame):
    raise Interrupted(signum)


def study_command(args: argparse.Namespace, argv: list[str] | None = None) -> int:
    """Run ``afc-mj study`` with parsed ``args``; the exit status (module docstring)."""
    from .execute import run_study
    from .runner import WorkerDied

    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        path = resolve_study(args.study)
        command = ["afc-mj", *(sys.argv[1:] if argv is None else argv)]
        res = run_study(path, args.out, workers=args.workers, scheduler=args.scheduler,
                        chunk=args.chunk, limit=args.limit, duration=args.duration,
                        quick=args.quick, plots=not args.no_plots, overwrite=args.overwrite,
                        progress=not args.no_progress, command=command,
                        formats=getattr(args, "format", ("png",)))
    except Interrupted as sig:
        print(f"afc-mj: interrupted by {sig.args[0]}; finished runs are kept, rerun the same "
              "command to finish", file=sys.stderr)
        return 128 + sig.signum
    except (SpecError, WorkerDied) as err:
        if getattr(args, "debug", False):
            traceback.print_exc()
        print(f"afc-mj: error: {err}", file=sys.stderr)
        return EXIT_RUN_FAILED if isinstance(err, WorkerDied) else EXIT_BAD_INPUT
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    reused = f" ({res.reused} already done)" if res.reused else ""
    print(f"{res.total} runs{reused} in {res.seconds:.1f} s; table {res.out / 'results.csv'}, "
          f"summary {res.out / 'summary.md'}", file=sys.stderr)
    if res.failed:
        print(f"afc-mj: error: {res.failed} run(s) failed (status column of {res.out / 'results.csv'})",
              file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """``python -m afc_mj.study STUDY --out DIR ...`` (until the main CLI wires ``study``)."""
    parser = argparse.ArgumentParser(prog="afc-mj")
    sub = parser.add_subparsers(dest="command", required=True)
    add_study_parser(sub)
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "study":
        argv = ["study", *argv]
    args = parser.parse_args(argv)
    return study_command(args, argv)
