"""Every number of the paper's table (``afc_mj/paper.py``) against Chang & Chen, Sec. VI.

Line numbers ("l. 588") refer to the extracted text of the paper
(``shared/seed/000_b57fc6c11dcdc53f.txt`` beside the project). The expected values below are typed from the
paper, never imported from the table; each spec of the table is compared as a whole
(dataclass equality covers every field), then its signals / memberships are evaluated
against the printed formulas, so a parametrization slip (a sign convention of the sigmoid, a
halved slope) is caught even where the expected spec would repeat it.

Values the text does not give are marked "not in the paper" with the reason they are what
they are. Last, the table must be the *only* source: the built controllers, the membership
figures and the ``--plant`` defaults take their numbers from it, and the bundled plant
files hold no task or controller of their own.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

from afc_mj import paper
from afc_mj.control.build import build_controller
from afc_mj.control.fuzzy import FuzzyPartition, Membership
from afc_mj.control.projection import HardProjection, SmoothProjection
from afc_mj.control.regressors import ArmRegressor, DiagonalInertiaRegressor
from afc_mj.physics.build import build_plant
from afc_mj.physics.mjcf import bundled_plants
from afc_mj.report.paper_figures import controller_partitions
from afc_mj.run.commands import bundled_plant, plant_specs
from afc_mj.specs import (
    AdaptationSpec,
    ControllerSpec,
    DisturbanceSpec,
    Gains,
    InitialState,
    PartitionSpec,
    ReferenceSpec,
    SetsSpec,
    SlidingSpec,
    SurfaceSpec,
    TaskSpec,
    load_file,
)
from afc_mj.tasks import Task

SOURCE = "afc_mj/paper.py"   # not in the paper: the table names itself as the specs' source
T = 2 * np.pi                # l. 588 / 716: "square waves with period T = 2 pi"
# Sample times: both halves of the first and the second period, the jumps at pi and 2 pi
# (d is "high" on 0 <= t < pi: the jump belongs to the second half), and some later times.
TIMES = np.array([0.0, 0.3, 1.0, np.pi - 1e-9, np.pi, 4.0, 2 * np.pi - 1e-9, 2 * np.pi,
                  2 * np.pi + 0.5, 3 * np.pi + 0.1, 11.7, 19.9])
# Membership sample points: the centres, between them, and far out on both shoulders.
POINTS = np.concatenate([np.linspace(-4.0, 4.0, 81), [-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0]])


# ---- the paper's formulas, typed from the text ---------------------------------------------

def _d1(t: float) -> float:
    """l. 590: d1 = 0.5 on 0 <= t < pi, 0 on pi <= t < 2 pi (period 2 pi)."""
    return 0.5 if (t % (2 * np.pi)) < np.pi else 0.0


def _d2(t: float) -> float:
    """l. 590: d2 = 0.25 on 0 <= t < pi, -0.25 on pi <= t < 2 pi (period 2 pi)."""
    return 0.25 if (t % (2 * np.pi)) < np.pi else -0.25


def _mu_A1(q):
    """l. 600: A_1^1 ... A_1^5 on q^1."""
    return [1 / (1 + np.exp(5 * (q + 2))), np.exp(-2 * (q + 1) ** 2), np.exp(-2 * q**2),
            np.exp(-2 * (q - 1) ** 2), 1 / (1 + np.exp(-5 * (q - 2)))]


def _mu_A2(qd):
    """l. 616: A_2^1 ... A_2^3 on qdot^1."""
    return [1 / (1 + np.exp(5 * (qd + 1))), np.exp(-(qd**2)), 1 / (1 + np.exp(-5 * (qd - 1)))]


def _mu_A3(phi):
    """l. 716: A_3^1 ... A_3^3 on phi."""
    return [1 / (1 + np.exp(5 * (phi + 1))), np.exp(-(phi**2)), 1 / (1 + np.exp(-5 * (phi - 1)))]


def _mu_A4(phid):
    """l. 737: A_4^1, A_4^2 on phidot."""
    return [1 / (1 + np.exp(phid + 0.5)), 1 / (1 + np.exp(-(phid - 0.5)))]


# Labels as printed (l. 596, 614, 716, 737).
LABELS = {
    "A1": ["negative large", "near -1", "near 0", "near 1", "positive large"],
    "A2": ["negative", "near 0", "positive"],
    "A3": ["negative", "near zero", "positive"],
    "A4": ["negative", "positive"],
}

# ---- the expected specs, written from the paper --------------------------------------------

EXAMPLE1_TASK = TaskSpec(
    name="example1",                       # not in the paper: the task's label
    reference=ReferenceSpec(amplitude=(1.0,), omega=(1.0,), phase=(0.0,), offset=(0.0,)),
    # l. 588: q_d^1(t) = sin(t)
    disturbance=DisturbanceSpec(high=(0.5, 0.25), low=(0.0, -0.25), period=2 * np.pi),
    # l. 590: d1 = 0.5 / 0, d2 = 0.25 / -0.25, T = 2 pi
    lambda_d=(10.0,),                      # l. 588: lambda_d(t) = 10
    surface=SurfaceSpec(),                 # (61): the fixed circle
    initial=InitialState(q=(0.0,), qd=(0.0,)),  # l. 588: q1(0) = 0, qdot1(0) = 0
    # Not in the text: Figs. 5 and 7 plot 20 s; the tests run shorter (conftest.py).
    duration=20.0,
    window=None,                           # not in the paper: metrics over one period T
    source=SOURCE,
)
# l. 696-698: Delta phi(t) = 0.2 sin 3t on the constraint surface, Case 2 otherwise.
EXAMPLE1_PERTURBED_TASK = dataclasses.replace(EXAMPLE1_TASK, name="example1_perturbed",
                                              surface=SurfaceSpec(amplitude=0.2, omega=3.0))
EXAMPLE2_TASK = TaskSpec(
    name="example2",
    # l. 716: theta_d(t) = sin(t), phi_d(t) = cos(t) = sin(t + pi/2)
    reference=ReferenceSpec(amplitude=(1.0, 1.0), omega=(1.0, 1.0), phase=(0.0, np.pi / 2),
                            offset=(0.0, 0.0)),
    # l. 716: on q = [x, y, theta, phi], d1, d2 as in Example 1, d3 = -d2, d4 = -d1.
    disturbance=DisturbanceSpec(high=(0.5, 0.25, -0.25, -0.5), low=(0.0, -0.25, 0.25, 0.0),  # d4 = -d1 = -0
                                period=2 * np.pi),
    lambda_d=None,                         # Example 2 controls the motion only (Cor. 4.1)
    surface=SurfaceSpec(),
    initial=InitialState(q=(0.0, 0.0), qd=(0.0, 0.0)),  # l. 716: theta = phi = 0, rates 0
    duration=20.0,                         # not in the text (Fig. 7 plots 20 s)
    window=None,
    source=SOURCE,
)

EXAMPLE1_PARTITION = PartitionSpec(
    # l. 600 in the Membership convention: sigmoid 1/(1 + exp(-slope (x - centre))),
    # gaussian exp(-slope (x - centre)^2).
    position=(("q1", SetsSpec(memberships=(
        Membership("sigmoid", -2.0, -5.0, LABELS["A1"][0]),
        Membership("gaussian", -1.0, 2.0, LABELS["A1"][1]),
        Membership("gaussian", 0.0, 2.0, LABELS["A1"][2]),
        Membership("gaussian", 1.0, 2.0, LABELS["A1"][3]),
        Membership("sigmoid", 2.0, 5.0, LABELS["A1"][4]),
    ))),),
    velocity=(("q1", SetsSpec(memberships=(  # l. 616
        Membership("sigmoid", -1.0, -5.0, LABELS["A2"][0]),
        Membership("gaussian", 0.0, 1.0, LABELS["A2"][1]),
        Membership("sigmoid", 1.0, 5.0, LABELS["A2"][2]),
    ))),),
    # default_position_count / default_velocity_count keep their defaults (5, 3): unused
    # when the sets are listed, as here.
)
EXAMPLE2_PARTITION = PartitionSpec(
    position=(("phi", SetsSpec(memberships=(  # l. 716: A_3 on phi
        Membership("sigmoid", -1.0, -5.0, LABELS["A3"][0]),
        Membership("gaussian", 0.0, 1.0, LABELS["A3"][1]),
        Membership("sigmoid", 1.0, 5.0, LABELS["A3"][2]),
    ))),),
    velocity=(("phi", SetsSpec(memberships=(  # l. 737: A_4 on phidot
        Membership("sigmoid", -0.5, -1.0, LABELS["A4"][0]),
        Membership("sigmoid", 0.5, 1.0, LABELS["A4"][1]),
    ))),),
)

# l. 647: gamma_1m = gamma_1c = gamma_1g = 10, M_theta_m = 200, M_theta_c = 400,
# M_theta_g = 200, delta = 10, smoothed projection (35) (l. 592: "smoothed projection law ...
# Remark 3.4"). l. 694 (Case 5): gamma_1 = 10, M_theta = 200, delta = 10 with (35).
EXAMPLE1_ADAPTATION = AdaptationSpec(gamma=10.0, projection="smooth", delta=10.0,
                                     bounds=(("ML", 200.0), ("CL", 400.0), ("GL", 200.0),
                                             ("masses", 200.0)))
# l. 766: gamma_2 = 10, M_theta = 1600, law (47) (the hard projection). delta keeps its
# default 10: unused by (47). "inertia" is the regressor baseline's bound, not in the paper
# (that baseline is this benchmark's): the same M_theta as the fuzzy law.
EXAMPLE2_ADAPTATION = AdaptationSpec(gamma=10.0, projection="hard", delta=10.0,
                                     bounds=(("Theta", 1600.0), ("inertia", 1600.0)))

# (case, law, p, k0, k_lambda, task, paper line)
EXAMPLE1_CASES = [
    ("case1", "fuzzy", 1.0, 10.0, 40.0, EXAMPLE1_TASK, 660),
    ("case2", "fuzzy", 2.0, 20.0, 40.0, EXAMPLE1_TASK, 662),
    ("case3", "fuzzy", 4.0, 40.0, 40.0, EXAMPLE1_TASK, 664),
    ("case4", "pd", 2.0, 20.0, 40.0, EXAMPLE1_TASK, 681),         # "p, k0, k_lambda as in Case 2"
    ("case5", "regressor", 2.0, 20.0, 40.0, EXAMPLE1_TASK, 683),  # "p, k0, k_lambda as in Case 2"
    ("case2_perturbed", "fuzzy", 2.0, 20.0, 40.0, EXAMPLE1_PERTURBED_TASK, 700),  # "as in Case 2"
]
# l. 772: Case 6 p = 1, k0 = 5; l. 774: Case 7 p = 2, k0 = 20. The PD-only and regressor
# baselines are this benchmark's (not in the paper), with the same gains. k_lambda keeps
# the default 40: a rolling plant has no force loop.
EXAMPLE2_CASES = [(f"case{num}_{law}", law, p, k0, 40.0, EXAMPLE2_TASK, line)
                  for num, p, k0, line in ((6, 1.0, 5.0, 772), (7, 2.0, 20.0, 774))
                  for law in ("fuzzy", "pd", "regressor")]


def _expected_controller(law, p, k0, k_lambda, example):
    adaptation, partition = ((EXAMPLE1_ADAPTATION, EXAMPLE1_PARTITION) if example == "example1"
                             else (EXAMPLE2_ADAPTATION, EXAMPLE2_PARTITION))
    # force_mode: not in the paper. The printed law lambda_c = lambda_d - k_lambda (lambda -
    # lambda_d) (l. 649) is an algebraic loop on a rigid constraint; "implicit" is its
    # discrete solution (afc_mj.control.force, tests/test_force_law.py).
    # sliding: not in the paper either; the sliding_mode baseline's switching term on each
    # example's plant (afc_mj.specs.controller.SlidingSpec's defaults for the arm).
    sliding = SlidingSpec() if example == "example1" else SlidingSpec(eta=5.0, phi=0.012)
    return ControllerSpec(law=law, gains=Gains(p=p, k0=k0, k_lambda=k_lambda),
                          adaptation=adaptation, partition=partition, force_mode="implicit",
                          sliding=sliding, name="", source=SOURCE)


def _ids(rows):
    return [f"{r[0]}-l{r[-1]}" for r in rows]


# ---- the table's list of cases ---------------------------------------------------------------

def test_case_names_examples_and_plants():
    names = [c.name for c in paper.CASES]
    assert names == ["case1", "case2", "case3", "case4", "case5", "case2_perturbed",
                     "case6_fuzzy", "case6_pd", "case6_regressor",
                     "case7_fuzzy", "case7_pd", "case7_regressor"]
    assert [c.name for c in paper.cases("example1")] == names[:6]
    assert [c.name for c in paper.cases("example2")] == names[6:]
    assert set(paper.EXAMPLES) == {"example1", "example2"}
    for c in paper.CASES:
        assert c.plant == {"example1": "arm_circle", "example2": "wheel"}[c.example], c.name
        assert paper.case(c.name) is c
    # Not in the paper: `afc-mj run --plant` runs Case 2 on the arm, Case 7 on the wheel.
    assert paper.PLANT_DEFAULTS == {"arm_circle": "case2", "wheel": "case7_fuzzy"}
    assert paper.PERIOD == pytest.approx(2 * np.pi, rel=1e-15)  # l. 588 / 716


def test_unknown_case_and_example_name_the_known_ones():
    with pytest.raises(KeyError, match=r"unknown case 'nope'; known: case1, case2"):
        paper.case("nope")
    with pytest.raises(KeyError, match=r"unknown example 'nope'; known: example1, example2"):
        paper.cases("nope")


# ---- Example 1 -----------------------------------------------------------------------------

def test_example1_task_is_the_papers():
    assert paper.EXAMPLE1_TASK == EXAMPLE1_TASK
    assert paper.EXAMPLE1_PERTURBED_TASK == EXAMPLE1_PERTURBED_TASK


@pytest.mark.parametrize("t", TIMES)
def test_example1_signals(t):
    task = Task(paper.EXAMPLE1_TASK)
    q_d, qd_d, qdd_d = task.reference(t)
    # l. 588: q_d^1 = sin t (Remark 6.1, l. 668: qdot_d^1 = cos t); rounding only.
    np.testing.assert_allclose([q_d[0], qd_d[0], qdd_d[0]], [np.sin(t), np.cos(t), -np.sin(t)],
                               rtol=0, atol=1e-15)
    # l. 590: the square waves, exactly (two numbers chosen by the half period).
    np.testing.assert_array_equal(task.disturbance(t), [_d1(t), _d2(t)])
    np.testing.assert_array_equal(task.lambda_d(t), [10.0])  # l. 588
    assert task.surface(t) == (0.0, 0.0) and not task.surface_moves


def test_example1_disturbance_halves_order_and_period():
    task = Task(paper.EXAMPLE1_TASK)
    # "high" first: 0.5 / 0.25 on [0, pi), then 0 / -0.25 on [pi, 2 pi), then again.
    assert list(task.disturbance(0.5)) == [0.5, 0.25]
    assert list(task.disturbance(np.pi + 0.5)) == [0.0, -0.25]
    assert list(task.disturbance(2 * np.pi + 0.5)) == [0.5, 0.25]
    assert paper.EXAMPLE1_TASK.disturbance.period == pytest.approx(2 * np.pi, rel=1e-15)


@pytest.mark.parametrize("t", TIMES[::3])
def test_example1_perturbed_surface_is_0_2_sin_3t(t):
    task = Task(paper.EXAMPLE1_PERTURBED_TASK)
    # l. 696: Delta phi(t) = 0.2 sin 3t; its rate 0.6 cos 3t.
    np.testing.assert_allclose(task.surface(t), (0.2 * np.sin(3 * t), 0.6 * np.cos(3 * t)),
                               rtol=0, atol=1e-15)
    assert task.surface_moves


def test_example1_initial_state_is_q1_qd1_zero():
    """l. 588: q1(0) = 0, qdot1(0) = 0; with (61), q2(0) = q2* = pi/2 (l. 647), qdot2(0) = 0."""
    plant = build_plant(bundled_plant("arm_circle"))
    obs = plant.reset(Task(paper.EXAMPLE1_TASK))
    np.testing.assert_array_equal(obs.q[:1], [0.0])
    np.testing.assert_array_equal(obs.qd, [0.0, 0.0])
    assert obs.q[1] == pytest.approx(np.pi / 2, abs=1e-12)
    # Recall l. 647: L = [1 0]^T, J(q2*) = [0 -2] (the nominal geometry the law uses).
    np.testing.assert_allclose(obs.J, [[0.0, -2.0]], atol=1e-12)
    np.testing.assert_allclose(obs.L, [[1.0], [0.0]], atol=1e-12)


def test_example1_partition_and_adaptation_are_the_papers():
    assert paper.EXAMPLE1_PARTITION == EXAMPLE1_PARTITION
    assert paper.EXAMPLE1_ADAPTATION == EXAMPLE1_ADAPTATION


def _table_sets(partition: PartitionSpec, side: str) -> tuple[str, FuzzyPartition]:
    (name, sets), = getattr(partition, side)
    return name, FuzzyPartition(sets.memberships)


@pytest.mark.parametrize(
    "partition, side, formula, labels, coordinate",
    [(paper.EXAMPLE1_PARTITION, "position", _mu_A1, LABELS["A1"], "q1"),
     (paper.EXAMPLE1_PARTITION, "velocity", _mu_A2, LABELS["A2"], "q1"),
     (paper.EXAMPLE2_PARTITION, "position", _mu_A3, LABELS["A3"], "phi"),
     (paper.EXAMPLE2_PARTITION, "velocity", _mu_A4, LABELS["A4"], "phi")],
    ids=["A1-l600", "A2-l616", "A3-l716", "A4-l737"])
def test_memberships_are_the_printed_formulas(partition, side, formula, labels, coordinate):
    name, sets = _table_sets(partition, side)
    assert name == coordinate
    assert [m.label for m in sets.memberships] == labels
    for x in POINTS:
        # The same elementary functions in another order: rounding only (the overflow-free
        # logistic of afc_mj.control.fuzzy differs from 1/(1 + exp) by a few ulps).
        np.testing.assert_allclose(sets.membership(x), formula(x), rtol=1e-12, atol=1e-300,
                                   err_msg=f"x = {x}")
        np.testing.assert_allclose([m(x) for m in sets.memberships], formula(x), rtol=1e-12,
                                   atol=1e-300, err_msg=f"x = {x}")


@pytest.mark.parametrize("row", EXAMPLE1_CASES, ids=_ids(EXAMPLE1_CASES))
def test_example1_cases(row):
    name, law, p, k0, k_lambda, task, _ = row
    c = paper.case(name)
    assert c.example == "example1"
    assert c.task == task
    assert c.controller == _expected_controller(law, p, k0, k_lambda, "example1")


def test_case4_and_case5_are_case2_with_another_law():
    """l. 681 / 683: Case 4 (fuzzy off) and Case 5 (Remark 3.5) use p, k0, k_lambda of Case 2."""
    case2 = paper.case("case2").controller
    assert paper.case("case4").controller == dataclasses.replace(case2, law="pd")
    assert paper.case("case5").controller == dataclasses.replace(case2, law="regressor")
    assert paper.case("case2_perturbed").controller == case2  # l. 700: "as in Case 2"


# ---- Example 2 -----------------------------------------------------------------------------

def test_example2_task_partition_adaptation_are_the_papers():
    assert paper.EXAMPLE2_TASK == EXAMPLE2_TASK
    assert paper.EXAMPLE2_PARTITION == EXAMPLE2_PARTITION
    assert paper.EXAMPLE2_ADAPTATION == EXAMPLE2_ADAPTATION


@pytest.mark.parametrize("t", TIMES)
def test_example2_signals(t):
    task = Task(paper.EXAMPLE2_TASK)
    z_d, zd_d, zdd_d = task.reference(t)
    # l. 716: theta_d = sin t, phi_d = cos t, and their derivatives. phi_d is computed as
    # sin(t + pi/2): rounding of the argument (ulp 3.6e-15 at t = 20) only.
    np.testing.assert_allclose(z_d, [np.sin(t), np.cos(t)], rtol=0, atol=1e-14)
    np.testing.assert_allclose(zd_d, [np.cos(t), -np.sin(t)], rtol=0, atol=1e-14)
    np.testing.assert_allclose(zdd_d, [-np.sin(t), -np.cos(t)], rtol=0, atol=1e-14)
    # l. 716: d = [d1, d2, d3, d4] on [x, y, theta, phi], d3 = -d2, d4 = -d1.
    np.testing.assert_array_equal(task.disturbance(t), [_d1(t), _d2(t), -_d2(t), -_d1(t)])
    assert task.lambda_d(t) is None


def test_example2_initial_state_is_zero():
    """l. 716: theta(0) = phi(0) = thetadot(0) = phidot(0) = 0."""
    plant = build_plant(bundled_plant("wheel"))
    obs = plant.reset(Task(paper.EXAMPLE2_TASK))
    free = list(plant.info.free_index)
    assert plant.info.free == ("theta", "phi")
    np.testing.assert_array_equal(obs.q[free], [0.0, 0.0])
    np.testing.assert_array_equal(obs.qd, np.zeros(4))  # qd = R zd = 0


@pytest.mark.parametrize("row", EXAMPLE2_CASES, ids=_ids(EXAMPLE2_CASES))
def test_example2_cases(row):
    name, law, p, k0, k_lambda, task, _ = row
    c = paper.case(name)
    assert c.example == "example2"
    assert c.task == task
    assert c.controller == _expected_controller(law, p, k0, k_lambda, "example2")


# ---- the table is the only source --------------------------------------------------------

@pytest.fixture(scope="module")
def plants():
    return {name: build_plant(bundled_plant(name)) for name in ("arm_circle", "wheel")}


@pytest.mark.parametrize("row", EXAMPLE1_CASES + EXAMPLE2_CASES,
                         ids=_ids(EXAMPLE1_CASES + EXAMPLE2_CASES))
def test_built_controller_has_the_papers_numbers(plants, row):
    name, law, p, k0, k_lambda, _, _ = row
    c = paper.case(name)
    ctrl = build_controller(plants[c.plant], c.task, c.controller)
    assert (ctrl.gains.p, ctrl.gains.k0) == (p, k0)
    assert ctrl.dt == 1e-3  # 1 kHz (models/*.toml; not in the paper)
    groups = [(g.name, g.gamma, g.projection) for g in ctrl.groups]
    if c.example == "example1":
        assert ctrl.force.k_lambda == k_lambda and ctrl.force.mode == "implicit"
        expected = {"fuzzy": [("ML", 10.0, SmoothProjection(200.0, 10.0)),   # l. 647
                              ("CL", 10.0, SmoothProjection(400.0, 10.0)),
                              ("GL", 10.0, SmoothProjection(200.0, 10.0))],
                    "pd": [],                                                 # l. 681
                    "regressor": [("masses", 10.0, SmoothProjection(200.0, 10.0))]}  # l. 694
    else:
        expected = {"fuzzy": [("Theta", 10.0, HardProjection(1600.0))],       # l. 766
                    "pd": [],
                    "regressor": [("inertia", 10.0, HardProjection(1600.0))]}
    assert groups == expected[law]
    if law == "fuzzy":
        # Sec. VI: 5 + 15 + 5 = 25 rules, 50 weights (l. 645, Remark 6.1); Example 2:
        # 3 + 6 = 9 rules, theta_1 ... theta_36 (l. 722, 747).
        assert (ctrl.rule_count, ctrl.theta.size) == ((25, 50) if c.example == "example1"
                                                      else (9, 36))


def test_case5_regressor_constants_are_the_nominal_ones(plants):
    """Case 5's Y11 ... Y14 (l. 687) use l1 = l2 = 1, q2* = pi/2, g = 9.8 (l. 588, 647).

    They are measured from the MJCF (afc_mj.physics.arm.two_link_constants), so this checks
    the model file against the paper too; rounding of sites and anchors only.
    """
    c = paper.case("case5")
    approx = build_controller(plants["arm_circle"], c.task, c.controller).approximator
    assert isinstance(approx, ArmRegressor)
    np.testing.assert_allclose([approx.l1, approx.l2, approx.q2s, approx.g],
                               [1.0, 1.0, np.pi / 2, 9.8], rtol=1e-12, atol=1e-12)
    wheel = paper.case("case7_regressor")
    assert isinstance(build_controller(plants["wheel"], wheel.task, wheel.controller).approximator,
                      DiagonalInertiaRegressor)


@pytest.mark.parametrize("name, formulas", [("case2", (_mu_A1, _mu_A2)),
                                            ("case7_fuzzy", (_mu_A3, _mu_A4))])
def test_figure_memberships_are_the_built_controllers(plants, name, formulas):
    """Fig. 5(a)/(b) and the Example 2 membership figures draw the controller's own sets."""
    position, velocity = controller_partitions(name)
    c = paper.case(name)
    approx = build_controller(plants[c.plant], c.task, c.controller).approximator
    (_, built_pos), = approx.position_partitions
    (_, built_vel), = approx.velocity_partitions
    assert position.memberships == built_pos.memberships
    assert velocity.memberships == built_vel.memberships
    for sets, formula in zip((position, velocity), formulas, strict=True):
        for x in POINTS:
            np.testing.assert_allclose(sets.membership(x), formula(x), rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("plant", ["arm_circle", "wheel"])
def test_bundled_paper_plants_have_no_task_or_controller(plant):
    path = bundled_plants()[plant]
    with open(path, "rb") as f:
        tables = tomllib.load(f)
    assert set(tables) == {"plant"}, sorted(tables)
    spec_file = load_file(path)
    assert spec_file.task is None and spec_file.controller is None


@pytest.mark.parametrize("plant", ["arm_circle", "wheel"])
def test_plant_runs_take_the_tables_case(plant):
    """``afc-mj run --plant arm_circle|wheel`` uses the table's Case 2 / Case 7, nothing else."""
    case = paper.case(paper.PLANT_DEFAULTS[plant])
    p, t, controllers = plant_specs(plant)
    assert p == bundled_plant(plant)
    assert t == case.task
    assert controllers == [dataclasses.replace(case.controller, law="fuzzy", name="")]


def test_no_stray_numbers_in_the_table_module():
    """The module's public numbers are the ones checked above (a new one needs a check here)."""
    public = {k: v for k, v in vars(paper).items()
              if not k.startswith("_") and isinstance(v, (int, float)) and not isinstance(v, bool)}
    assert public == {"PERIOD": pytest.approx(2 * math.pi, rel=1e-15)}
