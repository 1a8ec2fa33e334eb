"""The MuJoCo arm of Example 1 (models/arm_circle.xml) against the paper's closed forms.

The oracle is :class:`afc_mj.physics.arm.ArmParameters`: ``M(q)``, ``C(q, qd)``, ``G(q)`` of
(60), the constraint (61)/(37) with ``J = dphi/dq`` and the multiplier solved from the
reduced model (9). The plant is the generic :class:`afc_mj.physics.holonomic.HolonomicPlant`
of ``models/arm_circle.toml`` (``units = "length_squared"``: ``phi = l^2 - r^2``, lambda in
the paper's units), driven through ``reset(Task(...))`` and ``step(tau, d)``.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from afc_mj import paper
from afc_mj.physics.arm import ArmParameters
from afc_mj.physics.build import build_plant
from afc_mj.physics.mjcf import load_model, model_path
from afc_mj.run.commands import bundled_plant
from afc_mj.specs import InitialState, SpecError, SurfaceSpec, load_plant
from afc_mj.tasks import Task

PARAMS = ArmParameters()
Q2_STAR = np.pi / 2  # the elbow angle on the circle r = sqrt(2) with l1 = l2 = 1

# The model's point masses carry a 1e-9 kg m^2 rotational inertia each (MuJoCo needs it > 0);
# M11 picks up both (2e-9), M12 and M22 one each. 1e-8 is 5x that and far below any modelling
# error (a wrong mass or length changes M by O(1)).
MASS_MATRIX_ATOL = 1e-8


@pytest.fixture(scope="module")
def spec():
    return bundled_plant("arm_circle")


@pytest.fixture
def plant(spec):
    return build_plant(spec)


def _task(q1: float = 0.0, qd1: float = 0.0, base=paper.EXAMPLE1_TASK) -> Task:
    """Example 1's task started at the free state ``(q1, qd1)``; the plant completes q2, qd2."""
    return Task(dataclasses.replace(base, initial=InitialState(q=(q1,), qd=(qd1,))))


def _tendon(plant) -> int:
    return int(plant.model.eq_obj1id[plant.eq_ids[0]])


def _length(plant) -> float:
    """``l(q)`` (m) of MuJoCo's tendon: after a step, that of the state at the step's start."""
    return float(plant.data.ten_length[_tendon(plant)])


def _random_states(rng: np.random.Generator, count: int):
    q = rng.uniform(-np.pi, np.pi, size=(count, 2))
    qd = rng.uniform(-5.0, 5.0, size=(count, 2))
    return q, qd


class TestDynamicsMatchEq60:
    """Unconstrained terms of (60): the constraint does not enter ``M`` or ``qfrc_bias``."""

    def test_mass_matrix(self, plant, rng):
        model, data = plant.model, plant.data
        M = np.zeros((model.nv, model.nv))
        for q, qd in zip(*_random_states(rng, 100), strict=True):
            data.qpos[plant.qadr] = q
            data.qvel[plant.vadr] = qd
            mujoco.mj_forward(model, data)
            mujoco.mj_fullM(model, data, M)
            np.testing.assert_allclose(M, PARAMS.mass_matrix(q), rtol=0, atol=MASS_MATRIX_ATOL,
                                       err_msg=f"q = {q}")

    def test_bias_is_coriolis_plus_gravity(self, plant, rng):
        model, data = plant.model, plant.data
        for q, qd in zip(*_random_states(rng, 100), strict=True):
            data.qpos[plant.qadr] = q
            data.qvel[plant.vadr] = qd
            mujoco.mj_forward(model, data)
            expected = PARAMS.coriolis(q, qd) @ qd + PARAMS.gravity(q)
            # Planar rotation about z: the 1e-9 point-mass inertia gives no gyroscopic term, so
            # only rounding of O(100) N m products remains; 1e-9 N m is ~1e5 ulps of that.
            np.testing.assert_allclose(data.qfrc_bias[plant.vadr], expected, rtol=0, atol=1e-9,
                                       err_msg=f"q = {q}, qd = {qd}")

    def test_gravity_acts_in_the_arm_plane(self, plant):
        # At rest the bias is gravity alone: q1 = 0 (link 1 horizontal, |G1| maximal),
        # q1 = pi/2 with q2 = 0 (arm vertical, G = 0) and a generic pose.
        data = plant.data
        for q in ([0.0, 0.0], [np.pi / 2, 0.0], [0.3, -1.1]):
            data.qpos[plant.qadr] = q
            data.qvel[:] = 0.0
            mujoco.mj_forward(plant.model, data)
            # Rounding only (see test_bias_is_coriolis_plus_gravity).
            np.testing.assert_allclose(data.qfrc_bias, PARAMS.gravity(np.array(q)), atol=1e-9)

    def test_input_matrix_is_identity(self, plant):
        # One unit-gear motor per joint: B = I, so tau is the joint torque of (60) unchanged.
        np.testing.assert_array_equal(plant.B, np.eye(2))


