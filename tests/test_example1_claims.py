"""The claims of Sec. VI, Example 1, on short MuJoCo runs; the law (22)-(23) by hand; plumbing.

Runs last one period of the reference / disturbance plus a second (``PAPER_DURATION`` in
conftest.py, 2 pi + 1 s): long enough that every case has seen both halves of the square-wave
disturbance and the adaptation has acted for a full period, short enough (well under a
second of wall time per case on the compiled engine). Errors are RMS of ``q1 - q1_d`` (rad)
over the whole run, over the last full period ``[1, 2 pi + 1)`` (after the initial
transient) and over the first two seconds (speed of convergence).

Only the paper's own claims are asserted (l. = line of the extracted paper text):
Case 3 tracks much better than Case 1 (l. 666), Case 2 much better than Case 4 (l. 694),
Case 5 converges fastest (l. 694), the perturbed surface keeps the tracking (l. 700), and
the projection keeps ``||theta||^2 <= M_theta + delta`` (Remark 3.4). Nothing is asserted
about how well a case does in absolute terms, so a better baseline breaks no test.
"""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest

import afc_mj
from afc_mj import paper
from afc_mj.control.build import build_controller
from afc_mj.physics.build import build_plant
from afc_mj.protocols import Observation
from afc_mj.report.metrics import run_metrics
from afc_mj.run.commands import bundled_plant, plant_specs, simulate_case
from afc_mj.run.recording import Recording, spec_json
from afc_mj.run.runs import RunSpec, simulate

FIRST_SECONDS = 2.0


def _tracking_rms(rec, start: float = 0.0, stop: float = np.inf) -> float:
    t = rec["t"]
    w = (t >= start) & (t < stop)
    err = (rec["q_free"] - rec["q_ref"])[w, 0]
    return float(np.sqrt(np.mean(err**2)))


def _windows(paper_duration):
    return {"whole_run": (0.0, np.inf), "last_period": (paper_duration - 2 * np.pi, np.inf)}


@pytest.fixture(scope="module")
def cases(case_run):
    return {name: case_run(name) for name in ("case1", "case2", "case3", "case4", "case5")}


@pytest.mark.parametrize("window", ["whole_run", "last_period"])
def test_case3_tracks_much_better_than_case1(cases, paper_duration, window):
    """'The tracking performance in Case 3 with larger gains is much better than in Case 1.'"""
    a, b = _windows(paper_duration)[window]
    rms1, rms3 = _tracking_rms(cases["case1"], a, b), _tracking_rms(cases["case3"], a, b)
    # "Much better" read as at least halving the error; measured ratio 0.14 / 0.13
    # (0.12 vs 0.85 rad).
    assert rms3 < 0.5 * rms1, (rms3, rms1)


@pytest.mark.parametrize("window", ["whole_run", "last_period"])
def test_case2_fuzzy_tracks_much_better_than_case4_pd(cases, paper_duration, window):
    """'The tracking performance in Case 2 ... is much better than Case 4 without fuzzy.'"""
    a, b = _windows(paper_duration)[window]
    rms2, rms4 = _tracking_rms(cases["case2"], a, b), _tracking_rms(cases["case4"], a, b)
    # At least 25 % smaller; measured ratio 0.50 / 0.48 (0.31 vs 0.63 / 0.65 rad). The
    # margin allows for a different integrator or projection detail, not for a reversal.
    assert rms2 < 0.75 * rms4, (rms2, rms4)


@pytest.mark.parametrize(
    "window", [(0.0, np.inf), (0.0, FIRST_SECONDS)], ids=["whole_run", "first_2s"])
def test_case5_regressor_converges_fastest(cases, window):
    """'The speed of convergence in Case 5 ... is faster than the others' (Fig. 5(h), (i))."""
    rms5 = _tracking_rms(cases["case5"], *window)
    others = {n: _tracking_rms(cases[n], *window) for n in ("case2", "case4")}
    # The known regressor matches (60) exactly, so it should win by a wide margin: asserted
    # 2x, measured 25x / 14x against Case 2 (0.012 vs 0.31 rad; 0.020 vs 0.29 rad).
    for name, rms in others.items():
        assert rms5 < 0.5 * rms, (name, rms5, rms)


