"""The paper's figures from recordings: Fig. 5 (Example 1) and Fig. 7 (Example 2).

The membership figures are drawn from the partitions of the controller each case actually
builds (:func:`controller_partitions`), so they cannot drift from the law.

Each example's figures are a plan (:data:`PLANS`): one entry per figure, which names the
cases it reads, so that each figure can be drawn on its own (:func:`draw_figure`, one job
of a process pool per figure) from recordings loaded on demand.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from .. import paper
from ..control.build import build_controller
from ..physics.build import build_plant
from ..physics.mjcf import bundled_plants
from ..run.recording import Recording
from ..specs.toml import load_plant
from . import plotting as P


@functools.cache  # a case's two membership figures read it (the paper's cases are constants)
def controller_partitions(case_name: str):
    """The first position and velocity partitions of the approximator of ``case_name``."""
    case = paper.case(case_name)
    plant = build_plant(load_plant(bundled_plants()[case.plant]), check=False)
    approx = build_controller(plant, case.task, case.controller).approximator
    return approx.position_partitions[0][1], approx.velocity_partitions[0][1]


# Example 1's lambda is the multiplier of phi = l^2 - r^2 (61): N/m (J^T lambda in N m with
# J in m^2/rad). The tendon force is f = 2 l lambda (N), l = sqrt(2) m on the circle; the
# recording holds f itself as lambda_newton.
L_NOMINAL = math.sqrt(2.0)
LAMBDA_PAPER = "lambda (N/m, of phi = l^2 - r^2)"
LAMBDA_NEWTON = P.Secondary("f = 2 l lambda (N), l = sqrt 2 m",
                            lambda x: 2 * L_NOMINAL * np.asarray(x),
                            lambda y: np.asarray(y) / (2 * L_NOMINAL))


class _Runs:
    """In a plan: the recordings of ``cases``, looked up when the figure is drawn."""

    def __init__(self, *cases: str):
        self.cases = cases


class _Partition:
    """In a plan: the position (0) or velocity (1) partition of ``case``'s approximator."""

    def __init__(self, case: str, which: int):
        self.case, self.which = case, which


def _resolve(arg, recs: Mapping[str, Recording]):
    if isinstance(arg, _Runs):
        return [recs[c] for c in arg.cases]
    if isinstance(arg, _Partition):
        return controller_partitions(arg.case)[arg.which]
    return arg


Figure = tuple[Callable[..., Path], tuple, dict]


def _fig(fn, *args, **kwargs) -> Figure:
    return fn, args, kwargs


def plan_example1(out: Path) -> list[Figure]:
    """Fig. 5(a)-(k); the memberships are those of Case 2's own approximator."""
    c123, l123 = _Runs("case1", "case2", "case3"), ["Case 1", "Case 2", "Case 3"]
    c245, l245 = _Runs("case2", "case4", "case5"), ["Case 2", "Case 4", "Case 5"]
    pert, lp = _Runs("case2_perturbed"), ["Case 2, perturbed surface"]
    q1, qd1 = "q1 (rad)", "qdot1 (rad/s)"
    e_q1, e_qd1 = "|q1 - q1d| (rad)", "|qdot1 - qdot1d| (rad/s)"
    e_lam = "|lambda - lambda_d| (N/m)"
    return [
        _fig(P.memberships, _Partition("case2", 0), -3, 3, q1, "Fig. 5(a) memberships of q1",
             out / "fig5a_membership_q1.png"),
        _fig(P.memberships, _Partition("case2", 1), -3, 3, qd1, "Fig. 5(b) memberships of qdot1",
             out / "fig5b_membership_qd1.png"),
        _fig(P.series, c123, l123, "q_free", 0, q1, "Fig. 5(c) q1", out / "fig5c_q1.png",
             desired=("q_ref", 0), error_label=e_q1),
        _fig(P.series, c123, l123, "qd_free", 0, qd1, "Fig. 5(d) qdot1", out / "fig5d_qd1.png",
             desired=("qd_ref", 0), error_label=e_qd1),
        _fig(P.series, c123, l123, "lambda", 0, LAMBDA_PAPER, "Fig. 5(e) contact force",
             out / "fig5e_lambda.png", desired=("lambda_d", 0), error_label=e_lam,
             secondary=LAMBDA_NEWTON),
        _fig(P.series, c123, l123, "tau", 0, "tau1 (N m)", "Fig. 5(f) tau1", out / "fig5f_tau1.png"),
        _fig(P.series, c123, l123, "tau", 1, "tau2 (N m)", "Fig. 5(g) tau2", out / "fig5g_tau2.png"),
        _fig(P.series, c245, l245, "q_free", 0, q1, "Fig. 5(h) q1, Cases 2/4/5",
             out / "fig5h_q1_cases245.png", desired=("q_ref", 0), error_label=e_q1),
        _fig(P.series, c245, l245, "qd_free", 0, qd1, "Fig. 5(i) qdot1, Cases 2/4/5",
             out / "fig5i_qd1_cases245.png", desired=("qd_ref", 0), error_label=e_qd1),
        _fig(P.series, pert, lp, "q_free", 0, q1, "Fig. 5(j) q1 under 0.2 sin 3t",
             out / "fig5j_q1_perturbed.png", desired=("q_ref", 0), error_label=e_q1),
        _fig(P.series, pert, lp, "lambda", 0, LAMBDA_PAPER, "Fig. 5(k) lambda under 0.2 sin 3t",
             out / "fig5k_lambda_perturbed.png", desired=("lambda_d", 0), error_label=e_lam,
             secondary=P.Secondary("f = 2 l lambda (N), l = sqrt 2 m (nominal)",
                                   LAMBDA_NEWTON.forward, LAMBDA_NEWTON.inverse)),
    ]


