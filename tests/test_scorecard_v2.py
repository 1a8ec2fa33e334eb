"""Scorecard v2 (docs/evaluate.md, "Suite v2"): the new per-run metrics against hand values on
synthetic recordings, the multi-axis score and its budgets, the paired bootstrap's intervals,
suite v2's file (v1's version unmoved), the noise seeds of sensor_noise draws, the Pareto
figures, and the claim of issue 16: a chattering sliding-mode law beats the fuzzy law on
tracking yet loses overall."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from afc_mj.run.recording import Recording
from afc_mj.specs.controller import LAWS
from afc_mj.suite import evaluate as ev
from afc_mj.suite import scorecard as sc
from afc_mj.suite.spec import Cell, engine_version, load_suite, resolve_suite, select

ROOT = Path(__file__).resolve().parents[1]
CHATTERING = ROOT / "docs" / "examples" / "chattering.py"

# ----------------------------------------------------------------------------- one run

DT, N = 0.25, 8  # window = 1.0 s: the last 4 rows (t = 1.0 .. 1.75), exact in binary


def _rec(tau, **arrays):
    t = DT * np.arange(N)
    base = {"t": t, "q": np.zeros((N, 1)), "q_ref": np.zeros((N, 1)), "tau": np.asarray(tau, float)}
    meta = {"status": "complete", "control_dt": DT, "window": 1.0, "fault": None, "flags": [],
            "plant": {"joints": ["a"], "free": ["a"]}}
    return Recording({**base, **arrays}, meta)


def test_smoothness_of_an_alternating_torque_is_twice_its_amplitude():
    # outside the window a ramp (never counted); inside +3, -3, +3, -3 on one actuator and a
    # constant 1 on the other: the steps are 6 (3 of them) and 0 (3 of them)
    tau = np.zeros((N, 2))
    tau[:4, 0] = [10, 20, 30, 40]
    tau[4:, 0] = [3, -3, 3, -3]
    tau[4:, 1] = 1.0
    r = sc.run_result(_rec(tau))
    assert r["smoothness"] == pytest.approx(math.sqrt(3 * 36 / 6), rel=1e-15)  # 6 / sqrt(2)
    assert r["peak_effort"] == 3.0
    assert r["effort"] == pytest.approx(math.sqrt((4 * 9 + 4 * 1) / 8), rel=1e-15)
    # one actuator flipping +-a every step: smoothness = 2 a exactly
    flip = np.tile([[2.5], [-2.5]], (N // 2, 1))
    assert sc.run_result(_rec(flip))["smoothness"] == 5.0


def test_constraint_health_over_the_window():
    tau = np.zeros((N, 1))
    viol = np.array([9, 9, 9, 9, 1e-4, -3e-4, 2e-4, np.nan])[:, None]  # rows 0-3: outside
    assert sc.run_result(_rec(tau, violation=viol))["violation"] == 3e-4
    gap = np.array([-9, -9, -9, -9, 1e-3, -2e-4, -5e-4, 0.0])[:, None]  # penetration 5e-4 m
    assert sc.run_result(_rec(tau, gap=gap, in_contact=np.ones((N, 1))))["violation"] == 5e-4
    lifted = np.array([-9, -9, -9, -9, 1e-3, 2e-3, 0.0, 0.0])[:, None]
    assert sc.run_result(_rec(tau, gap=lifted, in_contact=np.ones((N, 1))))["violation"] == 0.0
    # two pairs (x, y each): the largest speed is |(3, 4)| = 5 at row 6; 99 lies outside
    slip = np.zeros((N, 4))
    slip[0] = 99.0
    slip[5] = [1.0, 0.0, 0.0, -2.0]
    slip[6] = [0.0, 0.0, 3.0, 4.0]
    ratio = np.zeros((N, 2))
    ratio[4:, 0] = [0.1, 0.4, np.inf, 0.2]  # a pair off the ground reads inf: not a number
    ratio[4:, 1] = 0.3
    ratio[0] = 7.0
    r = sc.run_result(_rec(tau, slip=slip, friction_ratio=ratio))
    assert (r["slip"], r["friction_ratio"]) == (5.0, 0.4)
    assert r["violation"] is None


# ----------------------------------------------------------------------------- one cell


def _cell(draws, metrics=("rms_err", "force_err", "effort", "smoothness", "failure_rate")):
    return Cell(plant="p", condition="model_error", name="m",
                params={"bodies": ("b",), "spread": 0.1, "draws": draws, "seed": 0}, metrics=metrics,
                duration=3.0, window=1.0, kind="holonomic", plant_file="p")


def _run(rms, force, effort, smooth, status="complete"):
    failed = status == "failed"
    return {"status": status, "cause": "nonfinite_state" if failed else None, "t_fault": None,
            "detail": None, "flags": [], "rms_err": None if failed else rms,
            "force_err": None if failed else force, "effort": None if failed else effort,
            "smoothness": None if failed else smooth}


def _entries(law_runs, ref_runs, draws, mode="multi_axis", **laws):
    cell = _cell(draws)
    entries = {"law": sc.aggregate(cell, law_runs, 0.9), "pd": sc.aggregate(cell, ref_runs, 0.9)}
    entries.update({k: sc.aggregate(cell, v, 0.9) for k, v in laws.items()})
    sc.add_scores(entries, "pd", mode)
    doc_cell = {"id": "p/m", "draws": draws, "results": entries}
    sc.add_intervals(doc_cell, "pd", mode)
    return entries


REF = [_run(1.0, 2.0, 4.0, 0.5), _run(3.0, 2.0, 4.0, 0.5)]


def test_the_multi_axis_score_is_the_geometric_mean_with_effort_and_smoothness_as_budgets():
    # means: law (0.5, 4, 8, 2) against pd (2, 2, 4, 0.5): ratios 0.25, 2, 2, 4
    law = [_run(0.25, 4.0, 8.0, 2.0), _run(0.75, 4.0, 8.0, 2.0)]
    e = _entries(law, REF, 2)
    assert (e["law"]["score_tracking"], e["law"]["score_force"]) == (0.25, 2.0)
    assert (e["law"]["score_effort"], e["law"]["score_smoothness"]) == (2.0, 4.0)
    assert e["law"]["score"] == pytest.approx((0.25 * 2 * 2 * 4) ** 0.25, rel=1e-14)  # = 2 ** 0.25
    assert e["pd"]["score"] == 1.0
    # half PD's effort and a tenth of its torque changes earn nothing: budgets, not rewards
    frugal = [_run(1.0, 2.0, 2.0, 0.05), _run(3.0, 2.0, 2.0, 0.05)]
    f = _entries(frugal, REF, 2)["law"]
    assert (f["score_effort"], f["score_smoothness"]) == (0.5, pytest.approx(0.1))
    assert f["score"] == 1.0
    # a law that applies no torque tracks badly and cannot win through effort (it would score
    # (4 x 1 x 1e-6 x 1e-6)^(1/4) = 0.002 with the ratios as they are)
    idle = [_run(8.0, 2.0, 0.0, 0.0), _run(8.0, 2.0, 0.0, 0.0)]
    assert _entries(idle, REF, 2)["law"]["score"] == pytest.approx(4 ** 0.25, rel=1e-14)
    # v1's formula: the tracking ratio alone, the other ratios reported beside it
    t = _entries(law, REF, 2, mode="tracking")["law"]
    assert t["score"] == 0.25 and t["score_effort"] == 2.0


def test_a_failed_draw_gates_the_score_and_the_interval():
    law = [_run(0.25, 4.0, 8.0, 2.0), _run(0, 0, 0, 0, status="failed")]
    e = _entries(law, REF, 2)
    assert e["law"]["score"] is None and e["law"]["score_ci"] is None
    assert e["law"]["per_draw"]["rms_err"] == [0.25, None]
    assert _entries(REF, law, 2)["pd"]["score"] is None  # the reference failed: nobody scores


# ----------------------------------------------------------------------------- bootstrap


def test_identical_draws_and_single_draws_give_zero_width_intervals():
    same = [_run(0.5, 1.0, 4.0, 1.0)] * 5
    e = _entries(same, [_run(1.0, 2.0, 4.0, 0.5)] * 5, 5)
    assert e["law"]["score_ci"] == [e["law"]["score"], e["law"]["score"]]
    one = _entries([_run(0.3, 1.0, 4.0, 1.0)], [_run(1.0, 2.0, 4.0, 0.5)], 1)
    assert one["law"]["score_ci"] == [one["law"]["score"]] * 2


def test_the_bootstrap_is_paired():
    # every draw of the law is exactly half the reference's on every axis, but the draws spread
    # over a factor of 10: a paired resample keeps the ratio 0.5 in every resample (zero width),
    # an unpaired one would not
    ref = [_run(x, x, x, x) for x in (1.0, 2.0, 5.0, 10.0)]
    law = [_run(x / 2, x / 2, x / 2, x / 2) for x in (1.0, 2.0, 5.0, 10.0)]
    e = _entries(law, ref, 4, mode="tracking")["law"]
    assert e["score"] == 0.5 and e["score_ci"] == pytest.approx([0.5, 0.5], rel=1e-14)
    unpaired = [_run(x / 2, 1, 1, 1) for x in (10.0, 5.0, 2.0, 1.0)]  # the same values, shuffled
    u = _entries(unpaired, ref, 4, mode="tracking")["law"]
    assert u["score"] == 0.5 and u["score_ci"][1] - u["score_ci"][0] > 0.2


def test_the_bootstrap_of_two_draws_by_hand():
    # two draws: the resamples are (0,0), (1,1) with probability 1/4 each and a mix (1/2); the
    # 2.5 and 97.5 percentiles of 2000 are the extremes 0.25 / 1 and 1 / 2 of the tracking ratio
    law = [_run(0.25, 1, 1, 1), _run(1.0, 1, 1, 1)]
    ref = [_run(1.0, 1, 1, 1), _run(2.0, 1, 1, 1)]
    e = _entries(law, ref, 2, mode="tracking")["law"]
    assert e["score"] == pytest.approx(1.25 / 3, rel=1e-15)
    assert e["score_ci"] == [0.25, 0.5]
    idx = sc.resample_indices("p/m", 2)
    assert idx.shape == (sc.BOOT_B, 2) and np.array_equal(idx, sc.resample_indices("p/m", 2))
    share = np.mean(idx.sum(axis=1) == 1)  # mixed resamples
    assert 0.45 < share < 0.55


def test_the_overall_interval_resamples_every_cell_at_once():
    law = [_run(0.25, 1, 1, 1), _run(1.0, 1, 1, 1)]
    ref = [_run(1.0, 1, 1, 1), _run(2.0, 1, 1, 1)]
    cells = [{"id": f"p/{k}", "draws": 2, "results": _entries(law, ref, 2, mode="tracking")}
             for k in "abcd"]
    s = sc.summary(cells, ["law", "pd"], "pd", "tracking")
    assert s["law"]["overall_score"] == pytest.approx(1.25 / 3, rel=1e-14)
    lo, hi = s["law"]["overall_ci"]
    # the four cells resample independently: all four at their lowest ratio 0.25 has
    # probability 1 / 256 (and three of them 4 / 128 more), under the 2.5 % tail, so the
    # overall's interval lies strictly inside a cell's [0.25, 0.5]: its ends are the
    # geometric means of three cells at an extreme and one at the middle 5 / 12
    assert lo == pytest.approx((0.25 ** 3 * 5 / 12) ** 0.25, rel=1e-12)  # 0.284
    assert hi == pytest.approx((0.5 ** 3 * 5 / 12) ** 0.25, rel=1e-12)  # 0.478
    assert s["pd"]["overall_ci"] == [1.0, 1.0]


# ----------------------------------------------------------------------------- the suite files


def test_v1_keeps_its_version_and_v2_holds_its_cells():
    v1, v2 = load_suite("v1"), load_suite("v2")
    if engine_version() == "mujoco-4.1":  # the version README and docs cite
        assert v1.version == "v1-27b41159be"
    assert v1.score == "tracking" and v1.score_given is None
    assert v2.score == "multi_axis"
    assert v2.baselines == ("fuzzy", "pd", "regressor", "computed_torque", "sliding_mode", "rbf")
    assert [c.id for c in v2.cells] == [c.id for c in v1.cells]
    for a, b in zip(v1.cells, v2.cells, strict=True):
        pa, pb = dict(a.params), dict(b.params)
        if b.condition == "sensor_noise":
            seeds = 8 if b.plant == "arm_circle" else 2
            assert pb.pop("draws") == seeds and b.draws == seeds and a.draws == 1
        if b.id == "diff_drive/model_error":
            assert (pa.pop("draws"), pb.pop("draws")) == (32, 8)
        assert pa == pb, a.id
        assert {"smoothness", "peak_effort"} <= set(b.metrics)
        assert set(a.metrics) <= set(b.metrics)
    by = {c.id: c for c in v2.cells}
    assert {"slip", "friction_ratio"} <= set(by["wheel/nominal"].metrics)
    assert "violation" in by["arm_circle/nominal"].metrics and "violation" in by["arm_ring/nominal"].metrics


def test_the_new_keys_are_hashed_only_when_present(tmp_path):
    text = resolve_suite("v1").read_text()
    v = load_suite("v1").version
    p = tmp_path / "v1.toml"
    p.write_text(text.replace('reference = "pd"', 'reference = "pd"\nscore = "tracking"'))
    assert load_suite(p).version != v  # written: hashed (the default, but said)
    noise = "# paper units (lambda_d = 10)\nseed = 1\n"  # arm_circle/sensor_noise
    assert noise in text
    p.write_text(text.replace(noise, noise + "draws = 1\n"))  # one noise draw, as without
    assert load_suite(p).version != v
    p.write_text(text)
    assert load_suite(p).version == v
    p.write_text(text.replace('reference = "pd"', 'reference = "pd"\nscore = "best"'))
    with pytest.raises(Exception, match=r"suite\.score: expected one of tracking, multi_axis"):
        load_suite(p)


def test_sensor_noise_draws_are_noise_seeds():
    suite = select(load_suite("v2", quick=True), ["wheel/sensor_noise"])
    cell = suite.cells[0]
    assert cell.draws == 2  # [quick] draws
    jobs, _ = ev.plan(replace(suite, baselines=("fuzzy", "pd")), ev.parse_controller("fuzzy"))
    seeds = sorted({(j.label, j.draw, j.task.noise.seed) for j in jobs})
    assert seeds == [("fuzzy", 0, 2), ("fuzzy", 1, 3), ("pd", 0, 2), ("pd", 1, 3)]
    assert all(j.plant == jobs[0].plant for j in jobs)  # the same plant, other noise


# ----------------------------------------------------------------------------- evaluations


def _short(ids, duration=2.0, baselines=("fuzzy", "pd")):
    """Suite v2's cells ``ids`` at ``duration`` s (window: the last half), on ``baselines``."""
    s = select(load_suite("v2"), ids)
    cells = tuple(replace(c, duration=duration, window=duration / 2) for c in s.cells)
    return replace(s, baselines=baselines, cells=cells)


