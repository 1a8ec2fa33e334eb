"""The command line and the output folder: names, errors, files, documented columns."""

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from afc_mj import cli

README = Path(__file__).resolve().parents[1] / "README.md"


def test_list_names_every_experiment_and_case(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("example1", "example2", "paper", "case2_perturbed", "case7_fuzzy"):
        assert name in out


def test_unknown_name_is_a_one_line_error(capsys, tmp_path):
    assert cli.main(["run", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("afc-mj: error: nope: NAME: unknown experiment; known: example1")
    assert "\n" not in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "example1", "--duration", "-1"], "must be a positive number"),
        (["run", "example1", "--duration", "nan"], "must be a positive number"),
        (["run", "example1", "--duration", "abc"], "not a number"),
        (["run", "example1", "--jobs", "0"], "must be >= 1"),
        (["run", "example1", "--controller", "pd"], "--task and --controller go with --plant"),
        (["run", "example1", "--plant", "wheel"], "give either an experiment NAME or --plant"),
    ],
    ids=["negative-duration", "nan-duration", "text-duration", "zero-jobs",
         "controller-without-plant", "name-and-plant"],
)
def test_bad_value_exits_2_without_traceback(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def _documented_columns() -> set[str]:
    """Column names in README's 'Metrics table' section (patterns with <c>/<group> expanded)."""
    text = README.read_text()
    section = text.split("## Metrics table", 1)[1].split("\n## ", 1)[0]
    names = set()
    for cell in re.findall(r"^\| ([^|]+) \|", section, flags=re.M):
        names.update(re.findall(r"`([^`]+)`", cell))
    return names


def _matches(column: str, documented: set[str]) -> bool:
    for pattern in documented:
        regex = (re.escape(pattern).replace("<c>", "[A-Za-z0-9_]+?")
                 .replace("<group>", "[A-Za-z]+").replace("<i>", "[0-9]+"))
        if re.fullmatch(regex, column):
            return True
    return False


def test_paper_run_writes_recordings_and_documented_table(tmp_path):
    # 0.2 s runs: enough to exercise every file the full reproduction writes.
    assert cli.main(["run", "paper", "--out", str(tmp_path), "--duration", "0.2", "--no-plots",
                     "--jobs", "1"]) == 0
    with open(tmp_path / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["case"] for r in rows][:6] == ["case1", "case2", "case3", "case4", "case5",
                                             "case2_perturbed"]
    assert len(rows) == 12
    rules = {r["case"]: int(r["rules"]) for r in rows}
    # Remark 6.1: 5 + 15 + 5 rules in Example 1, 3 + 6 in Example 2; none without fuzzy term.
    assert rules["case1"] == 25 and rules["case6_fuzzy"] == 9
    assert rules["case4"] == rules["case5"] == rules["case7_regressor"] == 0
    documented = _documented_columns()
    undocumented = [c for c in rows[0] if not _matches(c, documented)]
    assert not undocumented, f"columns missing from README's metrics table: {undocumented}"
    assert (tmp_path / "metrics.md").read_text().startswith("| example | case |")
    z = np.load(tmp_path / "example1" / "case3.npz")
    meta = json.loads(str(z["metadata"]))
    assert meta["case"] == "case3" and meta["steps"] == 200 and meta["status"] == "complete"
    assert meta["controller"]["gains"] == {"p": 4.0, "k0": 40.0, "k_lambda": 40.0}
    assert z["t"].shape == (200,) and z["lambda"].shape == (200, 1)
    assert z["qpos"].shape == (200, 2) and meta["sources"]["mjcf"].startswith("<!--")


def test_plant_run_columns_are_documented_too(tmp_path):
    """`run --plant` on the three-link arm and the robot: joint-named and numbered columns."""
    for plant in ("three_link_arm", "diff_drive"):
        assert cli.main(["run", "--plant", plant, "--controller", "all", "--duration", "0.05",
                         "--no-plots", "--out", str(tmp_path)]) == 0
        with open(tmp_path / plant / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
        assert [r["law"] for r in rows] == ["fuzzy", "pd", "sliding_mode", "rbf"]  # no regressor
        documented = _documented_columns()
        assert not [c for c in rows[0] if not _matches(c, documented)]


@pytest.mark.parametrize("argv, message", [
    (["run", "--plant", "nowhere"], "nowhere: --plant: no bundled plant of that name"),
    (["run", "--plant", "wheel", "--controller", "lqr"], "lqr: --controller: expected one of"),
    (["run", "--plant", "wheel", "--task", "missing.toml"], "missing.toml: file not found"),
    (["run", "--plant", "three_link_arm", "--controller", "regressor"],
     "plant.regressor: plant 'three_link_arm' supplies no regressor"),
], ids=["unknown-plant", "unknown-law", "missing-task", "no-regressor"])
def test_plant_run_errors_are_one_line(argv, message, capsys, tmp_path):
    assert cli.main([*argv, "--out", str(tmp_path), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_a_folder_named_like_a_bundled_plant_does_not_shadow_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "wheel").mkdir()
    assert cli.main(["run", "--plant", "wheel", "--controller", "pd", "--duration", "0.01",
                     "--no-plots", "--out", "out"]) == 0
    assert (tmp_path / "out" / "wheel" / "pd.npz").is_file()


def test_figures_are_written(tmp_path):
    assert cli.main(["run", "example1", "--out", str(tmp_path), "--duration", "0.1"]) == 0
    figs = sorted(p.name for p in (tmp_path / "example1" / "figures").glob("*.png"))
    assert len(figs) == 11 and figs[0].startswith("fig5a")
