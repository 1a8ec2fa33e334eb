"""Studies (afc_mj.study): study files and their expansion, bad files, the table across
workers, chunks and schedulers, resume after SIGTERM, the summary statistics, the bundled
studies. Every simulated run here is short (0.2-1 s simulated)."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from afc_mj.specs.errors import SpecError
from afc_mj.study import bundled_studies, expand, load_study, run_study, select
from afc_mj.study.cli_study import add_study_parser, study_command
from afc_mj.study.runner import Chunk, auto_chunk, chunks, run_chunk
from afc_mj.study.spec import draw_seeds, format_path, parse_path
from afc_mj.study.summary import cvar, groups, stats

ROOT = Path(__file__).resolve().parents[1]
MACHINE = ("wall_s", "engine")  # the only columns that may differ between two executions


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


SMALL = """
[study]
name = "small"
plant = "arm_circle"
controllers = ["fuzzy", "pd"]
samples = 2
seed = 7
duration = 0.3

[grid]
controller.gains.k_lambda = [0, 10]

[[draw]]
label = "m2"
paths = ['plant.scale."link2.mass"']
uniform = [0.8, 1.2]

[[draw]]
label = "noise"
paths = ["task.noise.q"]
uniform = [0.0, 0.001]
"""


def table(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in MACHINE} for r in csv.DictReader(f)]


# ----------------------------------------------------------------------------- expansion


def test_paths_parse_and_format_round_trip():
    assert parse_path('plant.scale."link2.mass"') == ("plant", "scale", "link2.mass")
    assert format_path(("plant", "scale", "link2.mass")) == 'plant.scale."link2.mass"'
    assert parse_path("controller.gains.k_lambda") == ("controller", "gains", "k_lambda")
    assert parse_path('plant.scale."link2.mass') == () and parse_path("a..b") == ()


def test_grid_and_draws_expand_to_every_run_with_their_specs(tmp_path):
    study = load_study(write(tmp_path, SMALL + """
[[axis]]
label = "M"
paths = ["controller.adaptation.bounds"]
op = "scale"
values = [1, 10]

[set]
task.disturbance.high.0 = 0.75
"""))
    runs = expand(study)
    assert study.size == len(runs) == 2 * 2 * 2 * 2  # controllers x k_lambda x M x samples
    assert [r.index for r in runs] == list(range(len(runs)))
    assert len({r.run_id for r in runs}) == len(runs)
    base_bounds = dict(study.controllers[0].adaptation.bounds)
    for r in runs:
        c, t, p = r.spec.controller, r.spec.task, r.spec.plant
        assert c.law == r.controller
        assert c.gains.k_lambda == float(r.point[0]) and isinstance(c.gains.k_lambda, float)
        factor = float(r.point[1])
        assert dict(c.adaptation.bounds) == {k: v * factor for k, v in base_bounds.items()}
        assert t.disturbance.high == (0.75, 0.25)  # [set] by index, the rest kept
        draws = dict(r.draws)
        assert dict(p.scale) == {"link2.mass": draws["m2"]} and 0.8 <= draws["m2"] <= 1.2
        assert t.noise.q == draws["noise"] and t.noise.seed == r.seed
        assert r.group == f"{r.controller} k_lambda={r.point[0]} M={r.point[1]}"
    # common random numbers: every group sees the same draws and seed for the same sample
    for s in range(2):
        same = {(r.draws, r.seed) for r in runs if r.sample == s}
        assert len(same) == 1
    assert runs[0].draws != runs[1].draws
    # the run id is afc_mj.run.output.run_hash of the resolved specs
    from afc_mj.run.output import run_hash

    assert all(r.run_id == run_hash(r.spec, 0.3, "compiled") for r in runs)


def test_seeds_depend_on_the_sample_only_not_on_chunks_workers_or_study_size(tmp_path):
    small = expand(load_study(write(tmp_path, SMALL)))
    big = expand(load_study(write(tmp_path, SMALL.replace("samples = 2", "samples = 5"), "b.toml")))
    first = {(r.group, r.sample): (r.run_id, r.seed, r.draws) for r in small}
    again = {(r.group, r.sample): (r.run_id, r.seed, r.draws) for r in big if r.sample < 2}
    assert first == again
    rng, noise = draw_seeds(7, 1)
    assert noise == int(np.random.SeedSequence([7, 1, 2]).generate_state(1)[0])
    assert rng.uniform() == np.random.default_rng(np.random.SeedSequence([7, 1, 1])).uniform()
    # the chunk a run lands in does not change its id, specs or seed
    for size in (1, 3, 8):
        flat = [r for c in chunks(small, size) for r in c]
        assert [r.run_id for r in flat] == [r.run_id for r in small]
    picked = select(small, 3)
    assert [r.index for r in picked] == [0, 4, 7]
    assert auto_chunk(1000, 2) == 4 and auto_chunk(5, 2) == 1
    assert auto_chunk(1000, 2, batched=True, steps=20000) == 52 and auto_chunk(10, 2, batched=True) == 3


def test_partition_counts_and_pairs_by_name(tmp_path):
    study = load_study(write(tmp_path, """
