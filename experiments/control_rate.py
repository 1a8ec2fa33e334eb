"""Case 5 against its control period: how much of its error is the digital controller's.

The paper integrates the closed loop in continuous time; afc_mj's controller is digital (the
torque is held over each control period and the adaptation is one Euler step per period).
This reruns Example 1's Case 5 (and Case 2 beside it) with the control period, and the
physics timestep with it (one substep per period, as the bundled plant), at each of
``--periods`` (ms), and prints the last-period RMS tracking error of q1 and the RMS force
error: as the period shrinks the error approaches the continuous-time value. The model copy
differs from ``models/arm_circle.xml`` only in its timestep (``experiments/convergence.py``,
``timestep_copy``).

    python experiments/control_rate.py [--periods 1 0.5 0.25] [--cases case5 case2]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from convergence import timestep_copy  # noqa: E402

from afc_mj.report.metrics import run_metrics  # noqa: E402
from afc_mj.run.commands import case_run  # noqa: E402
from afc_mj.run.runs import simulate  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=float, nargs="+", default=[1.0, 0.5, 0.25],
                    help="control periods = physics timesteps, ms (default: 1 0.5 0.25)")
    ap.add_argument("--cases", nargs="+", default=["case5", "case2"])
    ap.add_argument("--duration", type=float, default=None, help="s (default: the case's, 20)")
    args = ap.parse_args(argv)
    print("| case | control period (ms) | rms_err_q1_last (rad) | rms_force_err_last |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            run = case_run(case)
            for ms in args.periods:
                dt = ms * 1e-3
                mjcf = timestep_copy(Path(run.plant.mjcf), dt, Path(tmp))
                plant = replace(run.plant, mjcf=mjcf, control_dt=dt)
                row = run_metrics(simulate(replace(run, plant=plant), duration=args.duration))
                print(f"| {case} | {ms:g} | {row['rms_err_q1_last']:.6g} | "
                      f"{row['rms_force_err_last']:.6g} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
