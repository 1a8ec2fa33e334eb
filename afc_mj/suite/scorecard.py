"""The scorecard: per-run metrics, per-cell aggregates, the normalized scores with their
bootstrap intervals, and the Markdown, CSV and JSON files (with the JSON's schema and a
validator), the comparison figure and one Pareto figure per plant.

Per run (:func:`run_result`), on the last ``window`` seconds of the run (the cell's evaluation
window: one disturbance period in the bundled suites), with ``e = q_free - q_ref`` over every
free coordinate and every row of the window:

* ``rms_err`` = sqrt(mean e^2) (rad or m), ``max_err`` = max |e|;
* ``force_err`` = sqrt(mean (lambda - lambda_d)^2) (holonomic, unilateral and mobile plants,
  the plant's lambda units: the paper's for the two-link arms, N for the others);
* ``effort`` = sqrt(mean tau^2) over every actuator (N m or N; the torque applied, i.e. after
  saturation), ``peak_effort`` = max |tau|;
* ``smoothness`` = sqrt(mean (tau_k - tau_{k-1})^2) over the window's consecutive control steps
  and the actuators (N m per control step): the chattering an actuator cannot follow;
* ``violation``: holonomic and mobile, max |violation| over the window (the plant's m or rad);
  unilateral, the largest penetration max(0, -gap) (m);
* ``slip`` (rolling and mobile plants): the largest slip speed |(slip_x, slip_y)| of a contact pair over the
  window (m/s); ``friction_ratio``: the largest |lambda| / (mu N) (1; above 1 the pair slides);
* unilateral plants, over the whole run (every recorded row, also of a failed run):
  ``contact_fraction`` = the fraction of control steps in which the surface pushed, and
  ``max_gap`` = the largest ``l - r`` (m), 0 if the tip never left the surface.

A run that stopped at a fault (``failed``) contributes its cause to the cell's failures and no
window numbers. Per cell and law over its draws (one, the Monte Carlo draws of ``model_error``,
or the noise seeds of a ``sensor_noise`` cell with ``draws``; :func:`aggregate`): ``rms_err``,
``force_err``, ``effort`` and ``smoothness`` are means over the completed draws (each draw's value
is kept in ``per_draw``), ``max_err``, ``peak_effort``, ``violation``, ``slip`` and
``friction_ratio`` the largest over them, ``failure_rate`` = failed / draws with the causes
counted, ``cvar_rms_err`` = CVaR_alpha of ``rms_err`` over the completed draws (the mean of the
ceil((1 - alpha) N) largest of N values; with one draw, the value itself),
``contact_fraction`` the mean and ``max_gap`` the largest over all draws.

Scores (:func:`add_scores`), each a ratio to the reference law (PD) in the same cell, lower is
better, the reference scoring 1: ``score_tracking`` of ``rms_err``, ``score_force`` of
``force_err``, ``score_effort`` of ``effort``, ``score_smoothness`` of ``smoothness``. The cell's
``score`` is ``score_tracking`` for a ``tracking`` suite (v1, :data:`SCORE_FORMULA`) and the
geometric mean of the axis scores the cell has (:data:`AXES`) for a ``multi_axis`` suite (v2,
:data:`MULTI_FORMULA`), the cost axes (:data:`COST_AXES`: effort, smoothness) counted as
max(1, ratio). No score when the law or the reference failed in any draw of the cell.
Overall per law: the geometric mean of its cell scores. Intervals (:func:`add_intervals`,
:func:`overall_interval`): the 95 % percentile interval of a paired bootstrap over the draws,
:data:`BOOT_B` resamples seeded by :data:`BOOT_SEED` and the cell's id.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..files import atomic_path, write_text

SCHEMA_ID = "afc_mj.scorecard/2"
SCORE_FORMULA = ("score = rms_err(law) / rms_err(reference law), both the last-period RMS tracking "
                 "error averaged over the cell's completed draws; lower is better, the reference "
                 "scores 1; no score when either law failed in a draw of the cell")
MULTI_FORMULA = ("score = geometric mean of the cell's axis scores score_tracking, score_force "
                 "(holonomic, unilateral and mobile cells), max(1, score_effort) and max(1, "
                 "score_smoothness), each the ratio of the law's metric (rms_err, force_err, "
                 "effort, smoothness; means over the cell's draws) to the reference law's (effort "
                 "and smoothness are budgets: free up to the reference's, charged above); lower is "
                 "better, the reference scores 1; no score when either law failed in a draw of "
                 "the cell")
OVERALL_FORMULA = "overall = geometric mean of the law's cell scores (cells without a score left out)"
INTERVAL_TEXT = ("95 % percentile interval of a paired bootstrap: the cell's draws resampled with "
                 "replacement, the same indices for every law, 2000 resamples (seed 20261218 and the "
                 "cell's id); the overall's resamples every cell's draws at once; zero width for a "
                 "single-draw cell (a deterministic run has no sampling error)")
# Score axes: name -> the metric it is the ratio of.
AXES = {"tracking": "rms_err", "force": "force_err", "effort": "effort", "smoothness": "smoothness"}
# Per-draw values kept in the JSON (the bootstrap's and afc-mj compare's inputs).
DRAW_METRICS = tuple(AXES.values())
VALUE_METRICS = ("rms_err", "max_err", "force_err", "effort", "peak_effort", "smoothness", "violation",
                 "slip", "friction_ratio", "cvar_rms_err", "contact_fraction", "max_gap")
SCORE_KEYS = ("score", *(f"score_{a}" for a in AXES))
# Bootstrap: resamples, level, base seed (:func:`resample_indices`).
BOOT_B, BOOT_LEVEL, BOOT_SEED = 2000, 0.95, 20261218
# Cost axes: they count in a cell's score only above the reference's value (max(1, ratio)), as a
# budget: a law that applies no torque at all would otherwise score 0 on effort and win.
COST_AXES = ("effort", "smoothness")
# An axis ratio below this counts as this in a geometric mean (a law with no torque change at
# all in the window, smoothness 0, would otherwise score 0 whatever its other axes).
RATIO_FLOOR = 1e-6
METRIC_DOCS: dict[str, dict[str, str]] = {
    "rms_err": {"unit": "rad or m", "definition": "sqrt(mean e^2) over the evaluation window and the "
                "free coordinates, e = q_free - q_ref; mean over the completed draws"},
    "max_err": {"unit": "rad or m", "definition": "max |e| over the window; largest over the completed "
                "draws"},
    "force_err": {"unit": "the plant's lambda units", "definition": "sqrt(mean (lambda - lambda_d)^2) "
                  "over the window; mean over the completed draws"},
    "effort": {"unit": "N m or N", "definition": "sqrt(mean tau^2) over the window and the actuators "
               "(applied torque); mean over the completed draws"},
    "peak_effort": {"unit": "N m or N", "definition": "max |tau| over the window and the actuators; "
                    "largest over the completed draws"},
    "smoothness": {"unit": "N m (or N) per control step", "definition": "sqrt(mean (tau_k - "
                   "tau_(k-1))^2) over the window's consecutive control steps and the actuators; "
                   "mean over the completed draws"},
    "violation": {"unit": "m or rad", "definition": "holonomic: max |violation| of the constraint over "
                  "the window; unilateral: the largest penetration max(0, -gap); largest over the "
                  "completed draws"},
    "slip": {"unit": "m/s", "definition": "rolling plants: the largest slip speed |(slip_x, slip_y)| of "
             "a contact pair over the window; largest over the completed draws"},
    "friction_ratio": {"unit": "1", "definition": "rolling plants: the largest |lambda| / (mu N) of a "
                       "contact pair over the window (1: at the friction cone's edge); largest over "
                       "the completed draws"},
    "failure_rate": {"unit": "1", "definition": "failed draws / draws (a run stopped at a fault)"},
    "cvar_rms_err": {"unit": "rad or m", "definition": "CVaR_alpha of rms_err over the completed draws: "
                     "mean of the ceil((1 - alpha) N) largest"},
    "contact_fraction": {"unit": "1", "definition": "fraction of the control steps of the whole run in "
                         "which the surface pushed; mean over all draws"},
    "max_gap": {"unit": "m", "definition": "largest l - r over the whole run (0: never left the "
                "surface); largest over all draws"},
}


# ----------------------------------------------------------------------------- one run


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else None


def _maxabs(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else None


# One run's metrics (:func:`run_result`), None where the run or its plant does not give them.
RUN_METRICS = ("rms_err", "max_err", "force_err", "effort", "peak_effort", "smoothness", "violation",
               "slip", "friction_ratio", "contact_fraction", "max_gap")


def run_result(rec) -> dict[str, Any]:
    """The metrics of one recording (module docstring), JSON-ready."""
    meta = rec.metadata
    out: dict[str, Any] = {"status": meta["status"], "cause": None, "t_fault": None,
                           "flags": sorted({f["cause"] for f in meta.get("flags") or []}),
                           **dict.fromkeys(RUN_METRICS)}
    if meta["status"] == "failed":
        out["cause"], out["t_fault"] = meta["fault"]["cause"], float(meta["fault"]["t"])
        out["detail"] = " ".join(str(meta["fault"].get("detail") or "").split()) or None
    if "t" not in rec.arrays or len(rec["t"]) == 0:
        return out
    if "in_contact" in rec.arrays:
        inc, gap = rec["in_contact"][:, 0], rec["gap"][:, 0]
        ok = np.isfinite(inc)
        out["contact_fraction"] = float(np.mean(inc[ok] > 0)) if ok.any() else None
        g = gap[np.isfinite(gap)]
        out["max_gap"] = max(0.0, float(g.max())) if g.size else None
    if meta["status"] == "failed":
        return out
    t = rec["t"]
    last = t >= t[-1] + meta["control_dt"] - meta["window"]
    e = rec["q_free"][last] - rec["q_ref"][last]
    out["rms_err"] = _rms(e)
    out["max_err"] = float(np.max(np.abs(e)))
    if "lambda_d" in rec.arrays:
        out["force_err"] = _rms(rec["lambda"][last] - rec["lambda_d"][last])
    tau = rec["tau"][last]
    out["effort"] = _rms(tau)
    out["peak_effort"] = _maxabs(tau)
    out["smoothness"] = _rms(np.diff(tau, axis=0)) if len(tau) > 1 else None
    if "violation" in rec.arrays:
        out["violation"] = _maxabs(rec["violation"][last])
    elif "gap" in rec.arrays:
        g = rec["gap"][last]
        g = g[np.isfinite(g)]
        out["violation"] = max(0.0, float(-g.min())) if g.size else None
    if "slip" in rec.arrays:
        sl = rec["slip"][last]
        out["slip"] = _maxabs(np.hypot(sl[:, 0::2], sl[:, 1::2]))
    if "friction_ratio" in rec.arrays:
        out["friction_ratio"] = _maxabs(rec["friction_ratio"][last])
    return out


# ----------------------------------------------------------------------------- one cell


def cvar(values: list[float], alpha: float) -> float | None:
    """CVaR_alpha: the mean of the ceil((1 - alpha) N) largest of N values (None if N = 0)."""
    if not values:
        return None
    k = max(1, math.ceil(round((1 - alpha) * len(values), 9)))
    return float(np.mean(sorted(values, reverse=True)[:k]))


def _mean(vals):
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


def _max(vals):
    vals = [v for v in vals if v is not None]
    return float(max(vals)) if vals else None


def aggregate(cell, runs: list[dict[str, Any]] | None, alpha: float, note: str | None = None) -> dict:
    """One law's entry in one cell from its runs' results (None: the law is not available)."""
    entry: dict[str, Any] = {"available": runs is not None, "note": note, "draws": cell.draws,
                             "completed": 0, "failure_rate": None, "causes": {}, "details": [],
                             "flags": {}, **{m: None for m in VALUE_METRICS},
                             **dict.fromkeys(SCORE_KEYS), "score_ci": None, "per_draw": {}}
    if runs is None:
        return entry
    done = [r for r in runs if r["status"] != "failed"]
    entry["completed"] = len(done)
    entry["failure_rate"] = (len(runs) - len(done)) / len(runs)
    for r in runs:
        if r["cause"]:
            entry["causes"][r["cause"]] = entry["causes"].get(r["cause"], 0) + 1
            text = f"{r['cause']}: {r.get('detail') or 'no detail'}"[:MAX_DETAIL]
            if text not in entry["details"] and len(entry["details"]) < MAX_DETAILS:
                entry["details"].append(text)
        for f in r["flags"]:
            entry["flags"][f] = entry["flags"].get(f, 0) + 1
    entry["causes"] = dict(sorted(entry["causes"].items()))
    entry["flags"] = dict(sorted(entry["flags"].items()))

    def over_done(m, how):
        return how(r.get(m) for r in done)

    values = {"rms_err": over_done("rms_err", _mean), "max_err": over_done("max_err", _max),
              "force_err": over_done("force_err", _mean), "effort": over_done("effort", _mean),
              "peak_effort": over_done("peak_effort", _max),
              "smoothness": over_done("smoothness", _mean), "violation": over_done("violation", _max),
              "slip": over_done("slip", _max), "friction_ratio": over_done("friction_ratio", _max),
              "cvar_rms_err": cvar([r["rms_err"] for r in done if r["rms_err"] is not None], alpha),
              "contact_fraction": _mean(r.get("contact_fraction") for r in runs),
              "max_gap": _max(r.get("max_gap") for r in runs)}
    for m, v in values.items():
        if m in cell.metrics:
            entry[m] = v
    entry["per_draw"] = {m: [None if r["status"] == "failed" else r.get(m) for r in runs]
                         for m in DRAW_METRICS if m in cell.metrics}
    return entry


def _ratio(a, b):
    return float(a / b) if a is not None and b is not None and b > 0 else None


def geometric_mean(values) -> float:
    """exp(mean(log v)), each v floored at :data:`RATIO_FLOOR`."""
    return float(np.exp(np.mean(np.log(np.maximum(np.asarray(values, dtype=float), RATIO_FLOOR)))))


def _charged(axis: str, ratio):
    """What an axis ratio counts in a multi-axis score: a cost axis only above 1."""
    return ratio if ratio is None or axis not in COST_AXES else max(1.0, ratio)


def cell_axes(results: dict[str, dict], reference: str, mode: str) -> tuple[str, ...]:
    """The axes a cell's score combines: tracking alone (``tracking``), or every axis whose
    metric the cell scores and the reference's value of which is positive (``multi_axis``)."""
    if mode == "tracking":
        return ("tracking",)
    ref = results[reference]
    return tuple(a for a, m in AXES.items() if ref.get(m) is not None and ref[m] > 0)