@pytest.fixture(scope="module")
def chatter_doc():
    suite = _short(["arm_circle/nominal", "wheel/nominal"])
    return ev.evaluate(suite, ev.parse_controller(f"{CHATTERING}:Chattering"), workers=2)


def test_the_chattering_law_tracks_better_than_fuzzy_and_loses_overall(chatter_doc):
    doc = chatter_doc
    assert sc.validate(doc) == [] and doc["laws"] == ["Chattering", "fuzzy", "pd"]
    for c in doc["cells"]:
        chat, fuzzy = c["results"]["Chattering"], c["results"]["fuzzy"]
        assert chat["completed"] == 1 and fuzzy["completed"] == 1
        assert chat["score_tracking"] < fuzzy["score_tracking"], c["id"]
        assert chat["score_smoothness"] > 100 and chat["smoothness"] > 1.0  # N m per 1 ms step
        assert chat["score"] > fuzzy["score"], c["id"]
    s = doc["summary"]
    assert s["Chattering"]["overall_score"] > s["fuzzy"]["overall_score"]
    # v1's formula on the same runs: the chattering law would win
    v1_chat = math.prod(c["results"]["Chattering"]["score_tracking"] for c in doc["cells"])
    v1_fuzzy = math.prod(c["results"]["fuzzy"]["score_tracking"] for c in doc["cells"])
    assert v1_chat < v1_fuzzy


