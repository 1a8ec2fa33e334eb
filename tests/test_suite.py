"""Suites and scorecards (afc-mj evaluate): suite v1 loads, its version follows its cells, the
scorecard matches its schema, two evaluations give byte-identical scorecards, a factory loads by
path (also in a fresh interpreter), and bad inputs give one-line errors."""

import argparse
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from afc_mj.specs import SpecError
from afc_mj.suite import evaluate as ev
from afc_mj.suite import scorecard as sc
from afc_mj.suite.spec import CONDITIONS, load_suite, resolve_suite, select

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "computed_torque.py"
V1 = resolve_suite("v1")
# A reduced suite for the evaluations below: a holonomic, a rolling and the unilateral plant.
CELLS = "arm_circle/model_error,wheel/saturation,arm_ring/light_touch,three_link_arm/sensor_noise"


def _args(out, controller="fuzzy", **kw):
    base = dict(controller=controller, suite="v1", out=Path(out), jobs=1, quick=True, cells=CELLS,
                limit=None, no_plot=True)
    base.update(kw)
    return argparse.Namespace(**base)


# ----------------------------------------------------------------------------- the suite file


def test_v1_has_every_condition_on_every_plant_it_fits():
    s = load_suite("v1")
    ids = [c.id for c in s.cells]
    assert len(ids) == len(set(ids))
    by = {(c.plant, c.condition): c for c in s.cells}
    plants = {"arm_circle", "wheel", "three_link_arm", "diff_drive"}
    for p in plants:
        for cond in ("nominal", "disturbance", "model_error", "sensor_noise", "saturation"):
            assert (p, cond) in by, (p, cond)
        me = by[(p, "model_error")]
        assert me.draws >= 32 and me.params["spread"] == 0.3
        assert by[(p, "disturbance")].params["scale"] == 2.0
    for p in ("arm_circle", "three_link_arm"):  # the equality plants
        assert by[(p, "perturbed_surface")].kind == "holonomic"
    ring = [c for c in s.cells if c.plant == "arm_ring"]
    assert ring and all(c.kind == "unilateral" for c in ring)
    assert all({"contact_fraction", "max_gap", "force_err"} <= set(c.metrics) for c in ring)
    assert all("force_err" not in c.metrics for c in s.cells if c.kind == "nonholonomic")
    assert s.duration == 10.0 and s.window == pytest.approx(2 * math.pi)
    assert s.reference == "pd" and s.baselines == ("fuzzy", "pd", "regressor")


def test_monte_carlo_draws_are_fixed_and_within_the_spread():
    c = next(c for c in load_suite("v1").cells if c.id == "arm_circle/model_error")
    f = c.scale_factors()
    assert len(f) == 32 and all(len(row) == 2 for row in f)
    assert all(0.7 <= x <= 1.3 for row in f for x in row)
    assert f == c.scale_factors()  # a fixed seed
    plants = ev.cell_plants(c, ev.base_specs(c.plant_file)[0])
    assert plants[0].scale == (("link1.mass", f[0][0]), ("link1.inertia", f[0][0]),
                               ("link2.mass", f[0][1]), ("link2.inertia", f[0][1]))


def test_the_version_is_a_hash_of_the_cell_definitions(tmp_path):
    text = V1.read_text()
    v = load_suite(V1).version
    assert v.startswith("v1-") and len(v) == 13 and v == load_suite("v1").version

    def version_of(new_text):
        p = tmp_path / "v1.toml"
        p.write_text(new_text)
        return load_suite(p).version

    # comments and layout do not count
    assert version_of("# another comment\n" + text.replace("spread = 0.3", "spread   =   0.3")) == v
    # any cell value does
    assert version_of(text.replace("seed = 1\n", "seed = 5\n", 1)) != v
    assert version_of(text.replace("torque_limit = [36.0, 36.0]", "torque_limit = [36.0, 35.0]")) != v
    assert version_of(text.replace("lambda_d = [0.2]", "lambda_d = [0.3]")) != v
    # a metric, a cell more, another duration
    extra = '\n[[cell]]\nplant = "wheel"\ncondition = "nominal"\nname = "again"\n'
    assert version_of(text + extra) != v
    assert version_of(text.replace("duration = 10.0", "duration = 12.0")) != v
    # --quick and a selection are other sets of cells, with the full suite's version kept
    q = load_suite("v1", quick=True)
    assert q.version != v and q.base_version == v and q.quick
    part = select(load_suite("v1"), ["wheel/*"])
    assert part.version != v and part.base_version == v and part.selected