def add_scores(results: dict[str, dict], reference: str, mode: str = "tracking") -> None:
    """Fill the scores of every law's entry in one cell (module docstring): the axis ratios
    ``score_<axis>`` and the cell's ``score`` (``mode``: ``tracking`` or ``multi_axis``)."""
    ref = results.get(reference)
    ref_ok = ref is not None and ref["available"] and ref["failure_rate"] == 0
    if not ref_ok:
        return
    axes = cell_axes(results, reference, mode)
    for entry in results.values():
        if not entry["available"] or entry["failure_rate"] != 0:
            continue
        ratios = {a: _ratio(entry.get(m), ref.get(m)) for a, m in AXES.items()}
        entry.update({f"score_{a}": r for a, r in ratios.items()})
        used = [_charged(a, ratios[a]) for a in axes]
        if mode == "tracking":
            entry["score"] = ratios["tracking"]
        else:
            entry["score"] = geometric_mean(used) if used and None not in used else None


# ----------------------------------------------------------------------------- intervals


def resample_indices(cell_id: str, draws: int, b: int = BOOT_B) -> np.ndarray:
    """The bootstrap's draw indices of a cell, shape ``(b, draws)``: ``b`` resamples with
    replacement from ``numpy.random.default_rng([BOOT_SEED, hash of the cell's id])``. The
    same for every law and every scorecard of the cell, which pairs them."""
    key = int(hashlib.sha256(cell_id.encode()).hexdigest()[:12], 16)
    return np.random.default_rng([BOOT_SEED, key]).integers(0, draws, size=(b, draws))


