"""Example 2 (Sec. VI, Cases 6 and 7): the approximator and the law of Corollary 4.1, eqs.
(47)-(48), by hand; the regressor baseline; the claims in closed loop.

* The fuzzy approximator ``Y2 = [Y_MR Y_CR]`` is the paper's: 36 weights, 3 + 6 = 9 rules,
  entries equal to the membership formulas of Example 2 written out here by hand.
* The torque is (48) ``tau = Y2 Theta2 - k0 xbar2`` (``R^T B = I``) and the update is the
  projection law (47) with ``gamma2 = 10``, ``M_theta = 1600``.
* The regressor baseline (this benchmark's, not the paper's) is ``Y = diag(zeta1)``,
  ``zeta1 = zdd_d - p (zd - zd_d)``, ``Theta = [m + I_theta, I_phi] = [3, 1]``.
* In closed loop: the larger gains of Case 7 track better than Case 6 (Theorem 4.1, item 2),
  ``||Theta2||^2 <= M_theta`` (item 1), and the regressor's estimate approaches [3, 1].
  Nothing compares the paper's law with a baseline: a better baseline breaks no test.

Runs last ``PAPER_DURATION`` = 2 pi + 1 s (conftest.py, shared with Example 1); the
comparison window is the final period ``[1, 2 pi + 1)`` (the metrics' "last" window), which
holds one full high and one full low half of every square wave.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from afc_mj import paper
from afc_mj.control.build import build_controller
from afc_mj.physics.build import build_plant
from afc_mj.protocols import Observation
from afc_mj.report.metrics import run_metrics
from afc_mj.run.commands import bundled_plant, simulate_case
from afc_mj.run.runs import RunSpec, simulate
from afc_mj.specs import SpecError

DT = 1e-3        # the wheel's control period (models/wheel.toml)
GAMMA = 10.0     # l. 766: gamma_2 = 10
BOUND = 1600.0   # l. 766: M_theta = 1600
GAINS = {"case6": (1.0, 5.0), "case7": (2.0, 20.0)}  # (p, k0), l. 772 / 774
THETA_TRUE = np.array([3.0, 1.0])  # [m + I_theta, I_phi] with m = 2, I_theta = I_phi = 1 (l. 716)


@pytest.fixture(scope="module")
def wheel():
    return build_plant(bundled_plant("wheel"))


def _controller(wheel, name: str, engine: str = "reference"):
    """The built controller of case ``name``: ``reference`` is the numpy
    :class:`afc_mj.control.laws.NonholonomicController`, ``compiled`` the same law on the numba
    kernels that the runs use."""
    c = paper.case(name)
    return build_controller(wheel, c.task, c.controller, engine=engine)


def _window_rms(rec) -> np.ndarray:
    """RMS of ``[theta - theta_d, phi - phi_d]`` over ``t >= T - 2 pi``, shape ``(2,)``."""
    t = rec["t"]
    T = t[-1] + rec.metadata["control_dt"]
    last = t >= T - 2 * np.pi
    err = rec["q_free"][last] - rec["q_ref"][last]
    return np.sqrt(np.mean(err**2, axis=0))


# ---- the paper's fuzzy sets and basis, written out from Sec. VI, Example 2 ----------------

def _mu_phi(phi: float) -> np.ndarray:
    """A_3^1 (negative), A_3^2 (near zero), A_3^3 (positive) on phi."""
    return np.array([1 / (1 + np.exp(5 * (phi + 1))),
                     np.exp(-phi**2),
                     1 / (1 + np.exp(-5 * (phi - 1)))])


def _mu_phid(phid: float) -> np.ndarray:
    """A_4^1 (negative), A_4^2 (positive) on phidot."""
    return np.array([1 / (1 + np.exp(phid + 0.5)), 1 / (1 + np.exp(-(phid - 0.5)))])


def _paper_Y2(phi: float, phid: float, zeta1: np.ndarray, zeta2: np.ndarray) -> np.ndarray:
    """``Y2 = [Y_MR Y_CR]`` of Example 2, shape ``(2, 36)``.

    ``Y_MR = [zeta1_1 Y_m, zeta1_2 Y_m]``, ``Y_m = [[y_m1 y_m2 y_m3 0 0 0], [0 0 0 y_m1 y_m2
    y_m3]]``; ``Y_CR = [zeta2_1 Y_c, zeta2_2 Y_c]``, ``Y_c = [[y_ce, 0], [0, y_ce]]`` with
    ``y_ce = [y_c11 y_c12 y_c21 y_c22 y_c31 y_c32]`` in the order the rules ``R^{i1}, R^{i2}``
    (i = 1, 2, 3) are listed; ``zeta1 = zdd_d - p (zd - zd_d)``, ``zeta2 = zd_d - p (z - z_d)``.
    """
    mu3 = _mu_phi(phi)
    D = mu3[0] + mu3[1] + mu3[2]
    y_m = mu3 / D
    mu4 = _mu_phid(phid)
    D_C = sum(mu3[i] * mu4[j] for i in range(3) for j in range(2))
    y_ce = np.array([mu3[i] * mu4[j] / D_C for i in range(3) for j in range(2)])
    Y_m = np.zeros((2, 6))
    Y_m[0, 0:3], Y_m[1, 3:6] = y_m, y_m
    Y_c = np.zeros((2, 12))
    Y_c[0, 0:6], Y_c[1, 6:12] = y_ce, y_ce
    Y_MR = np.hstack([zeta1[0] * Y_m, zeta1[1] * Y_m])
    Y_CR = np.hstack([zeta2[0] * Y_c, zeta2[1] * Y_c])
    return np.hstack([Y_MR, Y_CR])


def _reference(t: float):
    """theta_d = sin t, phi_d = cos t and their derivatives."""
    return (np.array([np.sin(t), np.cos(t)]), np.array([np.cos(t), -np.sin(t)]),
            np.array([-np.sin(t), -np.cos(t)]))


def _random_inputs(rng: np.random.Generator):
    # phi and phid over +-3 cover the three phi sets (centres -1, 0, 1) and both phidot
    # shoulders (+-0.5); the runs stay within |phi| < 1.5, |phid| < 2.
    z = rng.uniform(-3, 3, size=2)
    zd = rng.uniform(-3, 3, size=2)
    return z, zd


def _observation(t, z, zd, x=0.0, y=0.0):
    """An observation of the wheel at ``z = [theta, phi]``, rolling (``qd = R(q) zd``)."""
    z_d, zd_d, zdd_d = _reference(t)
    q = np.array([x, y, *z])
    qd = np.array([zd[0] * np.cos(z[1]), zd[0] * np.sin(z[1]), *zd])
    R = np.array([[np.cos(z[1]), 0.0], [np.sin(z[1]), 0.0], [1.0, 0.0], [0.0, 1.0]])
    return Observation(t=t, q=q, qd=qd, lam=np.full(2, np.nan), q_ref=z_d, qd_ref=zd_d,
                       qdd_ref=zdd_d, R=R)


def _signals(t, z, zd, p):
    z_d, zd_d, zdd_d = _reference(t)
    xbar2 = zd - zd_d + p * (z - z_d)
    zeta1 = zdd_d - p * (zd - zd_d)
    zeta2 = zd_d - p * (z - z_d)
    return xbar2, zeta1, zeta2


class TestApproximatorIsThePapers:
    def test_sizes(self, wheel):
        ctrl = _controller(wheel, "case6_fuzzy")
        approx = ctrl.approximator
        assert approx.n_params == 36       # Theta_MR: theta_1..theta_12, Theta_CR: 13..36
        assert approx.rule_count == 9      # 3 rules on phi + 6 on (phi, phidot)
        assert [g.name for g in approx.groups] == ["Theta"]  # (47) projects Theta2 as a whole
        assert approx.groups[0].gamma == GAMMA
        assert approx.groups[0].projection.bound == BOUND
        assert ctrl.theta.shape == (36,) and not ctrl.theta.any()  # Theta2(0) = 0 (l. 766)
        Y = approx.regressor(np.zeros(2), np.zeros(2), np.ones(2), np.ones(2))
        assert Y.shape == (2, 36)

    def test_regressor_matches_hand_built_blocks(self, wheel):
        approx = _controller(wheel, "case6_fuzzy").approximator
        rng = np.random.default_rng(3)
        for _ in range(50):
            z, zd = _random_inputs(rng)
            zeta1, zeta2 = rng.uniform(-3, 3, size=2), rng.uniform(-3, 3, size=2)
            Y = approx.regressor(z, zd, zeta1, zeta2)
            # Same formulas evaluated in a different order: roundoff only (measured max
            # difference 8.9e-16 for entries up to 3); a swapped rule order or a wrong
            # membership slope changes entries by O(0.1).
            np.testing.assert_allclose(Y, _paper_Y2(z[1], zd[1], zeta1, zeta2), rtol=0,
                                       atol=1e-13, err_msg=f"z = {z}, zd = {zd}")

    def test_basis_depends_only_on_phi_and_phidot(self, wheel):
        approx = _controller(wheel, "case6_fuzzy").approximator
        ones = np.ones(2)
        Y_a = approx.regressor(np.array([0.3, 0.2]), np.array([-1.0, 0.7]), ones, ones)
        Y_b = approx.regressor(np.array([-2.0, 0.2]), np.array([5.0, 0.7]), ones, ones)
        np.testing.assert_array_equal(Y_a, Y_b)  # theta, thetadot are not fuzzy inputs


@pytest.mark.parametrize("engine", ["reference", "compiled"])
class TestLawIsCorollary41:
    """One controller call against (48) and (47), with the signals of Example 2 by hand."""

    @pytest.mark.parametrize("name", ["case6_fuzzy", "case7_fuzzy"], ids=["case6", "case7"])
    def test_torque_and_free_update(self, wheel, name, engine):
        p, k0 = GAINS[name[:5]]
        rng = np.random.default_rng(7)
        ctrl = _controller(wheel, name, engine)
        for _ in range(20):
            t = rng.uniform(0, 20)
            z, zd = _random_inputs(rng)
            theta0 = rng.normal(size=36)
            theta0 *= rng.uniform(0, 0.99) * np.sqrt(BOUND) / np.linalg.norm(theta0)
            ctrl.reset(theta0=theta0)
            tau = ctrl.control(_observation(t, z, zd, *rng.uniform(-1, 1, size=2)))
            xbar2, zeta1, zeta2 = _signals(t, z, zd, p)
            Y = _paper_Y2(z[1], zd[1], zeta1, zeta2)
            # (48) with R^T B = I; roundoff only (measured 7.8e-14 N m for |tau| up to 211).
            np.testing.assert_allclose(tau, Y @ theta0 - k0 * xbar2, rtol=1e-12, atol=1e-10)
            # (47) inside the ball: one Euler step of -gamma Y^T xbar2 (measured 8.9e-16).
            np.testing.assert_allclose(ctrl.theta, theta0 - DT * GAMMA * Y.T @ xbar2,
                                       rtol=0, atol=1e-12)
            assert not ctrl.projection_active.any()

    def test_projection_on_the_sphere(self, wheel, engine):
        p = GAINS["case6"][0]
        t = 0.4
        ctrl = _controller(wheel, "case6_fuzzy", engine)
        z, zd = np.array([0.5, 0.3]), np.array([-0.2, 0.4])
        obs = _observation(t, z, zd)
        xbar2, zeta1, zeta2 = _signals(t, z, zd, p)
        Y = _paper_Y2(z[1], zd[1], zeta1, zeta2)
        raw = -GAMMA * Y.T @ xbar2
        on_sphere = np.sqrt(BOUND) * raw / np.linalg.norm(raw)
        # Outward raw update on ||Theta||^2 = M: (47) removes the radial part, which is all
        # of it here, so Theta stays put and the projection is reported active.
        ctrl.reset(theta0=on_sphere)
        ctrl.control(obs)
        np.testing.assert_allclose(ctrl.theta, on_sphere, rtol=1e-12, atol=0)
        assert ctrl.projection_active.all()
        # Inward raw update on the sphere: (47) leaves it alone.
        ctrl.reset(theta0=-on_sphere)
        ctrl.control(obs)
        np.testing.assert_allclose(ctrl.theta, -on_sphere + DT * raw, rtol=0, atol=1e-12)
        assert not ctrl.projection_active.any()
        assert float(ctrl.theta @ ctrl.theta) < BOUND

    def test_projection_on_the_sphere_removes_only_the_radial_part(self, wheel, engine):
        # An outward raw update at 45 degrees to Theta on ||Theta||^2 = M: (47) keeps the
        # tangential half, thetadot = raw - (raw . Theta / ||Theta||^2) Theta. Its Euler step
        # leaves the sphere by dt^2 |thetadot|^2 and is rescaled back onto it (euler_step,
        # afc_mj.control.projection); dropping the projection term would move Theta by 2e-6.
        p, t = GAINS["case6"][0], 0.4
        ctrl = _controller(wheel, "case6_fuzzy", engine)
        z, zd = np.array([0.5, 0.3]), np.array([-0.2, 0.4])
        xbar2, zeta1, zeta2 = _signals(t, z, zd, p)
        raw = -GAMMA * _paper_Y2(z[1], zd[1], zeta1, zeta2).T @ xbar2
        w = np.random.default_rng(5).normal(size=36)
        w -= (w @ raw) / (raw @ raw) * raw
        u = raw / np.linalg.norm(raw) + w / np.linalg.norm(w)
        theta0 = np.sqrt(BOUND) * u / np.linalg.norm(u)
        ctrl.reset(theta0=theta0)
        ctrl.control(_observation(t, z, zd))
        rate = raw - (raw @ theta0) / (theta0 @ theta0) * theta0
        expected = theta0 + DT * rate
        expected *= np.sqrt(BOUND / (expected @ expected))
        np.testing.assert_allclose(ctrl.theta, expected, rtol=0, atol=1e-12)
        assert ctrl.projection_active.all()

    def test_pd_part_alone(self, wheel, engine):
        p, k0 = GAINS["case7"]
        ctrl = _controller(wheel, "case7_pd", engine)
        ctrl.reset()
        assert ctrl.approximator is None
        t, z, zd = 2.5, np.array([0.4, -0.9]), np.array([1.3, 0.2])
        xbar2, _, _ = _signals(t, z, zd, p)
        np.testing.assert_allclose(ctrl.control(_observation(t, z, zd)), -k0 * xbar2, rtol=1e-14)


# ---- the regressor baseline ------------------------------------------------------------------

@pytest.fixture(scope="module")
def estimates(case_run):
    """Theta(t) of each regressor run, rebuilt from the recording with Y = diag(zeta1)."""
    out = {}
    for num in (6, 7):
        rec = case_run(f"case{num}_regressor")
        p = GAINS[f"case{num}"][0]
        t = rec["t"]
        z, zd, z_d, zd_d = rec["q_free"], rec["qd_free"], rec["q_ref"], rec["qd_ref"]
        zdd_d = np.stack([-np.sin(t), -np.cos(t)], axis=1)
        xbar2 = zd - zd_d + p * (z - z_d)
        zeta1 = zdd_d - p * (zd - zd_d)
        zeta2 = zd_d - p * (z - z_d)
        # Row k records Theta after the update of step k (the hard projection never acts:
        # ||Theta||^2 <= 16 << 1600).
        theta = -DT * GAMMA * np.cumsum(zeta1 * xbar2, axis=0)
        wrong = -DT * GAMMA * np.cumsum(zeta2 * xbar2, axis=0)
        out[num] = rec, theta, wrong
    return out


class TestRegressorBaseline:
    """``R^T H = diag(m + I_theta, I_phi) zeta1`` for the wheel, so ``Y = diag(zeta1)``."""

    @pytest.mark.parametrize("name", ["case6_regressor", "case7_regressor"])
    def test_regressor_is_diag_zeta1(self, wheel, name):
        approx = _controller(wheel, name).approximator
        assert approx.n_params == 2 and [g.name for g in approx.groups] == ["inertia"]
        zeta1, zeta2 = np.array([0.9, -2.3]), np.array([-1.7, 0.6])
        Y = approx.regressor(np.array([0.3, -0.7]), np.array([1.1, -0.4]), zeta1, zeta2)
        np.testing.assert_array_equal(Y, [[0.9, 0.0], [0.0, -2.3]])

    @pytest.mark.parametrize("engine", ["reference", "compiled"])
    def test_law_uses_zeta1_not_zeta2(self, wheel, engine):
        p, k0 = GAINS["case7"]
        ctrl = _controller(wheel, "case7_regressor", engine)
        t, z, zd = 1.3, np.array([0.2, 0.9]), np.array([-0.6, 1.4])
        xbar2, zeta1, zeta2 = _signals(t, z, zd, p)
        assert np.abs(zeta1 - zeta2).min() > 0.5  # the two candidates really differ here
        ctrl.reset(theta0=THETA_TRUE)
        tau = ctrl.control(_observation(t, z, zd))
        # (48) with Y = diag(zeta1): tau = [3 zeta1_1, zeta1_2] - k0 xbar2; rounding only.
        np.testing.assert_allclose(tau, THETA_TRUE * zeta1 - k0 * xbar2, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(ctrl.theta, THETA_TRUE - DT * GAMMA * zeta1 * xbar2,
                                   rtol=1e-15, atol=1e-15)

    @pytest.mark.parametrize("num", [6, 7])
    def test_closed_loop_update_is_diag_zeta1(self, estimates, num):
        rec, theta, wrong = estimates[num]
        recorded = rec["theta_norm_sq"][:, 0]
        assert not rec["projection_active"].any()
        # Euler sums of 7283 steps, in another order than the controller's: measured 1e-13.
        np.testing.assert_allclose(np.sum(theta**2, axis=1), recorded, rtol=0, atol=1e-9)
        # Non-vacuity: the zeta2 regressor would give another estimate (measured 27 / 5.6 off).
        assert np.abs(np.sum(wrong**2, axis=1) - recorded).max() > 1.0

    @pytest.mark.parametrize("num", [6, 7])
    def test_estimate_approaches_the_true_inertias(self, estimates, num):
        rec, theta, _ = estimates[num]
        t = rec["t"]
        rel = np.linalg.norm(theta - THETA_TRUE, axis=1) / np.linalg.norm(THETA_TRUE)
        cos = theta @ THETA_TRUE / (np.linalg.norm(theta, axis=1) * np.linalg.norm(THETA_TRUE))
        # From Theta(0) = 0 (relative error 1): over the final second within 25 % of [3, 1]
        # (measured max 0.15 / 0.13 for Cases 6 / 7), and pointing along it from t = 2 s on
        # (measured min cos 0.9916 / 0.9968). The disturbance, which the regressor does not
        # model, keeps it from converging exactly.
        final = t >= t[-1] - 1.0
        assert rel[final].max() < 0.25, rel[final].max()
        assert cos[t >= 2.0].min() > 0.98, cos[t >= 2.0].min()


# ---- closed-loop claims ----------------------------------------------------------------------

class TestProjectionBoundInClosedLoop:
    @pytest.mark.parametrize("bound", [1600.0, 25.0], ids=["paper-M1600", "binding-M25"])
    def test_theta_norm_stays_in_ball(self, case_run, bound):
        # M = 1600 is the paper's; Case 6 only reaches ||Theta2||^2 = 29.6 in 7.3 s, so the
        # bound never acts. M = 25 makes it bind (active on 4.8 % of the steps from t = 1.09 s)
        # so the check is not vacuous.
        base = paper.case("case6_fuzzy").controller
        controller = None
        if bound != BOUND:
            controller = dataclasses.replace(base, adaptation=dataclasses.replace(
                base.adaptation, bounds=(("Theta", bound),)))
        rec = case_run("case6_fuzzy", controller=controller)
        norm_sq = rec["theta_norm_sq"][:, 0]
        # The continuous law (47) keeps ||Theta2||^2 <= M exactly; an explicit Euler step
        # tangent to the sphere would overshoot by dt^2 |Thetadot|^2, and euler_step rescales
        # such a step back onto the sphere, leaving roundoff.
        assert norm_sq.max() <= bound * (1 + 1e-12)
        if bound < BOUND:
            assert rec["projection_active"].any()
            assert norm_sq.max() >= bound * (1 - 1e-9)  # it does reach the sphere


class TestTrackingClaims:
    def test_case7_gains_track_better_than_case6(self, case_run):
        # Theorem 4.1, item 2: larger k0 (and p) shrink the error. Measured over the last
        # period: Case 7 [0.013, 0.038] vs Case 6 [0.065, 0.149] rad (theta, phi).
        rms6, rms7 = _window_rms(case_run("case6_fuzzy")), _window_rms(case_run("case7_fuzzy"))
        assert np.all(rms7 < 0.5 * rms6), (rms7, rms6)

    def test_window_rms_agrees_with_run_metrics(self, case_run):
        rec = case_run("case6_fuzzy")
        row = run_metrics(rec)
        rms = _window_rms(rec)
        # Same definition of the last period (t >= T - 2 pi); identical up to roundoff.
        assert row["rms_err_theta_last"] == pytest.approx(rms[0], rel=1e-12)
        assert row["rms_err_phi_last"] == pytest.approx(rms[1], rel=1e-12)
        last = rec["t"] >= rec["t"][-1] + DT - 2 * np.pi
        assert abs(int(last.sum()) - round(2 * np.pi / DT)) <= 1  # one period of samples
        assert row["rules"] == rec.metadata["rule_count"] == 9
        assert rec.metadata["window"] == pytest.approx(2 * np.pi)


class TestDeterminism:
    def test_same_run_twice_is_identical(self, case_run):
        a = case_run("case6_fuzzy", 1.5)
        b = simulate_case("case6_fuzzy", duration=1.5)
        assert a.arrays.keys() == b.arrays.keys()
        for name in a.arrays:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
        assert a.metadata == b.metadata


class TestBadInput:
    def test_unknown_case_names_known_cases(self):
        with pytest.raises(KeyError, match=r"'nope'.*case6_fuzzy.*case7_regressor"):
            paper.case("nope")
        with pytest.raises(KeyError, match="'nope'"):
            simulate_case("nope", duration=0.01)

    @pytest.mark.parametrize("control_dt", [1.5e-3, 5e-4], ids=["1.5ms", "0.5ms"])
    def test_control_dt_not_multiple_of_timestep(self, control_dt):
        spec = dataclasses.replace(bundled_plant("wheel"), control_dt=control_dt)
        with pytest.raises(SpecError, match=rf"{control_dt:g} s.*multiple.*timestep 0\.001 s"):
            build_plant(spec)

    def test_control_dt_multiple_is_accepted(self):
        case = paper.case("case6_pd")
        spec = dataclasses.replace(bundled_plant("wheel"), control_dt=2e-3)
        rec = simulate(RunSpec(spec, case.task, case.controller, case.example, case.name),
                       duration=0.02)
        assert rec.metadata["control_dt"] == pytest.approx(2e-3)
        assert rec.metadata["physics_timestep"] == pytest.approx(1e-3)
        assert len(rec["t"]) == 10

    def test_nonpositive_duration(self):
        with pytest.raises(ValueError, match="duration must be a positive"):
            simulate_case("case6_fuzzy", duration=0.0)
