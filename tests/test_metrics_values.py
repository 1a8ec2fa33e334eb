"""The metrics table (afc_mj/report/metrics.py, README "Metrics table") against hand
computations on short synthetic recordings: the evaluation window by row (an off-by-one
shows), each free coordinate on its own, per-contact norms with three contacts, the status
with its causes, and the CSV's empty cells. No simulation."""

import csv
import math

import numpy as np
import pytest

from afc_mj.report.metrics import per_contact_norm, run_metrics, write_table
from afc_mj.run.recording import Recording

# A power of two: t = k DT and t[-1] + DT - WINDOW are exact, the window is exactly 4 rows.
DT, WINDOW, N = 0.25, 1.0, 12
WIN = slice(N - 4, N)


def _meta(**kw):
    meta = {"status": "complete", "flags": [], "fault": None, "control_dt": DT, "window": WINDOW,
            "controller_class": "Law", "plant": {"name": "p", "joints": ["a", "b", "c"], "free": ["c", "a"]}}
    meta.update(kw)
    return meta


def _holonomic(**meta):
    """e = q_free - q_ref: column c is 10 before the window and 1, 2, 3, 4 in it; column a is 0
    before and 0, -1, 0, -5 in it. lambda - lambda_d = 1, -1, 3, 0 in the window (NaN at t = 0).
    tau peaks at 100 (tau1) and -150 (tau2); the violation at -2e-4."""
    q, q_ref = np.zeros((N, 3)), np.zeros((N, 2))
    q[:, 2] = 10.0
    q[WIN, 2] = [1, 2, 3, 4]
    q[WIN, 0] = [0, -1, 0, -5]
    q[:, 1] = 99.0
    tau = np.full((N, 2), 3.0)
    tau[1, 0], tau[0, 1] = 100.0, -150.0
    lam = np.full((N, 1), 50.0)
    lam[WIN, 0] = [11, 9, 13, 10]
    lam[0, 0] = np.nan
    viol = np.zeros((N, 1))
    viol[3, 0], viol[5, 0] = -2e-4, 1e-4
    arrays = {"t": DT * np.arange(N), "q": q, "q_ref": q_ref, "tau": tau, "lambda": lam,
              "lambda_d": np.full((N, 1), 10.0), "violation": viol}
    return Recording(arrays, _meta(**meta))


def test_errors_per_free_coordinate_whole_run_and_last_window():
    row = run_metrics(_holonomic())
    assert row["rms_err_c"] == pytest.approx(math.sqrt((8 * 100 + 30) / 12), rel=1e-15)
    assert row["max_err_c"] == 10.0
    assert row["rms_err_c_last"] == pytest.approx(math.sqrt(30 / 4), rel=1e-15)
    assert row["max_err_c_last"] == 4.0
    assert row["rms_err_a"] == pytest.approx(math.sqrt(26 / 12), rel=1e-15)
    assert row["max_err_a"] == 5.0 and row["max_err_a_last"] == 5.0  # |-5|
    assert row["rms_err_a_last"] == pytest.approx(math.sqrt(26 / 4), rel=1e-15)
    assert "rms_err_b" not in row  # not a free coordinate


def test_force_torque_and_violation_columns():
    row = run_metrics(_holonomic())
    assert row["rms_force_err_last"] == pytest.approx(math.sqrt(11 / 4), rel=1e-15)
    assert (row["peak_tau1"], row["peak_tau2"]) == (100.0, 150.0)
    assert "peak_tau0" not in row and "peak_tau3" not in row
    assert row["max_violation"] == 2e-4
    assert (row["example"], row["case"], row["law"], row["rules"]) == ("p", "Law", "", 0)


def test_status_names_its_causes():
    assert run_metrics(_holonomic())["status"] == "complete"
    flags = [{"cause": "sliding", "t": 0.5}, {"cause": "lift_off", "t": 1.0}]
    assert run_metrics(_holonomic(status="flagged", flags=flags))["status"] == "flagged (sliding, lift_off)"
    failed = _holonomic(status="failed", fault={"cause": "lost_contact", "t": 1.5, "detail": ""})
    assert run_metrics(failed)["status"] == "failed (lost_contact at 1.500 s)"


def _rolling():
    """Three rolling contacts: slip norms 5 (contact 1, row 2), 10 (contact 2, row 5), 13
    (contact 3, row 9: components 5 and -12); friction force norm 10 (components -6, 8)."""
    slip = np.zeros((N, 6))
    slip[2, 0:2] = 3, 4
    slip[5, 2:4] = 6, 8
    slip[9, 4:6] = 5, -12
    lam = np.zeros((N, 6))
    lam[4, 2:4] = -6, 8
    ratio = np.zeros((N, 3))
    ratio[7, 1] = 0.7
    active = np.zeros((N, 2))
    active[:6, 0] = 1.0
    active[:, 1] = 1.0
    q = np.zeros((N, 3))
    arrays = {"t": DT * np.arange(N), "q": q, "q_ref": np.zeros((N, 2)), "tau": np.ones((N, 2)),
              "lambda": lam, "slip": slip, "friction_ratio": ratio, "projection_active": active}
    return Recording(arrays, _meta(arrays={"projection_active": {"labels": ["theta_c", "theta_m"]}}))


def test_per_contact_norms_with_three_contacts():
    rec = _rolling()
    norms = per_contact_norm(rec["slip"])
    assert norms.shape == (N, 3)
    want = np.zeros((N, 3))
    want[2, 0], want[5, 1], want[9, 2] = 5.0, 10.0, 13.0
    assert np.array_equal(norms, want)
    row = run_metrics(rec)
    assert row["rms_slip"] == pytest.approx(math.sqrt((25 + 100 + 169) / (3 * N)), rel=1e-15)
    assert row["max_slip"] == 13.0  # a norm: the largest component is 12
    assert row["peak_lambda"] == 10.0  # the largest component is 8
    assert row["max_friction_ratio"] == 0.7


def test_projection_fraction_over_the_whole_run():
    row = run_metrics(_rolling())
    assert (row["proj_theta_c"], row["proj_theta_m"]) == (0.5, 1.0)


def test_table_leaves_nan_and_missing_cells_empty(tmp_path):
    rows = [{"case": "x", "rms": 0.125, "bad": float("nan")}, {"case": "y", "rms": 1 / 3, "extra": 2}]
    csv_path, md_path = write_table(rows, tmp_path / "metrics")
    with open(csv_path, newline="") as f:
        got = list(csv.DictReader(f))
    assert got == [{"case": "x", "rms": "0.125", "bad": "", "extra": ""},
                   {"case": "y", "rms": "0.333333", "bad": "", "extra": "2"}]
    assert md_path.read_text().splitlines()[2] == "| x | 0.125 |  |  |"
