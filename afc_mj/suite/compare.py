"""``afc-mj compare A/scorecard.json B/scorecard.json``: is the difference between two scores real?

Per cell and overall, the difference ``B - A`` of the two laws' scores (lower is better, so a
negative difference means B's law scores better) with its 95 % paired-bootstrap interval: the
same resampled draw indices for both scorecards (:func:`afc_mj.suite.scorecard.resample_indices`,
seeded by the cell's id), since both ran the same plants, the same noise seeds and the same
reference. A difference is significant at 95 % when its interval excludes 0. A single-draw
cell's difference is a deterministic number with a zero-width interval: any nonzero
difference there is significant, being no sampling error but a different run.

The laws compared are, by default, each scorecard's evaluated controller (``controller.label``);
``--law`` names one law of both, ``--law-a``/``--law-b`` one of each. The two scorecards must
be of the same suite version (``suite.version``) and engine (``suite.engine``, the MuJoCo minor
version): anything else is refused with one line naming the file and the field, as are a
missing file, a file that is not JSON and one that does not match the schema (exit status 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from . import scorecard as sc

EXIT_OK, EXIT_BAD_INPUT = 0, 2


class CompareError(Exception):
    """Bad input: one line naming the file and the field."""


def load(path: Path) -> dict[str, Any]:
    """A scorecard document, checked against its schema (:class:`CompareError` if not)."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise CompareError(f"{path}: file not found") from None
    except OSError as err:
        raise CompareError(f"{path}: cannot read it: {err.strerror or err}") from None
    try:
        doc = json.loads(text)
    except ValueError as err:
        raise CompareError(f"{path}: not JSON: {' '.join(str(err).split())}") from None
    if not isinstance(doc, dict):
        raise CompareError(f"{path}: $: expected a scorecard object, got {type(doc).__name__}")
    errs = sc.validate(doc)
    if errs:
        raise CompareError(f"{path}: {errs[0]} (schema {sc.SCHEMA_ID}; {len(errs)} error(s))")
    return doc


def _check_pair(a: dict, b: dict, path_b: Path) -> None:
    for field in ("version", "engine"):
        if a["suite"][field] != b["suite"][field]:
            raise CompareError(f"{path_b}: suite.{field}: {b['suite'][field]!r} differs from the first "
                               f"scorecard's {a['suite'][field]!r}; scores compare only within one suite "
                               "version and engine")
    ida = [(c["id"], c["draws"]) for c in a["cells"]]
    idb = [(c["id"], c["draws"]) for c in b["cells"]]
    if ida != idb:
        raise CompareError(f"{path_b}: cells: the cells or their draws differ from the first scorecard's")


def _law(doc: dict, law: str | None, path: Path, option: str) -> str:
    law = law or doc["controller"]["label"]
    if law not in doc["laws"]:
        raise CompareError(f"{path}: laws: no law {law!r} ({option}; the scorecard has "
                           f"{', '.join(doc['laws'])})")
    return law


def _diff(sa: np.ndarray | None, sb: np.ndarray | None, a: float | None, b: float | None) -> dict:
    if a is None or b is None or sa is None or sb is None:
        return {"a": a, "b": b, "diff": None, "ci": None, "significant": None}
    ci = sc.interval(sb - sa)
    diff = b - a
    if ci is not None:  # the point difference lies in its interval (rounding of the resamples)
        ci = [min(ci[0], diff), max(ci[1], diff)]
    return {"a": a, "b": b, "diff": diff, "ci": ci,
            "significant": None if ci is None else bool(ci[0] > 0 or ci[1] < 0)}