@pytest.mark.parametrize("patch, match", [
    (('condition = "nominal"', 'condition = "nominall"'), r"cell\[0\].condition: expected one of"),
    (("spread = 0.3", "spread = 1.3"), r"cell\[3\].spread: must be in \(0, 1\)"),
    (("draws = 32", "draws = 0"), r"cell\[3\].draws: expected an integer >= 1"),
    (('amplitude = 0.2', 'amplitud = 0.2'), r"cell\[1\].amplitud: unknown field"),
    (('plant = "arm_circle"', 'plant = "arm_circel"'), r"cell\[0\].plant: .*no bundled plant"),
    (('name = "disturbance_x2"           # d1', 'name = "x/y"           # d1'), r"cell\[2\].name"),
])
def test_bad_suite_files_give_one_line_errors(tmp_path, patch, match):
    p = tmp_path / "bad.toml"
    text = V1.read_text()
    assert patch[0] in text
    p.write_text(text.replace(patch[0], patch[1], 1))
    with pytest.raises(SpecError, match=match) as err:
        load_suite(p)
    assert "\n" not in str(err.value) and str(err.value).startswith(str(p))


def test_conditions_and_metrics_must_fit_the_plant(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[suite]\nname = "s"\n[[cell]]\nplant = "wheel"\ncondition = "perturbed_surface"\n'
                 'amplitude = 0.1\nomega = 1.0\n')
    with pytest.raises(SpecError, match="needs a holonomic plant; 'wheel' is nonholonomic"):
        load_suite(p)
    p.write_text('[suite]\nname = "s"\n[[cell]]\nplant = "wheel"\ncondition = "nominal"\n'
                 'metrics = ["force_err"]\n')
    with pytest.raises(SpecError, match="'force_err' does not apply to a nonholonomic plant"):
        load_suite(p)
    p.write_text('[suite]\nname = "s"\n[[cell]]\nplant = "wheel"\ncondition = "nominal"\n'
                 '[[cell]]\nplant = "wheel"\ncondition = "nominal"\n')
    with pytest.raises(SpecError, match="cell id 'wheel/nominal' is also cell"):
        load_suite(p)
    assert set(CONDITIONS) >= {"nominal", "perturbed_surface", "disturbance", "model_error",
                               "sensor_noise", "saturation"}


# ----------------------------------------------------------------------------- metrics and score


def test_cvar_and_the_score_formula():
    assert sc.cvar([5.0], 0.9) == 5.0
    assert sc.cvar(list(map(float, range(1, 11))), 0.9) == 10.0  # ceil(0.1 * 10) = 1
    assert sc.cvar(list(map(float, range(32))), 0.9) == pytest.approx((31 + 30 + 29 + 28) / 4)
    assert sc.cvar([], 0.9) is None
    entries = {law: {"available": True, "failure_rate": 0.0, "rms_err": r, "force_err": f}
               for law, r, f in (("pd", 0.4, 0.2), ("fuzzy", 0.1, 0.1), ("mine", 0.8, None))}
    entries["bad"] = {"available": True, "failure_rate": 0.5, "rms_err": 0.01, "force_err": 0.1}
    sc.add_scores(entries, "pd")
    assert entries["pd"]["score"] == 1.0 and entries["fuzzy"]["score"] == 0.25
    assert entries["fuzzy"]["score_force"] == 0.5 and entries["mine"]["score"] == 2.0
    assert "score" not in entries["bad"]  # a failed draw: no score