[study]
plant = "arm_circle"
[[axis]]
label = "sets"
paths = ["controller.partition.position.q1", "controller.partition.velocity.q1"]
values = [{count = 3}, {count = 7}]
[grid]
controller.adaptation.bounds.ML = [50, 500]
"""))
    runs = expand(study)
    assert len(runs) == 4
    assert [a.label for a in study.axes] == ["ML", "sets"]  # [grid] keys first, then [[axis]]
    for r in runs:
        part = r.spec.controller.partition
        n = int(r.point[1].split("=")[1])
        assert dict(part.position)["q1"].count == n and dict(part.position)["q1"].memberships == ()
        assert dict(part.velocity)["q1"].count == n
        assert dict(r.spec.controller.adaptation.bounds)["ML"] == float(r.point[0])


# ----------------------------------------------------------------------------- bad files

BAD = [
    ("[study]\nplant = 'arm_circle'\n[grid]\ncontroller.gains.k_lamda = [1, 2]\n",
     "grid.controller.gains.k_lamda: no field 'k_lamda'"),
    ("[study]\nplant = 'arm_circle'\n[grid]\ncontrol.gains.k0 = [1, 2]\n",
     "grid.control.gains.k0: a path starts with plant., task. or controller."),
    ("[study]\nplant = 'arm_circle'\n[grid]\ncontroller.gains.k0 = ['x']\n",
     "grid.controller.gains.k0: value x gives an invalid spec: expected a number, got 'x'"),
    ("[study]\nplant = 'arm_circle'\n[grid]\ncontroller.gains.k_lambda = [-1.0]\n",
     "grid.controller.gains.k_lambda: value -1 gives an invalid spec"),
    ("[study]\nplant = 'arm_circle'\nsamples = 3\n",
     "study.samples: runs 0 (fuzzy, sample 0) and 1 (fuzzy, sample 1) have identical specs"),
    ("[study]\nplant = 'arm_circle'\nsampels = 3\n", "study.sampels: unknown field"),
    ("[study]\nplant = 'nowhere'\n", "study.plant: nowhere: --plant: no bundled plant"),
    ("[study]\nplant = 'arm_circle'\ncontrollers = ['lqr']\n", "study.controllers: lqr:"),
    ("[study]\nplant = 'arm_circle'\n[[axis]]\npaths = ['plant.scale.\"link2.mass']\nvalues = [1]\n",
     "axis[0].paths: malformed dotted path"),
    ("[study]\nplant = 'arm_circle'\n[[draw]]\npaths = ['task.noise.q']\nuniform = [0, 1]\n"
     "normal = [0, 1]\n", "draw[0].uniform: give exactly one distribution"),
    ("[study]\nplant = 'arm_circle'\n[[draw]]\npaths = ['plant.keyframe']\nuniform = [0, 1]\nop = 'scale'\n",
     "draw[0].paths: holds 'initial'; only numbers"),
    ("[study]\nplant = 'arm_circle'\n[grid]\nplant.mjcf = ['x.xml']\n", "grid.plant.mjcf:"),
    ("[study]\nplant = 'arm_circle'\n[summary]\nx = 'k9'\n", "summary.x: no axis labelled 'k9'"),
    ("[study]\nplant = 'arm_circle'\nrecord = ['q', 'bogus']\nrecord_every = 10\n",
     "study.record: no array 'bogus'"),
    ("[study]\nplant = 'arm_circle'\n[grid]\nplant.scale.\"link9.mass\" = [1.2]\n",
     "run 0 (fuzzy link9.mass=1.2)"),
    ("[study]\nplant = 'arm_circle'\ntask = 'missing.toml'\n", "study.task: "),
    ("[study\n", "not valid TOML"),
]


@pytest.mark.parametrize("text, expected", BAD)
def test_bad_study_files_give_one_line_naming_the_file_and_the_field(tmp_path, text, expected):
    path = write(tmp_path, text)
    with pytest.raises(SpecError) as err:
        run_study(path, tmp_path / "out", workers=1, duration=0.01, progress=False, plots=False)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{path}: "), msg
    assert expected in msg, msg


def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys):
    import argparse

    path = write(tmp_path, "[study]\nplant = 'arm_circle'\n[grid]\ncontroller.gains.k_lamda = [1]\n")
    parser = argparse.ArgumentParser(prog="afc-mj")
    add_study_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["study", str(path), "--out", str(tmp_path / "o")])
    assert study_command(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"afc-mj: error: {path}: grid.controller.gains.k_lamda: no field 'k_lamda' in "
                   "controller.gains (Gains; fields: p, k0, k_lambda)"]


def test_folder_of_something_else_is_refused(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "mine.txt").write_text("x")
    with pytest.raises(SpecError, match="holds files afc-mj did not write"):
        run_study(write(tmp_path, SMALL), tmp_path / "out", workers=1, progress=False)


# ----------------------------------------------------------------------------- the table


@pytest.fixture(scope="module")
def small_local(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("local")
    path = write(tmp, SMALL)
    res = run_study(path, tmp / "out", workers=1, chunk=3, progress=False, plots=False)
    return path, tmp / "out", res


def test_table_has_one_row_per_run_with_labels_status_and_metrics(small_local):
    path, out, res = small_local
    rows = table(out)
    assert res.total == res.ran == len(rows) == 8 and res.failed == 0
    assert [int(r["index"]) for r in rows] == list(range(8))
    for col in ("run_id", "group", "controller", "k_lambda", "sample", "seed", "m2", "noise",
                "status", "rules", "rms_err_q1_last", "rms_force_err_last", "peak_tau1"):
        assert col in rows[0]
    assert {r["status"] for r in rows} == {"complete"}
    assert [r["run_id"] for r in rows] == [r.run_id for r in expand(load_study(path))]
    manifest = json.loads((out / "study.json").read_text())
    assert manifest["status"] == "complete" and manifest["done"] == 8 and manifest["name"] == "small"
    assert (out / "summary.md").exists() and (out / "summary.csv").exists()


def test_table_is_the_same_for_any_workers_and_chunks(small_local, tmp_path):
    path, out, _ = small_local
    other = run_study(path, tmp_path / "o2", workers=2, chunk=1, progress=False, plots=False)
    assert other.ran == 8
    assert table(tmp_path / "o2") == table(out)
    # a rerun into the same folder runs nothing and writes the same table
    again = run_study(path, tmp_path / "o2", workers=2, chunk=5, progress=False, plots=False)
    assert again.ran == 0 and again.reused == 8
    assert table(tmp_path / "o2") == table(out)
    # run by run through simulate (the fallback when the batched engine is missing or
    # declines): the same rows, up to the batched engine's 1-ulp lambda reading on the arm
    run_study(path, tmp_path / "o3", workers=2, chunk=2, progress=False, plots=False, batched=False)
    fallback, ref = table(tmp_path / "o3"), table(out)
    assert [r["run_id"] for r in fallback] == [r["run_id"] for r in ref]
    for a, b in zip(fallback, ref, strict=True):
        assert a.keys() == b.keys() and a["status"] == b["status"]
        for k in a:
            if a[k] != b[k]:
                assert float(a[k]) == pytest.approx(float(b[k]), rel=1e-9, abs=1e-15), k


def _close(a: dict, b: dict, rel: float) -> bool:
    """Metrics rows equal up to ``rel`` of each value (the batched engine reads the arm's
    lambda from qfrc_constraint: at most 1 ulp off efc_force, see afc_mj/run/batched.py)."""
    if a.keys() != b.keys():
        return False
    for k, x in a.items():
        y = b[k]
        if isinstance(x, float) and isinstance(y, float):
            if not (x == y or abs(x - y) <= rel * max(abs(x), abs(y), 1e-300)):
                return False
        elif x != y:
            return False
    return True


def test_chunk_is_the_same_through_simulate_and_through_the_batched_engine(small_local):
    path, out, _ = small_local
    runs = expand(load_study(path))
    c = Chunk(tuple((r.run_id, r.spec) for r in runs), 0.3, "compiled", batched=False)
    direct = run_chunk(Chunk(c.runs[:3], 0.3, "compiled", batched=False))
    assert [d["run_id"] for d in direct] == [r.run_id for r in runs[:3]]
    assert {d["engine"] for d in direct} == {"simulate"}
    rows = {r["run_id"]: r for r in table(out)}
    for d in direct:  # the fallback path against the table (whichever path made it)
        assert float(rows[d["run_id"]]["rms_force_err_last"]) == pytest.approx(
            d["metrics"]["rms_force_err_last"], rel=1e-9)
    try:
        import afc_mj.run.batched  # noqa: F401
    except ImportError:
        pytest.skip("no batched engine (afc_mj.run.batched) yet: the fallback path is the one tested")
    with open(out / "results.csv", newline="") as f:
        assert {r["engine"] for r in csv.DictReader(f)} == {"batched"}
    # fuzzy and pd in one chunk: two batches; every run as through simulate, and the same
    # whatever the chunk holds
    whole = run_chunk(replace(c, batched=True))
    assert {w["engine"] for w in whole} == {"batched"}
    alone = run_chunk(Chunk(c.runs[5:6], 0.3, "compiled"))
    assert alone[0]["metrics"] == whole[5]["metrics"]
    for a, b in zip(direct, whole[:3], strict=True):
        assert a["status"] == b["status"] and _close(a["metrics"], b["metrics"], 1e-9)


def test_recordings_only_when_asked_decimated(tmp_path):
    path = write(tmp_path, """
