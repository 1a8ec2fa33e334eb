"""The scorecard's numbers against hand computations: one run's metrics on a synthetic
recording (the window by row, every free coordinate, NaN readings, contact over the whole run),
one cell's aggregates over synthetic draws (failed and flagged draws, causes, CVaR), the scores,
the overall and the n/a and failed cells, the Markdown and CSV a user reads, and the suite's
version: it changes with every field that changes results (the engine included) and with
nothing else. No simulation: everything here is synthetic or a suite file loaded."""

import csv
import io
import math
import re
from dataclasses import replace
from fractions import Fraction

import mujoco
import numpy as np
import pytest

from afc_mj.run.recording import Recording
from afc_mj.specs import SpecError
from afc_mj.study import summary as study_summary
from afc_mj.suite import evaluate as ev
from afc_mj.suite import scorecard as sc
from afc_mj.suite.spec import METRICS, Cell, engine_version, load_suite, select

# A power of two: t = k DT, t[-1] + DT - WINDOW and every window bound are exact in binary, so
# "the last WINDOW seconds" is exactly WINDOW / DT = 4 rows and an off-by-one shows.
DT, WINDOW, N = 0.25, 1.0, 12
WIN = slice(N - 4, N)  # rows 8..11: t = 2.0 .. 2.75 >= t[-1] + DT - WINDOW = 2.0


def _recording(status="complete", *, window=WINDOW, fault=None, flags=(), unilateral=False):
    """Joints a, b, c with free coordinates (c, a): q_free = q[:, [2, 0]]. Inside the window
    e = q_free - q_ref = [[1, 0], [2, -1], [3, 0], [4, -5]]; outside it e = [10, 0] (an extra row
    in the window shows). tau = (3, 4) inside, 100 outside; lambda - lambda_d = 1, -1, 3, 0."""
    q, q_ref = np.zeros((N, 3)), np.zeros((N, 2))
    q[:, 2] = 10.0
    q[WIN, 2] = [1, 2, 3, 4]
    q[WIN, 0] = [0, -1, 0, -5]
    q[:, 1] = 77.0  # not a free coordinate: never in an error
    tau = np.full((N, 2), 100.0)
    tau[WIN] = [3.0, 4.0]
    lam = np.full((N, 1), 50.0)
    lam[WIN, 0] = [11, 9, 13, 10]
    lam[0, 0] = np.nan  # the plant reports NaN before its first step
    arrays = {"t": DT * np.arange(N), "q": q, "q_ref": q_ref, "tau": tau, "lambda": lam,
              "lambda_d": np.full((N, 1), 10.0)}
    if unilateral:
        arrays["in_contact"] = np.array([0, 0, 1.5, 2, 0, 3, 0, 0, 1, 1, 0, np.nan])[:, None]
        arrays["gap"] = np.array([-1e-4, 2e-3, -1e-3, 5e-3, 1e-3, 0, 0, 0, 0, 0, 0, np.nan])[:, None]
    meta = {"status": status, "control_dt": DT, "window": window, "fault": fault,
            "flags": [{"cause": c, "t": 0.5, "detail": ""} for c in flags],
            "plant": {"joints": ["a", "b", "c"], "free": ["c", "a"]}}
    return Recording(arrays, meta)


# ----------------------------------------------------------------------------- one run


def test_run_metrics_over_the_last_window_rows_and_every_free_coordinate():
    r = sc.run_result(_recording())
    # e over the 4 window rows and 2 free coordinates: squares 1+4+9+16 + 0+1+0+25 = 56
    assert r["rms_err"] == pytest.approx(math.sqrt(56 / 8), rel=1e-15)
    assert r["max_err"] == 5.0  # |-5|, the largest in absolute value (the largest e is 4)
    assert r["force_err"] == pytest.approx(math.sqrt((1 + 1 + 9 + 0) / 4), rel=1e-15)
    assert r["effort"] == pytest.approx(math.sqrt((9 + 16) / 2), rel=1e-15)
    assert r["status"] == "complete" and r["cause"] is None and r["flags"] == []
    assert r["contact_fraction"] is None and r["max_gap"] is None  # not a unilateral recording


