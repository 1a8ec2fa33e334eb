"""Theorem 3.1, item 3, in MuJoCo: the force error is proportional to 1 / (1 + k_lambda).

By PH3 the motion of the reduced model (9) does not depend on ``lambda_c`` (``L^T J^T = 0``),
and the constraint absorbs the commanded force one-to-one, so ``lambda = lambda_c + e`` with
``e`` independent of ``k_lambda``. With the implicit realization of
:mod:`afc_mj.control.force`, ``lambda_c[n] = lambda_d - k/(1+k) e[n-1]`` (``lambda_c[0] =
lambda_d``), hence

    (1 + k) (lambda[n] - lambda_d) = e[n] + k (e[n] - e[n-1]),

the continuous-time 1/(1 + k) law plus a one-step-lag term of size ``k dt de/dt``.

The multiplier is checked against a quantity the controller never computes: the reduced
model's multiplier (:meth:`afc_mj.physics.arm.ArmParameters.reduced_multiplier`, row 2 of
(9) on the nominal circle) from the recorded torque and disturbance. ``e`` is the force
error of the run without force feedback (``k_lambda = 0``, where ``lambda_c = lambda_d``),
again from that closed form; so the law above is checked between *different runs*.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from afc_mj import paper
from afc_mj.control.build import build_controller
from afc_mj.physics.arm import ArmParameters
from afc_mj.physics.build import build_plant
from afc_mj.run.commands import bundled_plant
from afc_mj.run.loop import RunFailed, run
from afc_mj.tasks import Task

K_LAMBDAS = (0.0, 5.0, 10.0, 20.0, 40.0)
CASE2 = paper.case("case2")
LAMBDA_D = 10.0  # Sec. VI, Example 1
# "Steady state": after the first period, from 0.1 s after the square wave's jump at t = 2 pi
# (a jump of d makes e jump, which the one-step-lag term amplifies by k for one sample) to the
# end of the run (2 pi + 1 s, see conftest.PAPER_DURATION).
WINDOW_START = 2 * np.pi + 0.1
# The recorded multiplier against the reduced model (9): MuJoCo's equality is rigid up to
# efc_R ~ 1e-15 (discrete integrator), and the only modelling difference is the 1e-9 kg m^2
# rotational inertia MuJoCo needs on the paper's point masses (models/arm_circle.xml), a
# ~1e-9 relative change of M(q): measured max |difference| 6e-9 for |lambda| up to 12 in every run below.
# 1e-6 is >100x that, and far below any timing slip (the previous row's torque and state
# give a multiplier off by 3e-3 in the median, up to 1.9, in these runs), unit slip (N vs
# paper units: factor 2 sqrt(2)) or sign.
MULTIPLIER_TOL = 1e-6
PARAMS = ArmParameters()


def _controller(k_lambda: float, **changes):
    """Case 2 with another force gain (None: Case 2 itself, so the cached run is shared)."""
    c = CASE2.controller
    if k_lambda == c.gains.k_lambda and not changes:
        return None
    return dataclasses.replace(c, gains=dataclasses.replace(c.gains, k_lambda=k_lambda), **changes)


@pytest.fixture(scope="module")
def runs(case_run, paper_duration):
    assert paper_duration > WINDOW_START + 0.5  # a window of at least 0.5 s
    return {k: case_run("case2", controller=_controller(k)) for k in K_LAMBDAS}


def _reduced_multiplier(rec) -> np.ndarray:
    """lambda of (9) from the recorded state, torque and disturbance of every row."""
    return np.array([PARAMS.reduced_multiplier(q[0], qd[0], tau, d)
                     for q, qd, tau, d in zip(rec["q"], rec["qd"], rec["tau"], rec["d"],
                                              strict=True)])


@pytest.fixture(scope="module")
def independent(runs):
    """The reduced-model multiplier of every run, ``{k: (N,)}``."""
    return {k: _reduced_multiplier(rec) for k, rec in runs.items()}


def _window(rec):
    return rec["t"] >= WINDOW_START


def _rms(x):
    return float(np.sqrt(np.mean(x**2)))


@pytest.mark.parametrize("k", K_LAMBDAS, ids=lambda k: f"k_lambda={k:g}")
def test_recorded_multiplier_is_the_reduced_models(runs, independent, k):
    rec = runs[k]
    # reduced_multiplier holds on the nominal circle q2 = q2* = pi/2, qd2 = 0: the run stays
    # there (measured |q2 - pi/2| 1e-15 rad, |qd2| 1.5e-12 rad/s).
    np.testing.assert_allclose(rec["q"][:, 1], np.pi / 2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec["qd"][:, 1], 0.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec["lambda"][:, 0], independent[k], rtol=MULTIPLIER_TOL,
                               atol=MULTIPLIER_TOL)
    np.testing.assert_array_equal(rec["lambda_d"], LAMBDA_D)
    # Non-vacuity: lambda really moves (the disturbance jumps, e ~ O(1) at k = 0).
    assert np.ptp(independent[k]) > 1.0 / (1 + k)


def test_motion_does_not_depend_on_k_lambda(runs):
    # PH3: lambda_c only enters along J^T, which the rigid constraint absorbs. Trajectories
    # agree to rounding (measured 4e-15 rad); 1e-9 rad would still flag any leak of
    # lambda_c into the motion.
    ref = runs[0.0]
    for k, rec in runs.items():
        np.testing.assert_allclose(rec["q"], ref["q"], rtol=0, atol=1e-9, err_msg=f"k = {k}")
        np.testing.assert_allclose(rec["tau"][:, 0], ref["tau"][:, 0], rtol=0, atol=1e-6,
                                   err_msg=f"k = {k}")  # tau1 has no lambda_c term


@pytest.mark.parametrize("k", K_LAMBDAS[1:], ids=lambda k: f"k_lambda={k:g}")
def test_discrete_force_law_against_the_open_loop_run(independent, k):
    """(1 + k)(lambda_k[n] - lambda_d) = e[n] + k (e[n] - e[n-1]), e from the k = 0 run."""
    e = independent[0.0] - LAMBDA_D        # lambda_c = lambda_d at k = 0, so e = lambda - lambda_d
    err = independent[k] - LAMBDA_D
    expected = np.empty_like(e)
    expected[0] = (1 + k) * e[0]           # first step: no measurement yet, lambda_c = lambda_d
    expected[1:] = e[1:] + k * (e[1:] - e[:-1])
    # Three reduced-model multipliers, each within ~6e-9 of MuJoCo's, weighted by up to
    # 1 + k and k: measured max 2.4e-7 at k = 40 (5e-8 at k = 10); allowed 1e-8 (2 + 2k) x 10.
    # A law off by one step, a wrong gain k/(1+k) or the literal law would be off by O(1).
    np.testing.assert_allclose((1 + k) * err, expected, rtol=0, atol=1e-7 * (2 + 2 * k))


def test_force_error_times_one_plus_k_is_invariant(runs, independent):
    w = _window(runs[0.0])
    scaled = {k: (1 + k) * _rms(lam[w] - LAMBDA_D) for k, lam in independent.items()}
    base = scaled[0.0]
    assert base > 1.0  # non-vacuity: without force feedback the error is O(1) (measured 3.0)
    # The lag term k (e[n] - e[n-1]) perturbs (1 + k) rms by at most k rms(de) (Minkowski);
    # measured rms(de) ~ 0.0096 on this window, i.e. at most 0.39 (13 %) at k = 40, and the
    # measured spread is 0.8 % .. 6.8 % (k = 5 .. 40). 10 % is the stated tolerance of
    # "the same for all k" at dt = 1 ms; the k-resolved bound is checked just below.
    for k, value in scaled.items():
        assert value == pytest.approx(base, rel=0.10), f"k = {k}: {scaled}"
    de = np.diff(independent[0.0], prepend=np.nan)[w]
    for k, value in scaled.items():
        # Slack 1e-6 (1 + k) for the multipliers' model error on O(3) values.
        assert abs(value - base) <= k * _rms(de) + 1e-6 * (1 + k), f"k = {k}"
    # ... and the error really shrinks with k (41x at k = 40 up to the lag term).
    assert _rms(independent[40.0][w] - LAMBDA_D) < _rms(independent[0.0][w] - LAMBDA_D) / 30


def test_implicit_force_error_never_worse_than_open_loop(independent):
    # |err_k[n]| <= |e[n]| / (1 + k) + k/(1 + k) |de[n]| <= max |e| for every sample; e is
    # the k = 0 force error itself. Slack 1e-6 (model error of the multipliers).
    worst_open_loop = np.max(np.abs(independent[0.0] - LAMBDA_D))
    for k, lam in independent.items():
        assert np.max(np.abs(lam - LAMBDA_D)) <= worst_open_loop + 1e-6, f"k = {k}"


# --- the literal (one-step-old) realization ------------------------------------------------

LITERAL_DURATION = 0.02  # 20 control steps: the pitfall shows within ~5


@pytest.fixture
def in_tmp_dir(tmp_path, monkeypatch):
    # MuJoCo writes MUJOCO_LOG.TXT into the working directory when it warns; keep it out of
    # the source tree.
    monkeypatch.chdir(tmp_path)


def test_literal_realization_diverges_at_k_lambda_40(in_tmp_dir, case_run):
    """eps[n] = e - k eps[n-1]: the printed law, used literally, is unstable for k > 1."""
    with pytest.raises(RunFailed) as excinfo:
        case_run("case2", LITERAL_DURATION, controller=_controller(40.0, force_mode="literal"))
    failure = excinfo.value
    # MuJoCo refused a torque above mjMAXVAL = 1e10 (it would zero all controls).
    assert failure.fault.cause == "mujoco_warning", failure.fault
    assert "mjWARN_BADCTRL" in failure.fault.detail
    rec = failure.recording
    assert rec.metadata["status"] == "failed"
    assert rec.metadata["fault"]["cause"] == "mujoco_warning"
    steps = round(LITERAL_DURATION / rec.metadata["control_dt"])
    rows = len(rec["t"])
    assert 2 < rows < steps  # partial: every row up to and including the faulted one
    assert rec.metadata["fault"]["t"] == pytest.approx(rec["t"][-1])
    # Huge force error within a few ms: it grows ~40x per step (|e| ~ 1.9 at the start); the
    # torques are still those of the law (tau2 = 2 lambda_c + ...).
    err = np.abs(rec["lambda"][:, 0] - rec["lambda_d"][:, 0])
    assert err[:6].max() > 1e6, err
    growth = err[2:5] / err[1:4]
    assert np.all(growth > 30), growth
    # The faulted row is the first whose torque MuJoCo could not apply; every earlier one
    # was applied (|tau| < mjMAXVAL).
    assert np.abs(rec["tau"][-1]).max() > 1e10
    assert np.abs(rec["tau"][:-1]).max() < 1e10


def test_divergence_is_not_silently_absorbed_by_mujoco(in_tmp_dir):
    """A run whose torques MuJoCo refused must not come back as a normal recording.

    MuJoCo zeroes *all* controls for a step when one exceeds mjMAXVAL = 1e10 and records
    mjWARN_BADCTRL; the loop, on the plant's own objects, must raise :class:`RunFailed`.
    """
    spec = _controller(40.0, force_mode="literal")
    plant = build_plant(bundled_plant("arm_circle"))
    controller = build_controller(plant, CASE2.task, spec)
    with pytest.raises(RunFailed):
        run(plant, controller, Task(CASE2.task), duration=LITERAL_DURATION)
    assert int(plant.data.warning[mujoco.mjtWarning.mjWARN_BADCTRL].number) > 0


def test_implicit_realization_stays_bounded_at_k_lambda_40(runs):
    rec = runs[40.0]
    first = rec["t"] < LITERAL_DURATION  # the literal law's horizon above
    # Bounded by max |e| (previous tests); here the first-step transient 1.9 is the worst.
    assert np.max(np.abs(rec["lambda"][first] - rec["lambda_d"][first])) < 5.0
    assert np.all(np.isfinite(rec["tau"]))


def test_literal_realization_is_stable_below_one(case_run):
    # The recursion eps[n] = e - k eps[n-1] contracts for k < 1: the pitfall is specific to
    # k_lambda > 1. With k = 0.5 the error stays O(|e|) (measured max 2.6 over 1 s).
    rec = case_run("case2", 1.0, controller=_controller(0.5, force_mode="literal"))
    assert rec.metadata["status"] == "complete"
    assert np.max(np.abs(rec["lambda"] - rec["lambda_d"])) < 10.0
