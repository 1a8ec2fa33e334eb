"""Nothing is written outside ``--out`` (issue 18, section 1).

* Every entry point (``afc-mj run``, ``study``, ``evaluate``, ``render``, the Gymnasium
  environment, the Python API) runs in a fresh process whose working folder is read-only
  (``chmod 0555``); tests run as root, who may write there anyway, so what is asserted is
  that the folder's listing is unchanged: in particular no ``MUJOCO_LOG.TXT``, which
  MuJoCo's default warning handler appends to in the working folder. Each run is made to
  warn (a PD law with gains of 1e12 gives torques above MuJoCo's 1e10: ``mjWARN_BADCTRL``),
  and the test checks that it did.
* Every name that becomes a path is a plain name, or is refused with one line naming the
  field; a refused input creates nothing (no ``--out``, no lock, manifest or table in it).
* ``--out ""`` (the working folder) is refused by every command.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from afc_mj import cli

HUGE_PD = """\
[controller]
law = "pd"
name = "huge"

[controller.gains]
p = 1e12
k0 = 1e12
"""

# A factory (afc-mj evaluate) whose torque, 1e12 N m, MuJoCo rejects (> mjMAXVAL = 1e10).
HUGE_FACTORY = """\
import numpy as np


class Huge:
    def __init__(self, n):
        self.n = n

    def reset(self):
        pass

    def control(self, obs):
        return np.full(self.n, 1e12)


def huge(plant, task, spec):
    return Huge(len(spec_actuators(plant)))


def spec_actuators(plant):
    return plant.actuator_ids