def test_v2_scorecard_files_intervals_and_pareto_figures(chatter_doc, tmp_path):
    paths = sc.write(chatter_doc, tmp_path)
    names = {p.name for p in paths}
    assert {"pareto_arm_circle.png", "pareto_wheel.png", "scorecard.png"} <= names
    assert all((tmp_path / n).stat().st_size > 10_000 for n in ("pareto_arm_circle.png", "pareto_wheel.png"))
    doc = json.loads((tmp_path / "scorecard.json").read_text())
    assert doc["schema"] == "afc_mj.scorecard/2" and doc["suite"]["engine"] == engine_version()
    assert doc["score"]["mode"] == "multi_axis"
    for c in doc["cells"]:  # deterministic single-draw cells: zero-width intervals
        for e in c["results"].values():
            assert e["score_ci"] == [e["score"], e["score"]]
            assert len(e["per_draw"]["rms_err"]) == 1
    md = (tmp_path / "scorecard.md").read_text()
    e = doc["cells"][0]["results"]["fuzzy"]
    assert f"| {sc._fmt(e['score'], 3)} [{sc._fmt(e['score'], 3)}, {sc._fmt(e['score'], 3)}] |" in md
    assert "## Axis scores per cell" in md
    header = (tmp_path / "scorecard.csv").read_text().splitlines()[0].split(",")
    assert {"smoothness", "score_effort", "score_lo", "score_hi"} <= set(header)


