"""afc-mj compare (afc_mj/suite/compare.py): differences of hand-made scorecards with known
values and intervals, significance, the choice of laws, and the one-line refusals (missing file,
bad JSON, schema errors, other suite version or engine, unknown law) with exit status 2."""

import io
import json
import re

import pytest

from afc_mj import cli
from afc_mj.suite import compare as cmp
from afc_mj.suite import scorecard as sc
from afc_mj.suite.spec import Cell

LAWS = ["mine", "fuzzy", "pd"]


def _run(rms):
    return {"status": "complete", "cause": None, "t_fault": None, "detail": None, "flags": [],
            "rms_err": rms, "effort": 1.0, "smoothness": 1.0}


def _doc(per_law: dict[str, list[list[float]]], label="mine", version="s-0123456789",
         engine="mujoco-4.1"):
    """A scorecard (tracking score) of cells whose draws have the given rms errors per law."""
    n_cells = len(per_law["pd"])
    cells = []
    for k in range(n_cells):
        draws = len(per_law["pd"][k])
        cell = Cell(plant="p", condition="model_error", name=f"c{k}",
                    params={"bodies": ("b",), "spread": 0.1, "draws": draws, "seed": 0},
                    metrics=("rms_err", "effort", "smoothness", "failure_rate"), duration=1.0,
                    window=0.5, kind="holonomic", plant_file="p")
        entries = {law: sc.aggregate(cell, [_run(x) for x in per_law[law][k]], 0.9) for law in LAWS}
        sc.add_scores(entries, "pd", "tracking")
        cells.append({"id": cell.id, "plant": "p", "condition": "model_error", "kind": "holonomic",
                      "params": {"draws": draws}, "metrics": list(cell.metrics), "duration": 1.0,
                      "window": 0.5, "draws": draws, "specs_hash": "0" * 16, "results": entries})
        sc.add_intervals(cells[-1], "pd", "tracking")
    return {"schema": sc.SCHEMA_ID,
            "suite": {"name": "s", "version": version, "base_version": version, "file": "s.toml",
                      "quick": False, "selected": False, "alpha": 0.9, "reference": "pd",
                      "baselines": ["fuzzy", "pd"], "cells": len(cells), "engine": engine,
                      "score": "tracking"},
            "controller": {"label": label, "spec": f"{label}.py:{label}", "builtin": False},
            "laws": LAWS,
            "environment": {k: "x" for k in ("afc_mj_version", "mujoco_version", "numpy_version",
                                             "python", "machine", "created")},
            "score": {"mode": "tracking", "formula": sc.SCORE_FORMULA, "overall": sc.OVERALL_FORMULA,
                      "reference": "pd", "interval": sc.INTERVAL_TEXT},
            "metrics": sc.METRIC_DOCS, "cells": cells, "summary": sc.summary(cells, LAWS, "pd")}


PD = [[1.0, 2.0, 4.0, 8.0], [2.0]]  # cell 0: four draws spread over 8x; cell 1: one draw
A = _doc({"mine": [[0.5, 1.0, 2.0, 4.0], [1.0]], "fuzzy": [[0.4, 0.8, 1.6, 3.2], [1.2]], "pd": PD})


def _write(tmp_path, name, doc):
    p = tmp_path / name
    p.write_text(sc.json_text(doc) if isinstance(doc, dict) else doc)
    return p


def test_the_hand_made_scorecards_validate():
    assert sc.validate(A) == []
    c0 = A["cells"][0]["results"]
    assert c0["mine"]["score"] == 0.5 and c0["mine"]["score_ci"] == [0.5, 0.5]  # paired: exact


def test_a_scorecard_against_itself_differs_by_zero_and_not_significantly():
    r = cmp.compare(A, A, "mine", "mine")
    for cell in r["cells"].values():
        assert cell["diff"] == 0.0 and cell["ci"] == [0.0, 0.0] and cell["significant"] is False
    assert r["overall"]["diff"] == 0.0 and r["overall"]["significant"] is False