def test_perturbed_surface_keeps_case2_tracking(cases, case_run):
    """Corollary 3.2 / Fig. 5(j): with Delta phi = 0.2 sin 3t the same law still tracks."""
    rec = case_run("case2_perturbed")
    # Within 20 % of the fixed-surface Case 2 (measured +2 %: 0.321 vs 0.314 rad).
    assert _tracking_rms(rec) < 1.2 * _tracking_rms(cases["case2"])
    # The end effector stayed on the moving surface (1e-4 m, the moving-surface requirement
    # of test_arm_physics; measured 4e-6 m) ...
    assert np.max(np.abs(rec["violation"])) < 1e-4
    # ... which moved: l. 700, q2 = acos(0.1 sin 3t), a 0.2 rad swing. Measured within 6e-6
    # rad of it at every row; a surface one step late would be 3e-4 rad off (|dq2/dt| <= 0.3).
    t = rec["t"]
    np.testing.assert_allclose(rec["q"][:, 1], np.arccos(0.1 * np.sin(3 * t)), rtol=0, atol=1e-4)
    assert np.ptp(rec["q"][:, 1]) > 0.19
    # The plant completed the initial velocity on the moving surface: qd2(0) = -0.3 rad/s
    # (d/dt acos(0.1 sin 3t) at t = 0), with q1(0) = qd1(0) = 0.
    np.testing.assert_allclose(rec["qd"][0], [0.0, -0.3], rtol=0, atol=1e-9)


def _bounds(rec):
    """M_theta + delta of every recorded parameter group, from the recording's metadata."""
    adaptation = rec.metadata["controller"]["adaptation"]
    bounds = {name: value for name, value in adaptation["bounds"]}
    groups = rec.metadata["arrays"]["theta_norm_sq"]["labels"]
    return np.array([bounds[g] + adaptation["delta"] for g in groups])


@pytest.mark.parametrize("name", ["case1", "case2", "case3", "case5"])
def test_projection_bound_holds(cases, name):
    rec = cases[name]
    norms = rec["theta_norm_sq"]
    bounds = _bounds(rec)
    assert norms.shape == (len(rec["t"]), len(bounds))
    # ||theta_g||^2 <= M_g + delta (Remark 3.4); the Euler step's rescale onto the sphere
    # rounds by ~1 ulp.
    assert np.all(norms <= bounds * (1 + 1e-12)), (norms.max(axis=0), bounds)
    assert norms[0].max() < 1.0  # theta(0) = 0, one step of adaptation


def test_projection_bound_is_exercised(cases):
    # Non-vacuity of test_projection_bound_holds: with the paper's M_theta the fuzzy weights
    # reach the boundary layer (measured: ML and GL of Case 2 at M + delta = 210).
    rec = cases["case2"]
    delta = rec.metadata["controller"]["adaptation"]["delta"]
    assert rec["projection_active"].any()
    assert np.any(rec["theta_norm_sq"].max(axis=0) > _bounds(rec) - delta)


# --- the law of Theorem 3.1, (22)-(23) with (35), by hand ------------------------------------

DT = 1e-3  # the arm's control period (models/arm_circle.toml)


@pytest.fixture(scope="module")
def arm():
    return build_plant(bundled_plant("arm_circle"))


def _controller(arm, name: str, engine: str, **controller_changes):
    c = paper.case(name)
    spec = c.controller
    if controller_changes:
        spec = dataclasses.replace(spec, **controller_changes)
    return build_controller(arm, c.task, spec, engine=engine)


def _observation(rng, lam, t=None):
    """A generic observation: state off the reference, a geometry other than the nominal one
    (so that J and L enter only where (23) and (22) put them)."""
    t = rng.uniform(0, 20) if t is None else t
    return Observation(
        t=t, q=np.array([rng.uniform(-2, 2), rng.uniform(1.0, 2.0)]),
        qd=rng.uniform(-2, 2, size=2), lam=np.asarray(lam, dtype=float),
        q_ref=np.array([np.sin(t)]), qd_ref=np.array([np.cos(t)]), qdd_ref=np.array([-np.sin(t)]),
        lambda_d=np.array([10.0]), J=np.array([[0.3, -1.9]]), L=np.array([[1.0], [0.15]]))


def _signals(obs, p):
    """(16) and Sec. V: xbar1, xbar2, zeta1 = qdd_d - p (qd1 - qd_d), zeta2 = qd_d - p xbar1."""
    q1, qd1 = obs.q[:1], obs.qd[:1]
    xbar1 = q1 - obs.q_ref
    xbar2 = qd1 - obs.qd_ref + p * xbar1
    zeta1 = obs.qdd_ref - p * (qd1 - obs.qd_ref)
    zeta2 = obs.qd_ref - p * xbar1
    return q1, qd1, xbar2, zeta1, zeta2


