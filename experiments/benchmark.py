"""Speed benchmark: a closed-loop control step against a bare ``mj_step`` loop, per engine.

Prints, all measured in this one run (these hosts are shared and noisy, so compare ratios
taken side by side):

* for every bundled plant and built-in law: the time per control step of the closed loop with
  the ``compiled`` (numba) and ``reference`` (numpy) engines and of the bare physics, and
  their ratio. The bare side replays the closed loop's own controls and disturbances through
  MuJoCo's ``rollout`` (same model, same substeps, same number of steps, started from the
  same state: MuJoCo's own cost), and the two are interleaved: each of ``--repeat`` rounds
  times a bare replay right before each closed loop, so a load swing hits both sides of a
  ratio. Per side the minimum and the median over the rounds; per ratio (closed over the bare
  replay just before it) the minimum, median and maximum. A ratio below 1 cannot be real (the
  closed loop does the bare loop's work and more) and is printed with ``noise``. A closed
  loop's time per step is the difference of a run of ``--duration`` (the compiled engine: ten
  times it) and one of a fifth of it over their difference in steps, so the per-run set-up
  (plant, controller, fused loop) drops out;
* the JIT cost of the compiled kernels: cold (an empty numba cache, in a fresh process) and
  warm (the cache on disk, a fresh process);
* the wall time of ``afc-mj run paper`` (all 12 runs and all figures) with a cold and with
  a warm JIT cache.

    python experiments/benchmark.py [--duration 5] [--repeat 5] [--no-paper] [--no-batch] [--no-jit]
        [--json out.json]

* the batched engine (``afc_mj.run.batched.benchmark_batch``): Example 1 Case 2 fuzzy on
  N = 256 and 1024 sims, 2 threads, against open-loop ``Batch.rollout``.

``--plants a,b`` times only those plants. A compiled run that the fused loop does not take runs
on the reference loop (its recording's ``loop``, printed ``compiled*``).

``--json`` writes ``[{"plant", "law", "engine", "loop", "bare_us", "closed_us", "ratio", "bare_median_us",
"closed_median_us", "ratio_min", "ratio_median", "ratio_max", "rounds"}, ...,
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
import numpy as np
from mujoco import rollout

from afc_mj.control.build import ENGINES
from afc_mj.physics.build import build_plant
from afc_mj.run.commands import case_run, plant_specs
from afc_mj.run.runs import RunSpec, simulate
from afc_mj.specs.errors import SpecError
from afc_mj.tasks import Task

# (plant, law, run): the paper's cases for the paper's plants, the plant files' own
# controllers for the others.
PAPER_CASES = {("arm_circle", "fuzzy"): "case2", ("arm_circle", "pd"): "case4",
               ("arm_circle", "regressor"): "case5", ("wheel", "fuzzy"): "case7_fuzzy",
               ("wheel", "pd"): "case7_pd", ("wheel", "regressor"): "case7_regressor"}


# The bundled plants beyond the paper's, each with every law it supports ("all").
OTHER_PLANTS = ("three_link_arm", "diff_drive", "panda_wipe", "mobile_manipulator")


def runs(plants: tuple[str, ...] | None = None) -> list[tuple[str, str, RunSpec]]:
    """``(plant, law, run)`` of every bundled plant and law, or of ``plants`` only."""
    out = [(p, law, case_run(c)) for (p, law), c in PAPER_CASES.items()
           if plants is None or p in plants]
    for name in OTHER_PLANTS:
        if plants is not None and name not in plants:
            continue
        try:
            plant, task, controllers = plant_specs(name, None, "all")
        except SpecError as e:  # a plant this checkout does not bundle yet
            print(f"skipping {name}: {e}", file=sys.stderr)
            continue
        out += [(name, c.law, RunSpec(plant, task, c, name, c.law)) for c in controllers]
    return out


def replay_inputs(run: RunSpec, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """The controls (actuator units) and disturbances (on q) of the closed loop's own run."""
    rec = simulate(run, duration=duration, engine="compiled")
    plant = build_plant(run.plant)
    tau, B = rec["tau"], plant.info.B
    # Holonomic plants apply B^-1 tau (B square); rolling plants' tau is the actuators' input.
    ctrl = np.linalg.solve(B, tau.T).T if B.shape[0] == B.shape[1] == tau.shape[1] else tau
    return ctrl, rec["d"]


