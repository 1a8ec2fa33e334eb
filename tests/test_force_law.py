"""Theorem 3.1, item 3, in MuJoCo: the steady force error is proportional to 1 / (1 + k_lambda).

By PH3 the motion of the reduced model (9) does not depend on ``lambda_c`` (``L^T J^T = 0``),
and the constraint absorbs the commanded force one-to-one, so ``lambda = lambda_c + e`` with
``e`` independent of ``k_lambda``. With the implicit realization of :mod:`afc_mj.force`,
``lambda_c[n] = lambda_d - k/(1+k) e[n-1]``, hence exactly

    (1 + k) (lambda[n] - lambda_d) = e[n] + k (e[n] - e[n-1]),

the continuous-time 1/(1 + k) law plus a one-step-lag term of size ``k dt de/dt``.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from afc_mj import example1
from afc_mj.simulate import SimulationDiverged, run

K_LAMBDAS = (0.0, 5.0, 10.0, 20.0, 40.0)
CASE2 = example1.CASES["case2"]
# "Steady state": after the first period, from 0.1 s after the square wave's jump at t = 2 pi
# (a jump of d makes e jump, which the one-step-lag term amplifies by k for one sample) to the
# end of the run (2 pi + 1 s, see conftest.PAPER_DURATION).
WINDOW_START = 2 * np.pi + 0.1


@pytest.fixture(scope="module")
def runs(example1_run, paper_duration):
    assert paper_duration > WINDOW_START + 0.5  # a window of at least 0.5 s
    return {k: example1_run(example1.with_k_lambda(CASE2, k)) for k in K_LAMBDAS}


def _window(rec):
    return rec["t"] >= WINDOW_START


def _force_error(rec):
    return (rec["lambda"] - rec["lambda_d"])[:, 0]


def _e(rec):
    """The part of the multiplier not commanded by this controller, ``lambda - lambda_c``."""
    return (rec["lambda"] - rec["lambda_c"])[:, 0]


def _rms(x):
    return float(np.sqrt(np.mean(x**2)))


def test_motion_does_not_depend_on_k_lambda(runs):
    # PH3: lambda_c only enters along J^T, which the rigid constraint absorbs. MuJoCo's
    # equality is rigid up to efc_R ~ 1e-15, so trajectories agree to rounding (measured
    # 4e-15 rad); 1e-9 rad would still flag any leak of lambda_c into the motion.
    ref = runs[0.0]
    for k, rec in runs.items():
        np.testing.assert_allclose(rec["q"], ref["q"], rtol=0, atol=1e-9, err_msg=f"k = {k}")
        np.testing.assert_allclose(rec["tau"][:, 0], ref["tau"][:, 0], rtol=0, atol=1e-6,
                                   err_msg=f"k = {k}")  # tau1 has no lambda_c term
        # e = lambda - lambda_c is k-independent (measured 1e-8 in paper units, from the
        # constraint's residual compliance times tau2 ~ 2 k lambda); 1e-6 of |e| ~ 10.
        np.testing.assert_allclose(_e(rec), _e(ref), rtol=0, atol=1e-6, err_msg=f"k = {k}")


@pytest.mark.parametrize("k", K_LAMBDAS[1:], ids=lambda k: f"k_lambda={k:g}")
def test_discrete_force_error_identity(runs, k):
    rec = runs[k]
    e = _e(rec)
    lhs = (1 + k) * _force_error(rec)[1:]
    rhs = e[1:] + k * (e[1:] - e[:-1])
    # Exact algebra of the implicit law on recorded float64 values of O(10): rounding of a
    # few operations scaled by (1 + k) ~ 40; 1e-9 is ~1e4 ulps.
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-9)


def test_force_error_times_one_plus_k_is_invariant(runs):
    w = _window(runs[0.0])
    scaled = {k: (1 + k) * _rms(_force_error(rec)[w]) for k, rec in runs.items()}
    base = scaled[0.0]
    assert base > 1.0  # non-vacuity: without force feedback the error is O(1) (measured 3.0)
    # The lag term k (e[n] - e[n-1]) perturbs (1 + k) rms by at most k rms(de) (Minkowski);
    # measured rms(de) ~ 0.0096 on this window, i.e. at most 0.39 (13 %) at k = 40, and
    # the measured spread is 0.8 % .. 6.8 % (k = 5 .. 40). 10 % is the stated tolerance of
    # "the same for all k" at dt = 1 ms; the k-resolved bound is checked just below.
    for k, value in scaled.items():
        assert value == pytest.approx(base, rel=0.10), f"k = {k}: {scaled}"
    de = np.diff(_e(runs[0.0]), prepend=np.nan)[w]
    for k, value in scaled.items():
        # Rounding slack 1e-9 on O(3) values.
        assert abs(value - base) <= k * _rms(de) + 1e-9, f"k = {k}"
    # ... and the error really shrinks with k (41x at k = 40 up to the lag term).
    assert _rms(_force_error(runs[40.0])[w]) < _rms(_force_error(runs[0.0])[w]) / 30


def test_implicit_force_error_never_worse_than_open_loop(runs):
    # |err_k[n]| <= |e[n]| / (1 + k) + k/(1 + k) |de[n]| <= max |e| for every sample; e is
    # the k = 0 force error itself. Rounding slack 1e-9.
    worst_open_loop = np.max(np.abs(_force_error(runs[0.0])))
    for k, rec in runs.items():
        assert np.max(np.abs(_force_error(rec))) <= worst_open_loop + 1e-9, f"k = {k}"


# --- the literal (one-step-old) realization ------------------------------------------------

LITERAL_DURATION = 0.02  # 20 control steps: the pitfall shows within ~5


def _literal_case(k_lambda: float):
    return dataclasses.replace(example1.with_k_lambda(CASE2, k_lambda), force_mode="literal")


@pytest.fixture
def in_tmp_dir(tmp_path, monkeypatch):
    # MuJoCo writes MUJOCO_LOG.TXT into the working directory when it warns; keep it out of
    # the source tree.
    monkeypatch.chdir(tmp_path)


def test_literal_realization_diverges_at_k_lambda_40(in_tmp_dir):
    """eps[n] = e - k eps[n-1]: the naive law is unstable for k_lambda > 1."""
    try:
        rec = example1.simulate(_literal_case(40.0), duration=LITERAL_DURATION)
    except SimulationDiverged:
        return  # reported as divergence: the documented outcome
    err = np.abs(_force_error(rec))
    # Huge force error within a few ms: it grows ~40x per step (|e| ~ 2 at the start).
    assert err[:6].max() > 1e6, err[:8]
    growth = err[2:5] / err[1:4]
    assert np.all(growth > 30), growth


def test_implicit_realization_stays_bounded_at_k_lambda_40(example1_run):
    rec = example1_run(example1.with_k_lambda(CASE2, 40.0), duration=LITERAL_DURATION)
    # Bounded by max |e| (previous test); here the first-step transient ~1.9 is the worst.
    assert np.max(np.abs(_force_error(rec))) < 5.0
    assert np.all(np.isfinite(rec["tau"]))


def test_literal_realization_is_stable_below_one(example1_run):
    # The recursion eps[n] = e - k eps[n-1] contracts for k < 1: the pitfall is specific to
    # k_lambda > 1. With k = 0.5 the error stays O(|e|) (measured max 2.6 over 1 s).
    rec = example1_run(_literal_case(0.5), duration=1.0)
    assert np.max(np.abs(_force_error(rec))) < 10.0


def test_divergence_is_not_silently_absorbed_by_mujoco(in_tmp_dir):
    """A run whose torques MuJoCo refused must not come back as a normal recording.

    MuJoCo zeroes *all* controls for a step when one exceeds mjMAXVAL = 1e10 and records
    mjWARN_BADCTRL; the recorded ``tau`` then is not what the plant received. ``run`` must
    either raise :class:`SimulationDiverged` or have had every torque applied.
    """
    case = _literal_case(40.0)
    plant = example1.make_plant(case)
    controller = example1.make_controller(case, plant.control_dt)
    q0, qd0 = example1.initial_state(case)
    try:
        run(plant, controller, duration=LITERAL_DURATION, disturbance=example1.disturbance(),
            q0=q0, qd0=qd0, lambda_d=lambda t: np.array([case.lambda_d]))
    except SimulationDiverged:
        return
    bad_ctrl = int(plant.data.warning[mujoco.mjtWarning.mjWARN_BADCTRL].number)
    assert bad_ctrl == 0, (
        f"run() returned normally although MuJoCo discarded the torques {bad_ctrl} time(s) "
        "(mjWARN_BADCTRL)"
    )
