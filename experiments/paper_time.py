"""Wall and CPU time of ``afc-mj run paper``, interleaved across source trees.

Each round runs the command once per variant (A B A B ...), each time into a fresh output
folder, and reads the CPU time of the command and all its processes from the children's
resource usage; the 1-minute load average before each run is printed with it. The summary
gives the min and the median of each variant, and the files each variant wrote (every variant
must write the same set of names; a difference is printed).

    python experiments/paper_time.py --rounds 5
    python experiments/paper_time.py --rounds 5 --variant base=../base-checkout --variant new=.
    python experiments/paper_time.py --rounds 3 -- --no-plots

A variant is ``NAME=DIR``: DIR goes first on ``PYTHONPATH``, so ``afc_mj`` is imported from
there (an installed checkout, or a copy with ``models``, ``studies`` and ``suites`` linked
into its ``afc_mj``); the default is one variant, ``installed``, the package as installed.
The first ``--warmup`` rounds (default 1) are run and not counted: they fill numba's cache
of a tree whose kernels changed and the page cache.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _written(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


def run_once(tree: Path | None, out: Path, extra: list[str]) -> tuple[float, float, float]:
    """One ``afc-mj run paper --out out`` (``out`` removed first); (wall s, CPU s, load).

    It runs in ``out``'s parent folder: ``python -m`` puts the working folder first on the
    path, which would shadow the variant's tree."""
    shutil.rmtree(out, ignore_errors=True)
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [env.get("PYTHONPATH")])])
    load = os.getloadavg()[0]
    cpu0, t0 = _cpu(), time.perf_counter()
    subprocess.run([sys.executable, "-m", "afc_mj", "run", "paper", "--out", str(out), *extra],
                   env=env, cwd=out.parent, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0, _cpu() - cpu0, load


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=DIR")
    ap.add_argument("extra", nargs="*", help="more arguments of afc-mj run paper (after --)")
    args = ap.parse_args(argv)
    variants: list[tuple[str, Path | None]] = []
    for v in args.variant:
        name, _, folder = v.partition("=")
        variants.append((name, Path(folder).resolve()))
    variants = variants or [("installed", None)]
    work = Path(tempfile.mkdtemp(prefix="paper_time_"))
    times: dict[str, list[tuple[float, float, float]]] = {n: [] for n, _ in variants}
    files: dict[str, set[str]] = {}
    try:
        for r in range(args.warmup + args.rounds):
            for name, tree in variants:
                out = work / name
                wall, cpu, load = run_once(tree, out, args.extra)
                files[name] = _written(out)
                counted = r >= args.warmup
                if counted:
                    times[name].append((wall, cpu, load))
                print(f"{'round ' + str(r - args.warmup + 1) if counted else 'warm-up':8s} "
                      f"{name:10s} wall {wall:6.2f} s  CPU {cpu:6.2f} s  load {load:4.2f}",
                      flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"\nafc-mj run paper {' '.join(args.extra)}".rstrip() + f", {args.rounds} rounds:")
    for name, rows in times.items():
        if not rows:
            continue
        wall, cpu, load = zip(*rows, strict=True)
        print(f"{name:10s} wall min {min(wall):5.2f} median {statistics.median(wall):5.2f} s; "
              f"CPU min {min(cpu):5.2f} median {statistics.median(cpu):5.2f} s; "
              f"load {min(load):.2f}-{max(load):.2f}; {len(files[name])} files")
    first = next(iter(files.values()), set())
    for name, got in files.items():
        if got != first:
            print(f"{name}: files differ from {variants[0][0]}'s: only here "
                  f"{sorted(got - first)}, missing {sorted(first - got)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