# ----------------------------------------------------------------------------- evaluations


@pytest.fixture(scope="module")
def fuzzy_card(tmp_path_factory):
    out = tmp_path_factory.mktemp("card")
    assert ev.evaluate_command(_args(out, no_plot=False), report=lambda m: None) == 0
    return out


def test_the_scorecard_matches_its_schema(fuzzy_card):
    doc = json.loads((fuzzy_card / "scorecard.json").read_text())
    assert sc.validate(doc) == []
    assert json.loads((fuzzy_card / "scorecard.schema.json").read_text()) == sc.SCHEMA
    assert doc["laws"] == ["fuzzy", "pd", "regressor"] and doc["suite"]["quick"]
    assert doc["suite"]["version"] == select(load_suite("v1", quick=True), CELLS.split(",")).version
    cells = {c["id"]: c for c in doc["cells"]}
    assert cells["arm_circle/model_error"]["draws"] == 2  # [quick] draws
    assert cells["wheel/saturation"]["results"]["fuzzy"]["force_err"] is None
    assert not cells["three_link_arm/sensor_noise"]["results"]["regressor"]["available"]
    ring = cells["arm_ring/light_touch"]["results"]["pd"]
    assert ring["contact_fraction"] is not None and ring["max_gap"] is not None
    for c in doc["cells"]:
        assert c["results"]["pd"]["score"] in (None, 1.0)
    md = (fuzzy_card / "scorecard.md").read_text()
    assert doc["suite"]["version"] in md and "MuJoCo" in md and "Machine:" in md
    assert (fuzzy_card / "scorecard.png").stat().st_size > 10_000
    header = (fuzzy_card / "scorecard.csv").read_text().splitlines()[0]
    assert header.split(",") == list(sc.CSV_COLUMNS)


def test_the_validator_catches_broken_scorecards(fuzzy_card):
    doc = json.loads((fuzzy_card / "scorecard.json").read_text())

    def broken(change):
        d = json.loads(json.dumps(doc))
        change(d)
        return sc.validate(d)

    assert broken(lambda d: d.pop("summary"))
    assert broken(lambda d: d["cells"][0]["results"]["fuzzy"].update(rms_err="0.1"))
    assert broken(lambda d: d["cells"][0]["results"]["fuzzy"].update(failure_rate=1.5))
    assert broken(lambda d: d["cells"][0]["results"].pop("pd"))
    assert broken(lambda d: d["cells"][0]["results"]["fuzzy"].update(extra=1))
    assert broken(lambda d: d["cells"][0]["results"]["fuzzy"].update(
        score=(d["cells"][0]["results"]["fuzzy"]["score"] or 1.0) * 1.01))
    assert broken(lambda d: d["cells"][0]["results"]["fuzzy"].update(completed=0))
    assert broken(lambda d: d.update(schema="afc_mj.scorecard/0"))


