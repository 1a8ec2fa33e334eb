"""The physics-convergence check (experiments/convergence.py, docs/convergence.md).

* The script's pieces on tiny inputs: the timestep copy of an MJCF differs from its model in
  the timestep only (and refuses a copy that compiles to something else), the table marks a
  plant's own timestep and computes the relative differences by hand-checkable arithmetic.
* Physics: the differential-drive robot's fuzzy run, the reason its MJCF timestep is
  0.025 ms (40 substeps per 1 ms control step): at its own step the tracking error is within
  the issue's 2 % of the converged one, at a 1 ms step it is not.
"""

from __future__ import annotations

import importlib.util
import re
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from afc_mj.report.metrics import run_metrics
from afc_mj.run.commands import plant_specs
from afc_mj.run.runs import RunSpec, simulate

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("convergence", ROOT / "experiments" / "convergence.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


conv = _script()

SMALL = """<mujoco>
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <worldbody>
    <body><joint name="j" type="hinge"/><geom size="0.1" pos="0.3 0 0"/></body>
  </worldbody>
</mujoco>
"""


def test_timestep_copy_changes_only_the_timestep(tmp_path):
    src = tmp_path / "m.xml"
    src.write_text(SMALL)
    out = tmp_path / "copies"
    out.mkdir()
    copy = conv.timestep_copy(src, 0.0005, out)
    assert copy.parent == out and src.read_text() == SMALL  # the original is untouched
    m0, m1 = (mujoco.MjModel.from_xml_path(str(p)) for p in (src, copy))
    assert m0.opt.timestep == 0.002 and m1.opt.timestep == 0.0005
    np.testing.assert_array_equal(m1.opt.gravity, [0, 0, -9.81])
    np.testing.assert_array_equal(m1.geom_pos, m0.geom_pos)


def test_timestep_copy_refuses_a_copy_that_compiles_differently(tmp_path):
    # A relative include resolves next to the file: the copy would read another part.xml
    # than the original does. Refused instead of simulating another model.
    (tmp_path / "part.xml").write_text('<mujoco><worldbody><geom size="0.2"/></worldbody></mujoco>')
    src = tmp_path / "m.xml"
    src.write_text(SMALL.replace("<worldbody>", '<include file="part.xml"/>\n  <worldbody>'))
    out = tmp_path / "copies"
    out.mkdir()
    (out / "part.xml").write_text('<mujoco><worldbody><geom size="0.3"/></worldbody></mujoco>')
    with pytest.raises(ValueError, match=r"m\.xml: option\.timestep: the copy at 0\.0005 s does "
                       "not compile to the same model"):
        conv.timestep_copy(src, 0.0005, out)


def test_a_plant_at_its_finest_timestep_also_runs_finer():
    assert conv.plant_timesteps(1.0, [1.0, 0.5]) == [1.0, 0.5]
    assert conv.plant_timesteps(0.25, [1.0, 0.5]) == [1.0, 0.5, 0.25, 0.125, 0.0625]


def _entry(own: float, values: dict[float, float]) -> dict:
    rows = {ms: {"status": "complete", "rms_err_q_last": v, "rms_slip": 1.0} for ms, v in values.items()}
    return {"plant": "p", "case": "c", "own_ms": own, "timesteps": sorted(values, reverse=True),
            "metrics": rows, "wall": dict.fromkeys(values, 1.0), "simulated": dict.fromkeys(values, 2.0)}


def _cells(lines: list[str], metric: str) -> list[str]:
    row = next(r for r in lines if f"`{metric}`" in r)
    return [c.strip() for c in row.strip().strip("|").split("|")]


def test_table_marks_the_own_timestep_and_judges_it_against_the_finest():
    # own 1 ms: 0.103 against 0.1 at the finest 0.25 ms is 3 % off (over the 2 %).
    lines, ok = conv.table([_entry(1.0, {1.0: 0.103, 0.5: 0.101, 0.25: 0.1})])
    assert not ok
    assert _cells(lines, "rms_err_q_last")[3:] == ["**0.103**", "0.101", "0.1", "3.00%",
                                                   "3.00% (over 2 %)"]
    # The same run with its own step at 0.5 ms: 1 % off, converged; the slip is not judged.
    lines, ok = conv.table([_entry(0.5, {1.0: 0.103, 0.5: 0.101, 0.25: 0.1})])
    assert ok
    assert _cells(lines, "rms_err_q_last")[3:] == ["0.103", "**0.101**", "0.1", "3.00%", "1.00%"]
    assert _cells(lines, "rms_slip")[3:] == ["1", "**1**", "1", "0.00%", "0.00%"]
    text, ok = conv.document([_entry(0.5, {1.0: 0.103, 0.5: 0.101, 0.25: 0.1})], command="cmd",
                             wall=3.0, load=((1.0, 2.0, 3.0), (1.5, 2.5, 3.5)), jobs=2, duration=2.0)
    assert ok and "`cmd`" in text and "2 s simulated" in text and "1.00, 2.00, 3.00" in text


# diff_drive's fuzzy run, 5 s (the 20 s of its task cost too much for a test: 40 and 80
# physics steps per control step). The tracking error converges at first order or better in
# the timestep h (docs/convergence.md: the difference roughly halves with every halving of
# h, from 1 ms down), so e(h) - e(0) <= 2 (e(h) - e(h/2)): a difference of at most 1 % between
# the plant's own step and half of it keeps its error within the 2 % of the issue from the
# converged one. Measured at 5 s: 0.51 % (theta_l) and 0.49 % (theta_r); at a 1 ms step
# instead, 77 % and 98 % from the 0.0125 ms run.
DURATION = 5.0


def test_diff_drive_fuzzy_error_converged_at_its_own_timestep(tmp_path):
    plant, task, controllers = plant_specs("diff_drive", None, "fuzzy")
    own = mujoco.MjModel.from_xml_path(str(plant.mjcf)).opt.timestep
    # The MJCF's comment states the step and the substeps; they must be the model's.
    stated = re.search(r"timestep ([0-9.]+) ms = (\d+) physics steps per 1 ms control step",
                       plant.mjcf.read_text())
    assert stated and float(stated[1]) * 1e-3 == pytest.approx(own, rel=1e-12)
    assert plant.control_dt == 1e-3 and round(plant.control_dt / own) == int(stated[2])

    def errors(timestep: float | None) -> np.ndarray:
        spec = plant if timestep is None else replace(
            plant, mjcf=conv.timestep_copy(plant.mjcf, timestep, tmp_path))
        row = run_metrics(simulate(RunSpec(spec, task, controllers[0], "diff_drive", "fuzzy"),
                                   duration=DURATION))
        return np.array([row["rms_err_theta_l_last"], row["rms_err_theta_r_last"]])

    half = errors(own / 2)
    assert np.all(np.abs(errors(None) - half) <= conv.TOLERANCE / 2 * half)
    # The reason for the fine step: at one physics step per control step the error is off.
    assert np.all(np.abs(errors(plant.control_dt) - half) > conv.TOLERANCE * half)
