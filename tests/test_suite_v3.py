"""Suite v3 (docs/evaluate.md, "Suite v3"): suite v2's cells unchanged, then the real robots'
cells (nominal, model error, sensor noise, saturation), which fit their plants and score."""

from __future__ import annotations

import mujoco
import pytest

from afc_mj.physics.build import build_plant
from afc_mj.run.commands import plant_specs
from afc_mj.suite import evaluate as ev
from afc_mj.suite import scorecard as sc
from afc_mj.suite.spec import load_suite, select

NEW_PLANTS = ("panda_wipe", "mobile_manipulator")
CONDITIONS = ["nominal", "model_error", "sensor_noise", "saturation"]


@pytest.fixture(scope="module")
def v2_v3():
    return load_suite("v2"), load_suite("v3")


def test_v3_keeps_every_v2_cell_and_setting(v2_v3):
    v2, v3 = v2_v3
    for field in ("duration", "window", "alpha", "reference", "score", "baselines"):
        assert getattr(v3, field) == getattr(v2, field), field
    head = v3.cells[:len(v2.cells)]
    assert [c.id for c in head] == [c.id for c in v2.cells]
    for a, b in zip(v2.cells, head, strict=True):  # every field of the cell, not only its id
        assert (a.condition, dict(a.params), a.metrics, a.draws, a.duration, a.window) == \
               (b.condition, dict(b.params), b.metrics, b.draws, b.duration, b.window), a.id
    assert v3.version != v2.version and v3.version.startswith("v3-")


@pytest.mark.parametrize("plant", NEW_PLANTS)
def test_the_new_plants_have_the_four_conditions_and_they_fit_the_plant(v2_v3, plant):
    v2, v3 = v2_v3
    new = [c for c in v3.cells[len(v2.cells):] if c.plant == plant]
    assert [c.condition for c in new] == CONDITIONS
    spec, _, _ = plant_specs(plant)
    model = build_plant(spec).model
    by = {c.condition: c for c in new}
    for body in by["model_error"].params["bodies"]:  # each names a massive body of the model
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        assert b >= 0 and model.body_mass[b] > 0, body
    assert len(by["saturation"].params["torque_limit"]) == len(spec.actuators)
    assert by["model_error"].draws >= 8 and by["sensor_noise"].draws >= 2
    assert {"force_err", "violation", "smoothness"} <= set(by["nominal"].metrics)


@pytest.mark.parametrize("plant", NEW_PLANTS)
def test_new_cells_score_on_the_laws_the_plant_supports(plant):
    """--quick (0.3 s runs) of the plant's four cells: the regressor and computed torque are
    n/a with the plant's reason, the other four laws complete every draw and score; the mobile
    plant's cells also hold its rolling contacts' slip and friction ratio."""
    suite = select(load_suite("v3", quick=True), [f"{plant}/*"])
    doc = ev.evaluate(suite, ev.parse_controller("fuzzy"), workers=2)
    assert sc.validate(doc) == []
    assert [c["id"] for c in doc["cells"]] == [f"{plant}/{k}" for k in CONDITIONS]
    for cell in doc["cells"]:
        for law in ("regressor", "computed_torque"):
            r = cell["results"][law]
            assert r["available"] is False and plant in r["note"] and r["score"] is None
        if plant == "mobile_manipulator":
            assert cell["kind"] == "mobile"
            for law in ("fuzzy", "pd"):
                r = cell["results"][law]
                assert 0 < r["slip"] < 1e-3 and 0 < r["friction_ratio"] < 1  # rolling, in the cone
        for law in ("fuzzy", "pd", "sliding_mode", "rbf"):
            r = cell["results"][law]
            assert r["available"] and r["failure_rate"] == 0.0, (cell["id"], law, r["causes"])
            assert r["completed"] == r["draws"] == cell["draws"]
            assert r["score"] > 0 and r["force_err"] is not None
        assert cell["results"]["pd"]["score"] == 1.0  # PD is the reference law
    assert doc["summary"]["fuzzy"]["cells_scored"] == 4
    assert doc["summary"]["regressor"]["cells_na"] == 4


def test_panda_saturation_binds_and_leaves_the_gravity_load():
    """The full-length saturation cell: its limits clip the fuzzy law's start-up and PD's load
    on joint 2 (peak |tau| = the limit), and both laws complete (tighter limits drive PD into a
    singular partition, suites/v3.toml says)."""
    from dataclasses import replace

    suite = select(load_suite("v3"), ["panda_wipe/saturation"])
    suite = replace(suite, baselines=("fuzzy", "pd"))
    doc = ev.evaluate(suite, ev.parse_controller("fuzzy"), workers=2)
    cell = doc["cells"][0]
    limit = cell["params"]["torque_limit"]
    for law in ("fuzzy", "pd"):
        assert cell["results"][law]["failure_rate"] == 0.0, cell["results"][law]["causes"]
    # peak_effort is over the window; the start-up's clipping shows in the fuzzy law's rows
    job = next(j for j in ev.plan(suite, ev.parse_controller("fuzzy"))[0] if j.label == "fuzzy")
    rec = ev.simulate_run(job.plant, job.task, job.controller)
    peak = abs(rec["tau"]).max(axis=0)
    assert peak[1] == pytest.approx(limit[1], rel=1e-12)  # joint 2 clipped at 19 N m
    assert (peak <= [x * (1 + 1e-12) for x in limit]).all()
    pd_job = next(j for j in ev.plan(suite, ev.parse_controller("fuzzy"))[0] if j.label == "pd")
    pd = ev.simulate_run(pd_job.plant, pd_job.task, pd_job.controller)
    window = pd["t"] >= pd["t"][-1] - cell["window"]
    assert abs(pd["tau"][window, 1]).max() == pytest.approx(limit[1], rel=1e-12)  # binds in the window


def test_a_suite_run_says_which_loop_ran_it():
    """evaluate's runs are run.runs.simulate's: the recording names the loop, and a run the
    fused loop does not take gives the reason (no silent slow path)."""
    suite = select(load_suite("v3", quick=True), ["panda_wipe/nominal", "panda_wipe/sensor_noise"])
    jobs, _ = ev.plan(suite, ev.parse_controller("fuzzy"))
    by = {(suite.cells[j.cell].condition, j.label): j for j in jobs}
    nominal = by[("nominal", "fuzzy")]
    rec = ev.simulate_run(nominal.plant, nominal.task, nominal.controller)
    assert rec.metadata["loop"] == "fused" and "loop_reason" not in rec.metadata
    noisy = by[("sensor_noise", "fuzzy")]
    rec = ev.simulate_run(noisy.plant, noisy.task, noisy.controller)
    assert rec.metadata["loop"] == "reference" and rec.metadata["loop_reason"]
