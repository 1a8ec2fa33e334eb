"""The scorecard: per-run metrics, per-cell aggregates, the normalized score, and the Markdown,
CSV and JSON files (with the JSON's schema and a validator) and the comparison figure.

Per run (:func:`run_result`), on the last ``window`` seconds of the run (the cell's evaluation
window: one disturbance period in ``suites/v1.toml``), with ``e = q_free - q_ref`` over every
free coordinate and every row of the window:

* ``rms_err`` = sqrt(mean e^2) (rad or m), ``max_err`` = max |e|;
* ``force_err`` = sqrt(mean (lambda - lambda_d)^2) (holonomic and unilateral plants, the
  plant's lambda units: the paper's for the two-link arms, N for the three-link arm);
* ``effort`` = sqrt(mean tau^2) over every actuator (N m or N; the torque applied, i.e. after
  saturation);
* unilateral plants, over the whole run (every recorded row, also of a failed run):
  ``contact_fraction`` = the fraction of control steps in which the surface pushed, and
  ``max_gap`` = the largest ``l - r`` (m), 0 if the tip never left the surface.

A run that stopped at a fault (``failed``) contributes its cause to the cell's failures and no
tracking, force or effort numbers. Per cell and law over its draws (one, or the Monte Carlo
draws of ``model_error``; :func:`aggregate`): ``rms_err``, ``force_err`` and ``effort`` are means
over the completed draws, ``max_err`` the largest over them, ``failure_rate`` = failed /
draws with the causes counted, ``cvar_rms_err`` = CVaR_alpha of ``rms_err`` over the
completed draws (the mean of the ceil((1 - alpha) N) largest of N values; with one draw, the
value itself), ``contact_fraction`` the mean and ``max_gap`` the largest over all draws.

Score (:data:`SCORE_FORMULA`): ``score = rms_err(law) / rms_err(reference law)`` in the same cell
(the reference is PD in v1): lower is better, the reference scores 1. No score when the law or
the reference failed in any draw of the cell. ``score_force`` is the same ratio of
``force_err``. Overall per law: the geometric mean of its cell scores.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..files import atomic_path, write_text

SCHEMA_ID = "afc_mj.scorecard/1"
SCORE_FORMULA = ("score = rms_err(law) / rms_err(reference law), both the last-period RMS tracking "
                 "error averaged over the cell's completed draws; lower is better, the reference "
                 "scores 1; no score when either law failed in a draw of the cell")
OVERALL_FORMULA = "overall = geometric mean of the law's cell scores (cells without a score left out)"
VALUE_METRICS = ("rms_err", "max_err", "force_err", "effort", "cvar_rms_err", "contact_fraction",
                 "max_gap")
METRIC_DOCS: dict[str, dict[str, str]] = {
    "rms_err": {"unit": "rad or m", "definition": "sqrt(mean e^2) over the evaluation window and the "
                "free coordinates, e = q_free - q_ref; mean over the completed draws"},
    "max_err": {"unit": "rad or m", "definition": "max |e| over the window; largest over the completed "
                "draws"},
    "force_err": {"unit": "the plant's lambda units", "definition": "sqrt(mean (lambda - lambda_d)^2) "
                  "over the window; mean over the completed draws"},
    "effort": {"unit": "N m or N", "definition": "sqrt(mean tau^2) over the window and the actuators "
               "(applied torque); mean over the completed draws"},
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


def run_result(rec) -> dict[str, Any]:
    """The metrics of one recording (module docstring), JSON-ready."""
    meta = rec.metadata
    out: dict[str, Any] = {"status": meta["status"], "cause": None, "t_fault": None,
                           "flags": sorted({f["cause"] for f in meta.get("flags") or []}),
                           "rms_err": None, "max_err": None, "force_err": None, "effort": None,
                           "contact_fraction": None, "max_gap": None}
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
    out["effort"] = _rms(rec["tau"][last])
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
                             "flags": {},
                             **{m: None for m in VALUE_METRICS}, "score": None, "score_force": None}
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
    values = {"rms_err": _mean(r["rms_err"] for r in done), "max_err": _max(r["max_err"] for r in done),
              "force_err": _mean(r["force_err"] for r in done), "effort": _mean(r["effort"] for r in done),
              "cvar_rms_err": cvar([r["rms_err"] for r in done if r["rms_err"] is not None], alpha),
              "contact_fraction": _mean(r["contact_fraction"] for r in runs),
              "max_gap": _max(r["max_gap"] for r in runs)}
    for m, v in values.items():
        if m in cell.metrics:
            entry[m] = v
    return entry


def _ratio(a, b):
    return float(a / b) if a is not None and b is not None and b > 0 else None


def add_scores(results: dict[str, dict], reference: str) -> None:
    """Fill ``score`` and ``score_force`` of every law's entry in one cell (module docstring)."""
    ref = results.get(reference)
    ref_ok = ref is not None and ref["available"] and ref["failure_rate"] == 0
    for entry in results.values():
        if not entry["available"] or entry["failure_rate"] != 0 or not ref_ok:
            continue
        entry["score"] = _ratio(entry["rms_err"], ref["rms_err"])
        entry["score_force"] = _ratio(entry["force_err"], ref["force_err"])


