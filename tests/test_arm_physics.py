"""The MuJoCo arm of Example 1 (models/arm_circle.xml) against the paper's closed forms.

The oracle is :class:`afc_mj.arm.ArmParameters`: ``M(q)``, ``C(q, qd)``, ``G(q)`` of (60), the
constraint (61) with ``J = dphi/dq`` and the multiplier solved from the reduced model (9).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from afc_mj.arm import ArmCirclePlant, ArmParameters
from afc_mj.plant import MjPlant, load_model, model_path

PARAMS = ArmParameters()
Q2_STAR = np.pi / 2  # the elbow angle on the circle r = sqrt(2) with l1 = l2 = 1

# The model's point masses carry a 1e-9 kg m^2 rotational inertia each (MuJoCo needs it > 0);
# M11 picks up both (2e-9), M12 and M22 one each. 1e-8 is 5x that and far below any modelling
# error (a wrong mass or length changes M by O(1)).
MASS_MATRIX_ATOL = 1e-8


@pytest.fixture
def plant() -> ArmCirclePlant:
    return ArmCirclePlant()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240607)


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
def samples():
    """One MuJoCo step from random on-circle states (q2 = q2*, qd2 = 0) with random tau, d."""
    plant = ArmCirclePlant()
    rows = []
    for q1, qd1, tau, d in _on_circle_samples(60, seed=7):
        plant.reset(q=np.array([q1, Q2_STAR]), qd=np.array([qd1, 0.0]))
        plant.step(tau, d)
        rows.append(dict(q1=q1, qd1=qd1, tau=tau, d=d, lam=plant.multiplier.copy(),
                         newton=plant.force_newton, length=plant.length,
                         qfrc_constraint=plant.data.qfrc_constraint[plant.vadr].copy()))
    return rows


class TestMeasuredMultiplier:
    """``plant.multiplier`` is the paper's lambda of (9), with ``J = dphi/dq`` of (61)."""

    def test_equals_reduced_model_multiplier(self, samples):
        for s in samples:
            expected = PARAMS.reduced_multiplier(s["q1"], s["qd1"], s["tau"], s["d"])
            np.testing.assert_allclose(s["lam"], [expected], rtol=MULTIPLIER_TOL,
                                       atol=MULTIPLIER_TOL, err_msg=str(s))

    def test_multiplier_depends_on_torque(self, samples):
        # Guard against a vacuous comparison: the torques really move the multiplier.
        lam = np.array([s["lam"][0] for s in samples])
        assert np.ptp(lam) > 10.0

    def test_no_measurement_before_the_first_step(self, plant):
        # Documented: before the first physics step after reset() there is no measurement.
        plant.reset(q=np.array([0.4, Q2_STAR]), qd=np.array([-1.2, 0.0]))
        assert plant.multiplier.shape == (1,)
        assert np.isnan(plant.multiplier).all()
        plant.step(np.zeros(2), np.zeros(2))
        expected = PARAMS.reduced_multiplier(0.4, -1.2, np.zeros(2), np.zeros(2))
        np.testing.assert_allclose(plant.multiplier, [expected], rtol=MULTIPLIER_TOL,
                                   atol=MULTIPLIER_TOL)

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
        plant.reset()
        worst = 0.0
        for _ in range(400):
            plant.step(rng.uniform(-20.0, 20.0, size=2), rng.uniform(-1.0, 1.0, size=2))
            # violation(t) reads the state at the start of the last step, i.e. at time - dt.
            worst = max(worst, abs(plant.violation(plant.time - plant.control_dt)))
            # The paper's residual (61) of the end-of-step state (the one the discrete
            # integrator enforces), from qpos with the closed form.
            assert abs(PARAMS.phi(plant.q)) < 2 * np.sqrt(2) * 1e-6  # |phi| ~ 2 r |l - r|
        assert worst < 1e-6  # the requirement stated in models/arm_circle.xml (metres)
        # Guard against a vacuous pass: the arm really moved along the circle.
        assert abs(plant.q[0]) > 0.05 or abs(plant.qd[0]) > 0.5

    def test_moving_surface(self):
        dphi = lambda t: 0.2 * np.sin(3 * t)  # noqa: E731  (m^2, Example 1's perturbation)
        plant = ArmCirclePlant(surface_perturbation=dphi)
        rng = np.random.default_rng(4)
        plant.reset()
        lengths, errors = [], []
        for _ in range(2200):  # > one period 2 pi / 3 s of the perturbation
            plant.step(rng.uniform(-20.0, 20.0, size=2), np.zeros(2))
            t = plant.time - plant.control_dt  # time of the state ten_length refers to
            lengths.append(plant.length)
            errors.append(plant.length - np.sqrt(2.0 + dphi(t)))
            # Same quantity; r^2 = sqrt(2)**2 rounds to 2 + 4e-16, hence 1e-12 m.
            np.testing.assert_allclose(plant.violation(t), errors[-1], rtol=0, atol=1e-12)
        # The end effector follows sqrt(2 + 0.2 sin 3t) to 1e-4 m (the moving-surface
        # requirement; measured ~4e-6 m, the discrete integrator's lag of a 1e-5 s timeconst).
        assert np.max(np.abs(errors)) < 1e-4
        # ... and the target really moves: sqrt(2.2) - sqrt(1.8) = 0.142 m over a period.
        assert np.ptp(lengths) > 0.05

    def test_phi_reading_matches_closed_form(self, plant):
        plant.reset(q=np.array([0.2, 1.4]))  # off the circle on purpose
        # l^2 - r^2 from MuJoCo's tendon vs (61) from q; rounding only.
        np.testing.assert_allclose(plant.phi(0.0), PARAMS.phi(plant.q), atol=1e-12)
        assert abs(plant.phi(0.0)) > 0.1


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

    def test_actuators_drive_their_joints_with_unit_gear(self, plant):
        m = plant.model
        for act, joint in zip(plant.actuator_ids, plant.joint_ids, strict=True):
            assert m.actuator_trntype[act] == mujoco.mjtTrn.mjTRN_JOINT
            assert m.actuator_trnid[act, 0] == joint
            assert m.actuator_gear[act, 0] == 1.0

    def test_equality_is_the_radius_tendon(self, plant):
        m = plant.model
        assert m.eq_type[plant.eq_id] == mujoco.mjtEq.mjEQ_TENDON
        assert m.eq_obj1id[plant.eq_id] == plant.tendon_id

    def test_keyframe_is_on_the_circle_at_rest(self, plant):
        plant.reset()
        np.testing.assert_allclose(plant.q, [0.0, PARAMS.q2_star], atol=1e-15)
        np.testing.assert_array_equal(plant.qd, [0.0, 0.0])
        assert abs(plant.violation(0.0)) < 1e-12  # on the circle up to rounding

    def test_control_period_integer_multiple(self):
        plant = ArmCirclePlant(control_dt=0.003)
        assert plant.substeps == 3
        plant.reset()
        plant.step(np.zeros(2), np.zeros(2))
        # Three 1 ms MuJoCo steps; times agree to rounding of three additions.
        np.testing.assert_allclose([plant.data.time, plant.time], [0.003, 0.003], atol=1e-15)

    @pytest.mark.parametrize("control_dt", [0.0015, 0.0004], ids=["1.5_steps", "0.4_steps"])
    def test_control_period_not_a_multiple(self, control_dt):
        with pytest.raises(ValueError, match=rf"{control_dt}.*0\.001\b"):
            ArmCirclePlant(control_dt=control_dt)

    @pytest.mark.parametrize(
        "joints, actuators, missing",
        [(("q1", "elbow"), ("tau1", "tau2"), "joint named 'elbow'"),
         (("q1", "q2"), ("tau1", "motor3"), "actuator named 'motor3'")],
        ids=["unknown_joint", "unknown_actuator"],
    )
    def test_unknown_names_raise_key_error(self, joints, actuators, missing):
        model = load_model(model_path("arm_circle.xml"))
        with pytest.raises(KeyError, match=missing):
            MjPlant(model, joints=joints, actuators=actuators)