def _on_circle_samples(count: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (rng.uniform(-2.5, 2.5), rng.uniform(-3.0, 3.0),
               rng.uniform(-30.0, 30.0, size=2), rng.uniform(-1.0, 1.0, size=2))


# The discrete integrator makes the equality (near) rigid (efc_R ~ 1e-15 for this model), so
# MuJoCo's multiplier is the rigid one of (9) up to the 1e-9 kg m^2 point-mass inertia, a
# ~4e-10 relative change of M11 (measured max |error| ~1.3e-9 for |lambda| up to ~40).
# 1e-6 (relative and absolute, paper units) is >100x that yet catches any timing error (force
# of another state or torque), unit slip (N vs paper units, factor 2 l) or sign error.
MULTIPLIER_TOL = 1e-6


@pytest.fixture(scope="module")
def samples(spec):
    """One MuJoCo step from random on-circle states (q2 = q2*, qd2 = 0) with random tau, d."""
    plant = build_plant(spec)
    rows = []
    for q1, qd1, tau, d in _on_circle_samples(60, seed=7):
        plant.reset(_task(q1, qd1))
        q0, qd0 = plant.q.copy(), plant.qd.copy()
        obs = plant.step(tau, d)
        rows.append(dict(q1=q1, qd1=qd1, tau=tau, d=d, q0=q0, qd0=qd0, lam=plant.multiplier.copy(),
                         obs_lam=obs.lam.copy(), newton=float(plant.readings()["lambda_newton"][0]),
                         length=_length(plant),
                         qfrc_constraint=plant.data.qfrc_constraint[plant.vadr].copy()))
    return rows


class TestMeasuredMultiplier:
    """``plant.multiplier`` is the paper's lambda of (9), with ``J = dphi/dq`` of (61)."""

    def test_reset_completes_the_state_on_the_circle(self, samples):
        # The task gives q1, qd1 only; the plant puts q2 on the circle with J qd = 0.
        for s in samples:
            np.testing.assert_allclose(s["q0"], [s["q1"], Q2_STAR], rtol=0, atol=1e-12)
            np.testing.assert_allclose(s["qd0"], [s["qd1"], 0.0], rtol=0, atol=1e-12)

    def test_equals_reduced_model_multiplier(self, samples):
        for s in samples:
            expected = PARAMS.reduced_multiplier(s["q1"], s["qd1"], s["tau"], s["d"])
            np.testing.assert_allclose(s["lam"], [expected], rtol=MULTIPLIER_TOL,
                                       atol=MULTIPLIER_TOL, err_msg=str(s))
            # The observation returned by step carries the same lambda (of that period).
            np.testing.assert_array_equal(s["obs_lam"], s["lam"])

    def test_multiplier_depends_on_torque(self, samples):
        # Guard against a vacuous comparison: the torques really move the multiplier.
        lam = np.array([s["lam"][0] for s in samples])
        assert np.ptp(lam) > 10.0

    def test_no_measurement_before_the_first_step(self, plant):
        # Documented: before the first physics step after reset() there is no measurement.
        obs = plant.reset(_task(0.4, -1.2))
        assert plant.multiplier.shape == (1,)
        assert np.isnan(plant.multiplier).all()
        assert np.isnan(obs.lam).all() and obs.lam.shape == (1,)
        assert plant.readings() == {}
        plant.step(np.zeros(2), np.zeros(2))
        expected = PARAMS.reduced_multiplier(0.4, -1.2, np.zeros(2), np.zeros(2))
        np.testing.assert_allclose(plant.multiplier, [expected], rtol=MULTIPLIER_TOL,
                                   atol=MULTIPLIER_TOL)

    def test_measurements_belong_to_their_own_step(self, plant):
        # lambda and the readings returned after step k describe step k (the state at its
        # start and the force over it): taking another step must not change them.
        # KNOWN BUG (working tree, not in HEAD 04531be): HolonomicPlant._measure now stores
        # readings()["lambda_newton"] as a view of MuJoCo's efc_force (rows as a slice, no
        # copy), so the dict returned after step k shows step k+1's force after the next
        # step. obs.lam (force / s, a new array) is not affected; recordings copy the readings
        # at once and are not affected either. This test fails until _measure copies again.
        plant.reset(Task(paper.EXAMPLE1_TASK))
        obs1 = plant.step(np.zeros(2), np.zeros(2))
        r1 = plant.readings()
        held = {"lam": obs1.lam.copy(), **{k: np.array(v, copy=True) for k, v in r1.items()}}
        plant.step(np.array([30.0, 5.0]), np.array([1.0, -1.0]))  # a different force
        assert plant.multiplier[0] != pytest.approx(held["lam"][0], abs=1.0)  # not vacuous
        np.testing.assert_array_equal(obs1.lam, held["lam"])
        for k, v in r1.items():
            np.testing.assert_array_equal(v, held[k], err_msg=f"readings()[{k!r}] changed")

    def test_newton_conversion(self, samples):
        # On the circle l = sqrt(2), so f = 2 l lambda = 2 sqrt(2) lambda; the only error is
        # rounding of l (l^2 = 2 + 2 cos(pi/2) = 2 + 1e-16), hence rtol 1e-12.
        for s in samples:
            np.testing.assert_allclose(s["length"], np.sqrt(2.0), rtol=1e-12)
            np.testing.assert_allclose(s["newton"], 2 * np.sqrt(2.0) * s["lam"][0], rtol=1e-12)

    def test_sign_convention_qfrc_constraint_is_JT_lambda(self, samples):
        J = PARAMS.jacobian(np.array([0.0, Q2_STAR]))
        np.testing.assert_allclose(J, [[0.0, -2.0]], atol=1e-15)  # J(q2*) = [0, -2] of Sec. VI
        for s in samples:
            # Both sides are the same efc_force times Jacobians that agree to rounding
            # (dl/dq2 = -1/sqrt(2)); 1e-9 N m on forces of O(100) N m.
            np.testing.assert_allclose(s["qfrc_constraint"], J.T @ s["lam"], rtol=0, atol=1e-9)


class TestConstraintHolds:
    def test_fixed_circle(self, plant):
        rng = np.random.default_rng(3)
        plant.reset(Task(paper.EXAMPLE1_TASK))
        worst = 0.0
        for _ in range(400):
            plant.step(rng.uniform(-20.0, 20.0, size=2), rng.uniform(-1.0, 1.0, size=2))
            # The violation reading is of the state at the start of the last step.
            worst = max(worst, abs(float(plant.readings()["violation"][0])))
            # The paper's residual (61) of the end-of-step state (the one the discrete
            # integrator enforces), from qpos with the closed form.
            assert abs(PARAMS.phi(plant.q)) < 2 * np.sqrt(2) * 1e-6  # |phi| ~ 2 r |l - r|
        assert plant.fault() is None
        assert worst < 1e-6  # the requirement stated in models/arm_circle.xml (metres)
        # Guard against a vacuous pass: the arm really moved along the circle.
        assert abs(plant.q[0]) > 0.05 or abs(plant.qd[0]) > 0.5

    def test_moving_surface(self, spec):
        a, w = 0.2, 3.0  # m^2, rad/s: Example 1's perturbation dphi = 0.2 sin 3t

        def dphi(t):
            return a * np.sin(w * t)

        plant = build_plant(spec)
        plant.reset(Task(dataclasses.replace(paper.EXAMPLE1_TASK, surface=SurfaceSpec(a, w))))
        rng = np.random.default_rng(4)
        lengths, errors = [], []
        for _ in range(2200):  # > one period 2 pi / 3 s of the perturbation
            q0 = plant.q.copy()
            plant.step(rng.uniform(-20.0, 20.0, size=2), np.zeros(2))
            t = plant.time - plant.control_dt  # time of the state ten_length refers to
            r = plant.readings()
            lengths.append(_length(plant))
            errors.append(lengths[-1] - np.sqrt(2.0 + dphi(t)))
            # Same quantity; r^2 = sqrt(2)**2 rounds to 2 + 4e-16, hence 1e-12 m.
            np.testing.assert_allclose(r["violation"], [errors[-1]], rtol=0, atol=1e-12)
            # The phi reading is the paper's (37) phi(q) = l^2 - r^2 - dphi(t) of that state
            # (rounding of O(1) m^2 terms only).
            np.testing.assert_allclose(r["phi"], [PARAMS.phi(q0, dphi(t))], rtol=0, atol=1e-12)
        assert plant.fault() is None
        # The end effector follows sqrt(2 + 0.2 sin 3t) to 1e-4 m (the moving-surface
        # requirement; measured ~4e-6 m, the discrete integrator's lag of a 1e-5 s timeconst).
        assert np.max(np.abs(errors)) < 1e-4
        # ... and the target really moves: sqrt(2.2) - sqrt(1.8) = 0.142 m over a period.
        assert np.ptp(lengths) > 0.05

    def test_phi_reading_matches_closed_form(self, plant):
        # Put the arm off the circle on purpose (reset() would complete it onto the circle),
        # then take one step: the readings are of that start-of-step state.
        plant.reset(Task(paper.EXAMPLE1_TASK))
        plant.data.qpos[plant.qadr] = [0.2, 1.4]
        mujoco.mj_forward(plant.model, plant.data)
        q0 = plant.q.copy()
        plant.step(np.zeros(2), np.zeros(2))
        r = plant.readings()
        # l^2 - r^2 from MuJoCo's tendon vs (61) from q; rounding only.
        np.testing.assert_allclose(r["phi"], [PARAMS.phi(q0)], rtol=0, atol=1e-12)
        assert abs(PARAMS.phi(q0)) > 0.1
        # violation = l - r in metres for the same state.
        l0 = np.sqrt(PARAMS.l1**2 + PARAMS.l2**2 + 2 * PARAMS.l1 * PARAMS.l2 * np.cos(q0[1]))
        np.testing.assert_allclose(r["violation"], [l0 - PARAMS.r], rtol=0, atol=1e-12)


class TestInitialStateOnMovingManifold:
    """Example 1 perturbed (dphi = 0.2 sin 3t): the initial state lies on the moving manifold.

    ``phi(q(0)) = dphi(0) = 0`` and ``J(q(0)) qd(0) = d(dphi)/dt(0) = a w = 0.6 m^2/s``; with
    ``J = [0, -2 l1 l2 sin q2]`` and ``qd1(0) = 0`` that is ``qd2(0) = -a w / (2 l1 l2 sin q2)
    = -0.3 rad/s``.
    """

    # The plant solves the 1 x 1 velocity equation exactly (MuJoCo's dl/dq2 = -1/sqrt(2) and
    # the target rate 0.6 / (2 sqrt(2)) m/s); 1e-12 is rounding with a wide margin, 1e6x below
    # the 0.6 m^2/s being checked.
    TOL = 1e-12

    @staticmethod
    def _manifold_residuals(q, qd, t, a=0.2, w=3.0):
        """``(phi(q) - dphi(t), J(q) qd - dphi'(t))`` from the paper's closed forms."""
        return (PARAMS.phi(q, a * np.sin(w * t)),
                float((PARAMS.jacobian(q) @ qd)[0] - a * w * np.cos(w * t)))

    @pytest.fixture(params=[None, (0.7, -1.5)], ids=["paper", "q1=0.7,qd1=-1.5"])
    def started(self, plant, request):
        """The plant reset on the perturbed task: the paper's start (q1 = qd1 = 0), and another
        free state (J1 = 0 on this arm, so qd2(0) = -0.3 rad/s for any q1, qd1)."""
        task = paper.EXAMPLE1_PERTURBED_TASK
        if request.param is not None:
            q1, qd1 = request.param
            task = dataclasses.replace(task, initial=InitialState(q=(q1,), qd=(qd1,)))
        obs = plant.reset(Task(task))
        return plant, obs, task.initial

    def test_task_surface_at_zero(self):
        assert paper.EXAMPLE1_PERTURBED_TASK.surface == SurfaceSpec(amplitude=0.2, omega=3.0)
        dphi, rate = Task(paper.EXAMPLE1_PERTURBED_TASK).surface(0.0)
        assert dphi == 0.0
        assert rate == pytest.approx(0.6, rel=1e-15)

    def test_state_satisfies_phi_and_jqd(self, started):
        plant, obs, _ = started
        q, qd = plant.q, plant.qd
        res_phi, res_jqd = self._manifold_residuals(q, qd, 0.0)
        assert abs(res_phi) < self.TOL, res_phi
        assert abs(res_jqd) < self.TOL, res_jqd
        # J(q(0)) qd(0) itself, in m^2/s, against the surface's rate 0.6.
        assert float((PARAMS.jacobian(q) @ qd)[0]) == pytest.approx(0.6, abs=self.TOL)
        # The observation carries the same state.
        np.testing.assert_array_equal(obs.q, q)
        np.testing.assert_array_equal(obs.qd, qd)

    def test_closed_form_velocity_and_its_sign(self, started):
        plant, _, initial = started
        q, qd = plant.q, plant.qd
        # dphi(0) = 0: q2 on the nominal circle; the free coordinates are the task's.
        np.testing.assert_allclose(q, [initial.q[0], Q2_STAR], rtol=0, atol=self.TOL)
        assert qd[0] == initial.qd[0]
        a, w = 0.2, 3.0
        expected = -a * w / (2 * PARAMS.l1 * PARAMS.l2 * np.sin(q[1]))
        assert expected == pytest.approx(-0.3, rel=1e-15)
        assert qd[1] == pytest.approx(expected, abs=self.TOL)
        # The sign explicitly: the surface grows at t = 0 (dphi' = +0.6) and l^2 = 2 + 2 cos q2
        # grows only as q2 falls (the arm straightens), so qd2 must be negative.
        assert qd[1] < 0.0
        assert np.sign(qd[1]) == np.sign(expected) == -1.0
        # A flipped sign (qd2 = +0.3) is off the velocity manifold by 1.2 m^2/s.
        flipped = np.array([qd[0], -qd[1]])
        _, res_flipped = self._manifold_residuals(q, flipped, 0.0)
        assert abs(res_flipped) > 1.0
        # The rest state qd = 0 (what the fixed circle would give) is off by 0.6 m^2/s.
        _, res_rest = self._manifold_residuals(q, np.zeros(2), 0.0)
        assert abs(res_rest) == pytest.approx(0.6, rel=1e-12)

    def test_mujoco_sees_the_same_rate(self, started):
        # MuJoCo's own constraint velocity of the initial state, converted to the paper's
        # units (jqd = 2 l efc_vel), read after the first step (of the state at its start).
        plant, _, _ = started
        plant.step(np.zeros(2), np.zeros(2))
        r = plant.readings()
        np.testing.assert_allclose(r["jqd"], [0.6], rtol=0, atol=self.TOL)
        np.testing.assert_allclose(r["phi"], [0.0], rtol=0, atol=self.TOL)


def _paper_disturbance_example1(t: float) -> tuple[float, float]:
    """Example 1's d(t) as printed in the paper, written out independently of afc_mj.paper:
    d1 = 0.5, d2 = 0.25 for 0 <= t < pi; d1 = 0, d2 = -0.25 for pi <= t < 2 pi; period 2 pi."""
    half = math.floor(t / math.pi)  # 0, 1, 2, ...: index of the half-period containing t
    return (0.5, 0.25) if half % 2 == 0 else (0.0, -0.25)


class TestDisturbance:
    """The square-wave disturbance of Example 1: its halves, signs and switching times."""

    EPS = 1e-9  # s: "just before / just after" the switches

    @pytest.mark.parametrize(
        "t, expected",
        [(0.0, (0.5, 0.25)), (1e-9, (0.5, 0.25)), (1.0, (0.5, 0.25)), (math.pi - 1e-9, (0.5, 0.25)),
         (math.pi, (0.0, -0.25)), (math.pi + 1e-9, (0.0, -0.25)), (4.5, (0.0, -0.25)),
         (2 * math.pi - 1e-9, (0.0, -0.25)), (2 * math.pi, (0.5, 0.25)),
         (2 * math.pi + 1e-9, (0.5, 0.25)), (3 * math.pi - 1e-9, (0.5, 0.25)),
         (3 * math.pi + 1e-9, (0.0, -0.25)), (17.0, (0.0, -0.25)), (19.9, (0.5, 0.25))],
    )
    def test_halves_and_signs(self, t, expected):
        d = Task(paper.EXAMPLE1_TASK).disturbance(t)
        assert d.shape == (2,)
        np.testing.assert_array_equal(d, expected)

    def test_every_control_step_matches_the_paper(self):
        # The run loop samples d at t_k = k dt (dt = 1 ms) over the 20 s of the paper.
        task = Task(paper.EXAMPLE1_TASK)
        dt = 1e-3
        for k in range(20001):
            t = k * dt
            np.testing.assert_array_equal(task.disturbance(t), _paper_disturbance_example1(t),
                                          err_msg=f"t = {t}")
        # The first low sample is the first control step at or after pi: k = 3142.
        assert task.disturbance(3.141)[1] == 0.25 and task.disturbance(3.142)[1] == -0.25

    def test_returned_array_is_a_copy(self):
        task = Task(paper.EXAMPLE1_TASK)
        d = task.disturbance(0.0)
        d[:] = 99.0
        np.testing.assert_array_equal(task.disturbance(0.0), (0.5, 0.25))


class TestModelStructure:
    @pytest.mark.parametrize(
        "obj, name",
        [
            (mujoco.mjtObj.mjOBJ_JOINT, "q1"),
            (mujoco.mjtObj.mjOBJ_JOINT, "q2"),
            (mujoco.mjtObj.mjOBJ_ACTUATOR, "tau1"),
            (mujoco.mjtObj.mjOBJ_ACTUATOR, "tau2"),
            (mujoco.mjtObj.mjOBJ_BODY, "link1"),
            (mujoco.mjtObj.mjOBJ_BODY, "link2"),
            (mujoco.mjtObj.mjOBJ_SITE, "base"),
            (mujoco.mjtObj.mjOBJ_SITE, "end_effector"),
            (mujoco.mjtObj.mjOBJ_TENDON, "radius"),
            (mujoco.mjtObj.mjOBJ_EQUALITY, "circle"),
            (mujoco.mjtObj.mjOBJ_KEY, "initial"),
        ],
        ids=lambda v: v if isinstance(v, str) else v.name.removeprefix("mjOBJ_").lower(),
    )
    def test_named_element_resolves(self, obj, name):
        model = load_model(model_path("arm_circle.xml"))
        assert mujoco.mj_name2id(model, obj, name) >= 0

    def test_spec_names_the_papers_coordinates(self, plant):
        m = plant.model
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in plant.joint_ids]
        assert names == ["q1", "q2"] and plant.n == 2
        np.testing.assert_array_equal(plant.free, [0])  # q^1 = q1, q2 = sigma(q1)
        assert plant.n_rows == 1
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_KEY, plant.keyframe) == "initial"

    def test_actuators_drive_their_joints_with_unit_gear(self, plant):
        m = plant.model
        for act, joint in zip(plant.actuator_ids, plant.joint_ids, strict=True):
            assert m.actuator_trntype[act] == mujoco.mjtTrn.mjTRN_JOINT
            assert m.actuator_trnid[act, 0] == joint
            assert m.actuator_gear[act, 0] == 1.0

    def test_equality_is_the_radius_tendon(self, plant):
        m = plant.model
        (eq,) = plant.eq_ids
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_EQUALITY, eq) == "circle"
        assert m.eq_type[eq] == mujoco.mjtEq.mjEQ_TENDON
        assert m.eq_obj1id[eq] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "radius")

    def test_keyframe_is_on_the_circle_at_rest(self, plant):
        plant.reset(Task(paper.EXAMPLE1_TASK))
        # Example 1 starts exactly at the keyframe (q1 = 0 from the task, q2 = pi/2).
        np.testing.assert_array_equal(plant.q, [0.0, Q2_STAR])
        np.testing.assert_allclose(plant.q, [0.0, PARAMS.q2_star], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(plant.qd, [0.0, 0.0])
        # On the circle up to rounding: MuJoCo's tendon vs the target r, and (61) from q.
        assert abs(_length(plant) - plant.target(0.0)) < 1e-12
        assert plant.target(0.0) == pytest.approx(np.sqrt(2.0), abs=1e-15)
        assert abs(PARAMS.phi(plant.q)) < 1e-12

    def test_control_period_integer_multiple(self, spec):
        plant = build_plant(dataclasses.replace(spec, control_dt=0.003))
        assert plant.substeps == 3
        assert plant.control_dt == pytest.approx(0.003, abs=1e-15)
        plant.reset(Task(paper.EXAMPLE1_TASK))
        obs = plant.step(np.zeros(2), np.zeros(2))
        # Three 1 ms MuJoCo steps; times agree to rounding of three additions.
        np.testing.assert_allclose([plant.data.time, plant.time, obs.t], [0.003] * 3, atol=1e-15)

    @pytest.mark.parametrize("surface", [SurfaceSpec(), SurfaceSpec(0.2, 3.0)], ids=["fixed", "moving"])
    def test_control_period_only_holds_the_inputs(self, spec, surface):
        # A 3 ms control period is three 1 ms MuJoCo steps with tau and d held: one step of
        # the 3 ms plant equals three steps of the 1 ms plant with the same inputs, also on
        # the moving surface (its target is moved before every MuJoCo step, not every period).
        task = Task(dataclasses.replace(paper.EXAMPLE1_TASK, surface=surface))
        slow, fast = build_plant(dataclasses.replace(spec, control_dt=0.003)), build_plant(spec)
        slow.reset(task)
        fast.reset(task)
        rng = np.random.default_rng(5)
        for _ in range(100):
            tau, d = rng.uniform(-20, 20, 2), rng.uniform(-1, 1, 2)
            slow.step(tau, d)
            for _ in range(3):
                fast.step(tau, d)
            # The same floating-point operations in the same order (measured: bitwise equal);
            # the tolerances only allow for rounding.
            np.testing.assert_allclose(slow.q, fast.q, rtol=0, atol=1e-12)
            np.testing.assert_allclose(slow.qd, fast.qd, rtol=0, atol=1e-9)
        assert slow.time == pytest.approx(fast.time, abs=1e-12)
        assert abs(slow.q[0]) > 0.1  # the arm moved (measured q1 = -0.27 rad after 0.3 s)

    @pytest.mark.parametrize("control_dt", [0.0015, 0.0004], ids=["1.5_steps", "0.4_steps"])
    def test_control_period_not_a_multiple(self, spec, control_dt):
        with pytest.raises(SpecError, match=rf"plant\.control_dt: .*{control_dt} s.*0\.001 s") as err:
            build_plant(dataclasses.replace(spec, control_dt=control_dt))
        assert str(err.value).startswith(f"{spec.source}: ")  # the file named first

    @pytest.mark.parametrize("control_dt", [0.0, -0.001, float("inf")], ids=["zero", "negative", "inf"])
    def test_control_period_not_positive(self, spec, control_dt):
        with pytest.raises(SpecError, match=r"plant\.control_dt: must be a positive number"):
            dataclasses.replace(spec, control_dt=control_dt)

    @pytest.mark.parametrize(
        "field, value, message",
        [("joints", ("q1", "elbow"), r"plant\.joints: arm_circle\.xml has no joint named 'elbow'"),
         ("actuators", ("tau1", "motor3"),
          r"plant\.actuators: arm_circle\.xml has no actuator named 'motor3'"),
         ("keyframe", "home", r"plant\.keyframe: arm_circle\.xml has no keyframe named 'home'")],
        ids=["unknown_joint", "unknown_actuator", "unknown_keyframe"],
    )
    def test_unknown_names_raise_spec_error(self, spec, field, value, message):
        with pytest.raises(SpecError, match=message):
            build_plant(dataclasses.replace(spec, **{field: value}))

    def test_unknown_equality_raises_spec_error(self, spec):
        bad = dataclasses.replace(spec, constraint=dataclasses.replace(spec.constraint,
                                                                       equalities=("sphere",)))
        with pytest.raises(SpecError, match=r"plant\.constraint\.equalities: arm_circle\.xml has "
                                            r"no equality named 'sphere'"):
            build_plant(bad)

    def test_unknown_joint_in_a_toml_file_names_file_and_field(self, tmp_path):
        text = model_path("arm_circle.toml").read_text()
        assert 'joints = ["q1", "q2"]' in text
        text = text.replace('joints = ["q1", "q2"]', 'joints = ["q1", "elbow"]')
        text = text.replace('mjcf = "arm_circle.xml"', f'mjcf = "{model_path("arm_circle.xml")}"')
        path = tmp_path / "arm_elbow.toml"
        path.write_text(text)
        with pytest.raises(SpecError) as err:
            build_plant(load_plant(path))
        assert str(err.value) == (f"{path}: plant.joints: arm_circle.xml has no joint named "
                                  "'elbow'")