def _smoothed_projection_step(theta, Y, v, gamma, M, delta, dt):
    """One Euler step of (35): ``thetadot = -gamma Y^T v`` plus, outside the ball
    ``||theta||^2 <= M`` and for ``s = v^T Y theta < 0``, ``gamma (||theta||^2 - M) s /
    (delta ||theta||^2) theta``; also whether the extra term acted."""
    s = float(v @ Y @ theta)
    n2 = float(theta @ theta)
    rate = -gamma * Y.T @ v
    active = n2 > M and s < 0
    if active:
        rate = rate + gamma * (n2 - M) * s / (delta * n2) * theta
    return theta + dt * rate, active


@pytest.mark.parametrize("engine", ["reference", "compiled"])
class TestLawIsTheorem31:
    """One controller call against (23) and (22)/(35) per block ((54)-(56)), by hand.

    ``reference`` is :class:`afc_mj.control.laws.HolonomicController`; ``compiled`` the same
    law on the numba kernels, which the runs use (equal up to summation order)."""

    K = 40.0  # k_lambda of Cases 1-3

    def test_case2_first_calls_with_theta_zero(self, arm, engine):
        ctrl = _controller(arm, "case2", engine)
        ctrl.reset()
        p, k0 = 2.0, 20.0  # Case 2
        rng = np.random.default_rng(11)
        E = np.array([[1.0], [0.0]])  # l. 647: E = [1 0]^T
        lam_c_prev = None
        for step, lam in enumerate([np.nan, 11.3, 7.9, 10.4]):
            obs = _observation(rng, [lam])
            q1, qd1, xbar2, zeta1, zeta2 = _signals(obs, p)
            Y = ctrl.approximator.regressor(q1, qd1, zeta1, zeta2)
            theta = ctrl.theta.copy()
            # The implicit force law: lambda_c = lambda_d at the first call (no measurement
            # yet), then lambda_d - k/(1+k) (lambda - previous lambda_c).
            lam_c = (np.array([10.0]) if step == 0
                     else 10.0 - self.K / (1 + self.K) * (lam - lam_c_prev))
            tau = ctrl.control(obs)
            np.testing.assert_allclose(ctrl.lambda_c, lam_c, rtol=1e-14, atol=1e-13)
            # (23): tau = Y theta - k0 E xbar2 - J^T lambda_c; roundoff of O(10-100) terms.
            expected = Y @ theta - k0 * (E @ xbar2) - obs.J.T @ lam_c
            np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-11)
            if step == 0:  # theta(0) = 0: only the robust part (Remark 3.1)
                np.testing.assert_allclose(tau, -k0 * E @ xbar2 - obs.J.T @ [10.0], rtol=1e-14)
            # (22) inside the balls: one Euler step of -gamma Y^T L xbar2, gamma = 10.
            np.testing.assert_allclose(ctrl.theta, theta - DT * 10.0 * Y.T @ (obs.L @ xbar2),
                                       rtol=0, atol=1e-13)
            lam_c_prev = lam_c
        assert np.any(ctrl.theta != 0)

    def test_case1_smoothed_projection_per_block(self, arm, engine):
        ctrl = _controller(arm, "case1", engine)
        p, k0, gamma, delta = 1.0, 10.0, 10.0, 10.0
        bounds = {"ML": 200.0, "CL": 400.0, "GL": 200.0}  # l. 647
        rng = np.random.default_rng(12)
        obs = _observation(rng, [np.nan])
        q1, qd1, xbar2, zeta1, zeta2 = _signals(obs, p)
        Y = ctrl.approximator.regressor(q1, qd1, zeta1, zeta2)
        v = obs.L @ xbar2
        assert [g.name for g in ctrl.groups] == list(bounds)
        index = {g.name: g.index for g in ctrl.groups}
        # ML in the boundary layer, raw update outward: (35) removes part of it.
        # CL well inside its ball (random direction): the raw update.
        # GL in the boundary layer, raw update inward: the raw update.
        theta0 = np.zeros(ctrl.theta.size)
        for name, sign in (("ML", -1.0), ("GL", 1.0)):
            g = Y[:, index[name]].T @ v
            theta0[index[name]] = sign * np.sqrt(bounds[name] + delta / 2) * g / np.linalg.norm(g)
        cl = rng.normal(size=index["CL"].stop - index["CL"].start)
        theta0[index["CL"]] = 0.5 * np.sqrt(bounds["CL"]) * cl / np.linalg.norm(cl)
        ctrl.reset(theta0=theta0)
        tau = ctrl.control(obs)
        np.testing.assert_allclose(
            tau, Y @ theta0 - k0 * np.array([1.0, 0.0]) * xbar2 - obs.J.T @ [10.0],
            rtol=1e-12, atol=1e-11)
        active = {}
        for name in bounds:
            i = index[name]
            new, active[name] = _smoothed_projection_step(theta0[i], Y[:, i], v, gamma,
                                                          bounds[name], delta, DT)
            assert float(new @ new) <= bounds[name] + delta  # no rescale onto the sphere here
            # One step of (35): roundoff of O(10) weights.
            np.testing.assert_allclose(ctrl.theta[i], new, rtol=0, atol=1e-12, err_msg=name)
        assert active == {"ML": True, "CL": False, "GL": False}
        labels = [g.name for g in ctrl.groups]
        assert dict(zip(labels, ctrl.diagnostics()["projection_active"], strict=True)) == active
        np.testing.assert_allclose(
            ctrl.diagnostics()["theta_norm_sq"],
            [float(ctrl.theta[index[n]] @ ctrl.theta[index[n]]) for n in labels], rtol=1e-14)

    def test_case4_is_the_robust_part_alone(self, arm, engine):
        """l. 681: tau = -k0 E xbar2 - J^T lambda_c."""
        ctrl = _controller(arm, "case4", engine)
        ctrl.reset()
        rng = np.random.default_rng(13)
        assert ctrl.approximator is None and ctrl.theta.size == 0
        for step, lam in enumerate([np.nan, 12.0]):
            obs = _observation(rng, [lam])
            _, _, xbar2, _, _ = _signals(obs, 2.0)
            lam_c = 10.0 if step == 0 else 10.0 - self.K / (1 + self.K) * (12.0 - 10.0)
            np.testing.assert_allclose(ctrl.control(obs),
                                       -20.0 * np.array([1.0, 0.0]) * xbar2 - obs.J.T @ [lam_c],
                                       rtol=1e-14, atol=1e-13)

    def test_literal_force_mode_is_the_printed_law(self, arm, engine):
        """l. 649: lambda_c = lambda_d - k_lambda (lambda - lambda_d), with the measured lambda."""
        ctrl = _controller(arm, "case4", engine, force_mode="literal")
        ctrl.reset()
        rng = np.random.default_rng(14)
        ctrl.control(_observation(rng, [np.nan]))
        np.testing.assert_allclose(ctrl.lambda_c, [10.0], rtol=0)
        ctrl.control(_observation(rng, [10.5]))
        np.testing.assert_allclose(ctrl.lambda_c, [10.0 - 40.0 * 0.5], rtol=1e-15)