def _stable(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    return [x for x in lines if not x.startswith(("Created:", "Machine:")) and '"created"' not in x
            and '"machine"' not in x]


def test_two_evaluations_give_byte_identical_scorecards(fuzzy_card, tmp_path):
    # another process count and a figure less: the same scorecard, apart from the two lines
    assert ev.evaluate_command(_args(tmp_path, jobs=2), report=lambda m: None) == 0
    for name in ("scorecard.md", "scorecard.csv", "scorecard.json"):
        a, b = fuzzy_card / name, tmp_path / name
        assert _stable(a) == _stable(b), name
        assert len(a.read_text().splitlines()) - len(_stable(a)) == (0 if name.endswith("csv") else 2)
    assert (fuzzy_card / "scorecard.csv").read_bytes() == (tmp_path / "scorecard.csv").read_bytes()


def test_the_example_factory_loads_by_path_and_is_scored(tmp_path):
    ref = ev.parse_controller(f"{EXAMPLE}:ComputedTorque")
    assert ref.label == "ComputedTorque" and not ref.builtin
    # a fresh interpreter (a spawned worker) imports it again by path
    code = ("from afc_mj.suite.evaluate import load_factory; "
            f"print(load_factory({ref.target!r}).__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ComputedTorque"
    args = _args(tmp_path, controller=f"{EXAMPLE}:ComputedTorque", cells="arm_circle/nominal,wheel/nominal",
                 jobs=2)
    assert ev.evaluate_command(args, report=lambda m: None) == 0
    doc = json.loads((tmp_path / "scorecard.json").read_text())
    assert sc.validate(doc) == [] and doc["laws"] == ["ComputedTorque", "fuzzy", "pd", "regressor"]
    for c in doc["cells"]:
        assert c["results"]["ComputedTorque"]["completed"] == 1


@pytest.mark.parametrize("controller, match", [
    ("lqr", r"^afc-mj: error: lqr: CONTROLLER: expected a built-in law \(fuzzy, pd, regressor[,)]"),
    ("nowhere.py:Law", r"^afc-mj: error: nowhere.py: CONTROLLER: file not found$"),
    ("afc_mj_no_such_module:Law", r"CONTROLLER: cannot import it: ModuleNotFoundError"),
    ("json:NoSuchThing", r"^afc-mj: error: json: CONTROLLER: has no attribute 'NoSuchThing'$"),
    ("json:__doc__", r"is not callable"),
    (f"{EXAMPLE}:", r"expected a built-in law"),
])
def test_bad_controllers_give_one_line_errors(tmp_path, capsys, controller, match):
    assert ev.evaluate_command(_args(tmp_path, controller=controller)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(match, err), err
    assert not (tmp_path / "scorecard.json").exists()


def test_bad_suites_and_cells_give_one_line_errors(tmp_path, capsys):
    assert ev.evaluate_command(_args(tmp_path, suite="v9")) == 2
    assert capsys.readouterr().err == ("afc-mj: error: v9: --suite: no bundled suite of that name "
                                       "(known: v1, v2, v3; or give a .toml path)\n")
    assert ev.evaluate_command(_args(tmp_path, cells="nothing/*")) == 2
    assert capsys.readouterr().err.startswith("afc-mj: error: nothing/*: --cells: matches no cell")
    bad = tmp_path / "file"
    bad.write_text("")
    assert ev.evaluate_command(_args(bad / "out")) == 2
    assert "--out" in capsys.readouterr().err


def test_a_crashing_factory_is_a_failed_run_not_a_crash(tmp_path):
    f = tmp_path / "bad_law.py"
    f.write_text("import numpy as np\n"
                 "class Bad:\n"
                 "    def __init__(self, plant, task, spec):\n"
                 "        if plant.info.kind != 'holonomic':\n"
                 "            raise NotImplementedError('holonomic plants only')\n"
                 "    def reset(self):\n        pass\n"
                 "    def control(self, obs):\n        raise ZeroDivisionError('oops')\n")
    args = _args(tmp_path / "out", controller=f"{f}:Bad", cells="arm_circle/nominal,wheel/nominal")
    assert ev.evaluate_command(args, report=lambda m: None) == 0
    doc = json.loads((tmp_path / "out" / "scorecard.json").read_text())
    arm, wheel = (c["results"]["Bad"] for c in doc["cells"])
    assert arm["failure_rate"] == 1.0 and arm["causes"] == {"exception": 1}
    assert not wheel["available"] and "holonomic plants only" in wheel["note"]


def test_a_factory_named_like_a_law_does_not_take_its_column(tmp_path):
    f = tmp_path / "mine.py"
    f.write_text("def pd(plant, task, spec):\n    raise NotImplementedError('no')\n")
    ref = ev.parse_controller(f"{f}:pd")
    assert ref.label == "custom:pd" and not ref.builtin
    assert ev.laws_of(load_suite("v1"), ref) == ["custom:pd", "fuzzy", "pd", "regressor"]