def test_the_validator_catches_broken_v2_entries(chatter_doc):
    def broken(change):
        d = json.loads(json.dumps(chatter_doc))
        change(d["cells"][0]["results"]["fuzzy"])
        return sc.validate(d)

    assert broken(lambda e: e.update(score=e["score"] * 1.001))  # off the geometric mean
    assert broken(lambda e: e.update(score_effort=e["score_effort"] * 1.01))
    assert broken(lambda e: e.update(score_ci=[e["score"] * 1.1, e["score"] * 1.2]))  # not around it
    assert broken(lambda e: e["per_draw"]["rms_err"].append(0.1))  # a draw too many
    assert broken(lambda e: e["per_draw"].update(rms_err=[e["rms_err"] * 2]))
    assert broken(lambda e: e.update(score_ci=[0.1]))


@pytest.mark.skipif(not {"computed_torque", "sliding_mode", "rbf"} <= set(LAWS),
                    reason="the new built-in laws are not in afc_mj.specs.controller.LAWS yet")
def test_v2_quick_runs_every_baseline(tmp_path):
    suite = select(load_suite("v2", quick=True), ["arm_circle/nominal", "wheel/model_error"])
    doc = ev.evaluate(suite, ev.parse_controller("fuzzy"), workers=2)
    assert sc.validate(doc) == [] and doc["laws"] == list(suite.baselines)
