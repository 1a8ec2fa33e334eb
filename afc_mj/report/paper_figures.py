"""The paper's figures from recordings: Fig. 5 (Example 1) and Fig. 7 (Example 2).

The membership figures are drawn from the partitions of the controller each case actually
builds (:func:`controller_partitions`), so they cannot drift from the law.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import paper
from ..control.build import build_controller
from ..physics.build import build_plant
from ..physics.mjcf import bundled_plants
from ..run.recording import Recording
from ..specs.toml import load_plant
from . import plotting as P


def controller_partitions(case_name: str):
    """The first position and velocity partitions of the approximator of ``case_name``."""
    case = paper.case(case_name)
    plant = build_plant(load_plant(bundled_plants()[case.plant]), check=False)
    approx = build_controller(plant, case.task, case.controller).approximator
    return approx.position_partitions[0][1], approx.velocity_partitions[0][1]


FIGURES = {}

# Example 1's lambda is the multiplier of phi = l^2 - r^2 (61): N/m (J^T lambda in N m with
# J in m^2/rad). The tendon force is f = 2 l lambda (N), l = sqrt(2) m on the circle; the
# recording holds f itself as lambda_newton.
L_NOMINAL = math.sqrt(2.0)
LAMBDA_PAPER = "lambda (N/m, of phi = l^2 - r^2)"
LAMBDA_NEWTON = P.Secondary("f = 2 l lambda (N), l = sqrt 2 m",
                            lambda x: 2 * L_NOMINAL * np.asarray(x),
                            lambda y: np.asarray(y) / (2 * L_NOMINAL))


def figures_example1(recs: dict[str, Recording], out: Path) -> list[Path]:
    """Fig. 5(a)-(k); the memberships are those of Case 2's own approximator."""
    out.mkdir(parents=True, exist_ok=True)
    position, velocity = controller_partitions("case2")
    c123 = [recs[c] for c in ("case1", "case2", "case3")]
    l123 = ["Case 1", "Case 2", "Case 3"]
    c245 = [recs[c] for c in ("case2", "case4", "case5")]
    l245 = ["Case 2", "Case 4", "Case 5"]
    pert = [recs["case2_perturbed"]]
    lp = ["Case 2, perturbed surface"]
    q1, qd1 = "q1 (rad)", "qdot1 (rad/s)"
    e_q1, e_qd1 = "|q1 - q1d| (rad)", "|qdot1 - qdot1d| (rad/s)"
    e_lam = "|lambda - lambda_d| (N/m)"
    files = [
        P.memberships(position, -3, 3, q1, "Fig. 5(a) memberships of q1",
                      out / "fig5a_membership_q1.png"),
        P.memberships(velocity, -3, 3, qd1, "Fig. 5(b) memberships of qdot1",
                      out / "fig5b_membership_qd1.png"),
        P.series(c123, l123, "q_free", 0, q1, "Fig. 5(c) q1", out / "fig5c_q1.png",
                 desired=("q_ref", 0), error_label=e_q1),
        P.series(c123, l123, "qd_free", 0, qd1, "Fig. 5(d) qdot1", out / "fig5d_qd1.png",
                 desired=("qd_ref", 0), error_label=e_qd1),
        P.series(c123, l123, "lambda", 0, LAMBDA_PAPER, "Fig. 5(e) contact force",
                 out / "fig5e_lambda.png", desired=("lambda_d", 0), error_label=e_lam,
                 secondary=LAMBDA_NEWTON),
        P.series(c123, l123, "tau", 0, "tau1 (N m)", "Fig. 5(f) tau1", out / "fig5f_tau1.png"),
        P.series(c123, l123, "tau", 1, "tau2 (N m)", "Fig. 5(g) tau2", out / "fig5g_tau2.png"),
        P.series(c245, l245, "q_free", 0, q1, "Fig. 5(h) q1, Cases 2/4/5",
                 out / "fig5h_q1_cases245.png", desired=("q_ref", 0), error_label=e_q1),
        P.series(c245, l245, "qd_free", 0, qd1, "Fig. 5(i) qdot1, Cases 2/4/5",
                 out / "fig5i_qd1_cases245.png", desired=("qd_ref", 0), error_label=e_qd1),
        P.series(pert, lp, "q_free", 0, q1, "Fig. 5(j) q1 under 0.2 sin 3t",
                 out / "fig5j_q1_perturbed.png", desired=("q_ref", 0), error_label=e_q1),
        P.series(pert, lp, "lambda", 0, LAMBDA_PAPER, "Fig. 5(k) lambda under 0.2 sin 3t",
                 out / "fig5k_lambda_perturbed.png", desired=("lambda_d", 0), error_label=e_lam,
                 secondary=P.Secondary("f = 2 l lambda (N), l = sqrt 2 m (nominal)",
                                       LAMBDA_NEWTON.forward, LAMBDA_NEWTON.inverse)),
    ]
    return files