class BareReplay:
    """The closed loop's own controls and disturbances replayed open loop by MuJoCo's
    ``rollout`` (a C loop of ``mj_step``; no Python per step): the plant's model, its substeps
    (each control row held for ``substeps`` physics steps), from the run's initial state."""

    def __init__(self, run: RunSpec, ctrl: np.ndarray, dist: np.ndarray):
        plant = build_plant(run.plant)
        plant.reset(Task(run.task))
        self.model, self.data, self.steps = plant.model, plant.data, len(ctrl)
        m = self.model
        self.spec = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED)
        u = np.zeros((len(ctrl), m.nu + m.nv))
        u[:, plant.actuator_ids] = ctrl
        u[:, m.nu + np.asarray(plant.vadr)] = dist
        self.control = np.repeat(u, plant.substeps, axis=0)[None]
        size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.initial = np.empty((1, size))
        mujoco.mj_getState(m, self.data, self.initial[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.state = np.empty((1, self.control.shape[1], size))

    def us_per_step(self) -> float:
        """Microseconds per control step (all its substeps)."""
        t0 = time.perf_counter()
        rollout.rollout(self.model, self.data, self.initial, self.control,
                        control_spec=self.spec, state=self.state)
        return (time.perf_counter() - t0) / self.steps * 1e6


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
    ap.add_argument("--duration", type=float, default=5.0,
                    help="simulated seconds per timing (the compiled engine: ten times it)")
    ap.add_argument("--repeat", type=int, default=5, help="interleaved rounds per plant and law")
    ap.add_argument("--no-paper", action="store_true", help="skip the afc-mj run paper timing")
    ap.add_argument("--no-batch", action="store_true", help="skip the batched-engine timing")
    ap.add_argument("--no-jit", action="store_true",
                    help="skip the JIT timings (and the afc-mj run paper timing)")
    ap.add_argument("--batch-duration", type=float, default=2.0,
                    help="simulated seconds of the batched-engine timing")
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    ap.add_argument("--plants", help="comma-separated plant names (default: every bundled plant)")
    args = ap.parse_args()
    plants = None if args.plants is None else tuple(args.plants.split(","))
    rows = []
    print("us per control step: min / median over the rounds; ratio: min / median / max")
    print(f"{'plant':15s} {'law':10s} {'engine':9s} {'closed us':>17s} {'bare us':>17s} "
          f"{'ratio':>18s}")
    for plant, law, run in runs(plants):
        # JIT and caches warm; the loop the compiled engine took (fused, or the reference loop
        # where the fused one does not apply: metadata["loop_reason"])
        loop = simulate(run, duration=0.05, engine="compiled").metadata.get("loop", "")
        bare = BareReplay(run, *replay_inputs(run, args.duration))  # as many steps as --duration
        times = {e: {"closed": [], "bare": []} for e in ENGINES}
        for _ in range(args.repeat):  # interleaved: bare replay, closed loop, for each engine
            for engine in ENGINES:
                times[engine]["bare"].append(bare.us_per_step())
                # The compiled loop is ~50x faster: ten times the simulated time, so that the
                # two runs whose difference is timed last long against their set-up's jitter.
                scale = 10.0 if engine == "compiled" else 1.0
                times[engine]["closed"].append(closed_us(run, scale * args.duration, engine))
        for engine in ENGINES:
            c, b = np.array(times[engine]["closed"]), np.array(times[engine]["bare"])
            ratio = c / b
            row = {"plant": plant, "law": law, "engine": engine,
                   "loop": loop if engine == "compiled" else "reference", "bare_us": round(b.min(), 3),
                   "closed_us": round(c.min(), 3), "ratio": round(c.min() / b.min(), 3),
                   "bare_median_us": round(float(np.median(b)), 3),
                   "closed_median_us": round(float(np.median(c)), 3),
                   "ratio_min": round(ratio.min(), 3), "ratio_median": round(float(np.median(ratio)), 3),
                   "ratio_max": round(ratio.max(), 3), "rounds": args.repeat}
            rows.append(row)
            noise = "  noise (a ratio < 1 is not real)" if row["ratio_median"] < 1 else ""
            shown = engine if row["loop"] != "reference" or engine == "reference" else "compiled*"
            print(f"{plant:15s} {law:10s} {shown:9s} {c.min():8.2f} {np.median(c):8.2f} "
                  f"{b.min():8.2f} {np.median(b):8.2f} {ratio.min():5.2f} {np.median(ratio):5.2f} "
                  f"{ratio.max():5.2f}{noise}", flush=True)
    from afc_mj.run.batched import benchmark_batch

    for nsim in () if args.no_batch else (256, 1024):
        b = benchmark_batch(nsim, args.batch_duration, 2)
        row = {"plant": "arm_circle", "law": "fuzzy", "engine": "batched", "nsim": nsim,
               "nthread": 2, "rollout_us": round(b["rollout_us"], 3),
               "closed_us": round(b["closed_loop_us"], 3), "ratio": round(b["ratio"], 3),
               "cpu_ratio": round(b["cpu_ratio"], 3)}
        rows.append(row)
        print(f"batched, Example 1 Case 2 fuzzy, N = {nsim}, 2 threads: rollout {row['rollout_us']:.2f} "
              f"us/sim-step, closed loop {row['closed_us']:.2f}, ratio {row['ratio']:.2f} (CPU "
              f"{row['cpu_ratio']:.2f})", flush=True)
    if args.no_jit:
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1) + "\n")
        return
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
