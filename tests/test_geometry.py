"""Constraint geometry from MuJoCo (J, L, R) against hand derivations, on every bundled plant.

The hand-derived versions are the oracles: the paper's J and L of Example 1, R of Example 2,
and the analytic J, L / R derived in models/three_link_arm/README.md and
models/diff_drive/README.md. Tolerance 1e-9: the generic versions come from MuJoCo's exact
Jacobians (efc_J, mj_jac) and differ from the closed forms by rounding and by the 1e-9 kg
carriage masses only where masses enter (they do not enter J, L or R).
"""

import dataclasses

import numpy as np
import pytest

from afc_mj import paper
from afc_mj.physics.arm import ArmParameters
from afc_mj.physics.build import build_plant
from afc_mj.physics.geometry import GeometryError, holonomic_L, rolling_R
from afc_mj.physics.mjcf import bundled_plants
from afc_mj.physics.wheel import WheelParameters
from afc_mj.run.commands import bundled_plant
from afc_mj.specs import InitialState, load_task
from afc_mj.tasks import Task

TOL = 1e-9


def test_every_bundled_plant_has_a_geometry_test():
    # The module's claim "on every bundled plant": a new bundled plant needs its oracle here
    # (arm_ring, the unilateral ring of the suite, has its own: tests/test_arm_ring.py; the
    # Panda's J and L against finite differences are in tests/test_panda_wipe.py; the mobile
    # manipulator's J_h, R and L against finite differences and diff_drive's R in
    # tests/test_mobile_manipulator.py).
    assert set(bundled_plants()) == {"arm_circle", "wheel", "three_link_arm", "diff_drive", "arm_ring",
                                     "panda_wipe", "mobile_manipulator"}


def test_holonomic_L_is_the_implicit_function_derivative():
    # phi(q) = q3 - q1^2 - 2 q2 (so q3 = sigma(q1, q2)); J = [-2 q1, -2, 1] at q1 = 0.5.
    J = np.array([[-1.0, -2.0, 1.0]])
    L = holonomic_L(J, [0, 1])
    np.testing.assert_allclose(L, [[1, 0], [0, 1], [1.0, 2.0]], atol=1e-15)
    np.testing.assert_allclose(J @ L, 0.0, atol=1e-15)  # PH3


@pytest.mark.parametrize("J", [[[1.0, 0.0]], [[0.5, -0.5, 1e-12]]], ids=["zero", "tiny-1x1"])
def test_holonomic_L_rejects_a_singular_partition(J):
    # A 1 x 1 J2 of 1e-12 next to entries of 0.5 is singular for every practical purpose.
    with pytest.raises(GeometryError, match="J2 .* is singular"):
        holonomic_L(np.array(J), list(range(len(J[0]) - 1)))


def test_rolling_R_of_a_knife_edge():
    # xd = v cos phi, yd = v sin phi, written as Jc qd = 0 on q = [x, y, s, phi], free (s, phi).
    phi = 0.7
    Jc = np.array([[1.0, 0.0, -np.cos(phi), 0.0], [0.0, 1.0, -np.sin(phi), 0.0]])
    R = rolling_R(Jc, [2, 3])
    np.testing.assert_allclose(R, [[np.cos(phi), 0], [np.sin(phi), 0], [1, 0], [0, 1]], atol=1e-15)


def test_rolling_R_rejects_constrained_free_velocities():
    # xd + sd = 0 and sd = 0 on q = [x, s] force xd = 0: x cannot be a free coordinate.
    with pytest.raises(GeometryError, match="restrict the free velocities"):
        rolling_R(np.array([[1.0, 1.0], [0.0, 1.0]]), [0])
    # sd unconstrained by the rows: the dependent velocity is not determined.
    with pytest.raises(GeometryError, match="do not determine the dependent velocities"):
        rolling_R(np.array([[1.0, 0.0]]), [0])


def test_arm_J_and_L_equal_the_paper(rng):
    """Example 1: J = [0, -2 l1 l2 sin q2] (61) in the paper's units, L = [1, 0]^T."""
    plant = build_plant(bundled_plant("arm_circle"))
    params = ArmParameters()
    for _ in range(20):
        q1, qd1 = rng.uniform(-np.pi, np.pi), rng.uniform(-2, 2)
        spec = dataclasses.replace(paper.EXAMPLE1_TASK, initial=InitialState(q=(q1,), qd=(qd1,)))
        obs = plant.reset(Task(spec))
        q = np.array([q1, params.q2_star])
        np.testing.assert_allclose(plant.q, q, rtol=0, atol=TOL)
        np.testing.assert_allclose(plant.jacobian(), params.jacobian(q), rtol=0, atol=TOL)
        np.testing.assert_allclose(plant.L(), [[1.0], [0.0]], rtol=0, atol=TOL)
        # and as used by the controller (geometry = "nominal"): the paper's constant J(q2*)
        np.testing.assert_allclose(obs.J, [[0.0, -2.0]], rtol=0, atol=TOL)
        np.testing.assert_allclose(obs.L, [[1.0], [0.0]], rtol=0, atol=TOL)