[study]
plant = "arm_circle"
duration = 0.1
record = ["q", "lambda"]
record_every = 10
[grid]
controller.gains.k0 = [10, 20]
""")
    res = run_study(path, tmp_path / "out", workers=1, progress=False, plots=False)
    from afc_mj.run.recording import Recording

    files = sorted((tmp_path / "out" / "recordings").glob("*.npz"))
    assert len(files) == 2 and {f.stem for f in files} == {r["run_id"] for r in res.rows}
    rec = Recording.load(files[0])
    assert set(rec.arrays) == {"t", "q", "lambda"} and len(rec["t"]) == 10
    assert np.allclose(np.diff(rec["t"]), 0.01) and "sources" not in rec.metadata


# ----------------------------------------------------------------------------- resume


def test_sigterm_mid_study_then_rerun_finishes_every_run_exactly_once(tmp_path):
    path = write(tmp_path, """
[study]
name = "resume"
plant = "arm_circle"
duration = 1.5
[grid]
controller.gains.k_lambda = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
""")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "afc_mj.study", str(path), "--out", str(out), "--workers", "2",
           "--chunk", "1", "--no-plots"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    parts = out / "parts"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if parts.is_dir() and len(list(parts.glob("*.csv"))) >= 3:
            break
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "interrupted by SIGTERM" in err
    manifest = json.loads((out / "study.json").read_text())
    assert manifest["status"] == "interrupted"
    before = {f.name for f in parts.glob("*.csv")}
    done_before = [r["run_id"] for f in before for r in csv.DictReader(open(parts / f))]
    assert 3 <= len(done_before) < 12
    assert len(table(out)) == len(done_before)  # the table holds what was finished

    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert again.returncode == 0, again.stderr
    rows = table(out)
    ids = [r.run_id for r in expand(load_study(path))]
    assert sorted(r["run_id"] for r in rows) == sorted(ids) and len(rows) == 12
    # no run was lost or simulated twice: every id is in exactly one part file
    all_parts = [r["run_id"] for f in parts.glob("*.csv") for r in csv.DictReader(open(f))]
    assert sorted(all_parts) == sorted(ids)
    assert json.loads((out / "study.json").read_text())["status"] == "complete"


# ----------------------------------------------------------------------------- summary


def test_statistics_against_a_hand_computation():
    x = [0.5, 0.1, 0.9, 0.3, 0.7, 0.2, 0.4, 0.8, 0.6, 1.0, 2.0, 0.05]  # n = 12
    s = stats(x)
    assert s["mean"] == pytest.approx(sum(x) / 12)
    m = sum(x) / 12
    assert s["std"] == pytest.approx(math.sqrt(sum((v - m) ** 2 for v in x) / 11))
    srt = sorted(x)
    assert s["median"] == pytest.approx((srt[5] + srt[6]) / 2)
    # 95th percentile, linear: position 0.95 * 11 = 10.45 between the 11th and 12th values
    assert s["p95"] == pytest.approx(srt[10] + 0.45 * (srt[11] - srt[10]))
    # CVaR0.9: the worst ceil(0.1 * 12) = 2 runs: (2.0 + 1.0) / 2
    assert s["cvar90"] == pytest.approx(1.5)
    assert cvar(list(range(1, 11))) == 10.0  # n = 10: the single worst
    assert cvar(list(range(1, 21))) == pytest.approx(19.5)  # n = 20: the two worst
    assert math.isnan(stats([1.0])["std"]) and math.isnan(cvar([]))


def test_groups_count_failures_and_thresholds(tmp_path):
    study = load_study(write(tmp_path, """
