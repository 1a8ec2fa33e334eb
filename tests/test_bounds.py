"""afc_mj.run.bounds.gravity_bound: the least-squares ||theta_GL||^2 of docs/plants.md's recipe.

The oracle fits the paper's closed-form gravity (60), not MuJoCo's bias force, on the same
states and the law's own basis: the two must give the same weights (MuJoCo's G equals (60) to
1e-9 kg m^2 of the point masses' inertia, tests/test_arm_physics.py).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from afc_mj.control.build import make_approximator
from afc_mj.physics.arm import ArmParameters
from afc_mj.physics.build import build_plant
from afc_mj.run.bounds import RCOND, SAFETY, gravity_bound
from afc_mj.run.commands import case_run, plant_specs
from afc_mj.run.runs import RunSpec, simulate
from afc_mj.specs import SpecError
from afc_mj.specs.controller import AdaptationSpec


def test_the_fit_is_that_of_the_closed_form_gravity():
    run = case_run("case2")
    got = gravity_bound(run, duration=2.0, every=5)
    rec = simulate(replace(run, controller=replace(run.controller, law="pd")), duration=2.0)
    q, qd = rec["q"][::5], rec["qd"][::5]
    G = np.array([ArmParameters().gravity(x) for x in q])
    approx = make_approximator(build_plant(run.plant), run.task, replace(
        run.controller, adaptation=AdaptationSpec(gamma=10.0, bounds=(("ML", 1.0), ("CL", 1.0),
                                                                      ("GL", 1.0)))))
    Y = np.array([approx.basis(a[:1], b[:1])[0] for a, b in zip(q, qd, strict=True)])
    theta = np.linalg.lstsq(Y, G, rcond=RCOND)[0]
    assert got.samples == len(q) == 400
    np.testing.assert_allclose(got.norm_sq, np.sum(theta**2), rtol=1e-6)
    assert got.suggested == SAFETY * got.norm_sq
    np.testing.assert_allclose(got.rms_gravity, np.sqrt(np.mean(G**2)), rtol=1e-6)
    # The basis fits gravity to a few percent along the motion (the estimate is meaningful),
    # and the bound is far above the paper's M_GL = 200, which Case 2's projection hits in 71 %
    # of its steps (metrics: proj_GL = 0.708).
    assert got.rms_residual < 0.1 * got.rms_gravity
    assert got.norm_sq > 10 * 200


def test_rolling_plants_are_refused_in_one_line():
    p, t, cs = plant_specs("wheel", None, "fuzzy")
    with pytest.raises(SpecError, match=r"plant\.kind: the gravity bound is for holonomic"):
        gravity_bound(RunSpec(p, t, cs[0], "x", "y"), duration=0.01)