def summary(cells: list[dict], laws: list[str]) -> dict[str, dict]:
    out = {}
    for law in laws:
        entries = [c["results"][law] for c in cells]
        scores = [e["score"] for e in entries if e["score"] is not None and e["score"] > 0]
        out[law] = {"overall_score": float(np.exp(np.mean(np.log(scores)))) if scores else None,
                    "cells_scored": len(scores),
                    "cells_failed": sum(1 for e in entries if e["available"] and e["failure_rate"]),
                    "cells_na": sum(1 for e in entries if not e["available"])}
    return out


# ----------------------------------------------------------------------------- JSON schema

# A failed law's distinct causes with their messages (``details``): at most this many, each
# cut to MAX_DETAIL characters.
MAX_DETAILS, MAX_DETAIL = 5, 300
_NUM = {"type": ["number", "null"]}
_COUNTS = {"type": "object", "additionalProperties": {"type": "integer", "minimum": 1}}
ENTRY_SCHEMA = {
    "type": "object",
    "required": ["available", "note", "draws", "completed", "failure_rate", "causes", "details", "flags",
                 *VALUE_METRICS, "score", "score_force"],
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
        "score": {"type": ["number", "null"], "minimum": 0},
        "score_force": {"type": ["number", "null"], "minimum": 0},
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
                         "reference", "baselines", "cells"],
            "properties": {
                "name": {"type": "string"}, "version": {"type": "string"},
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
            "type": "object", "additionalProperties": False, "required": ["formula", "overall", "reference"],
            "properties": {"formula": {"type": "string"}, "overall": {"type": "string"},
                           "reference": {"type": "string"}},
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
                    "kind": {"enum": ["holonomic", "nonholonomic", "unilateral"]},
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
                "required": ["overall_score", "cells_scored", "cells_failed", "cells_na"],
                "properties": {"overall_score": {"type": ["number", "null"], "minimum": 0},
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
    uses: type, const, enum, required, properties, additionalProperties, items, maxItems,
    minimum, maximum)."""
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
            if e["score"] is not None:
                r = c["results"][ref]
                if r["rms_err"] is None or e["rms_err"] is None or \
                        not math.isclose(e["score"], e["rms_err"] / r["rms_err"], rel_tol=1e-12):
                    errs.append(f"{we}.score: is not rms_err / the reference's rms_err")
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
    return _fmt(e["score"], 3)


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
        f"{doc['score']['overall']}.",
        "",
        "## Summary",
        "",
        "| law | overall score | cells scored | cells with failures | cells n/a |",
        "|---|---|---|---|---|",
    ]
    for law in laws:
        u = doc["summary"][law]
        lines.append(f"| {law} | {_fmt(u['overall_score'], 3)} | {u['cells_scored']} | {u['cells_failed']} "
                     f"| {u['cells_na']} |")
    lines += ["", "## Score per cell", "", "| cell | " + " | ".join(laws) + " |",
              "|---|" + "---|" * len(laws)]
    for c in doc["cells"]:
        lines.append(f"| {c['id']} | " + " | ".join(_score_text(c["results"][law]) for law in laws) + " |")
    lines += ["", "## Metrics per cell", "",
              "Last-period RMS and max tracking error (rad), force error (lambda units), effort (RMS "
              "tau, N m), failures (rate and causes), CVaR of the RMS error over the draws; unilateral "
              "cells: time in contact and the largest gap (m).", "",
              "| cell | law | draws | rms err | max err | force err | effort | failures | CVaR "
              f"{s['alpha']:g} | contact | max gap |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in doc["cells"]:
        for law in laws:
            e = c["results"][law]
            if not e["available"]:
                lines.append(f"| {c['id']} | {law} | - | n/a{': ' + e['note'] if e['note'] else ''} "
                             "| | | | | | | |")
                continue
            fails = "0" if not e["failure_rate"] else f"{e['failure_rate']:.0%} (" + ", ".join(
                f"{k} {n}" for k, n in e["causes"].items()) + ")"
            cf = "-" if e["contact_fraction"] is None else f"{e['contact_fraction']:.1%}"
            lines.append(f"| {c['id']} | {law} | {e['draws']} | {_fmt(e['rms_err'])} | {_fmt(e['max_err'])} "
                         f"| {_fmt(e['force_err'])} | {_fmt(e['effort'])} | {fails} | "
                         f"{_fmt(e['cvar_rms_err'])} | {cf} | {_fmt(e['max_gap'])} |")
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
               "failure_rate", "causes", "rms_err", "max_err", "force_err", "effort", "cvar_rms_err",
               "contact_fraction", "max_gap", "score", "score_force")


def csv_text(doc: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for c in doc["cells"]:
        for law in doc["laws"]:
            e = c["results"][law]
            row = {"suite_version": doc["suite"]["version"], "cell": c["id"], "plant": c["plant"],
                   "condition": c["condition"], "law": law, **e,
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
    ax.set_xlabel(f"score = rms_err / rms_err({doc['score']['reference']}), lower is better\n"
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


def write(doc: dict, out: Path, *, plot: bool = True) -> list[Path]:
    """``out/scorecard.{md,csv,json}``, ``scorecard.schema.json`` and ``scorecard.png``."""
    errs = validate(doc)
    if errs:
        raise ValueError(f"the scorecard does not match its schema: {errs[0]}")
    paths = [write_text(out / "scorecard.md", markdown(doc)),
             write_text(out / "scorecard.csv", csv_text(doc)),
             write_text(out / "scorecard.json", json_text(doc)),
             write_text(out / "scorecard.schema.json", json.dumps(SCHEMA, indent=1) + "\n")]
    if plot:
        paths.append(figure(doc, out / "scorecard.png"))
    return paths