def score_replicates(results: dict[str, dict], law: str, reference: str, mode: str,
                     idx: np.ndarray) -> dict[str, np.ndarray] | None:
    """A law's scores in one cell recomputed on resampled draws ``idx`` ``(B, N)`` from the
    entries' ``per_draw`` values: ``{"score": (B,), "<axis>": (B,), ...}``; None where the
    cell has no score for the law. Row ``b`` resamples the law and the reference alike."""
    e, ref = results[law], results[reference]
    if e.get("score") is None:
        return None
    out = {}
    for a, m in AXES.items():
        x, r = e["per_draw"].get(m), ref["per_draw"].get(m)
        if x is None or r is None or None in x or None in r:
            continue
        num = np.asarray(x, dtype=float)[idx].mean(axis=1)
        den = np.asarray(r, dtype=float)[idx].mean(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[a] = np.where(den > 0, num / den, np.nan)
    axes = cell_axes(results, reference, mode)
    if any(a not in out for a in axes):
        return None
    logs = [np.log(np.maximum(out[a], 1.0 if a in COST_AXES else RATIO_FLOOR)) for a in axes]
    out["score"] = np.exp(np.mean(logs, axis=0)) if mode == "multi_axis" else out["tracking"]
    return out


def interval(samples: np.ndarray, level: float = BOOT_LEVEL) -> list[float] | None:
    """The percentile interval ``[lo, hi]`` of bootstrap samples (None if any is not finite)."""
    samples = np.asarray(samples, dtype=float)
    if not samples.size or not np.all(np.isfinite(samples)):
        return None
    lo, hi = np.percentile(samples, [50 * (1 - level), 50 * (1 + level)])
    return [float(lo), float(hi)]


def cell_replicates(cell: dict, reference: str, mode: str) -> dict[str, dict[str, np.ndarray]]:
    """Every law's score replicates in one scorecard cell (law -> :func:`score_replicates`)."""
    idx = resample_indices(cell["id"], cell["draws"])
    out = {}
    for law in cell["results"]:
        r = score_replicates(cell["results"], law, reference, mode, idx)
        if r is not None:
            out[law] = r
    return out


def add_intervals(cell: dict, reference: str, mode: str) -> None:
    """``score_ci`` of every scored law in a scorecard cell (:func:`interval` of the
    :func:`cell_replicates`); a single-draw cell's is ``[score, score]``."""
    for law, reps in cell_replicates(cell, reference, mode).items():
        e = cell["results"][law]
        ci = interval(reps["score"])
        # the point estimate lies in its interval also where the resampled means round otherwise
        e["score_ci"] = None if ci is None else [min(ci[0], e["score"]), max(ci[1], e["score"])]


def overall_samples(cells: list[dict], law: str, reference: str, mode: str,
                    cell_ids: set[str] | None = None, axis: str = "score") -> np.ndarray | None:
    """Bootstrap samples ``(B,)`` of a law's overall (the geometric mean of its cell scores, or
    of one axis' scores), every cell's draws resampled at once; ``cell_ids``: only those."""
    logs = []
    for c in cells:
        if cell_ids is not None and c["id"] not in cell_ids:
            continue
        if c["results"][law].get("score") is None:
            continue
        r = score_replicates(c["results"], law, reference, mode, resample_indices(c["id"], c["draws"]))
        if r is not None and axis in r:
            logs.append(np.log(np.maximum(r[axis], RATIO_FLOOR)))
    return np.exp(np.mean(logs, axis=0)) if logs else None


def summary(cells: list[dict], laws: list[str], reference: str | None = None,
            mode: str = "tracking") -> dict[str, dict]:
    """Per law: the overall score (geometric mean of the cell scores), its interval
    (``overall_ci``, when ``reference`` is given) and the counts of cells."""
    out = {}
    for law in laws:
        entries = [c["results"][law] for c in cells]
        scores = [e["score"] for e in entries if e["score"] is not None and e["score"] > 0]
        overall = float(np.exp(np.mean(np.log(scores)))) if scores else None
        out[law] = {"overall_score": overall,
                    "cells_scored": len(scores),
                    "cells_failed": sum(1 for e in entries if e["available"] and e["failure_rate"]),
                    "cells_na": sum(1 for e in entries if not e["available"])}
        if reference is not None:
            samples = overall_samples(cells, law, reference, mode) if scores else None
            ci = None if samples is None else interval(samples)
            out[law]["overall_ci"] = None if ci is None else [min(ci[0], overall), max(ci[1], overall)]
    return out


# ----------------------------------------------------------------------------- JSON schema

# A failed law's distinct causes with their messages (``details``): at most this many, each
# cut to MAX_DETAIL characters.
MAX_DETAILS, MAX_DETAIL = 5, 300
_NUM = {"type": ["number", "null"]}
_COUNTS = {"type": "object", "additionalProperties": {"type": "integer", "minimum": 1}}
_CI = {"type": ["array", "null"], "items": {"type": "number", "minimum": 0}, "minItems": 2,
       "maxItems": 2}
ENTRY_SCHEMA = {
    "type": "object",
    "required": ["available", "note", "draws", "completed", "failure_rate", "causes", "details", "flags",
                 *VALUE_METRICS, *SCORE_KEYS, "score_ci", "per_draw"],
    "additionalProperties": False,
    "properties": {
        "available": {"type": "boolean"}, "note": {"type": ["string", "null"]},
        "draws": {"type": "integer", "minimum": 1}, "completed": {"type": "integer", "minimum": 0},
        "failure_rate": {"type": ["number", "null"], "minimum": 0, "maximum": 1},
        "causes": _COUNTS, "flags": _COUNTS,
        "details": {"type": "array", "items": {"type": "string"}, "maxItems": MAX_DETAILS},
        **{m: ({"type": ["number", "null"], "minimum": 0, "maximum": 1}
               if m == "contact_fraction" else {"type": ["number", "null"], "minimum": 0})
           for m in VALUE_METRICS},
        **{k: {"type": ["number", "null"], "minimum": 0} for k in SCORE_KEYS},
        "score_ci": _CI,
        "per_draw": {"type": "object", "additionalProperties": False,
                     "properties": {m: {"type": "array", "items": {"type": ["number", "null"], "minimum": 0}}
                                    for m in DRAW_METRICS}},
    },
}
SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": SCHEMA_ID,
    "title": "afc_mj scorecard (afc-mj evaluate; docs/evaluate.md)",
    "type": "object",
    "required": ["schema", "suite", "controller", "laws", "environment", "score", "metrics", "cells",
                 "summary"],
    "additionalProperties": False,
    "properties": {
        "schema": {"const": SCHEMA_ID},
        "suite": {
            "type": "object", "additionalProperties": False,
            "required": ["name", "version", "base_version", "file", "quick", "selected", "alpha",
                         "reference", "baselines", "cells", "engine", "score"],
            "properties": {
                "name": {"type": "string"}, "version": {"type": "string"},
                "engine": {"type": "string"}, "score": {"enum": ["tracking", "multi_axis"]},
                "base_version": {"type": "string"}, "file": {"type": "string"},
                "quick": {"type": "boolean"}, "selected": {"type": "boolean"},
                "alpha": {"type": "number", "minimum": 0, "maximum": 1},
                "reference": {"type": "string"}, "baselines": {"type": "array", "items": {"type": "string"}},
                "cells": {"type": "integer", "minimum": 1},
            },
        },
        "controller": {
            "type": "object", "additionalProperties": False, "required": ["label", "spec", "builtin"],
            "properties": {"label": {"type": "string"}, "spec": {"type": "string"},
                           "builtin": {"type": "boolean"}},
        },
        "laws": {"type": "array", "items": {"type": "string"}},
        "environment": {
            "type": "object", "additionalProperties": False,
            "required": ["afc_mj_version", "mujoco_version", "numpy_version", "python", "machine",
                         "created"],
            "properties": {k: {"type": "string"} for k in ("afc_mj_version", "mujoco_version",
                                                          "numpy_version", "python", "machine",
                                                          "created")},
        },
        "score": {
            "type": "object", "additionalProperties": False,
            "required": ["mode", "formula", "overall", "reference", "interval"],
            "properties": {"mode": {"enum": ["tracking", "multi_axis"]}, "formula": {"type": "string"},
                           "overall": {"type": "string"}, "reference": {"type": "string"},
                           "interval": {"type": "string"}},
        },
        "metrics": {
            "type": "object",
            "additionalProperties": {
                "type": "object", "additionalProperties": False, "required": ["unit", "definition"],
                "properties": {"unit": {"type": "string"}, "definition": {"type": "string"}},
            },
        },
        "cells": {
            "type": "array",
            "items": {
                "type": "object", "additionalProperties": False,
                "required": ["id", "plant", "condition", "kind", "params", "metrics", "duration", "window",
                             "draws", "specs_hash", "results"],
                "properties": {
                    "id": {"type": "string"}, "plant": {"type": "string"},
                    "condition": {"enum": ["nominal", "perturbed_surface", "disturbance", "model_error",
                                           "sensor_noise", "saturation", "contact_force"]},
                    "kind": {"enum": ["holonomic", "nonholonomic", "unilateral", "mobile"]},
                    "params": {"type": "object"},
                    "metrics": {"type": "array", "items": {"enum": [*METRIC_DOCS]}},
                    "duration": {"type": "number", "minimum": 0},
                    "window": {"type": "number", "minimum": 0},
                    "draws": {"type": "integer", "minimum": 1},
                    "specs_hash": {"type": "string"},
                    "results": {"type": "object", "additionalProperties": ENTRY_SCHEMA},
                },
            },
        },
        "summary": {
            "type": "object",
            "additionalProperties": {
                "type": "object", "additionalProperties": False,
                "required": ["overall_score", "overall_ci", "cells_scored", "cells_failed", "cells_na"],
                "properties": {"overall_score": {"type": ["number", "null"], "minimum": 0},
                               "overall_ci": _CI,
                               "cells_scored": {"type": "integer", "minimum": 0},
                               "cells_failed": {"type": "integer", "minimum": 0},
                               "cells_na": {"type": "integer", "minimum": 0}},
            },
        },
    },
}