# --- plumbing ---------------------------------------------------------------------------------

SHORT = 1.0  # s; determinism and file round trip need no long run


@pytest.fixture(scope="module")
def short_run(case_run):
    return case_run("case2", SHORT)


def test_same_run_twice_is_identical(short_run):
    again = simulate_case("case2", duration=SHORT)  # not the cached run
    assert again is not short_run
    assert set(again.arrays) == set(short_run.arrays)
    for name, values in short_run.arrays.items():
        np.testing.assert_array_equal(again[name], values, err_msg=name)
        assert again[name].dtype == values.dtype, name
    assert again.metadata == short_run.metadata


def test_recording_round_trip_with_plain_numpy(short_run, tmp_path):
    path = short_run.save(tmp_path / "case2.npz")
    assert path.is_file()
    with np.load(path) as z:
        files = set(z.files)
        arrays = {k: z[k] for k in files if k != "metadata"}
        meta = json.loads(str(z["metadata"]))
    assert files == set(short_run.arrays) | {"metadata"}
    for name, values in short_run.arrays.items():
        np.testing.assert_array_equal(arrays[name], values, err_msg=name)
        assert arrays[name].dtype == values.dtype, name
    assert meta == short_run.metadata
    assert meta["mujoco_version"] == mujoco.__version__
    assert meta["afc_mj_version"] == afc_mj.__version__
    assert meta["steps"] == len(short_run["t"]) == round(SHORT / meta["control_dt"])
    assert (meta["status"], meta["fault"]) == ("complete", None)
    assert (meta["example"], meta["case"], meta["law"]) == ("example1", "case2", "fuzzy")
    # The three specs, as data: what the run used, readable without afc_mj.
    case = paper.case("case2")
    assert meta["plant"] == spec_json(bundled_plant("arm_circle"))
    assert meta["task"] == spec_json(case.task)
    assert meta["controller"] == spec_json(case.controller)
    assert meta["controller"]["gains"] == {"p": 2.0, "k0": 20.0, "k_lambda": 40.0}
    assert meta["task"]["lambda_d"] == [10.0]
    assert meta["plant"]["name"] == "arm_circle" and meta["plant"]["free"] == ["q1"]
    assert meta["sources"]["mjcf"] == bundled_plant("arm_circle").mjcf.read_text()
    assert meta["arrays"]["lambda"]["labels"] == ["circle"]
    assert meta["arrays"]["theta_norm_sq"]["labels"] == ["ML", "CL", "GL"]


