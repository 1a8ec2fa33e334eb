"""Every command's bad input is one line (exit 2), every fault a named failure (issue 18,
section 3): new cases for ``study``, ``evaluate``, ``render``, ``run``, the Gymnasium
environment and the Dask executor (none of them in ``tests/test_bad_inputs.py``).

A refused input: exit status 2, one line on stderr ``afc-mj: error: <file>: <field>: ...``
(no traceback), and nothing created (``--out`` does not exist afterwards). The limits the
size cases hit are the stated ones (``MAX_STUDY_RUNS``, ``MAX_RECORD_BYTES``, ``MAX_DRAWS``,
``MAX_RUNS``, ``MAX_RECORDING_BYTES``, mjMAXVAL = 1e10 for task values), each case well
beyond its limit so the estimate's rounding does not matter.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from afc_mj import cli

MODELS = Path(cli.__file__).resolve().parents[1] / "models"
QUICK = ["--duration", "0.05", "--no-plots", "--jobs", "1"]
WHEEL_TASK = """\
[task]
name = "roll"
duration = 0.05

[task.reference]
amplitude = [1.0, 1.0]
omega = [1.0, 1.0]
phase = [0.0, 1.5707963267948966]
offset = [0.0, 0.0]

[task.disturbance]
high = [0.5, 0.25, -0.25, -0.5]
low = [0.0, -0.25, 0.25, 0.0]
"""


def refused(code: int, err: str, *parts: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("afc-mj: error: "), err
    assert "Traceback" not in err
    for p in parts:
        assert p in lines[0], f"{p!r} not in {lines[0]!r}"
    return lines[0]


def main(argv, capsys) -> tuple[int, str]:
    capsys.readouterr()
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        code = exc.code
    return code, capsys.readouterr().err


# ----------------------------------------------------------------------------- study

STUDY_HEAD = '[study]\nname = "s"\nplant = "wheel"\ncontrollers = ["pd"]\nengine = "reference"\n'
STUDY_CASES = {
    # sizes: refused before the study is expanded, with the estimate
    "runs-1e12": ("samples = 1000000000000\n", ("study.samples", "1e+12 runs", "GiB")),
    "runs-beyond-int64": ("samples = 99999999999999999999\n", ("study.samples", "1e+20 runs")),
    "grid-times-samples": ('samples = 1000000\n[grid]\ncontroller.gains.p = [1.0, 2.0]\n',
                           ("grid", "2e+06 runs")),
    "duration-1e9": ("duration = 1e9\n", ("run 0", "1e+09 s", "GiB")),
    # 1400 runs of 1000 s at 1 kHz, q and qd of the wheel (4 + 4 columns, 72 B per row): ~94 GiB
    "record-100GB": ('duration = 1000.0\nsamples = 1400\nrecord = ["q", "qd"]\n[[draw]]\n'
                     'paths = ["controller.gains.p"]\nuniform = [1.0, 2.0]\n',
                     ("study.record", "GiB", "the limit is 20 GiB")),
    # values through the study's own tables
    "set-amplitude-1e308": ("duration = 0.05\n[set]\ntask.reference.amplitude = [1e308, 1.0]\n",
                            ("set.task.reference.amplitude", "1e+10")),
    "grid-omega-1e308": ("duration = 0.05\n[grid]\ntask.reference.omega = [[1.0, 1.0], [1e308, 1.0]]\n",
                         ("grid.task.reference.omega", "1e+10")),
    "set-delay-beyond-int64": ("duration = 0.05\n[set]\ntask.delay = 99999999999999999999\n",
                               ("set.task.delay", "beyond the limit of 1,000,000")),
    "set-partition-count-huge": ("duration = 0.05\n[set]\n"
                                 "controller.partition.default_position_count = 10000000000\n",
                                 ("set.controller.partition.default_position_count",
                                  "10000000000 sets is beyond the limit of 1,000,000 per input")),
    "record-unknown-array": ('duration = 0.05\nrecord = ["nope"]\n', ("study.record", "'nope'")),
}


@pytest.mark.parametrize("extra,parts", STUDY_CASES.values(), ids=STUDY_CASES.keys())
def test_study_refuses(extra, parts, tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(STUDY_HEAD + extra)
    out = tmp_path / "out"
    code, err = main(["study", path, "--out", out, "--workers", "1", "--no-progress"], capsys)
    refused(code, err, f"{path}: ", *parts)
    assert not out.exists()


def test_study_of_a_model_with_timestep_zero_is_refused(tmp_path, capsys):
    xml = (MODELS / "wheel.xml").read_text()
    assert xml.count('timestep="0.001"') == 1
    (tmp_path / "w.xml").write_text(xml.replace('timestep="0.001"', 'timestep="0"'))
    plant = (MODELS / "wheel.toml").read_text().replace('mjcf = "wheel.xml"', 'mjcf = "w.xml"')
    (tmp_path / "w.toml").write_text(plant)
    path = tmp_path / "s.toml"
    path.write_text('[study]\nname = "s"\nplant = "w.toml"\ncontrollers = ["pd"]\nduration = 0.05\n')
    out = tmp_path / "out"
    code, err = main(["study", path, "--out", out, "--workers", "1", "--no-progress"], capsys)
    refused(code, err, f"{path}: run 0", "w.xml: option timestep: must be a positive number")
    assert not out.exists()


# ----------------------------------------------------------------------------- run


def _wheel_files(tmp_path: Path, task: str = WHEEL_TASK, timestep: str | None = None) -> Path:
    xml = (MODELS / "wheel.xml").read_text()
    if timestep is not None:
        xml = xml.replace('timestep="0.001"', f'timestep="{timestep}"')
    (tmp_path / "w.xml").write_text(xml)
    plant = (MODELS / "wheel.toml").read_text().replace('mjcf = "wheel.xml"', 'mjcf = "w.xml"')
    (tmp_path / "w.toml").write_text(plant.split("\n[task]")[0] + "\n" + task)
    return tmp_path / "w.toml"


RUN_TASK_CASES = {
    "amplitude-1e308": (("amplitude = [1.0, 1.0]", "amplitude = [1e308, 1.0]"),
                        "task.reference.amplitude: 1e+308 exceeds 1e+10"),
    "omega-1e308": (("omega = [1.0, 1.0]", "omega = [1e308, 1.0]"), "task.reference.omega: 1e+308"),
    # 1 rad at 1e6 rad/s: an acceleration of 1e12 rad/s^2 (a w^2), above 1e10
    "acceleration-overflows": (("omega = [1.0, 1.0]", "omega = [1e6, 1.0]"),
                               "task.reference.omega: amplitude[0] = 1 with omega[0] = 1e+06 gives an "
                               "acceleration of 1e+12"),
    "offset-1e11": (("offset = [0.0, 0.0]", "offset = [1e11, 0.0]"), "task.reference.offset: 1e+11 exceeds"),
    "delay-beyond-int64": (("duration = 0.05", "duration = 0.05\ndelay = 99999999999999999999"),
                           "task.delay: 99999999999999999999 control steps is beyond the limit of "
                           "1,000,000"),
    "noise-seed-beyond-int64": (("duration = 0.05", "duration = 0.05\n[task.noise]\nq = 0.001\n"
                                 "seed = 18446744073709551616"), "task.noise.seed: must be an integer"),
}


@pytest.mark.parametrize("edit,part", RUN_TASK_CASES.values(), ids=RUN_TASK_CASES.keys())
def test_run_refuses_overflowing_task_values(edit, part, tmp_path, capsys):
    assert WHEEL_TASK.count(edit[0]) == 1
    plant = _wheel_files(tmp_path, WHEEL_TASK.replace(*edit))
    out = tmp_path / "out"
    code, err = main(["run", "--plant", plant, "--controller", "pd", "--out", out, *QUICK], capsys)
    refused(code, err, f"{plant}: {part}")
    assert not out.exists()


@pytest.mark.parametrize("timestep", ["0", "-0.001"])
def test_run_refuses_a_model_timestep_that_is_not_positive(timestep, tmp_path, capsys):
    plant = _wheel_files(tmp_path, timestep=timestep)
    out = tmp_path / "out"
    code, err = main(["run", "--plant", plant, "--controller", "pd", "--out", out, *QUICK], capsys)
    refused(code, err, f"{tmp_path / 'w.xml'}: option timestep: must be a positive number of seconds")
    assert not out.exists()


def test_run_refuses_a_partition_count_beyond_int64(tmp_path, capsys):
    (tmp_path / "c.toml").write_text('[controller]\nlaw = "fuzzy"\n[controller.partition]\n'
                                     "default_velocity_count = 99999999999999999999\n")
    out = tmp_path / "out"
    code, err = main(["run", "--plant", "wheel", "--controller", tmp_path / "c.toml", "--out", out,
                      *QUICK], capsys)
    refused(code, err, f"{tmp_path / 'c.toml'}: controller.partition.default_velocity_count: "
                       "99999999999999999999 sets is beyond the limit of 1,000,000 per input")
    assert not out.exists()


# ----------------------------------------------------------------------------- evaluate

SUITE_HEAD = '[suite]\nname = "t"\nduration = 0.2\nwindow = 0.1\n'
SUITE_CASES = {
    "cell-draws-1e9": ('[[cell]]\nplant = "arm_circle"\ncondition = "model_error"\n'
                       'bodies = ["link1"]\nspread = 0.3\ndraws = 1000000000\nseed = 1\n',
                       ("cells: the evaluation would make 3e+09 runs",)),
    "cell-draws-20000": ('[[cell]]\nplant = "arm_circle"\ncondition = "model_error"\n'
                         'bodies = ["link1"]\nspread = 0.3\ndraws = 20000\nseed = 1\n',
                         ("cell[0] (arm_circle/model_error): draws: 2e+04 draws; the limit is 10,000",)),
    "suite-duration-1e9": ('[[cell]]\nplant = "arm_circle"\ncondition = "nominal"\nduration = 1e9\n',
                           ("cell[0] (arm_circle/nominal): task.duration: 1e+09 s", "GiB")),
    "surface-amplitude-1e308": ('[[cell]]\nplant = "arm_circle"\ncondition = "perturbed_surface"\n'
                                "amplitude = 1e308\nomega = 3.0\n",
                                ("cell[0] (arm_circle/perturbed_surface): task.surface: 1e+308",)),
    "surface-omega-1e308": ('[[cell]]\nplant = "arm_circle"\ncondition = "perturbed_surface"\n'
                            "amplitude = 0.2\nomega = 1e308\n", ("task.surface: 1e+308",)),
}


@pytest.mark.parametrize("body,parts", SUITE_CASES.values(), ids=SUITE_CASES.keys())
def test_evaluate_refuses_sizes_and_overflows(body, parts, tmp_path, capsys):
    suite = tmp_path / "t.toml"
    suite.write_text(SUITE_HEAD + body)
    out = tmp_path / "out"
    code, err = main(["evaluate", "pd", "--suite", suite, "--out", out, "--jobs", "1"], capsys)
    refused(code, err, f"{suite}: ", *parts)
    assert not out.exists()


@pytest.mark.parametrize("value", ["0", "-1", "nan", "x"])
def test_evaluate_run_timeout_must_be_positive(value, tmp_path, capsys):
    code, err = main(["evaluate", "pd", "--quick", "--out", tmp_path / "out", "--run-timeout", value],
                     capsys)
    refused(code, err, "--run-timeout")
    assert not (tmp_path / "out").exists()


CONTROLLERS = """\
import sys
import time

