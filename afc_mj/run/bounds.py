"""A starting bound for the gravity block of the fuzzy law on a new holonomic plant.

The projection of (54)-(56) keeps ``||theta_GL||^2 <= M_GL``. The weights of ``Y_GL theta_GL
= (I (x) y_g^T) theta_GL`` reproduce the gravity torque ``G(q)`` along the motion, so a least
squares fit of ``G`` on the law's own basis ``y_g`` over the states a run visits estimates the
``||theta_GL||^2`` the law will need (``docs/plants.md``, "Choosing the gains, gamma and the
bounds on a new plant", step 2). The states come from the robust PD part alone (step 1 of the
recipe), which needs no bound; ``G`` is MuJoCo's bias force at zero velocity (N m or N).

    from afc_mj.run.bounds import gravity_bound
    est = gravity_bound(RunSpec(plant, task, controller, "x", "y"))
    est.norm_sq, est.suggested        # ||theta_GL||^2 of the fit, and 1.5 times it
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np

from ..control.build import make_approximator
from ..physics.build import build_plant
from ..specs.controller import AdaptationSpec
from ..specs.errors import spec_error
from .loop import RunFailed
from .runs import RunSpec, simulate

SAFETY = 1.5  # the recipe's margin over the estimate (docs/plants.md)
# Directions of the basis whose singular value is below RCOND of the largest are dropped (numpy's
# lstsq rcond): rules the run barely visits then get small weights instead of huge ones that
# fit nothing. Measured on the three-link arm: 5700 at 1e-2 (residual 1.2 % of |G|), 1.3e4 at
# 1e-3, 2e6 at 1e-4 (residual 0.6 %); on Example 1's arm 4650 at every rcond from 1e-2 to 1e-4.
RCOND = 1e-2


@dataclass(frozen=True)
class GravityBound:
    """``norm_sq``: ``||theta_GL||^2`` of the least-squares fit; ``suggested``: SAFETY times it;
    ``rms_residual``: RMS of ``G - Y_GL theta`` over the samples (N m or N), against
    ``rms_gravity``, the RMS of ``G``; ``samples``: the number of states fitted."""

    norm_sq: float
    suggested: float
    rms_residual: float
    rms_gravity: float
    samples: int


def gravity_bound(run: RunSpec, *, duration: float | None = None, every: int = 10) -> GravityBound:
    """Least-squares ``||theta_GL||^2`` of the fuzzy law of ``run`` on ``run``'s plant (module
    docstring), fitted at every ``every``-th state of its PD run of ``duration`` s (default: the
    task's). The controller spec's partition is used; its bounds are not needed."""
    if run.plant.kind != "holonomic":
        raise spec_error(run.plant.source, "plant.kind", "the gravity bound is for holonomic "
                         "plants (the GL block of (53))")
    pd = replace(run, controller=replace(run.controller, law="pd"))
    try:
        rec = simulate(pd, duration=duration)
    except RunFailed as err:  # what the PD part visited before its fault still tells
        rec = err.recording
    if "q" not in rec or len(rec["q"]) == 0:
        raise spec_error(run.plant.source, "plant", "the PD run stopped before its first step")
    plant = build_plant(run.plant)
    # The basis does not depend on the bounds: give every block a placeholder one.
    placeholder = AdaptationSpec(gamma=run.controller.adaptation.gamma,
                                 bounds=(("ML", 1.0), ("CL", 1.0), ("GL", 1.0)))
    approx = make_approximator(plant, run.task, replace(run.controller, law="fuzzy",
                                                        adaptation=placeholder))
    m, d = plant.model, mujoco.MjData(plant.model)
    q_all, qd_all = rec["q"][::every], rec["qd"][::every]
    free = list(plant.info.free_index)
    Y, G = [], []
    for q, qd in zip(q_all, qd_all, strict=True):
        d.qpos[plant.qadr] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        G.append(d.qfrc_bias[plant.vadr].copy())  # gravity alone: no velocity, no Coriolis
        Y.append(approx.basis(q[free], qd[free])[0])
    Y, G = np.array(Y), np.array(G)
    theta, *_ = np.linalg.lstsq(Y, G, rcond=RCOND)  # one column of weights per output of G
    residual = G - Y @ theta
    norm_sq = float(np.sum(theta**2))
    return GravityBound(norm_sq=norm_sq, suggested=SAFETY * norm_sq,
                        rms_residual=float(np.sqrt(np.mean(residual**2))),
                        rms_gravity=float(np.sqrt(np.mean(G**2))), samples=len(Y))