[study]
plant = "arm_circle"
[grid]
controller.gains.k0 = [1, 2]
[summary]
metrics = ["rms_err_q1_last"]
fail_above = { rms_err_q1_last = 0.5 }
"""))
    rows = [{"group": "g", "controller": "fuzzy", "k0": "1", "status": "complete", "rms_err_q1_last": v}
            for v in ("0.1", "0.2", "0.9")]
    rows.append({"group": "g", "controller": "fuzzy", "k0": "1", "status": "failed (x at 1 s)",
                 "rms_err_q1_last": "3.0"})
    (g,) = groups(study, rows)
    assert g["n"] == 4 and g["failed"] == 2 and g["failure_rate"] == 0.5
    assert g["rms_err_q1_last_mean"] == pytest.approx(0.4)  # the fault's row is not in the stats
    assert g["rms_err_q1_last_cvar90"] == pytest.approx(0.9)


# ----------------------------------------------------------------------------- Dask


def test_dask_local_cluster_gives_the_same_table(small_local, tmp_path):
    distributed = pytest.importorskip("distributed")
    path, out, _ = small_local
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        res = run_study(path, tmp_path / "dask", scheduler=cluster.scheduler_address, chunk=3,
                        progress=False, plots=False)
    assert res.ran == 8
    assert table(tmp_path / "dask") == table(out)


# ----------------------------------------------------------------------------- bundled

BUNDLED = ["k_lambda", "rules_k0", "bounds", "robustness_example1", "robustness_example2",
           "saturation_delay"]


def test_bundled_studies_are_found():
    assert set(BUNDLED) <= set(bundled_studies())


@pytest.mark.parametrize("name", BUNDLED)
def test_each_bundled_study_loads_and_a_tiny_version_runs(name, tmp_path):
    path = bundled_studies()[name]
    study = load_study(path)
    runs = expand(study)
    assert len(runs) == study.size
    if name.startswith("robustness"):
        assert len(runs) >= 1000 and {c.law for c in study.controllers} == {"fuzzy", "pd", "regressor"}
    res = run_study(path, tmp_path / name, quick=True, workers=1, progress=False,
                    plots=name == "k_lambda")
    assert len(res.rows) == min(study.quick_limit, len(runs)) <= 8
    assert not [r for r in res.rows if r["status"].startswith("error")]
    assert (tmp_path / name / "summary.md").exists()
    if name == "k_lambda":
        assert (tmp_path / name / "figures" / "rms_force_err_last.png").exists()