def test_a_window_of_the_whole_run_skips_the_nan_of_t0():
    r = sc.run_result(_recording(window=N * DT))
    # rows 1..7 have lambda - lambda_d = 40, row 0 is NaN and left out, then 1, -1, 3, 0
    assert r["force_err"] == pytest.approx(math.sqrt((7 * 1600 + 11) / 11), rel=1e-15)
    assert r["effort"] == pytest.approx(math.sqrt((8 * 10000 + 4 * 12.5) / 12), rel=1e-15)


def test_contact_and_gap_over_the_whole_run_also_of_a_failed_run():
    fault = {"cause": "lost_contact", "t": 1.5, "detail": "the tip left"}
    r = sc.run_result(_recording("failed", fault=fault, flags=("sliding", "lift_off", "sliding"),
                                 unilateral=True))
    assert r["rms_err"] is None and r["max_err"] is None and r["force_err"] is None and r["effort"] is None
    assert (r["cause"], r["t_fault"]) == ("lost_contact", 1.5)
    assert r["flags"] == ["lift_off", "sliding"]  # each cause once, sorted
    # 11 finite rows, 5 of them with a positive normal force (a force of exactly 0 is no contact)
    assert r["contact_fraction"] == pytest.approx(5 / 11, rel=1e-15)
    assert r["max_gap"] == 5e-3


def test_max_gap_is_zero_when_the_tip_never_left():
    rec = _recording(unilateral=True)
    rec.arrays["gap"] = np.full((N, 1), -2e-3)
    assert sc.run_result(rec)["max_gap"] == 0.0


# ----------------------------------------------------------------------------- one cell


def _cell(metrics=tuple(METRICS), draws=5, kind="unilateral"):
    return Cell(plant="p", condition="model_error", name="m",
                params={"bodies": ("b",), "spread": 0.1, "draws": draws, "seed": 0},
                metrics=metrics, duration=3.0, window=1.0, kind=kind, plant_file="p")


def _run(status="complete", rms=None, mx=None, force=None, effort=None, cf=None, gap=None,
         cause=None, flags=()):
    return {"status": status, "cause": cause, "t_fault": None if cause is None else 1.0,
            "detail": None, "flags": list(flags), "rms_err": rms, "max_err": mx, "force_err": force,
            "effort": effort, "contact_fraction": cf, "max_gap": gap}


DRAWS = [_run(rms=1.0, mx=2.0, force=0.5, effort=3.0, cf=0.5, gap=0.01, flags=["sliding"]),
         _run("flagged", rms=3.0, mx=5.0, force=1.5, effort=5.0, cf=0.25, gap=0.02,
              flags=["lift_off", "sliding"]),
         _run(rms=2.0, mx=1.0, force=1.0, effort=4.0, cf=1.0, gap=0.0),
         _run("failed", cf=0.0, gap=0.3, cause="lost_contact"),
         _run("failed", cf=0.2, gap=0.1, cause="lost_contact")]


def test_cell_aggregates_by_hand():
    e = sc.aggregate(_cell(), DRAWS, alpha=0.5)
    assert e["available"] and e["draws"] == 5 and e["completed"] == 3  # a flagged draw completed
    assert e["failure_rate"] == 2 / 5
    assert e["causes"] == {"lost_contact": 2} and e["flags"] == {"lift_off": 1, "sliding": 2}
    assert e["rms_err"] == pytest.approx(2.0) and e["max_err"] == 5.0  # mean; largest
    assert e["force_err"] == pytest.approx(1.0) and e["effort"] == pytest.approx(4.0)
    # CVaR_0.5 of (1, 3, 2): the ceil(0.5 * 3) = 2 largest, (3 + 2) / 2
    assert e["cvar_rms_err"] == pytest.approx(2.5)
    # over all five draws, the failed ones too
    assert e["contact_fraction"] == pytest.approx((0.5 + 0.25 + 1.0 + 0.0 + 0.2) / 5)
    assert e["max_gap"] == 0.3


