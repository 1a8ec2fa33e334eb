"""docs/leaderboard.md is what tools/leaderboard.py writes from the committed scorecards, and the
generator shows paper-gain and tuned rows with intervals, and refuses scorecards that disagree."""

import copy
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("leaderboard", ROOT / "tools" / "leaderboard.py")
leaderboard = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(leaderboard)


def test_the_committed_leaderboard_matches_the_committed_scorecards():
    cards = sorted(leaderboard.SCORECARDS.glob("*.json"))
    assert cards, "docs/scorecards/ holds no scorecard"
    assert leaderboard.PAGE.read_text() == leaderboard.page(), "run python tools/leaderboard.py"
    assert leaderboard.main(["--check"]) == 0


def test_every_law_of_every_scorecard_has_a_row_with_its_interval():
    text = leaderboard.PAGE.read_text()
    docs = [json.loads(p.read_text()) for p in sorted(leaderboard.SCORECARDS.glob("*.json"))]
    tuned = 0
    for doc in docs:
        assert f"({doc['suite']['version']})" in text
        for law in doc["laws"]:
            e = doc["summary"][law]
            # the row in this suite version's table (one table per version)
            section = next(part for part in text.split("\n## ")
                           if part.startswith(f"Suite {doc['suite']['name']} ({doc['suite']['version']})"))
            row = next(line for line in section.splitlines()
                       if line.startswith("| ") and f"| {law} |" in line)
            assert f"| {leaderboard._fmt(e['overall_score'])} |" in row
            ci = e.get("overall_ci")
            if ci:
                assert f"[{leaderboard._fmt(ci[0])}, {leaderboard._fmt(ci[1])}]" in row
            gains = "tuned" if law.endswith("_tuned") else "paper"
            assert f"| {gains} |" in row
            tuned += gains == "tuned"
    assert tuned >= 1  # a tuned row beside the paper-gain ones


def _card(law="fuzzy", score=0.5, ci=(0.4, 0.6), version="v9-0000000000"):
    return {"suite": {"name": "v9", "version": version, "file": "suites/v9.toml", "cells": 1,
                      "reference": "pd", "quick": True, "selected": False},
            "environment": {"mujoco_version": "4.1.0", "afc_mj_version": "0.1.0"},
            "score": {"formula": "f", "overall": "o", "interval": "i"},
            "controller": {"label": law, "spec": f"{law}.toml", "builtin": True},
            "laws": [law, "pd"],
            "summary": {law: {"overall_score": score, "overall_ci": list(ci) if ci else None,
                              "cells_scored": 1, "cells_failed": 0, "cells_na": 0},
                        "pd": {"overall_score": 1.0, "cells_scored": 1, "cells_failed": 0, "cells_na": 0}}}


def test_rows_are_ranked_and_intervals_shown_only_where_present(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps(_card("fuzzy", 0.5)))
    (tmp_path / "b.json").write_text(json.dumps(_card("fuzzy_tuned", 0.25, ci=None)))
    lines = [x for x in leaderboard.page(tmp_path).splitlines() if x.startswith("| ") and "rank" not in x]
    assert [x.split(" | ")[1] for x in lines] == ["fuzzy_tuned", "fuzzy", "pd"]
    assert "| tuned | 0.25 | - |" in lines[0] and "(`fuzzy_tuned.toml`)" in lines[0]
    assert "| paper | 0.5 | [0.4, 0.6] |" in lines[1]
    (tmp_path / "a.json").write_text(json.dumps(_card("fuzzy", 0.5, ci=None)))
    (tmp_path / "b.json").write_text(json.dumps(_card("fuzzy_tuned", 0.25, ci=None)))
    assert "interval" not in leaderboard.page(tmp_path).split("| rank")[1].splitlines()[0]


def test_scorecards_that_disagree_on_a_law_are_refused(tmp_path):
    a = _card("fuzzy", 0.5)
    b = copy.deepcopy(a)
    b["summary"]["pd"]["overall_score"] = 0.9
    (tmp_path / "a.json").write_text(json.dumps(a))
    (tmp_path / "b.json").write_text(json.dumps(b))
    with pytest.raises(SystemExit, match="b.json: summary.pd: differs from a.json"):
        leaderboard.page(tmp_path)
    b["suite"]["version"] = "v9-1111111111"  # another version: its own table
    (tmp_path / "b.json").write_text(json.dumps(b))
    assert leaderboard.page(tmp_path).count("## Suite v9") == 2
