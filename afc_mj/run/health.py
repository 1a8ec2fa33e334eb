"""Health flags read from a finished recording: conditions that do not stop a run but make
its numbers suspect. The plants stop a run themselves on faults (non-finite state, MuJoCo
warnings, a near-singular partition, a lost contact: :class:`afc_mj.protocols.Fault`).

Each flag has a threshold, stated here and in README.md ("Health checks"):

* ``constraint_violation``: ``max |violation| > VIOLATION_TOL`` (holonomic; m or rad). The
  bundled near-rigid equalities stay below 1e-5 (4e-6 m behind the perturbed circle).
* ``sliding``: a rolling contact at the friction cone's edge, ``|lambda| / (mu N) >=
  FRICTION_EDGE``, or slipping faster than ``SLIP_TOL`` (m/s): the rolling constraint (11)
  no longer holds. The paper's wheel keeps ``|lambda| / (mu N) <= 0.38`` and slips at most
  2e-3 m/s.
* ``lift_off``: a rolling contact's normal force below ``LIFT_FRACTION`` of its median over
  the run (near lift-off; rolling is then not enforced).

A flagged recording gets ``metadata["status"] = "flagged"`` and ``metadata["flags"]``, one
entry per cause with the first time it held.
"""

from __future__ import annotations

import numpy as np

from .recording import Recording

VIOLATION_TOL = 1e-3  # m or rad
FRICTION_EDGE = 0.99  # |lambda| / (mu N)
SLIP_TOL = 0.05  # m/s
LIFT_FRACTION = 0.05  # of the median normal force


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def flags(rec: Recording) -> list[dict]:
    """The health flags of ``rec`` (module docstring), each ``{cause, t, detail}``."""
    if "t" not in rec:  # stopped before its first row
        return []
    t = rec["t"]
    out = []
    if "violation" in rec and len(t):
        v = np.abs(rec["violation"]).max(axis=1)
        first = _first(t, v > VIOLATION_TOL)
        if first is not None:
            out.append({"cause": "constraint_violation", "t": first,
                        "detail": f"|violation| reached {v.max():.3g} > {VIOLATION_TOL:g}"})
    if "friction_ratio" in rec and len(t):
        ratio = rec["friction_ratio"]
        slip = np.linalg.norm(rec["slip"].reshape(len(t), -1, 2), axis=2)
        bad = (ratio >= FRICTION_EDGE).any(axis=1) | (slip > SLIP_TOL).any(axis=1)
        first = _first(t, bad)
        if first is not None:
            out.append({"cause": "sliding", "t": first,
                        "detail": f"max |lambda|/(mu N) = {np.nanmax(ratio):.3g} (edge "
                                  f"{FRICTION_EDGE:g}), max slip {slip.max():.3g} m/s (limit "
                                  f"{SLIP_TOL:g}) in {bad.mean():.1%} of the steps"})
        normal = rec["normal_force"]
        low = normal < LIFT_FRACTION * np.median(normal, axis=0)
        first = _first(t, low.any(axis=1))
        if first is not None:
            out.append({"cause": "lift_off", "t": first,
                        "detail": f"normal force below {LIFT_FRACTION:.0%} of its median in "
                                  f"{low.any(axis=1).mean():.1%} of the steps"})
    return out


def apply(rec: Recording) -> Recording:
    """Set the recording's flags and, for a run that completed, status ``flagged``."""
    found = flags(rec)
    rec.metadata["flags"] = found
    if found and rec.metadata["status"] == "complete":
        rec.metadata["status"] = "flagged"
    return rec