def test_a_cell_holds_only_the_metrics_it_scores():
    e = sc.aggregate(_cell(metrics=("rms_err", "failure_rate"), kind="holonomic"), DRAWS, alpha=0.9)
    assert e["rms_err"] == pytest.approx(2.0)
    assert all(e[m] is None for m in ("max_err", "force_err", "effort", "cvar_rms_err",
                                      "contact_fraction", "max_gap"))
    na = sc.aggregate(_cell(), None, alpha=0.9, note="no regressor")
    assert not na["available"] and na["failure_rate"] is None and na["note"] == "no regressor"


@pytest.mark.parametrize("alpha", [0.5, 0.7, 0.75, 0.9, 0.95])
def test_cvar_is_the_mean_of_the_ceil_of_1_minus_alpha_n_largest(alpha, rng):
    for n in range(1, 25):
        values = list(rng.uniform(0.0, 1.0, n))
        # exact arithmetic: (1 - alpha) n with alpha read as the decimal it is written as
        k = max(1, math.ceil((1 - Fraction(str(alpha))) * n))
        want = sum(sorted(values)[-k:]) / k
        assert sc.cvar(values, alpha) == pytest.approx(want, rel=1e-12), (n, k)
        assert study_summary.cvar(values, alpha) == pytest.approx(want, rel=1e-12), (n, k)


# ----------------------------------------------------------------------------- scores, overall


def _entry(rms, force=None, failure=0.0, available=True):
    return {"available": available, "failure_rate": failure if available else None, "rms_err": rms,
            "force_err": force, "score": None, "score_force": None}


def test_scores_are_ratios_to_the_reference_and_need_every_draw_of_both():
    cell = {"fuzzy": _entry(0.5, 2.0), "pd": _entry(2.0, 4.0), "regressor": _entry(1.0, 1.0, 0.25),
            "mine": _entry(None, available=False)}
    sc.add_scores(cell, "pd")
    assert (cell["fuzzy"]["score"], cell["fuzzy"]["score_force"]) == (0.25, 0.5)
    assert cell["pd"]["score"] == 1.0
    assert cell["regressor"]["score"] is None and cell["mine"]["score"] is None
    failed_ref = {"fuzzy": _entry(0.5, 2.0), "pd": _entry(2.0, 4.0, 0.5)}
    sc.add_scores(failed_ref, "pd")
    assert failed_ref["fuzzy"]["score"] is None and failed_ref["pd"]["score"] is None


def test_overall_is_the_geometric_mean_of_the_scored_cells():
    cells = [{"results": {"fuzzy": {**_entry(1.0), "score": 0.25}}},
             {"results": {"fuzzy": {**_entry(8.0), "score": 4.0}}},
             {"results": {"fuzzy": _entry(None, available=False)}},
             {"results": {"fuzzy": _entry(1.0, failure=0.5)}}]
    s = sc.summary(cells, ["fuzzy"])["fuzzy"]
    assert s["overall_score"] == pytest.approx(1.0, rel=1e-12)  # sqrt(0.25 * 4), not 2.125
    assert (s["cells_scored"], s["cells_failed"], s["cells_na"]) == (2, 1, 1)


# ----------------------------------------------------------------------------- the documents


