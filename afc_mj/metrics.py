"""The metrics table: one row per run, columns documented in README.md ("Metrics table").

All errors are taken on the free coordinates (``q1`` for Example 1, ``theta``/``phi`` for
Example 2); "last" means the final disturbance period, ``t >= T - 2 pi``.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .simulate import Recording

LAST_PERIOD = 2 * np.pi  # s, the period of the square-wave disturbances


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _max_abs(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


def per_contact_norm(xy: np.ndarray) -> np.ndarray:
    """``|(x, y)|`` per rolling contact: ``(N, 2k)`` world components to ``(N, k)`` magnitudes."""
    return np.linalg.norm(xy.reshape(len(xy), -1, 2), axis=2)


def run_metrics(rec: Recording) -> dict[str, float | str]:
    """Metrics of one recording (see the README for every column)."""
    meta = rec.metadata
    t = rec["t"]
    last = t >= t[-1] + meta["control_dt"] - LAST_PERIOD
    row: dict[str, float | str] = {
        "example": meta.get("example", ""),
        "case": meta.get("case", {}).get("name", ""),
        "law": meta.get("case", {}).get("law", ""),
        "rules": int(meta.get("rule_count", 0)),
    }
    err = rec["q_free"] - rec["q_ref"]
    for j, name in enumerate(meta["free_coordinates"]):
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
        row["peak_lambda"] = _max_abs(per_contact_norm(rec["lambda"]))
    if "projection_active" in rec.arrays:
        active = rec["projection_active"]
        for j, g in enumerate(meta["parameter_groups"]):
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
    """Write ``stem.csv`` and ``stem.md``; a column a row lacks is left empty."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    cols = _columns(rows)
    csv_path, md_path = stem.with_suffix(".csv"), stem.with_suffix(".md")
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([_fmt(r.get(c, "")) for c in cols])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    md_path.write_text("\n".join(lines) + "\n")
    return csv_path, md_path