@pytest.mark.parametrize("filename", ["run.npz", "run"], ids=["with_suffix", "without_suffix"])
def test_save_returns_the_file_it_wrote(short_run, tmp_path, filename):
    # numpy appends ".npz" to a name without it; the returned path must be the written file.
    path = short_run.save(tmp_path / filename)
    assert path.is_file(), f"save() returned {path}, wrote {sorted(tmp_path.iterdir())}"
    loaded = Recording.load(path)
    np.testing.assert_array_equal(loaded["q"], short_run["q"])


def _assert_same_row(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key, value in a.items():
        both_nan = isinstance(value, float) and np.isnan(value) and np.isnan(b[key])
        assert both_nan or value == b[key], key  # bit-identical: the same arrays


def test_run_metrics_from_a_saved_recording_alone(cases, tmp_path):
    """run_metrics needs only the file: the window, the free coordinates, the group labels."""
    rec = cases["case2"]
    loaded = Recording.load(rec.save(tmp_path / "case2.npz"))
    row = run_metrics(loaded)
    _assert_same_row(row, run_metrics(rec))
    # By hand from the arrays: the last window = one disturbance period 2 pi.
    t = loaded["t"]
    last = t >= t[-1] + 1e-3 - 2 * np.pi
    err = loaded["q"][:, 0] - loaded["q_ref"][:, 0]
    assert row["rms_err_q1"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-12)
    assert row["rms_err_q1_last"] == pytest.approx(np.sqrt(np.mean(err[last] ** 2)), rel=1e-12)
    force = loaded["lambda"][last, 0] - 10.0
    assert row["rms_force_err_last"] == pytest.approx(np.sqrt(np.mean(force**2)), rel=1e-12)
    assert row["max_violation"] == pytest.approx(np.max(np.abs(loaded["violation"])), rel=1e-12)
    assert (row["example"], row["case"], row["law"], row["rules"], row["status"]) == (
        "example1", "case2", "fuzzy", 25, "complete")
    assert {f"proj_{g}" for g in ("ML", "CL", "GL")} <= row.keys()


def test_run_metrics_of_a_generic_plant_run(tmp_path):
    """A ``--plant`` run (three_link_arm: its own task and controller tables) and its metrics
    from the saved file alone: two free coordinates, no example/case of the paper."""
    plant, task, (controller,) = plant_specs("three_link_arm")
    rec = simulate(RunSpec(plant, task, controller, plant.name, controller.label), duration=0.3)
    loaded = Recording.load(rec.save(tmp_path / "fuzzy.npz"))
    assert loaded.free_names == ("q1", "q2")
    row = run_metrics(loaded)
    _assert_same_row(row, run_metrics(rec))
    assert (row["example"], row["case"], row["law"], row["status"]) == (
        "three_link_arm", "fuzzy", "fuzzy", "complete")
    err = loaded["q_free"] - loaded["q_ref"]
    for j, name in enumerate(("q1", "q2")):
        assert row[f"rms_err_{name}"] == pytest.approx(np.sqrt(np.mean(err[:, j] ** 2)), rel=1e-12)
        # The run is shorter than the 2 pi window: "last" is the whole run.
        assert row[f"rms_err_{name}_last"] == row[f"rms_err_{name}"]
    assert {"peak_tau1", "peak_tau2", "peak_tau3", "rms_force_err_last", "max_violation",
            "proj_ML", "proj_CL", "proj_GL"} <= row.keys()
    assert row["rms_force_err_last"] == pytest.approx(
        np.sqrt(np.mean((loaded["lambda"][:, 0] + 5.0) ** 2)), rel=1e-12)  # lambda_d = -5 N


@pytest.mark.parametrize("duration", [0.0, -1.0, float("nan"), float("inf")],
                         ids=["zero", "negative", "nan", "inf"])
def test_bad_duration_raises(duration):
    with pytest.raises(ValueError, match=r"duration must be a positive"):
        simulate_case("case2", duration=duration)


def test_duration_shorter_than_a_control_period_raises():
    with pytest.raises(ValueError, match=r"shorter than one control period"):
        simulate_case("case2", duration=1e-4)


def test_unknown_case_names_the_known_ones():
    with pytest.raises(KeyError, match=r"unknown case 'nope'") as excinfo:
        simulate_case("nope", duration=SHORT)
    for c in paper.CASES:
        assert c.name in str(excinfo.value)