def compare(a: dict, b: dict, law_a: str, law_b: str) -> dict[str, Any]:
    """Per cell (by id) and overall: both scores, ``diff`` = B - A, its interval ``ci`` and
    ``significant`` (the interval excludes 0); None where either law has no score."""
    ref, mode = a["suite"]["reference"], a["score"]["mode"]
    cells, common = {}, set()
    for ca, cb in zip(a["cells"], b["cells"], strict=True):
        idx = sc.resample_indices(ca["id"], ca["draws"])
        ra = sc.score_replicates(ca["results"], law_a, ref, mode, idx)
        rb = sc.score_replicates(cb["results"], law_b, ref, mode, idx)
        cells[ca["id"]] = _diff(None if ra is None else ra["score"], None if rb is None else rb["score"],
                                ca["results"][law_a]["score"], cb["results"][law_b]["score"])
        if cells[ca["id"]]["diff"] is not None:
            common.add(ca["id"])
    overall = {"a": None, "b": None, "diff": None, "ci": None, "significant": None}
    if common:
        sa = sc.overall_samples(a["cells"], law_a, ref, mode, common)
        sb = sc.overall_samples(b["cells"], law_b, ref, mode, common)
        ga = sc.geometric_mean([cells[i]["a"] for i in sorted(common)])
        gb = sc.geometric_mean([cells[i]["b"] for i in sorted(common)])
        overall = _diff(sa, sb, ga, gb)
    return {"cells": cells, "overall": overall, "common_cells": len(common)}


def _f(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def text(result: dict, a: dict, b: dict, law_a: str, law_b: str, path_a: Path, path_b: Path) -> str:
    lines = [f"suite {a['suite']['version']} ({a['suite']['engine']}, score {a['score']['mode']}): "
             f"A = {law_a} in {path_a}, B = {law_b} in {path_b}",
             "diff = B - A of the scores (lower is better: a negative diff means B scores better), "
             "95 % paired-bootstrap interval over the cell's draws; significant: the interval excludes 0",
             "",
             "| cell | A | B | diff B - A [95 % interval] | significant |",
             "|---|---|---|---|---|"]

    def row(name, r):
        if r["diff"] is None:
            return f"| {name} | {_f(r['a'])} | {_f(r['b'])} | - (a law has no score) | - |"
        ci = "" if r["ci"] is None else f" [{_f(r['ci'][0])}, {_f(r['ci'][1])}]"
        return (f"| {name} | {_f(r['a'])} | {_f(r['b'])} | {r['diff']:+.4g}{ci} | "
                f"{'yes' if r['significant'] else 'no'} |")

    lines += [row(cid, r) for cid, r in result["cells"].items()]
    lines.append(row(f"overall ({result['common_cells']} cells scored in both)", result["overall"]))
    return "\n".join(lines) + "\n"


def add_compare_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "compare", help="the difference of two scorecards' scores, per cell and overall, with intervals",
        description="Print B - A of the scores per cell and overall with a 95 %% paired-bootstrap "
                    "interval and whether it is significant (docs/evaluate.md, 'Suite v2').")
    p.add_argument("a", type=Path, metavar="A", help="the first scorecard.json")
    p.add_argument("b", type=Path, metavar="B", help="the second scorecard.json")
    p.add_argument("--law", default=None, help="compare this law of both scorecards (default: each "
                                              "scorecard's evaluated controller)")
    p.add_argument("--law-a", default=None, help="the law of A (default: A's controller)")
    p.add_argument("--law-b", default=None, help="the law of B (default: B's controller)")
    return p


def compare_command(args: argparse.Namespace, out=None) -> int:
    """Exit status 0 (the comparison printed) or 2 (bad input, one line on stderr)."""
    out = out or sys.stdout
    try:
        a, b = load(args.a), load(args.b)
        _check_pair(a, b, args.b)
        law_a = _law(a, args.law_a or args.law, args.a, "--law-a" if args.law_a else "--law")
        law_b = _law(b, args.law_b or args.law, args.b, "--law-b" if args.law_b else "--law")
    except CompareError as err:
        print(f"afc-mj: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    result = compare(a, b, law_a, law_b)
    out.write(text(result, a, b, law_a, law_b, args.a, args.b))
    return EXIT_OK