def plan_example2(out: Path) -> list[Figure]:
    """Fig. 7(a)-(h), the path, the slip and the baselines; memberships of Case 7's law."""
    fz, lf = _Runs("case6_fuzzy", "case7_fuzzy"), ["Case 6", "Case 7"]
    files = [
        _fig(P.memberships, _Partition("case7_fuzzy", 0), -3, 3, "phi (rad)", "memberships of phi",
             out / "membership_phi.png"),
        _fig(P.memberships, _Partition("case7_fuzzy", 1), -4, 4, "phidot (rad/s)",
             "memberships of phidot", out / "membership_phid.png"),
        _fig(P.series, fz, lf, "q_free", 0, "theta (rad)", "Fig. 7(a) theta", out / "fig7a_theta.png",
             desired=("q_ref", 0), error_label="|theta - theta_d| (rad)"),
        _fig(P.series, fz, lf, "q_free", 1, "phi (rad)", "Fig. 7(b) phi", out / "fig7b_phi.png",
             desired=("q_ref", 1), error_label="|phi - phi_d| (rad)"),
        _fig(P.series, fz, lf, "qd_free", 0, "thetadot (rad/s)", "Fig. 7(c) thetadot",
             out / "fig7c_thetad.png", desired=("qd_ref", 0),
             error_label="|thetadot - thetadot_d| (rad/s)"),
        _fig(P.series, fz, lf, "qd_free", 1, "phidot (rad/s)", "Fig. 7(d) phidot",
             out / "fig7d_phid.png", desired=("qd_ref", 1),
             error_label="|phidot - phidot_d| (rad/s)"),
        _fig(P.series, fz, lf, "tau", 0, "tau1 (N m)", "Fig. 7(e) tau1", out / "fig7e_tau1.png"),
        _fig(P.series, fz, lf, "tau", 1, "tau2 (N m)", "Fig. 7(f) tau2", out / "fig7f_tau2.png"),
        _fig(P.series, fz, lf, "lambda", 0, "lambda1 (N, world x)", "Fig. 7(g) lambda1",
             out / "fig7g_lambda1.png"),
        _fig(P.series, fz, lf, "lambda", 1, "lambda2 (N, world y)", "Fig. 7(h) lambda2",
             out / "fig7h_lambda2.png"),
        _fig(P.path_xy, fz, lf, "contact-point path", out / "path_xy.png"),
        _fig(P.slip, fz, lf, "slip speed at the contact", out / "slip.png"),
    ]
    for num in (6, 7):
        runs = _Runs(*(f"case{num}_{law}" for law in ("fuzzy", "pd", "regressor")))
        labels = ["adaptive fuzzy", "PD only", "regressor"]
        for j, coord in enumerate(("theta", "phi")):
            files.append(_fig(P.series, runs, labels, "q_free", j, f"{coord} (rad)",
                              f"Case {num}: {coord}, fuzzy vs baselines",
                              out / f"case{num}_{coord}_baselines.png", desired=("q_ref", j),
                              error_label=f"|{coord} - {coord}_d| (rad)"))
    return files


PLANS: dict[str, Callable[[Path], list[Figure]]] = {"example1": plan_example1,
                                                    "example2": plan_example2}


def figure_count(example: str) -> int:
    """How many figures :func:`draw_figure` draws for ``example``."""
    return len(PLANS[example](Path()))


def _weight(fig: Figure) -> tuple[int, int]:
    """What a figure costs to draw, roughly: its panels first (the axes, their ticks and the
    layout take most of the time), then its curves."""
    fn, args, kwargs = fig
    runs = sum(len(a.cases) for a in args if isinstance(a, _Runs))
    panels = 1 + (kwargs.get("desired") is not None) + (kwargs.get("secondary") is not None)
    return panels, runs


def figure_order(example: str) -> list[int]:
    """The indices of ``example``'s figures, the longest to draw first (a pool that takes them
    in this order ends with short ones)."""
    plan = PLANS[example](Path())
    return sorted(range(len(plan)), key=lambda i: _weight(plan[i]), reverse=True)


def draw_figure(example: str, index: int, recs: Mapping[str, Recording], out: Path) -> Path:
    """Figure ``index`` of ``example``'s plan into ``out``; reads only the cases it names."""
    fn, args, kwargs = PLANS[example](out)[index]
    out.mkdir(parents=True, exist_ok=True)
    return fn(*(_resolve(a, recs) for a in args), **kwargs)


def figures_example1(recs: Mapping[str, Recording], out: Path) -> list[Path]:
    """Fig. 5(a)-(k) into ``out`` (:func:`plan_example1`), one after the other."""
    return [draw_figure("example1", i, recs, out) for i in range(figure_count("example1"))]


def figures_example2(recs: Mapping[str, Recording], out: Path) -> list[Path]:
    """Fig. 7(a)-(h), the path, the slip and the baselines (:func:`plan_example2`)."""
    return [draw_figure("example2", i, recs, out) for i in range(figure_count("example2"))]


FIGURES = {"example1": figures_example1, "example2": figures_example2}