def _doc():
    """A complete scorecard document of two cells, built from aggregates as evaluate does."""
    laws = ["fuzzy", "pd", "regressor"]
    hol = _cell(metrics=("rms_err", "max_err", "effort", "failure_rate", "cvar_rms_err"),
                draws=2, kind="holonomic")
    ok = [_run(rms=0.1 + 0.2, mx=1 / 3, effort=2.0), _run(rms=1 / 3, mx=0.3, effort=2.0)]
    ref = [_run(rms=1.2, mx=2.0, effort=1.0), _run(rms=0.8, mx=2.0, effort=1.0)]
    bad = [_run("failed", cause="nonfinite_state"), _run(rms=0.5, mx=1.0, effort=2.0)]
    cells = []
    for k, runs in enumerate([{"fuzzy": ok, "pd": ref, "regressor": None},
                              {"fuzzy": ok, "pd": bad, "regressor": bad}]):
        entries = {law: sc.aggregate(hol, runs[law], 0.9, None if runs[law] else "no regressor")
                   for law in laws}
        sc.add_scores(entries, "pd")
        cells.append({"id": f"p/c{k}", "plant": "p", "condition": "model_error", "kind": "holonomic",
                      "params": {"draws": 2}, "metrics": list(hol.metrics), "duration": 3.0,
                      "window": 1.0, "draws": 2, "specs_hash": "0" * 16, "results": entries})
        sc.add_intervals(cells[-1], "pd", "tracking")
    return {"schema": sc.SCHEMA_ID,
            "suite": {"name": "s", "version": "s-0123456789", "base_version": "s-0123456789",
                      "file": "s.toml", "quick": False, "selected": False, "alpha": 0.9,
                      "reference": "pd", "baselines": laws, "cells": len(cells),
                      "engine": "mujoco-4.1", "score": "tracking"},
            "controller": {"label": "fuzzy", "spec": "fuzzy", "builtin": True}, "laws": laws,
            "environment": {k: "x" for k in ("afc_mj_version", "mujoco_version", "numpy_version",
                                             "python", "machine", "created")},
            "score": {"mode": "tracking", "formula": sc.SCORE_FORMULA, "overall": sc.OVERALL_FORMULA,
                      "reference": "pd", "interval": sc.INTERVAL_TEXT},
            "metrics": sc.METRIC_DOCS, "cells": cells, "summary": sc.summary(cells, laws, "pd")}


def test_the_document_validates_and_the_markdown_says_n_a_fail_and_ref_failed():
    doc = _doc()
    assert sc.validate(doc) == []
    assert doc["cells"][0]["results"]["fuzzy"]["score"] == pytest.approx((0.3 + 1 / 3) / 2 / 1.0)
    md = sc.markdown(doc)
    # the interval over the 2 draws' 4 resamples: 0.3 / 1.2, (0.3 + 1/3) / 2, 1/3 / 0.8
    assert "| p/c0 | 0.317 [0.25, 0.417] | 1 [1, 1] | n/a |" in md
    assert "| p/c1 | ok (ref. failed) | fail 50% | fail 50% |" in md


def test_the_csv_floats_read_back_exactly():
    doc = _doc()
    rows = list(csv.DictReader(io.StringIO(sc.csv_text(doc))))
    fuzzy = next(r for r in rows if r["cell"] == "p/c0" and r["law"] == "fuzzy")
    e = doc["cells"][0]["results"]["fuzzy"]
    for m in ("rms_err", "max_err", "score", "cvar_rms_err"):
        assert float(fuzzy[m]) == e[m], m  # repr: bit-exact, not 6 digits
    assert e["rms_err"] == ((0.1 + 0.2) + 1 / 3) / 2 and e["max_err"] == 1 / 3  # 17 digits each


@pytest.mark.parametrize("breaks", ["score", "failure_rate", "causes"])
def test_the_validator_catches_numbers_that_do_not_follow_the_formulas(breaks):
    doc = _doc()
    e = doc["cells"][0]["results"]["fuzzy"]
    if breaks == "score":
        e["score"] *= 1.001  # 0.1 % off the formula
    elif breaks == "failure_rate":
        e["failure_rate"] = 0.5  # no draw failed
    else:
        doc["cells"][1]["results"]["pd"]["causes"] = {}  # one failed draw, no cause
    assert any(breaks.split("_")[0] in err for err in sc.validate(doc))


# ----------------------------------------------------------------------------- the suite version

SUITE = """\
# a comment
[suite]
name = "t"
duration = 2.0
window = 0.5
alpha = 0.9
reference = "pd"
baselines = ["fuzzy", "pd", "regressor"]

[quick]
duration = 0.3
window = 0.5
draws = 2

[[cell]]
plant = "arm_circle"
condition = "model_error"
bodies = ["link1", "link2"]
spread = 0.3
draws = 4
seed = 1

[[cell]]
plant = "wheel"
condition = "disturbance"
scale = 2.0
duration = 0.25
"""

