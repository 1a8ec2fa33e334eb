"""Speed benchmark: a closed-loop control step against a bare ``mj_step`` loop, per engine.

Prints, all measured in this one run (interleaved, best of ``--repeat``; these hosts are
shared and noisy, so compare the ratios):

* for every bundled plant and built-in law: the time per control step of the bare physics
  (``mj_step`` x substeps on the same model), of the closed loop with the ``reference``
  (numpy) and ``compiled`` (numba) engines, and their ratios to the bare loop;
* the JIT cost of the compiled kernels: cold (an empty numba cache, in a fresh process) and
  warm (the cache on disk, a fresh process);
* the wall time of ``afc-mj run paper`` (all 12 runs and all figures) with a cold and with
  a warm JIT cache.

    python experiments/benchmark.py [--duration 5] [--repeat 3] [--no-paper] [--json out.json]

* the batched engine (``afc_mj.run.batched.benchmark_batch``): Example 1 Case 2 fuzzy on
  N = 256 and 1024 sims, 2 threads, against open-loop ``Batch.rollout``.

``--json`` writes ``[{"plant", "law", "engine", "bare_us", "closed_us", "ratio"}, ...,
{"engine": "batched", "nsim", "rollout_us", "closed_us", "ratio", ...},
{"jit_cold_s", "jit_warm_s"}, {"paper_wall_s", "paper_wall_cold_s"}]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco

from afc_mj.control.build import ENGINES
from afc_mj.physics.build import build_plant
from afc_mj.run.commands import case_run, plant_specs
from afc_mj.run.runs import RunSpec, simulate

# (plant, law, run): the paper's cases for the paper's plants, the plant files' own
# controllers for the others.
PAPER_CASES = {("arm_circle", "fuzzy"): "case2", ("arm_circle", "pd"): "case4",
               ("arm_circle", "regressor"): "case5", ("wheel", "fuzzy"): "case7_fuzzy",
               ("wheel", "pd"): "case7_pd", ("wheel", "regressor"): "case7_regressor"}


def runs() -> list[tuple[str, str, RunSpec]]:
    out = [(p, law, case_run(c)) for (p, law), c in PAPER_CASES.items()]
    for name in ("three_link_arm", "diff_drive"):
        plant, task, controllers = plant_specs(name, None, "all")
        out += [(name, c.law, RunSpec(plant, task, c, name, c.law)) for c in controllers]
    return out


def bare_us(run: RunSpec, steps: int) -> float:
    """Microseconds per control step of the physics alone (same model, same substeps)."""
    plant = build_plant(run.plant)
    m, d = plant.model, plant.data
    plant._reset_data()
    mujoco.mj_forward(m, d)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d, plant.substeps)
    return (time.perf_counter() - t0) / steps * 1e6


def closed_us(run: RunSpec, duration: float, engine: str) -> float:
    """Microseconds per control step of the closed loop, without the per-run set-up (plant
    and controller build, fused-loop preparation): the difference of a run of ``duration``
    and one of a fifth of it, over the difference of their steps."""
    times, steps = [], []
    for d in (duration / 5, duration):
        t0 = time.perf_counter()
        rec = simulate(run, duration=d, engine=engine)
        times.append(time.perf_counter() - t0)
        steps.append(rec.metadata["steps"])
    return (times[1] - times[0]) / (steps[1] - steps[0]) * 1e6


_JIT = ("import time; t0 = time.perf_counter(); from afc_mj.control.compiled import compile_all; "
        "from afc_mj.run.fast import compile_fast; compile_all(); compile_fast(); "
        "print(time.perf_counter() - t0)")


def jit_seconds(cache_dir: str) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    out = subprocess.run([sys.executable, "-c", _JIT], env=env, check=True, capture_output=True,
                         text=True).stdout
    return float(out.split()[-1])


def paper_wall(cache_dir: str) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "afc_mj.cli", "run", "paper", "--out", out],
                       env=env, check=True, capture_output=True)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per timing")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions; the best is kept")
    ap.add_argument("--no-paper", action="store_true", help="skip the afc-mj run paper timing")
    ap.add_argument("--batch-duration", type=float, default=2.0,
                    help="simulated seconds of the batched-engine timing")
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    args = ap.parse_args()
    rows = []
    print(f"{'plant':15s} {'law':10s} {'bare us':>8s} " + " ".join(f"{e + ' us':>13s} {'ratio':>6s}"
                                                                 for e in ENGINES))
    for plant, law, run in runs():
        simulate(run, duration=0.05, engine="compiled")  # JIT and caches warm
        steps = round(args.duration / run.plant.control_dt)
        bare = min(bare_us(run, steps) for _ in range(args.repeat))
        line = f"{plant:15s} {law:10s} {bare:8.2f} "
        for engine in ENGINES:
            closed = min(closed_us(run, args.duration, engine) for _ in range(args.repeat))
            rows.append({"plant": plant, "law": law, "engine": engine, "bare_us": round(bare, 3),
                         "closed_us": round(closed, 3), "ratio": round(closed / bare, 3)})
            line += f"{closed:13.2f} {closed / bare:6.2f} "
        print(line, flush=True)
    from afc_mj.run.batched import benchmark_batch

    for nsim in (256, 1024):
        b = benchmark_batch(nsim, args.batch_duration, 2)
        row = {"plant": "arm_circle", "law": "fuzzy", "engine": "batched", "nsim": nsim,
               "nthread": 2, "rollout_us": round(b["rollout_us"], 3),
               "closed_us": round(b["closed_loop_us"], 3), "ratio": round(b["ratio"], 3),
               "cpu_ratio": round(b["cpu_ratio"], 3)}
        rows.append(row)
        print(f"batched, Example 1 Case 2 fuzzy, N = {nsim}, 2 threads: rollout {row['rollout_us']:.2f} "
              f"us/sim-step, closed loop {row['closed_us']:.2f}, ratio {row['ratio']:.2f} (CPU "
              f"{row['cpu_ratio']:.2f})", flush=True)
    with tempfile.TemporaryDirectory() as cold, tempfile.TemporaryDirectory() as warm:
        jit = {"jit_cold_s": round(jit_seconds(cold), 3)}
        jit_seconds(warm)
        jit["jit_warm_s"] = round(jit_seconds(warm), 3)
        print(f"JIT of every kernel: cold {jit['jit_cold_s']:.2f} s, warm (cache on disk) "
              f"{jit['jit_warm_s']:.2f} s")
        rows.append(jit)
        if not args.no_paper:
            with tempfile.TemporaryDirectory() as empty:
                wall = {"paper_wall_cold_s": round(paper_wall(empty), 2)}
            paper_wall(warm)
            wall["paper_wall_s"] = round(paper_wall(warm), 2)
            print(f"afc-mj run paper (12 runs of 20 s, 27 figures, {os.cpu_count()} CPUs): "
                  f"{wall['paper_wall_s']:.1f} s warm JIT cache, {wall['paper_wall_cold_s']:.1f} s "
                  "cold (first run after install)")
            rows.append(wall)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
