"""A study's numbers against hand computations: the documented seed derivation reproduced for
every sample (distinct noise per sample, common random numbers across controllers and grid
points), grid expansion counts, resume keys (run ids) that follow what changes a result and
not where the files lie, the results table's exact float round trip and its folder's policy,
and the summary statistics against numpy. Nothing here simulates a run."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from afc_mj.run.output import run_hash
from afc_mj.specs.errors import SpecError
from afc_mj.study import expand, load_study, select
from afc_mj.study import summary as sm
from afc_mj.study.results import Store, fmt

SEEDED = """
[study]
name = "seeded"
plant = "arm_circle"
controllers = ["fuzzy", "pd"]
samples = 3
seed = 11
duration = 0.5

[set]
task.noise.q = 0.001

[grid]
controller.gains.k0 = [1, 2]

[[axis]]
label = "kl"
paths = ["controller.gains.k_lambda"]
op = "scale"
values = [0.5, 2, 4]

[[draw]]
label = "m2"
paths = ['plant.scale."link2.mass"']
uniform = [0.8, 1.2]

[[draw]]
label = "d"
paths = ["task.disturbance.high"]
normal = [0.0, 0.1]
op = "add"
each = true

[[draw]]
label = "s"
paths = ["controller.gains.k0"]
uniform = [0.5, 1.5]
op = "scale"
"""


def _study(tmp_path, text=SEEDED, name="s.toml", folder=None):
    d = tmp_path if folder is None else tmp_path / folder
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_text(text)
    return load_study(d / name)


@pytest.fixture(scope="module")
def seeded(tmp_path_factory):
    study = _study(tmp_path_factory.mktemp("seeded"))
    return study, expand(study)


def _by_hand(sample: int):
    """The module docstring's derivation: draws from default_rng(SeedSequence([seed, s, 1])) in
    file order, the noise seed from SeedSequence([seed, s, 2])."""
    g = np.random.default_rng(np.random.SeedSequence([11, sample, 1]))
    m2 = g.uniform(0.8, 1.2)
    d = g.normal(0.0, 0.1, size=2)
    s = g.uniform(0.5, 1.5)
    noise = int(np.random.SeedSequence([11, sample, 2]).generate_state(1)[0])
    return m2, d, s, noise


def test_grid_counts(seeded):
    study, runs = seeded
    # 2 controllers x (2 k0 x 3 kl) grid points x 3 samples
    assert study.groups == 12 and study.size == 36 and len(runs) == 36
    assert len({r.group for r in runs}) == 12 and len({r.run_id for r in runs}) == 36
    points = {r.point for r in runs}
    assert points == {(k0, kl) for k0 in ("1", "2") for kl in ("0.5", "2", "4")}


def test_every_sample_draws_and_seeds_as_documented_shared_by_every_group(seeded):
    study, runs = seeded
    base = study.controllers[0]
    high0 = study.task.disturbance.high
    for r in runs:
        m2, d, s, noise = _by_hand(r.sample)
        assert r.draws == (("m2", m2), ("d[0]", d[0]), ("d[1]", d[1]), ("s", s))
        assert dict(r.spec.plant.scale) == {"link2.mass": m2}
        assert r.spec.task.disturbance.high == (high0[0] + d[0], high0[1] + d[1])
        k0, kl = (float(v) for v in r.point)
        assert r.spec.controller.gains.k0 == pytest.approx(k0 * s, rel=1e-15)
        assert r.spec.controller.gains.k_lambda == base.gains.k_lambda * kl  # a scale axis
        assert r.seed == noise and r.spec.task.noise.seed == noise
    # distinct noise and draws for every sample
    assert len({r.seed for r in runs}) == 3 and len({r.draws for r in runs}) == 3


def test_quick_selection_spans_the_study(seeded):
    _, runs = seeded
    picked = select(runs, 4)
    # evenly spread over the 36 runs: round(i * 35 / 3) for i = 0..3
    assert [r.index for r in picked] == [0, 12, 23, 35]
    assert select(runs, None) == runs and select(runs, 99) == runs


def test_run_ids_are_run_hashes_of_what_changes_a_result(tmp_path, seeded):
    study, runs = seeded
    assert all(r.run_id == run_hash(r.spec, 0.5, "compiled") for r in runs[::5])
    longer = expand(study, duration=0.75)
    assert all(a.run_id != b.run_id for a, b in zip(runs, longer, strict=True))
    ref = expand(_study(tmp_path, SEEDED.replace('duration = 0.5', 'duration = 0.5\nengine = "reference"')))
    assert all(a.run_id != b.run_id for a, b in zip(runs, ref, strict=True))


def test_run_ids_do_not_depend_on_where_the_files_lie(tmp_path):
    text = SEEDED.replace('plant = "arm_circle"', 'plant = "arm_circle"\ntask = "task.toml"')
    task = ("[task]\nduration = 0.5\nlambda_d = [10.0]\n[task.reference]\namplitude = [1.0]\n"
            "omega = [1.0]\nphase = [0.0]\noffset = [0.0]\n[task.disturbance]\nhigh = [0.5, 0.25]\n"
            "low = [0.0, -0.25]\nperiod = 6.283185307179586\n[task.initial]\nq = [0.0]\nqd = [0.0]\n")
    ids = []
    for folder in ("a", "b/c"):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "task.toml").write_text(task)
        ids.append([r.run_id for r in expand(_study(tmp_path, text, folder=folder))])
    assert ids[0] == ids[1]


# ----------------------------------------------------------------------------- the table


def test_table_cells_round_trip_exactly():
    for v in (0.1 + 0.2, 1 / 3, 1e-300, -2.5e17, math.pi):
        assert float(fmt(v)) == v
    assert float(fmt(np.float32(0.1))) == float(np.float32(0.1))
    assert fmt(np.int64(3)) == "3" and fmt(float("nan")) == "" and fmt(None) == ""
    assert fmt(True) == "true"


def _store(out, study, **kw):
    store = Store(out, study, **kw)
    getattr(store, "begin", lambda: None)()  # the folder is written from begin() on
    return store


def _result(run, value):
    return {"run_id": run.run_id, "status": "complete", "metrics": {"rms_err_q1_last": value},
            "engine": "compiled", "wall_s": 0.125}


def test_stored_chunks_resume_with_their_exact_values_and_labels(tmp_path, seeded):
    study, runs = seeded
    out = tmp_path / "out"
    store = _store(out, study)
    values = [0.1 + 0.2, 1 / 3, 2 / 7]
    results = [_result(r, v) for r, v in zip(runs[:3], values, strict=True)]
    results[1]["metrics"]["max_err_q1_last"] = 0.5  # a column the first row lacks
    store.add(results)
    assert store.done() == {r.run_id for r in runs[:3]}
    store.write_table(runs)
    store.finish("interrupted", "test", total=len(runs), failed=0)
    again = _store(out, study)
    assert again.done() == {r.run_id for r in runs[:3]}
    with open(out / "results.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        cols = reader.fieldnames
    assert cols[-2:] == ["engine", "wall_s"]  # the machine's columns last
    assert cols[:4] == ["index", "run_id", "group", "controller"]
    assert [float(r["rms_err_q1_last"]) for r in rows] == values
    assert [int(r["seed"]) for r in rows] == [r.seed for r in runs[:3]]
    assert [r["m2"] for r in rows] == [repr(dict(r.draws)["m2"]) for r in runs[:3]]
    again.finish("complete", None, total=len(runs), failed=0)


def test_another_studys_folder_and_other_files_are_refused(tmp_path, seeded):
    study, runs = seeded
    out = tmp_path / "out"
    _store(out, study).finish("complete", None, total=0, failed=0)
    other = _study(tmp_path, SEEDED.replace('name = "seeded"', 'name = "other"'), "o.toml")
    with pytest.raises(SpecError, match="holds the results of study 'seeded', not 'other'"):
        _store(out, other)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(SpecError, match=r"files afc-mj did not write \(notes\.txt\)"):
        _store(mine, study)


def test_overwrite_discards_the_previous_recordings(tmp_path, seeded):
    study, runs = seeded
    out = tmp_path / "out"
    store = _store(out, study)
    arrays = {"t": np.arange(3) * 0.1, "q": np.zeros((3, 2))}
    store.add([{**_result(runs[0], 1.0), "arrays": arrays, "meta": {}}])
    store.finish("complete", None, total=1, failed=0)
    assert (out / "recordings" / f"{runs[0].run_id}.npz").is_file()
    again = _store(out, study, overwrite=True)
    assert again.done() == set() and not list((out / "recordings").glob("*.npz"))
    again.finish("complete", None, total=0, failed=0)


# ----------------------------------------------------------------------------- the summary

SUMMARY = """
[study]
name = "sum"
plant = "arm_circle"
[grid]
controller.gains.k0 = [1, 2]
[summary]
metrics = ["rms_err_q1_last"]
fail_above = { rms_err_q1_last = 0.5 }
"""


def _row(value, status="complete", k0="1"):
    return {"group": f"fuzzy k0={k0}", "controller": "fuzzy", "k0": k0, "status": status,
            "rms_err_q1_last": value}


def test_group_statistics_against_numpy(tmp_path, rng):
    study = _study(tmp_path, SUMMARY)
    x = rng.lognormal(-1.5, 0.5, 23)
    rows = [_row(repr(float(v))) for v in x]
    (g,) = sm.groups(study, rows)
    assert g["rms_err_q1_last_mean"] == pytest.approx(np.mean(x), rel=1e-12)
    assert g["rms_err_q1_last_std"] == pytest.approx(np.std(x, ddof=1), rel=1e-12)
    assert g["rms_err_q1_last_median"] == pytest.approx(np.median(x), rel=1e-12)
    assert g["rms_err_q1_last_p95"] == pytest.approx(np.percentile(x, 95), rel=1e-12)
    k = math.ceil(0.1 * 23 - 1e-9)  # the 3 worst
    assert g["rms_err_q1_last_cvar90"] == pytest.approx(np.sort(x)[-k:].mean(), rel=1e-12)
    assert g["failed"] == int((x > 0.5).sum()) and g["n"] == 23


def test_failures_count_faults_errors_and_values_above_the_threshold(tmp_path):
    study = _study(tmp_path, SUMMARY)
    rows = [_row("0.1"), _row("0.5"), _row("0.50000001"), _row("9.0", "failed (nonfinite_state at 0.2 s)"),
            _row("0.2", "error: ValueError: bad torque"), _row("0.3", k0="2")]
    g1, g2 = sm.groups(study, rows)
    # at the threshold is not above it; a fault and an error (a run that could not run) fail
    assert (g1["n"], g1["failed"], g1["failure_rate"]) == (5, 3, 3 / 5)
    # statistics over the runs that did not fail (the fault's 9.0 and the error's 0.2 left out)
    assert g1["rms_err_q1_last_mean"] == pytest.approx((0.1 + 0.5 + 0.50000001) / 3, rel=1e-12)
    assert (g2["n"], g2["failed"], g2["rms_err_q1_last_mean"]) == (1, 0, 0.3)
    assert math.isnan(g2["rms_err_q1_last_std"])  # one run: no standard deviation


def test_default_metrics_are_the_last_period_errors(tmp_path):
    study = _study(tmp_path, SUMMARY.replace('metrics = ["rms_err_q1_last"]\n', ""))
    rows = [{"group": "g", "controller": "fuzzy", "status": "complete", "rms_err_q1": "1",
             "rms_err_q1_last": "1", "max_err_q1_last": "1", "rms_force_err_last": "1",
             "rms_err_q2_last": "1"}]
    assert sm.metrics_of(study, rows) == ["rms_err_q1_last", "rms_err_q2_last", "rms_force_err_last"]


def test_the_law_fit_is_least_squares_on_the_logarithms():
    x = np.array([0.0, 1.0, 3.0, 9.0, 4.0])
    eps = np.array([0.2, -0.1, 0.3, 0.0, 0.0])
    y = 2.0 / (1 + x) * np.exp(eps)
    y[-1] = 0.0  # not positive: left out of the fit
    # log y + log(1 + x) = log c + eps: the least-squares log c is the mean, eps averages 0.1
    assert sm.law_fit(x, y) == pytest.approx(2.0 * math.exp(0.1), rel=1e-12)