def test_known_differences_and_their_significance():
    # fuzzy is 0.8 x mine on every draw of cell 0 (paired: 0.4 - 0.5 = -0.1 in every resample),
    # and 1.2 / 2 - 1 / 2 = +0.1 on the single draw of cell 1
    r = cmp.compare(A, A, "mine", "fuzzy")
    c0, c1 = r["cells"]["p/c0"], r["cells"]["p/c1"]
    assert (c0["a"], c0["b"]) == (0.5, pytest.approx(0.4))
    assert c0["diff"] == pytest.approx(-0.1) and c0["ci"] == pytest.approx([-0.1, -0.1])
    assert c0["significant"]
    assert c1["diff"] == pytest.approx(0.1) and c1["ci"] == pytest.approx([0.1, 0.1])
    # overall: sqrt(0.4 x 0.6) - sqrt(0.5 x 0.5)
    assert r["overall"]["diff"] == pytest.approx((0.4 * 0.6) ** 0.5 - 0.5, rel=1e-12)
    assert r["common_cells"] == 2


def test_a_difference_within_the_noise_of_the_draws_is_not_significant():
    # B's law improves two draws and worsens two: the mean ratio moves, the resamples straddle 0
    b = _doc({"mine": [[0.3, 1.3, 1.5, 4.5], [1.0]], "fuzzy": [[0.4, 0.8, 1.6, 3.2], [1.2]], "pd": PD})
    r = cmp.compare(A, b, "mine", "mine")
    c0 = r["cells"]["p/c0"]
    assert c0["diff"] == pytest.approx((0.3 + 1.3 + 1.5 + 4.5) / 15 - 0.5)
    assert c0["ci"][0] < 0 < c0["ci"][1] and not c0["significant"]
    assert r["cells"]["p/c1"]["diff"] == 0.0


def test_the_command_prints_every_cell_and_the_overall(tmp_path, capsys):
    a = _write(tmp_path, "a.json", A)
    b = _write(tmp_path, "b.json", A)
    assert cli.main(["compare", str(a), str(b), "--law-b", "fuzzy"]) == 0
    out = capsys.readouterr().out
    assert "A = mine" in out and "B = fuzzy" in out and "diff = B - A" in out
    assert re.search(r"\| p/c0 \| 0\.5 \| 0\.4 \| -0\.1 \[-0\.1, -0\.1\] \| yes \|", out), out
    assert "| overall (2 cells scored in both) |" in out
    buf = io.StringIO()
    args = cmp.add_compare_parser(_sub()).parse_args([str(a), str(a), "--law", "fuzzy"])
    assert cmp.compare_command(args, out=buf) == 0 and "A = fuzzy" in buf.getvalue()


def _sub():
    import argparse

    return argparse.ArgumentParser().add_subparsers()


@pytest.mark.parametrize("make, match", [
    (lambda t: t / "none.json", r"none\.json: file not found$"),
    (lambda t: _write(t, "bad.json", "{not json"), r"bad\.json: not JSON: "),
    (lambda t: _write(t, "list.json", "[1, 2]"), r"list\.json: \$: expected a scorecard object"),
    (lambda t: _write(t, "old.json", {**A, "schema": "afc_mj.scorecard/1"}),
     r"old\.json: \$\.schema: expected 'afc_mj\.scorecard/2'"),
    (lambda t: _write(t, "v.json", _doc({"mine": [[1.0]], "fuzzy": [[1.0]], "pd": [[1.0]]},
                                        version="s-9999999999")),
     r"v\.json: suite\.version: 's-9999999999' differs from the first scorecard's 's-0123456789'"),
    (lambda t: _write(t, "e.json", {**A, "suite": {**A["suite"], "engine": "mujoco-4.2"}}),
     r"e\.json: suite\.engine: 'mujoco-4\.2' differs"),
    (lambda t: _write(t, "c.json", _doc({"mine": [[1.0]], "fuzzy": [[1.0]], "pd": [[1.0]]})),
     r"c\.json: cells: the cells or their draws differ"),
])
def test_bad_inputs_are_refused_with_one_line_and_status_2(tmp_path, capsys, make, match):
    a = _write(tmp_path, "a.json", A)
    b = make(tmp_path)
    assert cli.main(["compare", str(a), str(b)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("afc-mj: error: ") and re.search(match, err), err


def test_an_unknown_law_and_a_broken_first_file_are_refused(tmp_path, capsys):
    a = _write(tmp_path, "a.json", A)
    assert cli.main(["compare", str(a), str(a), "--law-b", "lqr"]) == 2
    assert re.search(r"a\.json: laws: no law 'lqr' \(--law-b; the scorecard has mine, fuzzy, pd\)",
                     capsys.readouterr().err)
    broken = json.loads(sc.json_text(A))
    broken["cells"][0]["results"]["mine"]["score"] = 0.6  # off its formula
    bad = _write(tmp_path, "broken.json", broken)
    assert cli.main(["compare", str(bad), str(a)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "broken.json: $.cells[0].results.mine.score" in err