import numpy as np


class Law:
    def __init__(self, plant, how):
        self.n, self.how = len(plant.actuator_ids), how

    def reset(self):
        pass

    def control(self, obs):
        if self.how == "exit":
            sys.exit(7)
        if self.how == "none":
            return None
        if self.how == "hang":
            while True:
                time.sleep(0.01)
        return np.zeros(self.n)


def exits(plant, task, spec):
    return Law(plant, "exit")


def returns_none(plant, task, spec):
    return Law(plant, "none")


def hangs(plant, task, spec):
    return Law(plant, "hang")


def factory_raises(plant, task, spec):
    raise RuntimeError("no law for | this plant")
"""

# (factory, cause, a part of its message); the hang stops at --run-timeout 1 s; None is
# the loop's bad_torque fault (afc_mj.run.loop), the others the evaluation's own causes
FAILURES = {
    "sys-exit-in-control": ("exits", "exit", "the controller called sys.exit(7)"),
    "returns-none": ("returns_none", "bad_torque", "returned torque of shape (), expected (2,)"),
    "never-returns": ("hangs", "timeout", "more than 1 s of wall time"),
    "factory-raises": ("factory_raises", "exception", "RuntimeError: no law for"),
}


def _scorecard(out: Path) -> tuple[dict, str]:
    return json.loads((out / "scorecard.json").read_text()), (out / "scorecard.md").read_text()


@pytest.mark.parametrize("name,cause,part", FAILURES.values(), ids=FAILURES.keys())
def test_evaluate_a_failing_controller_is_a_failed_run_with_its_cause(name, cause, part, tmp_path,
                                                                      capsys):
    (tmp_path / "laws.py").write_text(CONTROLLERS)
    out = tmp_path / "out"
    code, err = main(["evaluate", f"{tmp_path / 'laws.py'}:{name}", "--quick", "--cells",
                      "arm_circle/nominal", "--out", out, "--jobs", "1", "--no-plot",
                      "--run-timeout", "1"], capsys)
    assert code == 0, err  # the scorecard is written; the run is scored as failed
    doc, md = _scorecard(out)
    e = doc["cells"][0]["results"][name]
    assert e["failure_rate"] == 1.0 and e["causes"] == {cause: 1}, e
    assert len(e["details"]) == 1 and e["details"][0].startswith(f"{cause}: ") and part in e["details"][0]
    assert f"| arm_circle/nominal | {name} | {cause}: " in md and part in md
    assert doc["cells"][0]["results"]["pd"]["failure_rate"] == 0.0  # the baselines ran


def test_evaluate_sys_exit_at_import_fails_every_run(tmp_path, capsys):
    (tmp_path / "bye.py").write_text("import sys\nsys.exit(3)\n")
    out = tmp_path / "out"
    code, err = main(["evaluate", f"{tmp_path / 'bye.py'}:f", "--quick", "--cells",
                      "arm_circle/nominal,wheel/nominal", "--out", out, "--jobs", "1", "--no-plot"],
                     capsys)
    assert code == 0, err
    doc, md = _scorecard(out)
    for c in doc["cells"]:
        assert c["results"]["f"]["causes"] == {"exit": 1}
        assert "called sys.exit(3) when imported" in c["results"]["f"]["details"][0]
    assert md.count("called sys.exit(3) when imported") == 2


# ----------------------------------------------------------------------------- render


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "out"
    assert cli.main(["run", "--plant", "arm_circle", "--controller", "pd", "--out", str(out),
                     *QUICK]) == 0
    return out / "arm_circle" / "pd.npz"


def _variant(src: Path, dst: Path, change) -> Path:
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("metadata")))
    arrays, meta = change(arrays, meta)
    if meta is not None:
        arrays["metadata"] = np.array(meta if isinstance(meta, str) else json.dumps(meta))
    with open(dst, "wb") as f:
        np.savez(f, **arrays)
    return dst


def _drop_constraint(a, m):
    del m["plant"]["constraint"]
    return a, m


RENDER_CASES = {
    "metadata-a-list": (lambda a, m: (a, [1, 2]), "metadata: expected a JSON object, got list"),
    "metadata-a-string": (lambda a, m: (a, json.dumps("plant")), "metadata: expected a JSON object, got str"),
    "no-metadata": (lambda a, m: (a, None), "no 'metadata' entry"),
    "plant-without-constraint": (_drop_constraint, "metadata.plant: not a plant spec (missing field "
                                                   "'constraint')"),
    "control-dt-zero": (lambda a, m: (a, {**m, "control_dt": 0}), "metadata.control_dt: expected a positive"),
    "qpos-wrong-width": (lambda a, m: ({**a, "qpos": a["qpos"][:, :1]}, m),
                         "qpos: expected 2 columns (the model's nq), got 1"),
    "zero-rows": (lambda a, m: ({k: v[:0] for k, v in a.items()}, m), "t: the recording has no rows"),
    # 0.05 s at 1 ms per control step: 50 rows
    "qpos-rows-differ": (lambda a, m: ({**a, "qpos": a["qpos"][:3]}, m), "qpos: expected shape (50, ...)"),
}


@pytest.mark.parametrize("change,part", RENDER_CASES.values(), ids=RENDER_CASES.keys())
def test_render_refuses(change, part, recording, tmp_path, capsys):
    bad = _variant(recording, tmp_path / "bad.npz", change)
    out = tmp_path / "videos" / "bad.mp4"
    code, err = main(["render", bad, "--out", out], capsys)
    refused(code, err, f"{bad}: " if "qpos: expected 2" not in part else f"{out}: ", part)
    assert not (tmp_path / "videos").exists()


@pytest.mark.parametrize("cut", [0.5, 0.95])
def test_render_refuses_a_truncated_recording(cut, recording, tmp_path, capsys):
    data = recording.read_bytes()
    bad = tmp_path / "cut.npz"
    bad.write_bytes(data[:int(len(data) * cut)])
    code, err = main(["render", bad, "--out", tmp_path / "v" / "cut.mp4"], capsys)
    refused(code, err, f"{bad}: not a recording (truncated")
    assert not (tmp_path / "v").exists()


def test_render_refuses_a_folder_as_out(recording, tmp_path, capsys):
    (tmp_path / "v.mp4").mkdir()
    code, err = main(["render", recording, "--out", tmp_path / "v.mp4"], capsys)
    refused(code, err, "--out: is a folder")


# ----------------------------------------------------------------------------- Gymnasium


@pytest.fixture
def env():
    pytest.importorskip("gymnasium")
    from afc_mj.envs import ConstrainedEnv
    from afc_mj.run.commands import plant_specs

    plant, task, _ = plant_specs("arm_circle")
    e = ConstrainedEnv(plant, task, duration=0.003)  # 3 steps of 1 ms, then truncated
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("action,got", [
    (1.0, "got shape ()"), (np.zeros(3), "got shape (3,)"), (np.zeros((2, 1)), "got shape (2, 1)"),
    (["a", "b"], "got list"),
], ids=["scalar", "three", "column", "strings"])
def test_gym_action_of_the_wrong_shape_names_the_expected_one(env, action, got):
    with pytest.raises(ValueError, match=r"action: expected (shape|an array of shape) \(2,\)") as exc:
        env.step(action)
    assert got in str(exc.value) and "tau1, tau2" in str(exc.value)


def test_gym_non_finite_action_is_refused(env):
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))


def test_gym_no_step_after_the_episode_ended(env):
    results = [env.step(np.zeros(2)) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]  # truncated at the third step
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(2))
    env.reset()
    assert env.step(np.zeros(2))[3] is False  # a new episode steps again


def test_gym_no_step_after_termination(tmp_path):
    pytest.importorskip("gymnasium")
    from afc_mj.envs import ConstrainedEnv
    from afc_mj.run.commands import plant_specs

    plant, task, _ = plant_specs("arm_circle")
    env = ConstrainedEnv(plant, task, torque_bound=1e12)
    env.reset()
    terminated = env.step(np.full(2, 1e12))[2]  # MuJoCo rejects 1e12 N m (> 1e10): a fault
    assert terminated
    with pytest.raises(RuntimeError, match="ended"):
        env.step(np.zeros(2))


# ----------------------------------------------------------------------------- Dask


def test_dask_with_every_worker_lost_says_so_then_stops(capsys):
    distributed = pytest.importorskip("distributed")
    from afc_mj.study.runner import Dask, WorkerDied

    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        ex = Dask(client, warn_after=0.3, give_up_after=1.5)
        ex.poll = 0.1
        fut = client.submit(time.sleep, 3, pure=False)
        cluster.scale(0)
        t_end = time.monotonic() + 30
        while client.nthreads():
            assert time.monotonic() < t_end
            time.sleep(0.02)
        t0 = time.monotonic()
        with pytest.raises(WorkerDied, match="no Dask worker connected for 1.5 s"):
            ex.wait({fut})
        waited = time.monotonic() - t0
    err = capsys.readouterr().err
    assert "afc-mj: no Dask worker connected for" in err and "waiting up to 1.5 s" in err
    assert waited >= 1.5  # it waited the stated limit before giving up
