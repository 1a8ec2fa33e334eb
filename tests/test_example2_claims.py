"""Claims of Example 2 (Sec. VI, Cases 6 and 7) and the law of Corollary 4.1, eqs. (47)-(48).

* The fuzzy approximator ``Y2 = [Y_MR Y_CR]`` is the paper's: 36 weights, 3 + 6 = 9 rules,
  entries equal to the membership formulas of Example 2 written out here by hand.
* The torque is (48) ``tau = Y2 Theta2 - k0 xbar2`` (``R^T B = I``) and the update is the
  projection law (47) with ``gamma2 = 10``, ``M_theta = 1600``.
* In closed loop the fuzzy law tracks better than its PD part alone, the larger gains of
  Case 7 track better than Case 6 (Theorem 4.1, item 2), and ``||Theta2||^2 <= M_theta``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from afc_mj import example2
from afc_mj.example2 import CASES, get_case, make_approximator, make_controller
from afc_mj.metrics import run_metrics

# One disturbance period 2 pi plus 3 s. The comparison window is the final period
# t >= T - 2 pi = [3, 9.28) s: it holds one full high and one full low half of every square
# wave, so neither half of d is over-weighted, and it starts after the initial transient
# (phi(0) - phi_d(0) = -1 rad decays like exp(-p t); in Case 6, p = 1, that is 5 % by 3 s).
# About 1 s of wall time per fuzzy run, 0.4 s per PD run.
DURATION = 2 * np.pi + 3.0
WINDOW = 2 * np.pi


@pytest.fixture(scope="module")
def run_case():
    cache: dict = {}

    def run(case, duration: float = DURATION):
        if isinstance(case, str):
            case = get_case(case)
        key = (dataclasses.astuple(case), float(duration))
        if key not in cache:
            cache[key] = example2.simulate(case, duration=duration)
        return cache[key]

    return run


def _window_rms(rec) -> np.ndarray:
    """RMS of ``[theta - theta_d, phi - phi_d]`` over ``t >= T - 2 pi``, shape ``(2,)``."""
    t = rec["t"]
    T = t[-1] + rec.metadata["control_dt"]
    last = t >= T - WINDOW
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


class TestApproximatorIsThePapers:
    def test_sizes(self):
        approx = make_approximator(CASES["case6_fuzzy"])
        assert approx.n_params == 36       # Theta_MR: theta_1..theta_12, Theta_CR: 13..36
        assert approx.rule_count == 9      # 3 rules on phi + 6 on (phi, phidot)
        assert [g.name for g in approx.groups] == ["Theta"]  # (47) projects Theta2 as a whole
        assert approx.groups[0].gamma == 10.0
        assert approx.groups[0].projection.bound == 1600.0
        Y = approx.regressor(np.zeros(2), np.zeros(2), np.ones(2), np.ones(2))
        assert Y.shape == (2, 36)

    def test_regressor_matches_hand_built_blocks(self):
        approx = make_approximator(CASES["case6_fuzzy"])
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

    def test_basis_depends_only_on_phi_and_phidot(self):
        approx = make_approximator(CASES["case6_fuzzy"])
        ones = np.ones(2)
        Y_a = approx.regressor(np.array([0.3, 0.2]), np.array([-1.0, 0.7]), ones, ones)
        Y_b = approx.regressor(np.array([-2.0, 0.2]), np.array([5.0, 0.7]), ones, ones)
        np.testing.assert_array_equal(Y_a, Y_b)  # theta, thetadot are not fuzzy inputs


class TestLawIsCorollary41:
    """One controller call against (48) and (47), with the signals of Example 2 by hand."""

    @pytest.mark.parametrize("name", ["case6_fuzzy", "case7_fuzzy"], ids=["case6", "case7"])
    def test_torque_and_free_update(self, name):
        case = CASES[name]
        dt = 1e-3
        rng = np.random.default_rng(7)
        ctrl = make_controller(case, dt)
        for _ in range(20):
            t = rng.uniform(0, 20)
            z, zd = _random_inputs(rng)
            q = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), *z])
            qd = np.array([zd[0] * np.cos(z[1]), zd[0] * np.sin(z[1]), *zd])
            theta0 = rng.normal(size=36)
            theta0 *= rng.uniform(0, 0.99) * np.sqrt(case.bound) / np.linalg.norm(theta0)
            ctrl.reset(theta0=theta0)
            tau = ctrl.control(t, q, qd, np.full(2, np.nan))
            z_d, zd_d, zdd_d = _reference(t)
            xbar2 = zd - zd_d + case.p * (z - z_d)
            zeta1 = zdd_d - case.p * (zd - zd_d)
            zeta2 = zd_d - case.p * (z - z_d)
            Y = _paper_Y2(z[1], zd[1], zeta1, zeta2)
            # (48) with R^T B = I; roundoff only (measured 7.8e-14 N m for |tau| up to 211).
            np.testing.assert_allclose(tau, Y @ theta0 - case.k0 * xbar2, rtol=1e-12, atol=1e-10)
            # (47) inside the ball: one Euler step of -gamma Y^T xbar2 (measured 8.9e-16).
            np.testing.assert_allclose(ctrl.theta, theta0 - dt * case.gamma * Y.T @ xbar2,
                                       rtol=0, atol=1e-12)
            assert not ctrl.projection_active.any()

    def test_projection_on_the_sphere(self):
        case = CASES["case6_fuzzy"]
        dt, t = 1e-3, 0.4
        ctrl = make_controller(case, dt)
        z, zd = np.array([0.5, 0.3]), np.array([-0.2, 0.4])
        q, qd = np.array([0.0, 0.0, *z]), np.array([-0.2 * np.cos(0.3), -0.2 * np.sin(0.3), *zd])
        z_d, zd_d, zdd_d = _reference(t)
        xbar2 = zd - zd_d + case.p * (z - z_d)
        Y = _paper_Y2(z[1], zd[1], zdd_d - case.p * (zd - zd_d), zd_d - case.p * (z - z_d))
        raw = -case.gamma * Y.T @ xbar2
        on_sphere = np.sqrt(case.bound) * raw / np.linalg.norm(raw)
        # Outward raw update on ||Theta||^2 = M: (47) removes the radial part, which is all
        # of it here, so Theta stays put and the projection is reported active.
        ctrl.reset(theta0=on_sphere)
        ctrl.control(t, q, qd, np.full(2, np.nan))
        np.testing.assert_allclose(ctrl.theta, on_sphere, rtol=1e-12, atol=0)
        assert ctrl.projection_active.all()
        # Inward raw update on the sphere: (47) leaves it alone.
        ctrl.reset(theta0=-on_sphere)
        ctrl.control(t, q, qd, np.full(2, np.nan))
        np.testing.assert_allclose(ctrl.theta, -on_sphere + dt * raw, rtol=0, atol=1e-12)
        assert not ctrl.projection_active.any()
        assert float(ctrl.theta @ ctrl.theta) < case.bound


class TestProjectionBoundInClosedLoop:
    @pytest.mark.parametrize("bound", [1600.0, 25.0], ids=["paper-M1600", "binding-M25"])
    def test_theta_norm_stays_in_ball(self, run_case, bound):
        # M = 1600 is the paper's; Case 6 only reaches ||Theta2||^2 = 29.6 in 9.3 s, so the
        # bound never acts. M = 25 makes it bind (active on 3.7 % of the steps from t = 1.09 s)
        # so the check is not vacuous.
        case = CASES["case6_fuzzy"]
        if bound != case.bound:
            case = dataclasses.replace(case, name=f"case6_fuzzy_M{bound:g}", bound=bound)
        rec = run_case(case)
        norm_sq = rec["theta_norm_sq"][:, 0]
        # The continuous law (47) keeps ||Theta2||^2 <= M exactly; an explicit Euler step
        # tangent to the sphere would overshoot by dt^2 |Thetadot|^2, and euler_step rescales
        # such a step back onto the sphere, leaving roundoff: measured max excess 7e-16 M.
        assert norm_sq.max() <= bound * (1 + 1e-12)
        if bound < 1600:
            assert rec["projection_active"].any()
            assert norm_sq.max() >= bound * (1 - 1e-9)  # it does reach the sphere


class TestTrackingClaims:
    @pytest.mark.parametrize("num", [6, 7], ids=["case6", "case7"])
    def test_fuzzy_beats_pd_only(self, run_case, num):
        fuzzy = _window_rms(run_case(f"case{num}_fuzzy"))
        pd = _window_rms(run_case(f"case{num}_pd"))
        # Measured RMS [theta, phi] over the last period: Case 6 fuzzy [0.050, 0.063] vs PD
        # [0.379, 0.131]; Case 7 fuzzy [0.0079, 0.0106] vs PD [0.050, 0.018]. The PD law
        # leaves the inertia and the disturbance uncompensated; the fuzzy term learns them.
        assert np.all(fuzzy < pd), (fuzzy, pd)

    def test_case7_gains_track_better_than_case6(self, run_case):
        # Theorem 4.1, item 2: larger k0 (and p) shrink the error. Measured Case 7
        # [0.0079, 0.0106] vs Case 6 [0.050, 0.063] rad.
        assert np.all(_window_rms(run_case("case7_fuzzy")) < _window_rms(run_case("case6_fuzzy")))

    def test_window_rms_agrees_with_run_metrics(self, run_case):
        rec = run_case("case6_fuzzy")
        row = run_metrics(rec)
        rms = _window_rms(rec)
        # Same definition of the last period (t >= T - 2 pi); identical up to roundoff.
        assert row["rms_err_theta_last"] == pytest.approx(rms[0], rel=1e-12)
        assert row["rms_err_phi_last"] == pytest.approx(rms[1], rel=1e-12)
        last = rec["t"] >= rec["t"][-1] + 1e-3 - WINDOW
        assert abs(int(last.sum()) - round(WINDOW / 1e-3)) <= 1  # one period of samples
        assert rec.metadata["rule_count"] == 9


class TestDeterminism:
    def test_same_run_twice_is_identical(self):
        a = example2.simulate("case6_fuzzy", duration=1.5)
        b = example2.simulate("case6_fuzzy", duration=1.5)
        assert a.arrays.keys() == b.arrays.keys()
        for name in a.arrays:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
        assert a.metadata == b.metadata


class TestBadInput:
    def test_unknown_case_names_known_cases(self):
        with pytest.raises(KeyError, match=r"'nope'.*case6_fuzzy.*case7_regressor"):
            get_case("nope")
        with pytest.raises(KeyError, match="'nope'"):
            example2.simulate("nope", duration=0.01)

    @pytest.mark.parametrize("control_dt", [1.5e-3, 5e-4], ids=["1.5ms", "0.5ms"])
    def test_control_dt_not_multiple_of_timestep(self, control_dt):
        with pytest.raises(ValueError, match=rf"{control_dt:g} s.*multiple.*timestep 0\.001 s"):
            example2.simulate("case6_fuzzy", duration=0.01, control_dt=control_dt)

    def test_control_dt_multiple_is_accepted(self):
        rec = example2.simulate("case6_pd", duration=0.02, control_dt=2e-3)
        assert rec.metadata["control_dt"] == pytest.approx(2e-3)
        assert rec.metadata["physics_timestep"] == pytest.approx(1e-3)
        assert len(rec["t"]) == 10

    def test_nonpositive_duration(self):
        with pytest.raises(ValueError, match="duration must be a positive"):
            example2.simulate("case6_fuzzy", duration=0.0)