_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def _type_ok(v, t: str) -> bool:
    if t == "integer":
        return isinstance(v, int) and not isinstance(v, bool)
    if t == "number":
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    return isinstance(v, _TYPES[t])


def schema_errors(value, schema: dict, where: str = "$") -> list[str]:
    """Errors of ``value`` against ``schema`` (the subset of JSON Schema that :data:`SCHEMA`
    uses: type, const, enum, required, properties, additionalProperties, items, minItems,
    maxItems, minimum, maximum)."""
    errs: list[str] = []
    if "const" in schema and value != schema["const"]:
        return [f"{where}: expected {schema['const']!r}, got {value!r}"]
    if "enum" in schema and value not in schema["enum"]:
        return [f"{where}: expected one of {schema['enum']}, got {value!r}"]
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else types
        if not any(_type_ok(value, t) for t in types):
            return [f"{where}: expected {' or '.join(types)}, got {type(value).__name__} {value!r}"[:200]]
    if _type_ok(value, "number"):
        if "minimum" in schema and value < schema["minimum"]:
            errs.append(f"{where}: {value} < minimum {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            errs.append(f"{where}: {value} > maximum {schema['maximum']}")
    if isinstance(value, dict):
        for k in schema.get("required", []):
            if k not in value:
                errs.append(f"{where}: missing {k!r}")
        props = schema.get("properties", {})
        extra = schema.get("additionalProperties", True)
        for k, v in value.items():
            if k in props:
                errs += schema_errors(v, props[k], f"{where}.{k}")
            elif extra is False:
                errs.append(f"{where}: unexpected {k!r}")
            elif isinstance(extra, dict):
                errs += schema_errors(v, extra, f"{where}.{k}")
    if isinstance(value, list) and len(value) > schema.get("maxItems", len(value)):
        errs.append(f"{where}: more than {schema['maxItems']} items")
    if isinstance(value, list) and len(value) < schema.get("minItems", 0):
        errs.append(f"{where}: fewer than {schema['minItems']} items")
    if isinstance(value, list) and "items" in schema:
        for i, v in enumerate(value):
            errs += schema_errors(v, schema["items"], f"{where}[{i}]")
    return errs


def validate(doc: dict) -> list[str]:
    """Every error of a scorecard document: :data:`SCHEMA`, then the rules the schema cannot
    say (every cell has every law; counts agree; a metric has a value only if the cell scores
    it; scores follow the formula)."""
    errs = schema_errors(doc, SCHEMA)
    if errs:
        return errs
    laws, ref = doc["laws"], doc["suite"]["reference"]
    if doc["controller"]["label"] != laws[0]:
        errs.append("$.laws: the controller's label must come first")
    if len(doc["cells"]) != doc["suite"]["cells"]:
        errs.append("$.suite.cells: does not match the number of cells")
    if set(doc["summary"]) != set(laws):
        errs.append("$.summary: needs one entry per law")
    for i, c in enumerate(doc["cells"]):
        w = f"$.cells[{i}]"
        if set(c["results"]) != set(laws):
            errs.append(f"{w}.results: needs exactly the laws {laws}")
            continue
        if c["id"] != f"{c['plant']}/{c['id'].split('/', 1)[-1]}":
            errs.append(f"{w}.id: must start with the plant's name")
        for law, e in c["results"].items():
            we = f"{w}.results.{law}"
            if e["draws"] != c["draws"]:
                errs.append(f"{we}.draws: differs from the cell's {c['draws']}")
            if not e["available"]:
                if e["completed"] or e["failure_rate"] is not None or \
                        any(e[m] is not None for m in VALUE_METRICS):
                    errs.append(f"{we}: an unavailable law has no results")
                continue
            if not 0 <= e["completed"] <= e["draws"]:
                errs.append(f"{we}.completed: not in [0, draws]")
            if abs(e["failure_rate"] - (1 - e["completed"] / e["draws"])) > 1e-12:
                errs.append(f"{we}.failure_rate: is not 1 - completed / draws")
            if sum(e["causes"].values()) != e["draws"] - e["completed"]:
                errs.append(f"{we}.causes: do not count the failed draws")
            for m in VALUE_METRICS:
                if e[m] is not None and m not in c["metrics"]:
                    errs.append(f"{we}.{m}: a value for a metric the cell does not score")
            errs += _score_errors(we, c, e, c["results"][ref], ref, doc["score"]["mode"])
    return errs


def _score_errors(we: str, cell: dict, e: dict, r: dict, reference: str, mode: str) -> list[str]:
    """The rules of one entry's scores (module docstring) and of its per-draw values."""
    errs = []
    for m, vals in e["per_draw"].items():
        if len(vals) != e["draws"]:
            errs.append(f"{we}.per_draw.{m}: needs one value per draw")
        elif e[m] is not None and not math.isclose(
                float(np.mean([v for v in vals if v is not None])), e[m], rel_tol=1e-9):
            errs.append(f"{we}.per_draw.{m}: its mean over the completed draws is not {m}")
    if e["score"] is None:
        if e["score_ci"] is not None:
            errs.append(f"{we}.score_ci: an interval without a score")
        return errs
    for a, m in AXES.items():
        want = _ratio(e[m], r[m])
        got = e[f"score_{a}"]
        if (got is None) != (want is None) or (
                got is not None and not math.isclose(got, want, rel_tol=1e-12)):
            errs.append(f"{we}.score_{a}: is not {m} / the reference's {m}")
    if mode == "tracking":
        want = _ratio(e["rms_err"], r["rms_err"])
        if want is None or not math.isclose(e["score"], want, rel_tol=1e-12):
            errs.append(f"{we}.score: is not rms_err / the reference's rms_err")
    else:
        axes = cell_axes(cell["results"], reference, mode)
        used = [_charged(a, e[f"score_{a}"]) for a in axes]
        if not used or None in used or not math.isclose(e["score"], geometric_mean(used), rel_tol=1e-12):
            errs.append(f"{we}.score: is not the geometric mean of the axis scores {list(axes)}")
    ci = e["score_ci"]
    if ci is not None and not (ci[0] <= e["score"] * (1 + 1e-12) and e["score"] <= ci[1] * (1 + 1e-12)):
        errs.append(f"{we}.score_ci: must be an interval [lo, hi] around the score")
    return errs


# ----------------------------------------------------------------------------- writers


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _score_text(e: dict) -> str:
    if not e["available"]:
        return "n/a"
    if e["failure_rate"]:
        return f"fail {e['failure_rate']:.0%}"
    if e["score"] is None and e["rms_err"] is not None:
        return "ok (ref. failed)"
    return _fmt(e["score"], 3) + _ci_text(e["score_ci"])


def _ci_text(ci) -> str:
    return "" if ci is None else f" [{_fmt(ci[0], 3)}, {_fmt(ci[1], 3)}]"


def markdown(doc: dict) -> str:
    s, env, laws = doc["suite"], doc["environment"], doc["laws"]
    ctrl = doc["controller"]
    derived = [w for w, on in (("the quick version", s["quick"]), ("a selection of the cells", s["selected"]))
               if on]
    subset = f" ({' and '.join(derived)} of `{s['base_version']}`)" if derived else ""
    lines = [
        f"# Scorecard: {ctrl['label']} on suite {s['name']}",
        "",
        f"Suite `{s['name']}` version `{s['version']}`{subset}, "
        f"{s['cells']} cells, file `{s['file']}`.",
        f"Controller `{ctrl['spec']}`; baselines {', '.join(b for b in laws[1:])}.",
        f"afc_mj {env['afc_mj_version']}, MuJoCo {env['mujoco_version']}, numpy {env['numpy_version']}, "
        f"Python {env['python']}.",
        f"Machine: {env['machine']}",
        f"Created: {env['created']}",
        "",
        f"Score: {doc['score']['formula']} (reference: {doc['score']['reference']}). "
        f"{doc['score']['overall']}. Intervals: {doc['score']['interval']}.",
        "",
        "## Summary",
        "",
        "| law | overall score [95 % interval] | cells scored | cells with failures | cells n/a |",
        "|---|---|---|---|---|",
    ]
    for law in laws:
        u = doc["summary"][law]
        lines.append(f"| {law} | {_fmt(u['overall_score'], 3)}{_ci_text(u['overall_ci'])} | "
                     f"{u['cells_scored']} | {u['cells_failed']} | {u['cells_na']} |")
    lines += ["", "## Score per cell", "", "Score [95 % interval].", "",
              "| cell | " + " | ".join(laws) + " |", "|---|" + "---|" * len(laws)]
    for c in doc["cells"]:
        lines.append(f"| {c['id']} | " + " | ".join(_score_text(c["results"][law]) for law in laws) + " |")
    if doc["score"]["mode"] == "multi_axis":
        lines += ["", "## Axis scores per cell", "",
                  "Ratios to the reference law: tracking, force, effort, smoothness (- where the cell has "
                  "no such axis or no score).", "",
                  "| cell | law | tracking | force | effort | smoothness | score |",
                  "|---|---|---|---|---|---|---|"]
        for c in doc["cells"]:
            for law in laws:
                e = c["results"][law]
                if e["score"] is None:
                    continue
                lines.append(f"| {c['id']} | {law} | " + " | ".join(
                    _fmt(e[f"score_{a}"], 3) for a in AXES) + f" | {_fmt(e['score'], 3)} |")
    lines += ["", "## Metrics per cell", "",
              "Last-period RMS and max tracking error (rad), force error (lambda units), effort (RMS "
              "and peak tau, N m), smoothness (RMS tau change per control step, N m), failures (rate "
              "and causes), CVaR of the RMS error over the draws; constraint health: violation (m or "
              "rad; unilateral: penetration), slip (m/s) and friction ratio of the rolling plants, time "
              "in contact and the largest gap (m) of the unilateral ones.", "",
              "| cell | law | draws | rms err | max err | force err | effort | peak effort | smoothness "
              f"| failures | CVaR {s['alpha']:g} | violation | slip | friction ratio | contact | max gap |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in doc["cells"]:
        for law in laws:
            e = c["results"][law]
            if not e["available"]:
                lines.append(f"| {c['id']} | {law} | - | n/a{': ' + e['note'] if e['note'] else ''} "
                             "| | | | | | | | | | | | |")
                continue
            fails = "0" if not e["failure_rate"] else f"{e['failure_rate']:.0%} (" + ", ".join(
                f"{k} {n}" for k, n in e["causes"].items()) + ")"
            cf = "-" if e["contact_fraction"] is None else f"{e['contact_fraction']:.1%}"
            lines.append(f"| {c['id']} | {law} | {e['draws']} | {_fmt(e['rms_err'])} | {_fmt(e['max_err'])} "
                         f"| {_fmt(e['force_err'])} | {_fmt(e['effort'])} | {_fmt(e['peak_effort'])} | "
                         f"{_fmt(e['smoothness'])} | {fails} | {_fmt(e['cvar_rms_err'])} | "
                         f"{_fmt(e['violation'])} | {_fmt(e['slip'])} | {_fmt(e['friction_ratio'])} | "
                         f"{cf} | {_fmt(e['max_gap'])} |")
    failures = [(c["id"], law, d) for c in doc["cells"] for law in laws
                for d in c["results"][law]["details"]]
    if failures:
        lines += ["", "## Failures", "", "The cause of each failed run, with its message (distinct "
                  "messages per cell and law).", "", "| cell | law | cause |", "|---|---|---|"]
        lines += [f"| {cid} | {law} | {_md_cell(d)} |" for cid, law, d in failures]
    lines += ["", "## Cells", "", "| cell | condition | parameters | duration (s) | window (s) | draws |",
              "|---|---|---|---|---|---|"]
    for c in doc["cells"]:
        params = ", ".join(f"{k} = {_fmt_param(v)}" for k, v in c["params"].items()) or "-"
        lines.append(f"| {c['id']} | {c['condition']} | {params} | {c['duration']:g} | {c['window']:.4g} "
                     f"| {c['draws']} |")
    return "\n".join(lines) + "\n"


def _md_cell(text: str) -> str:
    """Text for a Markdown table cell: one line, pipes escaped."""
    return " ".join(text.split()).replace("|", "\\|")


def _fmt_param(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_fmt_param(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


CSV_COLUMNS = ("suite_version", "cell", "plant", "condition", "law", "available", "draws", "completed",
               "failure_rate", "causes", *VALUE_METRICS, *SCORE_KEYS, "score_lo", "score_hi")


def csv_text(doc: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for c in doc["cells"]:
        for law in doc["laws"]:
            e = c["results"][law]
            ci = e["score_ci"] or [None, None]
            row = {"suite_version": doc["suite"]["version"], "cell": c["id"], "plant": c["plant"],
                   "condition": c["condition"], "law": law, **e, "score_lo": ci[0], "score_hi": ci[1],
                   "causes": ";".join(f"{k}:{n}" for k, n in e["causes"].items())}
            w.writerow(["" if row[k] is None else (repr(row[k]) if isinstance(row[k], float) else row[k])
                        for k in CSV_COLUMNS])
    return buf.getvalue()


def json_text(doc: dict) -> str:
    """Indented, sorted keys: ``created`` and ``machine`` each sit on a line of their own."""
    return json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n"


def figure(doc: dict, path: Path) -> Path:
    """One figure: the score of every law, cell by cell (log scale). x: a draw of the cell
    failed; o: the law completed where the reference failed (no score); no mark: n/a."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells, laws = doc["cells"], doc["laws"]
    n = len(cells)
    fig, ax = plt.subplots(figsize=(8.0, 1.6 + 0.2 * n * max(1.0, len(laws) / 2)))
    height = 0.8 / len(laws)
    colors = ["#d62728", "#1f77b4", "#7f7f7f", "#2ca02c", "#9467bd"]
    scores = [e["score"] for c in cells for e in c["results"].values() if e["score"]]
    lo, hi = min(scores + [1.0]) / 3, max(scores + [1.0]) * 3
    for j, law in enumerate(laws):
        color = colors[j % len(colors)]
        ys = np.arange(n) + (j - (len(laws) - 1) / 2) * height
        vals = [c["results"][law]["score"] for c in cells]
        ax.barh([y for y, v in zip(ys, vals, strict=True) if v], [v - lo for v in vals if v], height=height,
                left=lo, color=color, label=law)
        for y, c in zip(ys, cells, strict=True):
            e = c["results"][law]
            if e["available"] and e["failure_rate"]:
                ax.plot([hi / 1.6], [y], marker="x", color=color, ms=6, mew=2)
            elif e["available"] and e["score"] is None and e["rms_err"] is not None:
                ax.plot([hi / 1.6], [y], marker="o", mfc="none", color=color, ms=6, mew=1.5)
    ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.set_yticks(np.arange(n), [c["id"] for c in cells], fontsize=8)
    ax.set_ylim(n - 0.5, -0.5)
    what = ("rms_err / rms_err({ref})" if doc["score"]["mode"] == "tracking" else
            "geometric mean of the axis ratios to {ref}").format(ref=doc["score"]["reference"])
    ax.set_xlabel(f"score = {what}, lower is better\n"
                  "x: a draw failed;  o: completed where the reference failed;  no bar: n/a",
                  fontsize=8)
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=len(laws), fontsize=8, frameon=False)
    fig.suptitle(f"{doc['controller']['label']} against the baselines, suite {doc['suite']['version']}",
                 fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png", metadata={"Software": None})
    plt.close(fig)
    return path


def pareto_points(doc: dict, plant: str) -> dict[str, dict[str, Any]]:
    """Per law on one plant: the geometric means over the plant's cells the law scored of its
    tracking and effort scores, each with its bootstrap interval (law -> ``{"tracking": x,
    "tracking_ci": [lo, hi], "effort": ..., "effort_ci": ..., "cells": n}``)."""
    ref, mode = doc["suite"]["reference"], doc["score"]["mode"]
    cells = [c for c in doc["cells"] if c["plant"] == plant]
    out = {}
    for law in doc["laws"]:
        scored = [c for c in cells if c["results"][law]["score"] is not None]
        point = {}
        for axis in ("tracking", "effort"):
            vals = [c["results"][law][f"score_{axis}"] for c in scored]
            if not vals or None in vals:
                break
            samples = overall_samples(cells, law, ref, mode, axis=axis)
            point[axis] = geometric_mean(vals)
            point[f"{axis}_ci"] = None if samples is None else interval(samples)
        else:
            if scored:
                out[law] = {**point, "cells": len(scored)}
    return out


def pareto_figure(doc: dict, plant: str, path: Path) -> Path:
    """Tracking score against effort score on one plant, one marker per law with its 95 %
    intervals as error bars (log axes; lower left is better; the reference sits at (1, 1))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = pareto_points(doc, plant)
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    colors = ["#d62728", "#1f77b4", "#7f7f7f", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]
    markers = "osD^vP*X"
    for j, law in enumerate(doc["laws"]):
        if law not in pts:
            continue
        p = pts[law]
        x, y = p["effort"], p["tracking"]
        xerr = [[x - p["effort_ci"][0]], [p["effort_ci"][1] - x]] if p["effort_ci"] else None
        yerr = [[y - p["tracking_ci"][0]], [p["tracking_ci"][1] - y]] if p["tracking_ci"] else None
        ax.errorbar([x], [y], xerr=xerr, yerr=yerr, fmt=markers[j % len(markers)],
                    color=colors[j % len(colors)], ms=7, capsize=3, label=f"{law} ({p['cells']} cells)")
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    for axis, key in ((ax.xaxis, "effort"), (ax.yaxis, "tracking")):
        vals = [1.0] + [v for p in pts.values() for v in (p[key], *(p[f"{key}_ci"] or ()))]
        (ax.set_xscale if key == "effort" else ax.set_yscale)("log")
        # at least 0.5x to 2x around the reference, so that labelled ticks (1, 2, 5 x 10^k) show
        (ax.set_xlim if key == "effort" else ax.set_ylim)(min(vals) / 2.2, max(vals) * 2.2)
        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        axis.set_minor_locator(NullLocator())
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
    ax.axvline(1.0, color="k", lw=0.6, ls=":")
    ax.axhline(1.0, color="k", lw=0.6, ls=":")
    ref = doc["suite"]["reference"]
    ax.set_xlabel(f"effort score = RMS tau / RMS tau({ref})", fontsize=9)
    ax.set_ylabel(f"tracking score = rms_err / rms_err({ref})", fontsize=9)
    ax.set_title(f"{plant}: tracking vs effort (geometric means over its cells, 95 % intervals)\n"
                 f"suite {doc['suite']['version']}; lower left is better", fontsize=8)
    ax.legend(fontsize=7, frameon=False, loc="best")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png", metadata={"Software": None})
    plt.close(fig)
    return path


def write(doc: dict, out: Path, *, plot: bool = True) -> list[Path]:
    """``out/scorecard.{md,csv,json}``, ``scorecard.schema.json``, ``scorecard.png`` and one
    ``pareto_<plant>.png`` per plant (those with a scored law)."""
    errs = validate(doc)
    if errs:
        raise ValueError(f"the scorecard does not match its schema: {errs[0]}")
    paths = [write_text(out / "scorecard.md", markdown(doc)),
             write_text(out / "scorecard.csv", csv_text(doc)),
             write_text(out / "scorecard.json", json_text(doc)),
             write_text(out / "scorecard.schema.json", json.dumps(SCHEMA, indent=1) + "\n")]
    if plot:
        paths.append(figure(doc, out / "scorecard.png"))
        for plant in dict.fromkeys(c["plant"] for c in doc["cells"]):
            if pareto_points(doc, plant):
                paths.append(pareto_figure(doc, plant, out / f"pareto_{plant}.png"))
    return paths