def figures_example2(recs: dict[str, Recording], out: Path) -> list[Path]:
    """Fig. 7(a)-(h), the path, the slip and the baselines; memberships of Case 7's law."""
    out.mkdir(parents=True, exist_ok=True)
    position, velocity = controller_partitions("case7_fuzzy")
    fz = [recs["case6_fuzzy"], recs["case7_fuzzy"]]
    lf = ["Case 6", "Case 7"]
    files = [
        P.memberships(position, -3, 3, "phi (rad)", "memberships of phi",
                      out / "membership_phi.png"),
        P.memberships(velocity, -4, 4, "phidot (rad/s)", "memberships of phidot",
                      out / "membership_phid.png"),
        P.series(fz, lf, "q_free", 0, "theta (rad)", "Fig. 7(a) theta", out / "fig7a_theta.png",
                 desired=("q_ref", 0), error_label="|theta - theta_d| (rad)"),
        P.series(fz, lf, "q_free", 1, "phi (rad)", "Fig. 7(b) phi", out / "fig7b_phi.png",
                 desired=("q_ref", 1), error_label="|phi - phi_d| (rad)"),
        P.series(fz, lf, "qd_free", 0, "thetadot (rad/s)", "Fig. 7(c) thetadot",
                 out / "fig7c_thetad.png", desired=("qd_ref", 0),
                 error_label="|thetadot - thetadot_d| (rad/s)"),
        P.series(fz, lf, "qd_free", 1, "phidot (rad/s)", "Fig. 7(d) phidot",
                 out / "fig7d_phid.png", desired=("qd_ref", 1),
                 error_label="|phidot - phidot_d| (rad/s)"),
        P.series(fz, lf, "tau", 0, "tau1 (N m)", "Fig. 7(e) tau1", out / "fig7e_tau1.png"),
        P.series(fz, lf, "tau", 1, "tau2 (N m)", "Fig. 7(f) tau2", out / "fig7f_tau2.png"),
        P.series(fz, lf, "lambda", 0, "lambda1 (N, world x)", "Fig. 7(g) lambda1",
                 out / "fig7g_lambda1.png"),
        P.series(fz, lf, "lambda", 1, "lambda2 (N, world y)", "Fig. 7(h) lambda2",
                 out / "fig7h_lambda2.png"),
        P.path_xy(fz, lf, "contact-point path", out / "path_xy.png"),
        P.slip(fz, lf, "slip speed at the contact", out / "slip.png"),
    ]
    for num in (6, 7):
        runs = [recs[f"case{num}_{law}"] for law in ("fuzzy", "pd", "regressor")]
        labels = ["adaptive fuzzy", "PD only", "regressor"]
        for j, coord in enumerate(("theta", "phi")):
            files.append(P.series(runs, labels, "q_free", j, f"{coord} (rad)",
                                  f"Case {num}: {coord}, fuzzy vs baselines",
                                  out / f"case{num}_{coord}_baselines.png", desired=("q_ref", j),
                                  error_label=f"|{coord} - {coord}_d| (rad)"))
    return files


FIGURES.update(example1=figures_example1, example2=figures_example2)