# One edit of every field that changes results: each must change the version.
CHANGES = {
    "alpha": ("alpha = 0.9", "alpha = 0.8"),
    "reference": ('reference = "pd"', 'reference = "fuzzy"'),
    "baselines": ('baselines = ["fuzzy", "pd", "regressor"]', 'baselines = ["fuzzy", "pd"]'),
    "baselines order": ('baselines = ["fuzzy", "pd", "regressor"]',
                        'baselines = ["pd", "fuzzy", "regressor"]'),
    "suite duration": ("duration = 2.0", "duration = 3.0"),
    "window": ("window = 0.5\nalpha", "window = 0.25\nalpha"),
    "spread": ("spread = 0.3", "spread = 0.2"),
    "draws": ("draws = 4", "draws = 5"),
    "seed": ("seed = 1", "seed = 2"),
    "bodies": ('bodies = ["link1", "link2"]', 'bodies = ["link2", "link1"]'),
    "scale": ("scale = 2.0", "scale = 3.0"),
    "cell duration": ("duration = 0.25", "duration = 0.5"),
    "cell name": ('condition = "disturbance"', 'condition = "disturbance"\nname = "d2"'),
    "metrics": ('scale = 2.0', 'scale = 2.0\nmetrics = ["rms_err", "max_err"]'),
    "plant": ('plant = "wheel"', 'plant = "diff_drive"'),
    "condition": ('condition = "disturbance"\nscale = 2.0', 'condition = "nominal"'),
    "cell order": (None, None),
}


def _load(tmp_path, text, name="t.toml", **kw):
    path = tmp_path / name
    path.write_text(text)
    return load_suite(path, **kw)


def _swap_cells(text):
    head, c1, c2 = text.split("[[cell]]")
    return head + "[[cell]]" + c2.rstrip() + "\n\n[[cell]]" + c1.rstrip() + "\n"


def test_the_version_is_name_and_10_hex_digits_and_ignores_layout(tmp_path):
    s = _load(tmp_path, SUITE)
    assert re.fullmatch(r"t-[0-9a-f]{10}", s.version)
    relaid = SUITE.replace("# a comment", "# another comment\n\n")
    relaid = relaid.replace("spread = 0.3", "spread   =   0.30")
    assert _load(tmp_path, relaid, "u.toml").version == s.version  # the file's name is no field
    # neither the description nor the [quick] table changes the full suite's results
    other = SUITE.replace('name = "t"', 'name = "t"\ndescription = "words"').replace("draws = 2", "draws = 3")
    assert _load(tmp_path, other, "v.toml").version == s.version
    assert s.base_version == s.version


@pytest.mark.parametrize("field", list(CHANGES))
def test_the_version_changes_with_every_field_that_changes_results(tmp_path, field):
    old, new = CHANGES[field]
    text = _swap_cells(SUITE) if old is None else SUITE.replace(old, new, 1)
    assert text != SUITE
    assert _load(tmp_path, text).version != _load(tmp_path, SUITE, "base.toml").version, field


def test_the_version_follows_the_mujoco_minor_version_not_the_patch(tmp_path, monkeypatch):
    s = _load(tmp_path, SUITE)
    major, minor = mujoco.__version__.split(".")[:2]
    v = s.version
    assert engine_version() == f"mujoco-{major}.{minor}"
    monkeypatch.setattr(mujoco, "__version__", f"{major}.{minor}.99")
    assert s.version == v
    monkeypatch.setattr(mujoco, "__version__", f"{major}.{int(minor) + 1}.0")
    assert s.version != v
    monkeypatch.setattr(mujoco, "__version__", f"{int(major) + 1}.{minor}.0")
    assert s.version != v


def test_monte_carlo_factors_follow_the_documented_draw(tmp_path):
    c = _load(tmp_path, SUITE).cells[0]
    want = np.random.default_rng(1).uniform(0.7, 1.3, size=(4, 2))  # seed 1, one row per draw
    assert np.array_equal(np.array(c.scale_factors()), want)
    assert c.draws == 4 and _load(tmp_path, SUITE).cells[1].draws == 1


