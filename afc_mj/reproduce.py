"""Reproduce the paper's experiments into a folder: recordings, figures, metrics tables.

Layout of ``out/``::

    out/example1/<case>.npz        one recording per case (afc_mj.simulate.Recording)
    out/example1/metrics.{csv,md}  one row per case
    out/example1/figures/*.png     Fig. 5(a)-(k)
    out/example2/...               same for Example 2 (Fig. 7)
    out/metrics.{csv,md}           combined table (``afc-mj run paper``)
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from . import example1, example2
from . import plotting as P
from .fuzzy import (
    example1_position_sets,
    example1_velocity_sets,
    example2_heading_rate_sets,
    example2_heading_sets,
)
from .metrics import run_metrics, write_table
from .simulate import Recording

Reporter = Callable[[str], None]


@dataclass(frozen=True)
class Experiment:
    """A named group of runs of one example, with its figures."""

    name: str
    description: str
    cases: tuple[str, ...]
    simulate: Callable[..., Recording]
    figures: Callable[[dict[str, Recording], Path], list[Path]]


def _figures_example1(recs: dict[str, Recording], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    c123 = [recs[c] for c in ("case1", "case2", "case3")]
    l123 = ["Case 1", "Case 2", "Case 3"]
    c245 = [recs[c] for c in ("case2", "case4", "case5")]
    l245 = ["Case 2", "Case 4", "Case 5"]
    pert = [recs["case2_perturbed"]]
    files = [
        P.memberships(example1_position_sets(), -3, 3, "q1 (rad)", "Fig. 5(a) memberships of q1",
                      out / "fig5a_membership_q1.png"),
        P.memberships(example1_velocity_sets(), -3, 3, "qdot1 (rad/s)",
                      "Fig. 5(b) memberships of qdot1", out / "fig5b_membership_qd1.png"),
        P.series(c123, l123, "q_free", 0, "q1 (rad)", "Fig. 5(c) q1", out / "fig5c_q1.png",
                 desired=("q_ref", 0)),
        P.series(c123, l123, "qd_free", 0, "qdot1 (rad/s)", "Fig. 5(d) qdot1",
                 out / "fig5d_qd1.png", desired=("qd_ref", 0)),
        P.series(c123, l123, "lambda", 0, "lambda (paper units)", "Fig. 5(e) contact force",
                 out / "fig5e_lambda.png", desired=("lambda_d", 0)),
        P.series(c123, l123, "tau", 0, "tau1 (N m)", "Fig. 5(f) tau1", out / "fig5f_tau1.png"),
        P.series(c123, l123, "tau", 1, "tau2 (N m)", "Fig. 5(g) tau2", out / "fig5g_tau2.png"),
        P.series(c245, l245, "q_free", 0, "q1 (rad)", "Fig. 5(h) q1, Cases 2/4/5",
                 out / "fig5h_q1_cases245.png", desired=("q_ref", 0)),
        P.series(c245, l245, "qd_free", 0, "qdot1 (rad/s)", "Fig. 5(i) qdot1, Cases 2/4/5",
                 out / "fig5i_qd1_cases245.png", desired=("qd_ref", 0)),
        P.series(pert, ["Case 2, perturbed surface"], "q_free", 0, "q1 (rad)",
                 "Fig. 5(j) q1 under 0.2 sin 3t", out / "fig5j_q1_perturbed.png",
                 desired=("q_ref", 0)),
        P.series(pert, ["Case 2, perturbed surface"], "lambda", 0, "lambda (paper units)",
                 "Fig. 5(k) lambda under 0.2 sin 3t", out / "fig5k_lambda_perturbed.png",
                 desired=("lambda_d", 0)),
    ]
    return files


def _figures_example2(recs: dict[str, Recording], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    fz = [recs["case6_fuzzy"], recs["case7_fuzzy"]]
    lf = ["Case 6", "Case 7"]
    files = [
        P.memberships(example2_heading_sets(), -3, 3, "phi (rad)", "memberships of phi",
                      out / "membership_phi.png"),
        P.memberships(example2_heading_rate_sets(), -4, 4, "phidot (rad/s)",
                      "memberships of phidot", out / "membership_phid.png"),
        P.series(fz, lf, "q_free", 0, "theta (rad)", "Fig. 7(a) theta", out / "fig7a_theta.png",
                 desired=("q_ref", 0)),
        P.series(fz, lf, "q_free", 1, "phi (rad)", "Fig. 7(b) phi", out / "fig7b_phi.png",
                 desired=("q_ref", 1)),
        P.series(fz, lf, "qd_free", 0, "thetadot (rad/s)", "Fig. 7(c) thetadot",
                 out / "fig7c_thetad.png", desired=("qd_ref", 0)),
        P.series(fz, lf, "qd_free", 1, "phidot (rad/s)", "Fig. 7(d) phidot",
                 out / "fig7d_phid.png", desired=("qd_ref", 1)),
        P.series(fz, lf, "tau", 0, "tau1 (N m)", "Fig. 7(e) tau1", out / "fig7e_tau1.png"),
        P.series(fz, lf, "tau", 1, "tau2 (N m)", "Fig. 7(f) tau2", out / "fig7f_tau2.png"),
        P.series(fz, lf, "lambda", 0, "lambda1 (N)", "Fig. 7(g) lambda1", out / "fig7g_lambda1.png"),
        P.series(fz, lf, "lambda", 1, "lambda2 (N)", "Fig. 7(h) lambda2", out / "fig7h_lambda2.png"),
        P.path_xy(fz, lf, "contact-point path", out / "path_xy.png"),
        P.slip(fz, lf, "slip speed at the contact", out / "slip.png"),
    ]
    for num in (6, 7):
        runs = [recs[f"case{num}_{law}"] for law in ("fuzzy", "pd", "regressor")]
        labels = ["adaptive fuzzy", "PD only", "regressor"]
        for j, coord in enumerate(("theta", "phi")):
            files.append(P.series(runs, labels, "q_free", j, f"{coord} (rad)",
                                  f"Case {num}: {coord}, fuzzy vs baselines",
                                  out / f"case{num}_{coord}_baselines.png", desired=("q_ref", j)))
    return files


EXPERIMENTS: dict[str, Experiment] = {
    "example1": Experiment(
        "example1", "two-link arm on a circle: Cases 1-5 and the perturbed surface (Fig. 5)",
        tuple(example1.CASES), example1.simulate, _figures_example1),
    "example2": Experiment(
        "example2", "vertical wheel rolling on a plane: Cases 6-7, fuzzy and baselines (Fig. 7)",
        tuple(example2.CASES), example2.simulate, _figures_example2),
}


def _simulate_one(args) -> tuple[str, Recording, float]:
    exp_name, case, duration = args
    t0 = time.perf_counter()
    rec = EXPERIMENTS[exp_name].simulate(case, duration=duration)
    return case, rec, time.perf_counter() - t0


def stderr_report(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_experiment(name: str, out: str | Path, *, duration: float = 20.0, plots: bool = True,
                   jobs: int | None = None, report: Reporter | None = stderr_report) -> list[dict]:
    """Run every case of experiment ``name`` into ``out/name``; return the metrics rows."""
    exp = get_experiment(name)
    if not (duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    folder = Path(out) / exp.name
    folder.mkdir(parents=True, exist_ok=True)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(exp.cases)))
    work = [(exp.name, c, duration) for c in exp.cases]
    recs: dict[str, Recording] = {}
    done = 0

    def finished(case: str, rec: Recording, seconds: float) -> None:
        nonlocal done
        done += 1
        recs[case] = rec
        rec.save(folder / f"{case}.npz")
        if report:
            report(f"[{exp.name} {done}/{len(work)}] {case}: {seconds:.1f} s")

    if jobs == 1:
        for w in work:
            finished(*_simulate_one(w))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for result in pool.map(_simulate_one, work):
                finished(*result)
    rows = [run_metrics(recs[c]) for c in exp.cases]
    write_table(rows, folder / "metrics")
    if plots:
        files = exp.figures(recs, folder / "figures")
        if report:
            report(f"[{exp.name}] {len(files)} figures in {folder / 'figures'}")
    return rows


def run_paper(out: str | Path, *, duration: float = 20.0, plots: bool = True,
              jobs: int | None = None, report: Reporter | None = stderr_report) -> list[dict]:
    """Both examples into ``out``, plus the combined table ``out/metrics.{csv,md}``."""
    rows: list[dict] = []
    for name in PAPER:
        rows += run_experiment(name, out, duration=duration, plots=plots, jobs=jobs, report=report)
    write_table(rows, Path(out) / "metrics")
    return rows


PAPER = ("example1", "example2")


def get_experiment(name: str) -> Experiment:
    try:
        return EXPERIMENTS[name]
    except KeyError:
        known = ", ".join([*EXPERIMENTS, "paper"])
        raise KeyError(f"unknown experiment {name!r}; known: {known}") from None