"""


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def one_line_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("afc-mj: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def inputs(tmp_path) -> Path:
    d = tmp_path / "in"
    d.mkdir()
    (d / "huge.toml").write_text(HUGE_PD)
    (d / "huge.py").write_text(HUGE_FACTORY)
    return d


def _in_readonly_cwd(tmp_path: Path, code: str, timeout: float = 240) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh Python whose working folder is an empty, read-only folder;
    assert the folder is still empty after."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    cwd.chmod(0o555)
    try:
        done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, text=True,
                              capture_output=True, timeout=timeout,
                              env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
        assert listing(cwd) == [], f"written into the working folder: {listing(cwd)}\n{done.stderr}"
    finally:
        cwd.chmod(0o755)
    return done


def test_run_writes_no_mujoco_log_in_the_working_folder(tmp_path, inputs):
    out = tmp_path / "out"
    done = _in_readonly_cwd(tmp_path, f"""
        import sys
        from afc_mj.cli import main
        sys.exit(main(["run", "--plant", "arm_circle", "--controller", {str(inputs / 'huge.toml')!r},
                       "--out", {str(out)!r}, "--duration", "0.05", "--no-plots", "--jobs", "1"]))
        """)
    assert done.returncode == 1, done.stderr  # the run failed at MuJoCo's warning
    entry = json.loads((out / "run.json").read_text())["runs"]["arm_circle/huge.npz"]
    assert entry["fault"]["cause"] == "mujoco_warning", entry


def test_study_writes_no_mujoco_log_in_the_working_folder(tmp_path, inputs):
    study = inputs / "s.toml"
    study.write_text('[study]\nname = "warns"\nplant = "arm_circle"\ncontrollers = ["huge.toml"]\n'
                     'duration = 0.05\nengine = "reference"\n')
    out = tmp_path / "out"
    done = _in_readonly_cwd(tmp_path, f"""
        import sys
        from afc_mj.cli import main
        sys.exit(main(["study", {str(study)!r}, "--out", {str(out)!r}, "--workers", "1",
                       "--no-plots", "--no-progress"]))
        """)
    assert done.returncode == 1, done.stderr
    assert "mujoco_warning" in (out / "results.csv").read_text()


def test_evaluate_writes_no_mujoco_log_in_the_working_folder(tmp_path, inputs):
    out = tmp_path / "out"
    done = _in_readonly_cwd(tmp_path, f"""
        import sys
        from afc_mj.cli import main
        sys.exit(main(["evaluate", {str(inputs / 'huge.py') + ':huge'!r}, "--quick", "--cells",
                       "arm_circle/nominal", "--out", {str(out)!r}, "--jobs", "1", "--no-plot"]))
        """)
    assert done.returncode == 0, done.stderr
    doc = json.loads((out / "scorecard.json").read_text())
    assert doc["cells"][0]["results"]["huge"]["causes"] == {"mujoco_warning": 1}


def test_python_api_writes_no_mujoco_log_in_the_working_folder(tmp_path, inputs):
    done = _in_readonly_cwd(tmp_path, f"""
        from afc_mj.run.commands import plant_specs
        from afc_mj.run.loop import RunFailed
        from afc_mj.run.runs import RunSpec, simulate
        plant, task, ctrls = plant_specs("arm_circle", None, {str(inputs / 'huge.toml')!r})
        try:
            simulate(RunSpec(plant, task, ctrls[0], "x", "y"), duration=0.05)
        except RunFailed as err:
            print(err.recording.metadata["fault"]["cause"])
        """)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "mujoco_warning"


def test_gym_env_writes_no_mujoco_log_in_the_working_folder(tmp_path):
    pytest.importorskip("gymnasium")
    done = _in_readonly_cwd(tmp_path, """
        import numpy as np
        from afc_mj.envs import ConstrainedEnv
        from afc_mj.run.commands import plant_specs
        plant, task, _ = plant_specs("arm_circle")
        env = ConstrainedEnv(plant, task, torque_bound=1e12)
        env.reset(seed=0)
        obs, r, terminated, truncated, info = env.step(np.full(2, 1e12))
        print(terminated, info["fault"]["cause"])
        """)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "mujoco_warning"]


def test_render_writes_nothing_in_the_working_folder(tmp_path, inputs):
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "out"
    assert cli.main(["run", "--plant", "arm_circle", "--controller", "pd", "--out", str(out),
                     "--duration", "0.05", "--no-plots", "--jobs", "1"]) == 0
    video = tmp_path / "v" / "pd.mp4"
    done = _in_readonly_cwd(tmp_path, f"""
        import sys
        from afc_mj.cli import main
        sys.exit(main(["render", {str(out / 'arm_circle' / 'pd.npz')!r}, "--out", {str(video)!r},
                       "--width", "64", "--height", "48"]))
        """)
    if "no headless OpenGL" in done.stderr:
        pytest.skip(done.stderr.strip())
    assert done.returncode == 0, done.stderr
    assert listing(video.parent) == ["pd.mp4"]  # and no temporary file


# ----------------------------------------------------------------------------- --out ""


@pytest.mark.parametrize("argv", [
    ["run", "example1", "--duration", "0.05"],
    ["study", "k_lambda"],
    ["evaluate", "pd"],
    ["render", "x.npz"],
], ids=["run", "study", "evaluate", "render"])
def test_empty_out_is_refused(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        cli.main([*argv, "--out", ""])
    assert exc.value.code == 2
    line = one_line_error(capsys.readouterr().err)
    assert "--out" in line and "empty" in line
    assert listing(tmp_path) == []


# ----------------------------------------------------------------------------- names -> paths


def _study(inputs: Path, extra: str, name: str = "s") -> Path:
    path = inputs / "s.toml"
    path.write_text(f'[study]\nname = "{name}"\nplant = "wheel"\ncontrollers = ["pd"]\n'
                    f'duration = 0.05\n{extra}')
    return path


@pytest.mark.parametrize("extra,name,field", [
    ('[summary]\nmetrics = ["../../escaped"]\n', "s", "summary.metrics"),
    ('[summary]\nmetrics = ["/tmp/escaped"]\n', "s", "summary.metrics"),
    ('[summary]\nmetrics = [".hidden"]\n', "s", "summary.metrics"),
    ("", "..", "study.name"),
    ("", "a/b", "study.name"),
    ('[set]\ncontroller.name = "../up"\n', "s", "set.controller.name"),
    ('[grid]\nplant.name = ["ok", "../../up"]\n', "s", "grid.plant.name"),
], ids=["metric-parent", "metric-absolute", "metric-hidden", "name-dotdot", "name-separator",
        "set-controller-name", "grid-plant-name"])
def test_study_names_that_become_paths_are_plain(extra, name, field, tmp_path, inputs, capsys):
    study = _study(inputs, extra, name)
    out = tmp_path / "deep" / "out"
    code = cli.main(["study", str(study), "--out", str(out), "--workers", "1", "--no-plots",
                     "--no-progress"])
    line = one_line_error(capsys.readouterr().err)
    assert code == 2
    assert f"{study}: {field}" in line, line
    assert not (tmp_path / "deep").exists()
    assert not list(tmp_path.rglob("escaped*")) and not list(tmp_path.rglob("up*"))


def test_a_metric_column_with_a_separator_stays_in_figures(tmp_path):
    """A metric column named after a joint with a separator (as MJCF allows) is drawn into
    ``figures/``, under a name with the separators replaced."""
    from afc_mj.study.summary import _figure_path

    folder = tmp_path / "figures"
    for metric in ("rms_err_../../x_last", "/abs", "..", "a\\b"):
        p = _figure_path(folder, metric)
        assert p.parent == folder and "/" not in p.name and "\\" not in p.name and p.name != "..", p


# ----------------------------------------------------------------------------- refused = nothing made


def test_refused_study_creates_nothing_in_an_existing_folder(tmp_path, inputs, capsys):
    """A study whose run cannot be built (a controller file with a bad law) is refused before
    the folder gets a lock, a manifest, a copy of the study or a table."""
    (inputs / "bad.toml").write_text('[controller]\nlaw = "pd"\n[controller.gains]\np = -1.0\n')
    study = inputs / "s.toml"
    study.write_text('[study]\nname = "s"\nplant = "wheel"\ncontrollers = ["bad.toml"]\n')
    out = tmp_path / "out"
    out.mkdir()
    code = cli.main(["study", str(study), "--out", str(out), "--workers", "1", "--no-progress"])
    one_line_error(capsys.readouterr().err)
    assert code == 2 and listing(out) == []


def test_refused_study_run_creates_nothing(tmp_path, inputs, capsys):
    """Refused at preflight (a run's recording would not fit: task.duration of 1e9 s)."""
    study = inputs / "s.toml"
    study.write_text('[study]\nname = "s"\nplant = "wheel"\ncontrollers = ["pd"]\n'
                     '[set]\ntask.duration = 1e9\n')
    out = tmp_path / "out"
    code = cli.main(["study", str(study), "--out", str(out), "--workers", "1", "--no-progress"])
    line = one_line_error(capsys.readouterr().err)
    assert code == 2 and "GiB" in line and not out.exists()


def test_refused_evaluate_creates_nothing(tmp_path, inputs, capsys):
    (inputs / "bad.py").write_text("raise ImportError('no such thing')\n")
    out = tmp_path / "out"
    code = cli.main(["evaluate", f"{inputs / 'bad.py'}:f", "--quick", "--out", str(out)])
    line = one_line_error(capsys.readouterr().err)
    assert code == 2 and "CONTROLLER" in line and not out.exists()
    code = cli.main(["evaluate", "pd", "--suite", "no_such_suite", "--out", str(out)])
    one_line_error(capsys.readouterr().err)
    assert code == 2 and not out.exists()


def test_refused_render_creates_nothing(tmp_path, capsys):
    rec = tmp_path / "r.npz"
    rec.write_bytes(b"PK\x03\x04 truncated")
    out = tmp_path / "videos" / "r.mp4"
    code = cli.main(["render", str(rec), "--out", str(out)])
    line = one_line_error(capsys.readouterr().err)
    assert code == 2 and str(rec) in line and not (tmp_path / "videos").exists()


def test_study_with_an_unreachable_scheduler_creates_nothing(tmp_path, inputs, capsys, monkeypatch):
    """The scheduler is connected to before the folder is made (the connection is refused
    here at once; a real unreachable address fails after Dask's 30 s timeout)."""
    distributed = pytest.importorskip("distributed")

    def refuse(address, timeout):
        raise OSError(f"Timed out trying to connect to {address} after {timeout} s")

    monkeypatch.setattr(distributed, "Client", refuse)
    study = _study(inputs, "")
    out = tmp_path / "out"
    code = cli.main(["study", str(study), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9",
                     "--no-progress"])
    line = one_line_error(capsys.readouterr().err)
    assert code == 2 and "tcp://127.0.0.1:9: --scheduler: cannot connect" in line
    assert not out.exists()
