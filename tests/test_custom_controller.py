"""A user's own controller plugs into the run loop through the Observation alone.

The README's example is executed as written (extracted from README.md) on every bundled
plant; a computed-torque law on the wheel checks the loop against the reduced model (41).
"""

import re
from pathlib import Path

import numpy as np
import pytest

from afc_mj.physics.wheel import WheelParameters
from afc_mj.run.commands import plant_specs
from afc_mj.run.runs import RunSpec, simulate

README = Path(__file__).resolve().parents[1] / "README.md"


def _readme_controller():
    """The ``MyPD`` class of README's 'Your own controller' section, executed."""
    text = README.read_text().split("## Your own controller", 1)[1]
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    code = code[:code.index("plant, task, controllers =")]  # the class, not the usage lines
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    return scope["MyPD"]


class GeometryProbe:
    """Wraps a controller and checks PH3 (J L = 0, L[free] = I) on every observation."""

    def __init__(self, inner, free):
        self.inner, self.free, self.worst = inner, list(free), 0.0

    def reset(self):
        self.inner.reset()

    def control(self, obs):
        np.testing.assert_array_equal(obs.L[self.free], np.eye(len(self.free)))
        self.worst = max(self.worst, float(np.abs(obs.J @ obs.L).max()))
        return self.inner.control(obs)


# Max |q_free - q_ref| over a 2 s run of the README's PD (the robust part of (23)/(48) with
# the plant's own gains), measured (0.68, 1.0, 0.083, 0.024, 0.56 rad) and rounded up: the
# arms' PD sags under gravity (Case 4 of the paper; the Panda's joint 2 carries the most), the
# wheel's phi starts 1 rad off its reference cos t. A sign error in the law makes all of
# these diverge.
BOUNDS = {"arm_circle": 0.8, "wheel": 1.0 + 1e-9, "three_link_arm": 0.1, "diff_drive": 0.05,
          "arm_ring": 0.8,  # the ring: arm_circle's arm pressing on contact, same PD sag
          "panda_wipe": 0.7,
          # the shoulder's PD sag under the arm's weight, 0.0495 rad measured (the built-in
          # pd law's own: 0.0495 rad over the same 2 s)
          "mobile_manipulator": 0.06}


NOT_FOR_MYPD: set[str] = set()  # bundled plants README's MyPD does not drive: none


def test_every_bundled_plant_is_covered():
    from afc_mj.physics.mjcf import bundled_plants

    assert set(bundled_plants()) == set(BOUNDS) | NOT_FOR_MYPD


@pytest.mark.parametrize("plant_name", list(BOUNDS))
def test_readme_controller_runs_on_every_bundled_plant(plant_name):
    MyPD = _readme_controller()
    plant, task, controllers = plant_specs(plant_name)
    probes = []

    def factory(p, t, c):
        ctrl = MyPD(p, t, c)
        if p.spec.kind == "holonomic" and p.spec.holonomic.geometry == "measured":
            ctrl = GeometryProbe(ctrl, p.info.free_index)
            probes.append(ctrl)
        return ctrl

    rec = simulate(RunSpec(plant, task, controllers[0], plant_name, "my_pd"), duration=2.0,
                   factory=factory)
    assert rec.metadata["status"] == "complete" and rec.metadata["controller_class"] in (
        "MyPD", "GeometryProbe")
    err = np.abs(rec["q_free"] - rec["q_ref"])
    assert err.max() < BOUNDS[plant_name]
    if plant_name == "wheel":  # from phi(0) = 0 against phi_d(0) = 1, the error must shrink
        assert err[-200:, 1].max() < 0.1 * err[0, 1]
    for p in probes:  # measured geometry: PH3 holds to rounding at every step
        assert p.worst < 1e-12


class ComputedTorque:
    """tau = A_R (zdd_d - 2 w e_dot - w^2 e) for the wheel: exact reduced model (41), R^T B = I."""

    def __init__(self, w: float):
        self.w = w
        self.A = WheelParameters().reduced_inertia()

    def reset(self) -> None:
        pass

    def control(self, obs):
        e, e_dot = obs.q[2:] - obs.q_ref, obs.qd[2:] - obs.qd_ref
        return self.A @ (obs.qdd_ref - 2 * self.w * e_dot - self.w**2 * e)


def test_computed_torque_tracks_through_the_generic_loop():
    plant, task, controllers = plant_specs("wheel")
    from dataclasses import replace

    from afc_mj.specs import DisturbanceSpec

    calm = replace(task, disturbance=DisturbanceSpec((0.0,) * 4, (0.0,) * 4))
    rec = simulate(RunSpec(plant, calm, controllers[0], "wheel", "ct"), duration=3.0,
                   factory=lambda p, t, c: ComputedTorque(w=5.0))
    err = rec["q_free"] - rec["q_ref"]
    # Exact model, no disturbance: e'' + 2w e' + w^2 e = 0 from e(0) = (0, -1), so
    # |e(3 s)| = (1 + 15) exp(-15) = 5e-6; 1e-3 leaves room for the one-step friction lag.
    assert np.abs(err[0]).max() == 1.0
    assert np.abs(err[-100:]).max() < 1e-3
    assert "theta_norm_sq" not in rec.arrays and rec.metadata["rule_count"] == 0


def test_bad_torque_names_the_controller():
    from afc_mj.run.loop import RunFailed

    class Broken:
        def reset(self):
            pass

        def control(self, obs):
            return np.zeros(3)  # the wheel has 2 actuators

    plant, task, controllers = plant_specs("wheel")
    with pytest.raises(RunFailed, match=r"wheel/broken: bad_torque at t = 0.0000 s: controller "
                                        r"broken returned torque of shape \(3,\), expected \(2,\)"):
        simulate(RunSpec(plant, task, controllers[0], "wheel", "broken"), duration=0.1,
                 factory=lambda p, t, c: Broken())


def test_docs_plants_controllers_run_as_written(capsys):
    """docs/plants.md's two controllers (measured-geometry holonomic, rolling) run as written
    (1 s instead of 5 s) and track: final errors under 0.05 rad, runs complete."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "plants.md").read_text()
    code = re.search(r"```python\n(import numpy as np\nfrom afc_mj.control.force.*?)```", text, re.S).group(1)
    assert code.count("duration=5.0") == 2
    scope: dict = {}
    exec(compile(code.replace("duration=5.0", "duration=1.0"), "docs/plants.md", "exec"), scope)
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out] == ["complete", "complete"]
    rec = scope["rec"]  # the last one: the diff-drive robot with RollingCT
    assert rec.metadata["plant"]["name"] == "diff_drive" and "traction" in rec.arrays
    assert np.abs(rec["q_free"][-1] - rec["q_ref"][-1]).max() < 0.05