def test_arm_nominal_geometry_is_frozen_at_the_initial_state():
    """geometry = "nominal": every observation carries J, L of the initial state, even when
    the state leaves q2* (here on the perturbed surface, where q2 moves by ~0.1 rad)."""
    plant = build_plant(bundled_plant("arm_circle"))
    params = ArmParameters()
    obs = plant.reset(Task(paper.EXAMPLE1_PERTURBED_TASK))
    J0 = params.jacobian(plant.q)
    np.testing.assert_allclose(obs.J, J0, rtol=0, atol=TOL)
    for _ in range(500):  # a quarter period of 0.2 sin 3t: q2 leaves pi/2
        obs = plant.step(np.zeros(2), np.zeros(2))
        np.testing.assert_array_equal(obs.J, J0)
        np.testing.assert_array_equal(obs.L, [[1.0], [0.0]])
    assert abs(plant.q[1] - params.q2_star) > 0.05  # the measured J did change (not vacuous)
    assert abs(params.jacobian(plant.q)[0, 1] - J0[0, 1]) > 1e-3


def test_wheel_R_equals_the_paper(rng):
    """Example 2: R(q) = [[cos phi, 0], [sin phi, 0], [1, 0], [0, 1]]."""
    plant = build_plant(bundled_plant("wheel"))
    plant.reset(Task(paper.EXAMPLE2_TASK))
    for _ in range(20):
        plant.step(rng.uniform(-3, 3, 2), np.zeros(4))  # roll and turn to new states
        for _ in range(50):
            plant.step(np.zeros(2), np.zeros(4))
        R = plant.R()
        np.testing.assert_allclose(R, WheelParameters.R(plant.q), rtol=0, atol=TOL)
        # R spans the velocities: the measured qd is R zd up to the slip (< 1e-2 m/s here)
        np.testing.assert_allclose(plant.qd, R @ plant.qd[2:], atol=1e-2)


def diff_drive_R(psi: float, r: float = 0.1, b: float = 0.2) -> np.ndarray:
    """Analytic R(q) of models/diff_drive (README there): rows x, y, psi, theta_l, theta_r."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[r / 2 * c, r / 2 * c], [r / 2 * s, r / 2 * s],
                     [-r / (2 * b), r / (2 * b)], [1.0, 0.0], [0.0, 1.0]])


def test_diff_drive_R_equals_the_analytic_R(rng):
    plant = build_plant(bundled_plant("diff_drive"))
    plant.reset(Task(load_task(bundled_plants()["diff_drive"])))
    for _ in range(20):
        tau = rng.uniform(-0.05, 0.05, 2) + np.array([-0.05, 0.05])  # drive and turn left
        for _ in range(50):
            plant.step(tau, np.zeros(5))
        psi = plant.q[2]
        np.testing.assert_allclose(plant.R(), diff_drive_R(psi), rtol=0, atol=TOL)
    assert abs(plant.q[2]) > 0.05  # the states visited really turned


def three_link_J(q, l=(1.0, 0.8, 0.6), c=(0.4, 0.4)) -> np.ndarray:
    """Analytic J = dl/dq of models/three_link_arm (README there): J_k = (c - o_k) x u."""
    a = np.cumsum(q)
    e = np.stack([np.cos(a), np.sin(a)], axis=1)
    o = [np.zeros(2), l[0] * e[0], l[0] * e[0] + l[1] * e[1]]
    p = o[2] + l[2] * e[2]
    u = (p - np.asarray(c)) / np.linalg.norm(p - np.asarray(c))
    cross = [(c[0] - ok[0]) * u[1] - (c[1] - ok[1]) * u[0] for ok in o]
    return np.array([cross])


def test_three_link_J_and_L_equal_the_analytic_forms(rng):
    plant = build_plant(bundled_plant("three_link_arm"))
    plant.reset(Task(load_task(bundled_plants()["three_link_arm"])))
    for _ in range(20):
        for _ in range(int(rng.integers(1, 6))):
            obs = plant.step(rng.uniform(-5, 5, 3), np.zeros(3))
        # geometry = "measured": jacobian() and L() are those of the current state, and the
        # observation given to the controller carries them
        J = three_link_J(plant.q)
        np.testing.assert_allclose(plant.jacobian(), J, rtol=0, atol=TOL)
        np.testing.assert_allclose(obs.J, J, rtol=0, atol=TOL)
        np.testing.assert_array_equal(obs.q, plant.q)
        L_expected = np.vstack([np.eye(2), -J[:, :2] / J[0, 2]])
        np.testing.assert_allclose(plant.L(), L_expected, rtol=0, atol=TOL)
        np.testing.assert_allclose(J @ plant.L(), 0.0, atol=TOL)  # PH3
    # The circle's centre is off the base, so J1 is not identically zero (unlike Example 1).
    assert abs(three_link_J(plant.q)[0, 0]) > 0.05


def test_wheel_slip_reading_is_the_papers_rolling_residual(case_run):
    """The generic slip (contact-point Jacobian times qd) is xd - thetad cos phi, yd - thetad sin phi."""
    rec = case_run("case7_fuzzy", 1.0)
    q, qd = rec["q"], rec["qd"]
    expected = np.array([WheelParameters().slip(a, b) for a, b in zip(q, qd, strict=True)])
    np.testing.assert_allclose(rec["slip"], expected, rtol=0, atol=TOL)
    assert np.abs(expected).max() > 1e-5  # not vacuous: the residual is nonzero (one-step lag)
