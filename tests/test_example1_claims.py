"""The qualitative claims of Sec. VI, Example 1, on short MuJoCo runs, and the run plumbing.

Runs last one period of the reference / disturbance plus a second (``PAPER_DURATION`` in
conftest.py, 2 pi + 1 s): long enough that every case has seen both halves of the square-wave
disturbance and the adaptation has acted for a full period, short enough (~0.3-0.8 s of wall
time per case) to keep this file at a few seconds. Errors are RMS of ``q1 - q1_d`` (rad) over
the whole run, over the last full period ``[1, 2 pi + 1)`` (after the initial transient) and
over the first two seconds (speed of convergence).
"""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest

import afc_mj
from afc_mj import example1

FIRST_SECONDS = 2.0


def _tracking_rms(rec, start: float = 0.0, stop: float = np.inf) -> float:
    t = rec["t"]
    w = (t >= start) & (t < stop)
    err = (rec["q_free"] - rec["q_ref"])[w, 0]
    return float(np.sqrt(np.mean(err**2)))


def _windows(paper_duration):
    return {"whole_run": (0.0, np.inf), "last_period": (paper_duration - 2 * np.pi, np.inf)}


@pytest.fixture(scope="module")
def cases(example1_run):
    return {name: example1_run(name) for name in ("case1", "case2", "case3", "case4", "case5")}


@pytest.mark.parametrize("window", ["whole_run", "last_period"])
def test_case3_tracks_much_better_than_case1(cases, paper_duration, window):
    """'The tracking performance in Case 3 with larger gains is much better than in Case 1.'"""
    a, b = _windows(paper_duration)[window]
    rms1, rms3 = _tracking_rms(cases["case1"], a, b), _tracking_rms(cases["case3"], a, b)
    # "Much better" read as at least halving the error; measured ratio 0.14 (0.12 vs 0.85 rad).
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


def test_case5_settles_within_the_first_second(cases):
    # Convergence, not only a smaller RMS: |q1 - q1_d| enters and stays below 0.05 rad within
    # 1 s (measured 0.32 s); neither Case 2 nor Case 4 gets there in this run.
    def settle_time(rec, threshold=0.05):
        above = np.flatnonzero(np.abs(rec["q_free"] - rec["q_ref"])[:, 0] > threshold)
        return 0.0 if above.size == 0 else rec["t"][above[-1]] + rec.metadata["control_dt"]

    assert settle_time(cases["case5"]) < 1.0
    for name in ("case2", "case4"):
        assert settle_time(cases[name]) > 1.0, name


def test_perturbed_surface_keeps_case2_tracking(cases, example1_run):
    """Corollary 3.2 / Fig. 5(j): with phi(q) = 0.2 sin 3t the same law still tracks."""
    rec = example1_run("case2_perturbed")
    # Within 20 % of the fixed-surface Case 2 (measured +2 %: 0.321 vs 0.314 rad).
    assert _tracking_rms(rec) < 1.2 * _tracking_rms(cases["case2"])
    # The surface really moved under the arm and the end effector stayed on it (1e-4 m, the
    # moving-surface requirement of test_arm_physics; measured 4e-6 m).
    assert np.max(np.abs(rec["violation"])) < 1e-4
    assert np.ptp(rec["q"][:, 1]) > 0.1  # q2 = acos(0.1 sin 3t) swings by 0.2 rad


def _bounds(rec):
    """M_theta + delta of every recorded parameter group, from the recorded case fields."""
    case = rec.metadata["case"]
    field = {"ML": "bound_ml", "CL": "bound_cl", "GL": "bound_gl", "masses": "bound_regressor"}
    return np.array([case[field[g]] + case["delta"] for g in rec.metadata["parameter_groups"]])


@pytest.mark.parametrize("name", ["case1", "case2", "case3", "case5"])
def test_projection_bound_holds(cases, name):
    rec = cases[name]
    norms = rec["theta_norm_sq"]
    bounds = _bounds(rec)
    assert norms.shape == (len(rec["t"]), len(bounds))
    # ||theta_g||^2 <= M_g + delta; the Euler step's rescale onto the sphere rounds by ~1 ulp.
    assert np.all(norms <= bounds * (1 + 1e-12)), (norms.max(axis=0), bounds)
    assert norms[0].max() < 1.0  # theta(0) = 0, one step of adaptation


def test_projection_bound_is_exercised(cases):
    # Non-vacuity of test_projection_bound_holds: with the paper's M_theta the fuzzy weights
    # reach the boundary layer (measured: ML and GL of Case 2 at M + delta = 210).
    rec = cases["case2"]
    assert rec["projection_active"].any()
    assert np.any(rec["theta_norm_sq"].max(axis=0) > _bounds(rec) - rec.metadata["case"]["delta"])


# --- plumbing ---------------------------------------------------------------------------------

SHORT = 1.0  # s; determinism and file round trip need no long run


@pytest.fixture(scope="module")
def short_run():
    return example1.simulate("case2", duration=SHORT)


def test_same_run_twice_is_identical(short_run):
    again = example1.simulate("case2", duration=SHORT)
    assert set(again.arrays) == set(short_run.arrays)
    for name, values in short_run.arrays.items():
        np.testing.assert_array_equal(again[name], values, err_msg=name)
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
    assert meta["mujoco_version"] == mujoco.__version__
    assert meta["afc_mj_version"] == afc_mj.__version__
    assert meta["case"] == dataclasses.asdict(example1.CASES["case2"])
    assert meta["steps"] == len(short_run["t"]) == round(SHORT / meta["control_dt"])
    assert meta == short_run.metadata


@pytest.mark.parametrize("filename", ["run.npz", "run"], ids=["with_suffix", "without_suffix"])
def test_save_returns_the_file_it_wrote(short_run, tmp_path, filename):
    # numpy appends ".npz" to a name without it; the returned path must be the written file.
    path = short_run.save(tmp_path / filename)
    assert path.is_file(), f"save() returned {path}, wrote {sorted(tmp_path.iterdir())}"
    loaded = type(short_run).load(path)
    np.testing.assert_array_equal(loaded["q"], short_run["q"])


@pytest.mark.parametrize("duration", [0.0, -1.0, float("nan"), float("inf")],
                         ids=["zero", "negative", "nan", "inf"])
def test_bad_duration_raises(duration):
    with pytest.raises(ValueError, match=r"duration must be a positive"):
        example1.simulate("case2", duration=duration)


def test_duration_shorter_than_a_control_period_raises():
    with pytest.raises(ValueError, match=r"shorter than one control period"):
        example1.simulate("case2", duration=1e-4)


def test_unknown_case_names_the_known_ones():
    with pytest.raises(KeyError, match=r"unknown Example 1 case 'nope'") as excinfo:
        example1.get_case("nope")
    for name in example1.CASES:
        assert name in str(excinfo.value)
    with pytest.raises(KeyError, match=r"'nope'"):
        example1.simulate("nope", duration=SHORT)
