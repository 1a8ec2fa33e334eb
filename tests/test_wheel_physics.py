"""The MuJoCo wheel of Example 2 (models/wheel.xml) against the paper's reduced model.

The oracle is :class:`afc_mj.physics.wheel.WheelParameters`: the mass matrix ``diag(m, m,
I_theta, I_phi)`` of (12), the reduced dynamics (41) ``(m + I_theta) thetadd = tau1 + d1 cos
phi + d2 sin phi + d3``, ``I_phi phidd = tau2 + d4`` and the multiplier from rows 1-2 of
(12), ``lambda = m (xdd, ydd) - (d1, d2)`` with ``xdd = thetadd cos phi - thetad phid sin
phi``. The plant is the generic :class:`afc_mj.physics.rolling.NonholonomicPlant` of
``models/wheel.toml``, driven through ``reset(Task(...))`` and ``step(tau, d)``.

MuJoCo enforces rolling through Coulomb friction on the velocity at the end of each 1 ms step,
using the contact frame at the start of the step. The heading turns by ``phid h`` within the
step, so the measured quantities differ from the continuous model by O(h) terms whose scale
is given next to each tolerance.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from afc_mj import paper
from afc_mj.physics.build import build_plant
from afc_mj.physics.mjcf import model_path
from afc_mj.physics.wheel import WheelParameters
from afc_mj.run.commands import bundled_plant
from afc_mj.specs import InitialState, SpecError, load_plant
from afc_mj.tasks import Task

PARAMS = WheelParameters()
WEIGHT = PARAMS.m * 9.81  # N, m g = 19.62 N: the normal force of the paper's wheel

# Random rolling states for the one-step checks: |thetad|, |phid| <= 3 rad/s, |tau| <= 5 N m,
# |d| <= 1 (N or N m); about 3x the largest velocities and torques of the Case 6/7 runs
# after their first 0.1 s, so the O(h) error terms are exercised harder than in the runs.
N_STATES = 60
# Steps with the same (tau, d) before the measured step. reset() puts the velocity on the
# rolling direction of the *current* heading (qd = R(q) zd from the task's zd), while
# MuJoCo's steady state lags it by one step (its rows use the contact frame at the start of
# the step). The first step after
# reset therefore lacks the centripetal part m thetad phid of lambda (measured: lambda error
# = 1.000 m thetad phid to 3 digits over 30 states); after 3 steps the errors sit at their
# steady O(h) level (thetadd error ratio 0.81 -> 0.57 -> 0.58 at 3, 5, 20 steps). 5 is used.
SETTLE_STEPS = 5


@pytest.fixture(scope="module")
def spec():
    return bundled_plant("wheel")


@pytest.fixture
def plant(spec):
    return build_plant(spec)


def _task(z=None, zd=None) -> Task:
    """Example 2's task started at the free state ``z = (theta, phi)``, ``zd`` (None: the
    keyframe's); the plant keeps the keyframe's x = y = 0 and sets ``qd = R(q) zd``."""
    z = None if z is None else tuple(float(v) for v in z)
    zd = None if zd is None else tuple(float(v) for v in zd)
    return Task(dataclasses.replace(paper.EXAMPLE2_TASK, initial=InitialState(q=z, qd=zd)))


def _rolling_state(rng: np.random.Generator):
    """``q, qd`` on the rolling constraint (r = 1) and a random ``tau`` and ``d``."""
    th_d, phi, ph_d = rng.uniform(-3, 3), rng.uniform(-np.pi, np.pi), rng.uniform(-3, 3)
    q = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3), phi])
    qd = np.array([th_d * np.cos(phi), th_d * np.sin(phi), th_d, ph_d])
    return q, qd, rng.uniform(-5, 5, size=2), rng.uniform(-1, 1, size=4)


def _normal_force(plant) -> float:
    return float(plant.readings()["normal_force"][0])  # one contact pair


class TestStructure:
    """Names, coordinate order and actuator wiring of the wheel plant."""

    def test_named_elements_resolve(self, plant):
        model = plant.model
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in plant.joint_ids]
        assert names == ["x", "y", "theta", "phi"]
        assert plant.n == 4
        np.testing.assert_array_equal(plant.free, [2, 3])  # z = [theta, phi]
        for name, joint in (("tau1", "theta"), ("tau2", "phi")):
            a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            assert a in plant.actuator_ids
            assert model.actuator_trnid[a, 0] == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
            assert model.actuator_gear[a, 0] == 1.0  # ctrl is the joint torque in N m
        # R^T B = I: tau1 drives theta, tau2 drives phi, nothing else.
        np.testing.assert_array_equal(plant.B, [[0, 0], [0, 0], [1, 0], [0, 1]])
        np.testing.assert_array_equal(plant.RtB_inv, np.eye(2))
        ((wheel, ground),) = plant.pairs
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, wheel) == "wheel"
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, ground) == "ground"
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_KEY, plant.keyframe) == "initial"
        assert plant.timestep == plant.control_dt == 1e-3
        assert plant.n_rows == 2
        assert np.all(np.isnan(plant.multiplier))  # no step taken yet
        obs = plant.reset(_task())
        assert obs.lam.shape == (2,) and np.all(np.isnan(obs.lam))

    def test_missing_geom_in_the_mjcf_is_named(self, spec, tmp_path):
        xml = model_path("wheel.xml").read_text()
        assert xml.count('name="ground"') == 1
        path = tmp_path / "wheel.xml"
        path.write_text(xml.replace('name="ground"', 'name="floor"'))
        with pytest.raises(SpecError, match=r"plant\.contacts\.pairs: wheel\.xml has no geom named "
                                            r"'ground'") as err:
            build_plant(dataclasses.replace(spec, mjcf=path))
        assert str(err.value).startswith(f"{spec.source}: ")

    def test_missing_geom_in_the_toml_is_named(self, tmp_path):
        text = model_path("wheel.toml").read_text()
        assert 'pairs = [["wheel", "ground"]]' in text
        text = text.replace('pairs = [["wheel", "ground"]]', 'pairs = [["wheel", "floor"]]')
        text = text.replace('mjcf = "wheel.xml"', f'mjcf = "{model_path("wheel.xml")}"')
        path = tmp_path / "wheel_floor.toml"
        path.write_text(text)
        with pytest.raises(SpecError) as err:
            build_plant(load_plant(path))
        assert str(err.value) == f"{path}: plant.contacts.pairs: wheel.xml has no geom named 'floor'"

    @pytest.mark.parametrize("control_dt", [0.0025, 0.0005], ids=["2.5_steps", "0.5_steps"])
    def test_control_period_not_a_multiple(self, spec, control_dt):
        with pytest.raises(SpecError, match=rf"plant\.control_dt: .*{control_dt} s.*0\.001 s"):
            build_plant(dataclasses.replace(spec, control_dt=control_dt))

    def test_control_period_integer_multiple(self, spec):
        plant = build_plant(dataclasses.replace(spec, control_dt=0.002))
        assert plant.substeps == 2
        plant.reset(_task())
        obs = plant.step(np.array([1.0, 0.0]), np.zeros(4))
        np.testing.assert_allclose([plant.data.time, plant.time, obs.t], [0.002] * 3, atol=1e-15)
        assert plant.qd[2] > 0  # the torque was applied over the period

    def test_keyframe_rests_on_ground(self, plant):
        plant.reset(Task(paper.EXAMPLE2_TASK))
        z0 = float(plant.data.qpos[2])
        for _ in range(300):
            plant.step(np.zeros(2), np.zeros(4))
        # Measured: q stays exactly 0 and z moves by 0.0 m (the keyframe height is the
        # equilibrium penetration); 1e-12 only allows for roundoff.
        np.testing.assert_allclose(plant.q, 0.0, rtol=0, atol=1e-12)
        assert abs(plant.data.qpos[2] - z0) < 1e-12
        # Measured N - m g = 1.96e-8 N: the 2e-9 kg of carriage_z + fork also rest on the wheel.
        assert _normal_force(plant) == pytest.approx(WEIGHT, abs=1e-7)
        assert plant.fault() is None

    @pytest.mark.parametrize("phi0", [0.0, np.pi / 2, 3 * np.pi / 4],
                             ids=["phi=0", "phi=pi/2", "phi=3pi/4"])
    def test_positive_thetad_rolls_along_heading(self, plant, phi0):
        tau1, steps = 1.0, 300
        plant.reset(_task(z=(0.0, phi0)))
        np.testing.assert_array_equal(plant.q, [0.0, 0.0, 0.0, phi0])
        for _ in range(steps):
            plant.step(np.array([tau1, 0.0]), np.zeros(4))
        x, y, theta, phi = plant.q
        assert theta > 0 and plant.qd[2] > 0
        # theta = tau1 / (m + I_theta) T^2 / 2: the rolling wheel has inertia m r^2 + I_theta.
        # Measured 0.01505 vs 0.01500; the step sum h^2 N (N + 1) / 2 exceeds T^2 / 2 by 1/N.
        T = steps * plant.timestep
        assert theta == pytest.approx(0.5 * tau1 / (PARAMS.m + PARAMS.i_theta) * T**2, rel=1e-2)
        disp = np.array([x, y])
        # Displacement along (cos phi, sin phi), length r theta. Measured |disp| - theta =
        # -1.05e-8 m and direction error 2e-16; 1e-6 m is 100x that and 1/15000 of theta, so
        # a flipped axis (|disp| error 2 theta = 0.03 m) or sliding would fail.
        np.testing.assert_allclose(disp, PARAMS.r * theta * np.array([np.cos(phi0), np.sin(phi0)]),
                                   rtol=0, atol=1e-6)
        assert phi == pytest.approx(phi0, abs=1e-12)  # tau1 exerts no torque about the vertical

    def test_positive_tau2_turns_heading_in_place(self, plant):
        plant.reset(Task(paper.EXAMPLE2_TASK))
        for _ in range(300):
            plant.step(np.array([0.0, 1.0]), np.zeros(4))
        # phi = tau2 / I_phi T^2 / 2 (measured 0.04515 vs 0.045, the 1/N of the step sum).
        assert plant.q[3] == pytest.approx(0.5 * 1.0 / PARAMS.i_phi * 0.3**2, rel=1e-2)
        # Turning about the vertical through the contact point moves nothing else (measured 0).
        np.testing.assert_allclose(plant.q[:3], 0.0, rtol=0, atol=1e-12)


class TestMassMatrix:
    def test_mass_matrix_is_diag_m_m_itheta_iphi(self, plant):
        model, data = plant.model, plant.data
        rng = np.random.default_rng(11)
        M = np.zeros((model.nv, model.nv))
        expected = np.diag([PARAMS.m, PARAMS.m, PARAMS.i_theta, PARAMS.i_phi])
        for _ in range(50):
            q, qd, _, _ = _rolling_state(rng)
            data.qpos[plant.qadr] = q
            data.qvel[plant.vadr] = qd
            mujoco.mj_forward(model, data)
            mujoco.mj_fullM(model, data, M)
            # The four 1e-9 kg carriages add at most 4e-9 (on x); 1e-8 is 2.5x that. Off the
            # diagonal (no coupling between x, y, theta, phi) the measured entries are 0.
            np.testing.assert_allclose(M[np.ix_(plant.vadr, plant.vadr)], expected,
                                       rtol=0, atol=1e-8, err_msg=f"q = {q}")
            # The height z (the extra MuJoCo dof) does not couple to the paper's coordinates.
            z = 2
            np.testing.assert_allclose(M[z, plant.vadr], 0.0, rtol=0, atol=1e-8)


@pytest.fixture(scope="module")
def one_step(spec):
    """Measured vs predicted quantities of one step from ``N_STATES`` rolling states."""
    plant = build_plant(spec)
    h = plant.timestep
    rng = np.random.default_rng(20240607)
    out = {k: [] for k in ("zdd_meas", "zdd_pred", "qacc", "lam_meas", "lam_pred", "qd0",
                           "normal", "ratio", "slip", "tau", "d", "reset_q", "reset_qd",
                           "want_q", "want_qd")}
    for _ in range(N_STATES):
        q, qd, tau, d = _rolling_state(rng)
        plant.reset(_task(z=q[2:], zd=qd[2:]))
        out["reset_q"].append(plant.q.copy())
        out["reset_qd"].append(plant.qd.copy())
        out["want_q"].append(np.array([0.0, 0.0, *q[2:]]))  # x, y: the keyframe's
        out["want_qd"].append(qd)
        for _ in range(SETTLE_STEPS):
            plant.step(tau, d)
        q0, qd0 = plant.q.copy(), plant.qd.copy()
        plant.step(tau, d)
        zdd = PARAMS.reduced_acceleration(q0, tau, d)
        r = plant.readings()
        out["zdd_meas"].append((plant.qd[2:] - qd0[2:]) / h)
        out["qacc"].append(plant.data.qacc[plant.vadr[2:]].copy())
        out["zdd_pred"].append(zdd)
        out["lam_meas"].append(plant.multiplier.copy())
        out["lam_pred"].append(PARAMS.multiplier(q0, qd0, zdd, d))
        out["qd0"].append(qd0)
        out["normal"].append(float(r["normal_force"][0]))  # one contact pair
        out["ratio"].append(float(r["friction_ratio"][0]))
        out["slip"].append(np.linalg.norm(r["slip"]))
        out["tau"].append(tau)
        out["d"].append(d)
    return {k: np.array(v) for k, v in out.items()} | {"h": h}


class TestOneStepMatchesReducedModel:
    """One ``plant.step(tau, d)`` from a rolling state against (41) and (12)."""

    def test_reset_puts_the_state_on_the_rolling_manifold(self, one_step):
        # The task gives z = (theta, phi) and zd; the plant keeps the keyframe's x = y = 0 (the
        # plane is homogeneous) and completes the velocity as qd = R(q) zd, i.e.
        # xd = thetad cos phi, yd = thetad sin phi (rounding of MuJoCo's contact Jacobian).
        np.testing.assert_allclose(one_step["reset_q"], one_step["want_q"], rtol=0, atol=1e-15)
        np.testing.assert_allclose(one_step["reset_qd"], one_step["want_qd"], rtol=0, atol=1e-12)

    def test_sample_stays_inside_friction_cone(self, one_step):
        # Precondition of the comparison: the wheel sticks (measured max ratio 0.41 < 1),
        # so the friction force is the rolling multiplier and not the sliding force mu N.
        assert one_step["ratio"].max() < 1.0

    def test_realized_acceleration_is_qacc(self, one_step):
        # The discrete integrator updates qvel by h qacc: measured difference 2.2e-13.
        np.testing.assert_allclose(one_step["qacc"], one_step["zdd_meas"], rtol=0, atol=1e-9)

    def test_rolling_acceleration(self, one_step):
        th_d, ph_d = one_step["qd0"][:, 2], one_step["qd0"][:, 3]
        err = np.abs(one_step["zdd_meas"][:, 0] - one_step["zdd_pred"][:, 0])
        # O(h) error: within the step the heading turns by phid h, so the friction impulse
        # that rotates the momentum m thetad phid h has a component m thetad phid^2 h^2
        # along the new heading. Scale m |thetad| phid^2 h / 2; measured err <= 0.37 of it
        # here (max 7.9e-3 rad/s^2 for |thetadd| up to 2.0), <= 0.61 over 1000 states. The
        # 1e-6 floor covers straight rolling, phid -> 0 (measured up to 1.5e-7 there: the
        # 1e-9 kg carriages and the 99.9 % constraint impedance).
        scale = PARAMS.m * np.abs(th_d) * ph_d**2 * one_step["h"] / 2
        assert np.all(err <= scale + 1e-6), (err / scale).max()

    def test_heading_acceleration_no_contact_torque(self, one_step):
        # I_phi phidd = tau2 + d4 exactly up to the fork's 1e-9 kg m^2 (measured error
        # 5.9e-9 rad/s^2 for |tau2 + d4| <= 6): the point contact under the centre (condim 3)
        # exerts no torque about the vertical. A torsional friction or an offset contact
        # would give errors of order mu N r = 39 N m.
        tau2_d4 = one_step["tau"][:, 1] + one_step["d"][:, 3]
        np.testing.assert_allclose(PARAMS.i_phi * one_step["zdd_meas"][:, 1], tau2_d4,
                                   rtol=0, atol=1e-8)

    def test_multiplier_is_rolling_constraint_force(self, one_step):
        qd0, zdd = one_step["qd0"], one_step["zdd_pred"]
        th_d, ph_d = qd0[:, 2], qd0[:, 3]
        err = np.linalg.norm(one_step["lam_meas"] - one_step["lam_pred"], axis=1)
        # O(h): the centripetal part m thetad phid of lambda acts one step late (the rows use
        # the contact frame at the start of the step), an error m h d/dt(thetad phid), plus
        # the in-step turn m |thetad| phid^2 h. Scale S = m h (|thetad| phid^2 +
        # |thetadd phid| + |thetad phidd|); measured err <= 0.17 S here (max 7.9e-3 N for
        # |lambda| up to 16 N), <= 0.18 S over 1000 states; asserted err <= S / 2 + 1e-5 N
        # (the floor is the solver softness, measured 1.4e-6 N in straight rolling).
        S = PARAMS.m * one_step["h"] * (np.abs(th_d) * ph_d**2 + np.abs(zdd[:, 0] * ph_d)
                                        + np.abs(th_d * zdd[:, 1]))
        assert np.all(err <= S / 2 + 1e-5), (err / S).max()
        # Not vacuous: the multiplier reaches 16 N here, 3 orders above the tolerance.
        assert np.linalg.norm(one_step["lam_pred"], axis=1).max() > 5.0

    def test_normal_force_is_weight(self, one_step):
        # Measured N - m g = 1.96e-8 N (carriage_z + fork, 2e-9 kg, rest on the wheel);
        # 1e-7 N is 5x that. No vertical coupling: turning and rolling do not load the wheel.
        np.testing.assert_allclose(one_step["normal"], WEIGHT, rtol=0, atol=1e-7)

    def test_slip_is_the_one_step_lag(self, one_step):
        th_d, ph_d = one_step["qd0"][:, 2], one_step["qd0"][:, 3]
        # Rolling, not sliding: the residual slip is the heading turning during one step,
        # (h + timeconst / 2) |thetad phid| = 1.05 h |thetad phid| (model notes); measured
        # ratio 1.047-1.051 here, 1.02-1.16 over 1000 states. 1.25 h |thetad phid| + 1e-6 m/s
        # would fail for any sliding.
        lag = one_step["h"] * np.abs(th_d * ph_d)
        assert np.all(one_step["slip"] <= 1.25 * lag + 1e-6)


def _paper_disturbance_example1(t: float) -> tuple[float, float]:
    """Example 1's d(t) as printed in the paper, written out independently of afc_mj.paper:
    d1 = 0.5, d2 = 0.25 for 0 <= t < pi; d1 = 0, d2 = -0.25 for pi <= t < 2 pi; period 2 pi."""
    half = math.floor(t / math.pi)  # 0, 1, 2, ...: index of the half-period containing t
    return (0.5, 0.25) if half % 2 == 0 else (0.0, -0.25)


def _check_example2_disturbance(t: float, d: np.ndarray) -> None:
    """Example 2: d1, d2 as in Example 1, d3 = -d2, d4 = -d1 (on q = [x, y, theta, phi])."""
    d1, d2 = _paper_disturbance_example1(t)
    assert d.shape == (4,)
    np.testing.assert_array_equal(d[:2], [d1, d2], err_msg=f"t = {t}")
    assert d[2] == -d[1] and d[3] == -d[0], (t, d)
    np.testing.assert_array_equal(d, [d1, d2, -d2, -d1], err_msg=f"t = {t}")


class TestDisturbance:
    """Example 2's square waves: the halves and signs of Example 1 on x, y, mirrored on theta, phi."""

    @pytest.mark.parametrize(
        "t", [0.0, 1e-9, 1.0, math.pi - 1e-9, math.pi, math.pi + 1e-9, 4.5, 2 * math.pi - 1e-9,
              2 * math.pi, 2 * math.pi + 1e-9, 3 * math.pi - 1e-9, 3 * math.pi + 1e-9, 17.0, 19.9])
    def test_halves_and_signs(self, t):
        _check_example2_disturbance(t, Task(paper.EXAMPLE2_TASK).disturbance(t))

    def test_explicit_values_around_the_switches(self):
        task = Task(paper.EXAMPLE2_TASK)
        high, low = [0.5, 0.25, -0.25, -0.5], [0.0, -0.25, 0.25, 0.0]
        for t in (0.0, math.pi - 1e-9, 2 * math.pi, 2 * math.pi + 1e-9):
            np.testing.assert_array_equal(task.disturbance(t), high, err_msg=f"t = {t}")
        for t in (math.pi, math.pi + 1e-9, 2 * math.pi - 1e-9):
            np.testing.assert_array_equal(task.disturbance(t), low, err_msg=f"t = {t}")

    def test_every_control_step_matches_the_paper(self):
        task = Task(paper.EXAMPLE2_TASK)
        for k in range(20001):  # t_k = k dt over the paper's 20 s
            t = k * 1e-3
            _check_example2_disturbance(t, task.disturbance(t))

    def test_the_run_applies_it(self, case_run):
        # The closed loop records the d it applied at each row's t: the same square waves.
        rec = case_run("case7_fuzzy", 5.0)
        assert rec["t"][-1] > math.pi  # the first switch is inside the run
        for t, d in zip(rec["t"], rec["d"], strict=True):
            _check_example2_disturbance(float(t), d)


