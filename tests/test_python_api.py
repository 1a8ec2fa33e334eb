"""The Python API below the command line: what `simulate` and `build_plant` promise on their own.

* MuJoCo's default warning handler appends to ``MUJOCO_LOG.TXT`` in the working folder;
  ``afc_mj.run.runs.simulate`` silences it (``afc_mj.files.quiet_mujoco``) even when the specs
  come from ``load_plant`` and the paper's table, not from a command or ``case_run``.
* A model whose timestep is not positive, handed to ``build_plant`` in Python (the commands
  refuse it in the file before), is one ``SpecError`` naming the MJCF and the field.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from afc_mj.physics.build import build_plant
from afc_mj.physics.mjcf import load_model
from afc_mj.run.commands import bundled_plant
from afc_mj.specs import SpecError

ROOT = Path(__file__).resolve().parents[1]

# Case 2 with a 1e300 N m disturbance from t = 0.1 s: MuJoCo warns (bad acceleration) and the
# run stops with mujoco_warning, on MuJoCo 4.0.1 and 4.1.0 alike (tests/test_fast_loop.py).
SCRIPT = """
import dataclasses
from afc_mj import paper
from afc_mj.physics.mjcf import resolve_plant_file
from afc_mj.run.loop import RunFailed
from afc_mj.run.runs import RunSpec, simulate
from afc_mj.specs import DisturbanceSpec, load_plant
case = paper.case("case2")
task = dataclasses.replace(case.task, disturbance=DisturbanceSpec(high=(0.5, 0.25),
                           low=(1e300, 0.0), period=0.2))
run = RunSpec(load_plant(resolve_plant_file("arm_circle")), task, case.controller, "api", "c")
try:
    simulate(run, duration=0.3)
    print("completed")
except RunFailed as err:
    print(err.recording.metadata["fault"]["cause"])
"""


def test_simulate_keeps_mujoco_log_out_of_the_working_folder(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", SCRIPT], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split()[-1] == "mujoco_warning"  # MuJoCo did warn
    assert list(tmp_path.iterdir()) == []  # and wrote nothing here


@pytest.mark.parametrize("timestep", [0.0, -0.001, float("nan")])
def test_a_model_without_a_positive_timestep_is_one_spec_error(timestep):
    spec = bundled_plant("arm_circle")
    model = load_model(spec.mjcf)
    model.opt.timestep = timestep
    with pytest.raises(SpecError, match=r"arm_circle\.xml: option timestep: must be a positive "
                                        r"number of seconds"):
        build_plant(spec, model=model)

