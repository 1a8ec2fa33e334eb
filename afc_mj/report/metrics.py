"""The metrics table: one row per run, columns documented in README.md ("Metrics table").

All errors are taken on the free coordinates (``q1`` for Example 1, ``theta``/``phi`` for
Example 2); "last" means the task's evaluation window at the end of the run (default: the
last disturbance period). Everything is read from the recording and its metadata.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..files import write_text
from ..run.recording import Recording


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _max_abs(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


def per_contact_norm(xy: np.ndarray) -> np.ndarray:
    """``|(x, y)|`` per rolling contact: ``(N, 2k)`` world components to ``(N, k)`` magnitudes."""
    return np.linalg.norm(xy.reshape(len(xy), -1, 2), axis=2)


def _status(meta) -> str:
    """``complete``, ``flagged (causes)`` or ``failed (cause at t)``."""
    if meta["status"] == "failed":
        return f"failed ({meta['fault']['cause']} at {meta['fault']['t']:.3f} s)"
    if meta.get("flags"):
        return "flagged (" + ", ".join(f["cause"] for f in meta["flags"]) + ")"
    return meta["status"]


def run_metrics(rec: Recording) -> dict[str, float | str]:
    """Metrics of one recording (see the README for every column)."""
    meta = rec.metadata
    t = rec["t"]
    last = t >= t[-1] + meta["control_dt"] - meta["window"]
    row: dict[str, float | str] = {
        "example": meta.get("example", meta["plant"]["name"]),
        "case": meta.get("case", meta["controller_class"]),
        "law": meta.get("law", ""),
        "rules": int(meta.get("rule_count", 0)),
        "status": _status(meta),
    }
    err = rec["q_free"] - rec["q_ref"]
    for j, name in enumerate(rec.free_names):
        row[f"rms_err_{name}"] = _rms(err[:, j])
        row[f"max_err_{name}"] = _max_abs(err[:, j])
        row[f"rms_err_{name}_last"] = _rms(err[last, j])
        row[f"max_err_{name}_last"] = _max_abs(err[last, j])
    if "lambda_d" in rec.arrays:
        row["rms_force_err_last"] = _rms(rec["lambda"][last] - rec["lambda_d"][last])
    tau = rec["tau"]
    for j in range(tau.shape[1]):
        row[f"peak_tau{j + 1}"] = _max_abs(tau[:, j])
    if "violation" in rec.arrays:
        row["max_violation"] = _max_abs(rec["violation"])
    if "slip" in rec.arrays:
        slip = per_contact_norm(rec["slip"])
        row["rms_slip"] = _rms(slip)
        row["max_slip"] = _max_abs(slip)
        row["max_friction_ratio"] = _max_abs(rec["friction_ratio"])
        if "contact_force" not in rec.arrays:  # a mobile plant's lambda is its holonomic rows'
            row["peak_lambda"] = _max_abs(per_contact_norm(rec["lambda"]))
    if "projection_active" in rec.arrays:
        active = rec["projection_active"]
        for j, g in enumerate(meta["arrays"]["projection_active"]["labels"]):
            row[f"proj_{g}"] = float(np.mean(active[:, j]))
    return row


def _columns(rows: Sequence[dict]) -> list[str]:
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    return cols


def _fmt(v) -> str:
    if isinstance(v, float):
        return "" if np.isnan(v) else f"{v:.6g}"
    return str(v)


def write_table(rows: Sequence[dict], stem: str | Path) -> tuple[Path, Path]:
    """Write ``stem.csv`` and ``stem.md`` (atomically); a column a row lacks is left empty."""
    stem = Path(stem)
    cols = _columns(rows)
    csv_path, md_path = stem.with_suffix(".csv"), stem.with_suffix(".md")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_fmt(r.get(c, "")) for c in cols])
    write_text(csv_path, buf.getvalue())
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    write_text(md_path, "\n".join(lines) + "\n")
    return csv_path, md_path