@pytest.fixture
def closed_loop(case_run):
    # 5 s covers the initial transient (peak friction ratio at t < 0.3 s) and the first
    # disturbance switch at t = pi; the slip depends only on thetad phid, which is largest
    # in the transient. ~0.6 s of wall time per run (session-cached by conftest's case_run).
    return lambda name: case_run(name, 5.0)


@pytest.mark.parametrize("case", ["case7_fuzzy", "case6_fuzzy"], ids=["case7", "case6"])
class TestClosedLoopRolling:
    """The paper assumes pure rolling: the closed-loop runs must not slide."""

    def test_rms_slip_is_small(self, closed_loop, case):
        slip = closed_loop(case)["slip"]
        rms = np.sqrt(np.mean(np.sum(slip**2, axis=1)))
        # Measured RMS |slip| 5.0e-4 m/s (Case 7), 4.1e-4 (Case 6): the one-step lag
        # 1.05 h |thetad phid| with |thetad phid| <= 2 rad^2/s^2. 2e-3 m/s is the bound of the
        # brief, 4x the measured values; sliding would give slip ~ velocity, ~1 m/s.
        assert rms < 2e-3

    def test_slip_tracks_the_lag_every_step(self, closed_loop, case):
        rec = closed_loop(case)
        lag = 1e-3 * np.abs(rec["qd"][:, 2] * rec["qd"][:, 3])
        # Measured |slip| / (h |thetad phid|) in [1.03, 1.07] (exceeding 1.2x by 3.8e-7 m/s
        # only in the first step); 1.25x + 1e-6 m/s as in the one-step check.
        assert np.all(np.linalg.norm(rec["slip"], axis=1) <= 1.25 * lag + 1e-6)

    def test_friction_never_reaches_cone(self, closed_loop, case):
        # Measured max |lambda| / (mu N) = 0.38 (Case 7, t = 0.09 s), 0.17 (Case 6); 1 is
        # the edge of the Coulomb cone, where the wheel would start sliding.
        assert np.max(closed_loop(case)["friction_ratio"]) < 1.0

    def test_normal_force_is_weight(self, closed_loop, case):
        # Measured 19.6200000196-19.6200000197 N over the run (2e-9 kg carriages, see above).
        np.testing.assert_allclose(closed_loop(case)["normal_force"], WEIGHT, rtol=0, atol=1e-7)