def test_quick_and_selected_suites_have_their_own_versions(tmp_path):
    full = _load(tmp_path, SUITE)
    assert full.cells[1].window == 0.25  # a cell's window never exceeds its duration
    q = _load(tmp_path, SUITE, quick=True)
    assert q.quick and q.base_version == full.version and q.version != full.version
    assert [c.duration for c in q.cells] == [0.3, 0.3]
    assert [c.window for c in q.cells] == [0.3, 0.3]  # [quick] window 0.5 > duration 0.3
    assert q.cells[0].draws == 2  # min(4, [quick] draws)
    sel = select(full, ["arm_circle/*"])
    assert sel.selected and [c.id for c in sel.cells] == ["arm_circle/model_error"]
    assert sel.version != full.version and sel.base_version == full.version
    lim = select(full, None, limit=1)
    assert len(lim.cells) == 1 and lim.selected


@pytest.mark.parametrize("alpha", ["0.0", "1.0"])
def test_alpha_must_lie_strictly_between_0_and_1(tmp_path, alpha):
    with pytest.raises(SpecError, match=r"t\.toml: suite\.alpha: must be in \(0, 1\)"):
        _load(tmp_path, SUITE.replace("alpha = 0.9", f"alpha = {alpha}"))


# ----------------------------------------------------------------------------- the cells' runs


def _cond(condition, **params):
    return replace(_cell(), condition=condition, params=params, duration=1.5, window=0.75)


def test_cell_conditions_change_the_task_as_documented():
    plant, task, _ = ev.base_specs("arm_circle")
    t = ev.cell_task(_cond("nominal"), task)
    assert (t.duration, t.window) == (1.5, 0.75)
    t = ev.cell_task(_cond("disturbance", scale=2.0), task)
    assert t.disturbance.high == tuple(2.0 * x for x in task.disturbance.high)
    assert t.disturbance.low == tuple(2.0 * x for x in task.disturbance.low)
    assert any(task.disturbance.high) and any(task.disturbance.low)
    t = ev.cell_task(_cond("sensor_noise", q=1e-3, qd=2e-2, lam=0.5, seed=7), task)
    assert (t.noise.q, t.noise.qd, t.noise.lam, t.noise.seed) == (1e-3, 2e-2, 0.5, 7)
    t = ev.cell_task(_cond("saturation", torque_limit=(30.0, 20.0)), task)
    assert tuple(t.torque_limit) == (30.0, 20.0)
    t = ev.cell_task(_cond("perturbed_surface", amplitude=0.1, omega=4.0), task)
    assert (t.surface.amplitude, t.surface.omega) == (0.1, 4.0)
    t = ev.cell_task(_cond("contact_force", lambda_d=(7.0,)), task)
    assert tuple(t.lambda_d) == (7.0,)


def test_model_error_scales_mass_and_inertia_on_top_of_the_plants_own_scale(tmp_path):
    plant, _, _ = ev.base_specs("arm_circle")
    plant = replace(plant, scale=(("link1.mass", 2.0),))
    c = _load(tmp_path, SUITE).cells[0]
    plants = ev.cell_plants(c, plant)
    assert len(plants) == 4
    for p, row in zip(plants, c.scale_factors(), strict=True):
        assert p.scale == (("link1.mass", 2.0), ("link1.mass", row[0]), ("link1.inertia", row[0]),
                           ("link2.mass", row[1]), ("link2.inertia", row[1]))


def test_columns_and_specs_hash_name_each_law_once(tmp_path):
    suite = _load(tmp_path, SUITE)
    ref = ev.parse_controller("pd")
    assert ev.laws_of(suite, ref) == ["pd", "fuzzy", "regressor"]
    jobs, _ = ev.plan(select(suite, ["wheel/*"]), ref)
    h = ev.specs_hash(jobs, ref)
    assert ev.specs_hash([replace(j, label=f"{j.label}2") for j in jobs], ref) != h
    other = replace(ref, text="mine.py:Other", builtin=False)
    with_target = [replace(j, target="mine.py:Mine") for j in jobs]
    assert ev.specs_hash(with_target, replace(ref, text="mine.py:Mine", builtin=False)) != \
        ev.specs_hash(with_target, other)
