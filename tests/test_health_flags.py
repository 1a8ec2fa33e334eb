"""Health flags at their documented thresholds (afc_mj/run/health.py, README "Health checks"),
from both sides, per constraint row and per contact, with the sign of a violation both ways,
and what a flag does to a recording's status. Synthetic recordings: no simulation.

The documented thresholds: |violation| > 1e-3 (m or rad); |lambda| / (mu N) >= 0.99 or a slip
speed > 0.05 m/s; a normal force below 5 % of its own contact's median over the run."""

import numpy as np
import pytest

from afc_mj.run import health
from afc_mj.run.recording import Recording

N = 9
T = 0.01 * np.arange(N)


def _holonomic(violation, status="complete"):
    return Recording({"t": T, "violation": np.asarray(violation, dtype=float)}, {"status": status})


def _rolling(ratio=None, slip=None, normal=None, status="complete"):
    """Two rolling contacts: ratio (N, 2), slip (N, 4) world (x, y) per contact, normal (N, 2)
    with medians 10 N and 100 N."""
    arrays = {"t": T,
              "friction_ratio": np.full((N, 2), 0.5) if ratio is None else ratio,
              "slip": np.zeros((N, 4)) if slip is None else slip,
              "normal_force": np.column_stack([np.full(N, 10.0), np.full(N, 100.0)])
              if normal is None else normal}
    return Recording(arrays, {"status": status})


def _causes(rec):
    return {f["cause"]: f["t"] for f in health.flags(rec)}


def _violations(row, col, value):
    v = np.zeros((N, 2))
    v[row, col] = value
    return v


@pytest.mark.parametrize("value, flagged", [(1e-3, False), (1.0001e-3, True), (-1.0001e-3, True),
                                            (9.999e-4, False), (-9.999e-4, False), (2e-3, True)])
@pytest.mark.parametrize("col", [0, 1])
def test_violation_flag_at_its_threshold_on_each_constraint_row(value, flagged, col):
    got = _causes(_holonomic(_violations(4, col, value)))
    assert got == ({"constraint_violation": T[4]} if flagged else {})


def test_a_flag_gives_the_first_time_it_held():
    v = _violations(6, 0, 5e-3) + _violations(3, 1, -5e-3)
    assert _causes(_holonomic(v)) == {"constraint_violation": T[3]}


@pytest.mark.parametrize("ratio, flagged", [(0.99, True), (0.9899, False), (0.995, True), (1.2, True)])
@pytest.mark.parametrize("contact", [0, 1])
def test_friction_edge_on_each_contact(ratio, flagged, contact):
    r = np.full((N, 2), 0.5)
    r[5, contact] = ratio
    assert _causes(_rolling(ratio=r)) == ({"sliding": T[5]} if flagged else {})


@pytest.mark.parametrize("vx, vy, flagged", [(0.04, 0.04, True), (0.035, 0.035, False), (0.0, 0.0501, True),
                                             (-0.0501, 0.0, True), (0.05, 0.0, False)])
@pytest.mark.parametrize("contact", [0, 1])
def test_slip_speed_is_the_norm_per_contact(vx, vy, flagged, contact):
    # |(0.04, 0.04)| = 0.0566 > 0.05 although each component is below; |(0.035, 0.035)| = 0.0495
    s = np.zeros((N, 4))
    s[2, 2 * contact:2 * contact + 2] = vx, vy
    assert _causes(_rolling(slip=s)) == ({"sliding": T[2]} if flagged else {})


@pytest.mark.parametrize("force, flagged", [(4.99, True), (5.0, False), (20.0, False)])
def test_lift_off_against_the_contacts_own_median(force, flagged):
    # contact 2's median stays 100 N (one row of nine changes): 5 % is 5 N. Against the median
    # of both contacts (55 N, 5 %: 2.75 N) a 4.99 N force would not count.
    n = np.column_stack([np.full(N, 10.0), np.full(N, 100.0)])
    n[7, 1] = force
    assert _causes(_rolling(normal=n)) == ({"lift_off": T[7]} if flagged else {})


def test_lift_off_on_the_first_contact_only():
    n = np.column_stack([np.full(N, 10.0), np.full(N, 100.0)])
    n[1, 0] = 0.4  # < 5 % of 10 N
    assert _causes(_rolling(normal=n)) == {"lift_off": T[1]}


def test_flags_set_the_status_of_a_completed_run_only():
    r = np.full((N, 2), 0.5)
    r[3, 0] = 1.0
    n = np.column_stack([np.full(N, 10.0), np.full(N, 100.0)])
    n[6, 1] = 1.0
    rec = health.apply(_rolling(ratio=r, normal=n))
    assert rec.metadata["status"] == "flagged"
    assert [(f["cause"], f["t"]) for f in rec.metadata["flags"]] == [("sliding", T[3]), ("lift_off", T[6])]
    failed = health.apply(_rolling(ratio=r, status="failed"))
    assert failed.metadata["status"] == "failed" and len(failed.metadata["flags"]) == 1
    clean = health.apply(_rolling())
    assert clean.metadata["status"] == "complete" and clean.metadata["flags"] == []
    assert health.flags(Recording({}, {"status": "failed"})) == []  # stopped before its first row
