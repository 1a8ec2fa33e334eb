"""Speed benchmark: cost of a closed-loop control step against a bare ``mj_step`` loop.

For each plant, prints (all measured in this one run, interleaved, best of ``--repeat``):
the time per control step of the bare physics loop (``mj_step`` x substeps on the same
model), of the full closed loop (:func:`afc_mj.simulate.run`: controller, plant readings,
recording), and their ratio; then the wall time of the whole reproduction of each example.
Ratios are what to compare across machines: these hosts are shared and noisy.

    python experiments/benchmark.py [--duration 5] [--repeat 3] [--no-reproduce]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import mujoco
import numpy as np

from afc_mj import example1, example2, experiment, reproduce
from afc_mj.constrained import build_plant


def bare_loop(plant, steps: int) -> float:
    """Seconds per control step of the physics alone (same model, same substeps)."""
    m, d = plant.model, plant.data
    plant.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d, plant.substeps)
    return (time.perf_counter() - t0) / steps


def closed_loop(simulate, case: str, duration: float, dt: float) -> float:
    t0 = time.perf_counter()
    simulate(case, duration=duration)
    return (time.perf_counter() - t0) / round(duration / dt)


def _described(desc):
    def simulate(law: str, *, duration: float):
        return experiment.simulate_plant(desc, law, duration=duration)
    return simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per timing")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions; the best is kept")
    ap.add_argument("--no-reproduce", action="store_true", help="skip the full reproductions")
    args = ap.parse_args()
    rows = [
        ("arm, Case 2 (fuzzy)", example1.make_plant(example1.CASES["case2"]), example1.simulate, "case2"),
        ("arm, Case 4 (PD)", example1.make_plant(example1.CASES["case4"]), example1.simulate, "case4"),
        ("wheel, Case 7 (fuzzy)", example2.WheelPlant(), example2.simulate, "case7_fuzzy"),
        ("wheel, Case 7 (PD)", example2.WheelPlant(), example2.simulate, "case7_pd"),
    ]
    for name in ("three_link_arm", "diff_drive"):
        desc = experiment.resolve(name)
        for law in ("fuzzy", "pd"):
            rows.append((f"{name} ({law})", build_plant(desc), _described(desc), law))
    print(f"{'plant / law':24s} {'bare us/step':>13s} {'closed us/step':>15s} {'ratio':>7s}")
    for label, plant, simulate, case in rows:
        steps = round(args.duration / plant.control_dt)
        bare, loop = np.inf, np.inf
        for _ in range(args.repeat):
            bare = min(bare, bare_loop(plant, steps))
            loop = min(loop, closed_loop(simulate, case, args.duration, plant.control_dt))
        print(f"{label:24s} {bare * 1e6:13.1f} {loop * 1e6:15.1f} {loop / bare:7.1f}")
    if args.no_reproduce:
        return
    with tempfile.TemporaryDirectory() as out:
        for name in reproduce.PAPER:
            t0 = time.perf_counter()
            reproduce.run_experiment(name, out, report=None)
            print(f"afc-mj run {name} (20 s runs, figures included): {time.perf_counter() - t0:.1f} s")
        t0 = time.perf_counter()
        reproduce.run_paper(out, report=None)
        print(f"afc-mj run paper: {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
