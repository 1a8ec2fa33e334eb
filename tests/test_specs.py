"""Specs: loading each table into its own object, immutability, and the load/build-time checks
with their exact messages.

A file with a mistake must fail when it is loaded or built, with a SpecError that names the
file, the field and the problem (docs/plants.md lists them), never later.
"""

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from afc_mj import cli, paper
from afc_mj.control.build import build_controller, fuzzy_inputs, make_approximator
from afc_mj.physics.build import build_plant
from afc_mj.physics.mjcf import model_path
from afc_mj.run.commands import bundled_plant, plant_specs
from afc_mj.run.runs import RunSpec, simulate
from afc_mj.specs import (
    ControllerSpec,
    SpecError,
    TaskSpec,
    load_controller,
    load_file,
    load_plant,
    load_task,
)

# Example 1's task and Case 2's controller written as TOML tables (the form a user writes).
ARM_TASK = """
[task]
name = "sine"
duration = 20.0
lambda_d = [10.0]

[task.reference]
amplitude = [1.0]
omega = [1.0]
phase = [0.0]
offset = [0.0]

[task.disturbance]
high = [0.5, 0.25]
low = [0.0, -0.25]
period = 6.283185307179586

[task.initial]
q = [0.0]
qd = [0.0]
"""

ARM_CONTROLLER = """
[controller]
law = "fuzzy"

[controller.gains]
p = 2.0
k0 = 20.0
k_lambda = 40.0

[controller.adaptation]
gamma = 10.0
delta = 10.0
projection = "smooth"
bounds = { ML = 200.0, CL = 400.0, GL = 200.0, masses = 200.0 }

[controller.partition.position.q1]
range = [-2.0, 2.0]
count = 5

[controller.partition.velocity.q1]
range = [-1.0, 1.0]
count = 3
"""


def _copy(tmp_path: Path, stem: str, edit=None, xml_edit=None, extra: str = "") -> Path:
    """Copy a bundled plant (MJCF + TOML, plus ``extra`` tables) into tmp_path, with edits."""
    xml = model_path(f"{stem}.xml").read_text()
    toml = model_path(f"{stem}.toml").read_text() + extra
    for old, new in (xml_edit or {}).items():
        assert old in xml, old
        xml = xml.replace(old, new)
    for old, new in (edit or {}).items():
        assert old in toml, old
        toml = toml.replace(old, new)
    (tmp_path / f"{stem}.xml").write_text(xml)
    path = tmp_path / f"{stem}.toml"
    path.write_text(toml)
    return path


def _build_all(path: Path):
    """Load every table of ``path`` and build what they describe (as ``afc-mj run`` does)."""
    f = load_file(path)
    plant = build_plant(f.plant)
    if f.task is not None:
        from afc_mj.specs.task import check_against_plant
        from afc_mj.tasks import Task

        check_against_plant(f.task, f.plant)
        plant.reset(Task(f.task))
        if f.controller is not None:
            build_controller(plant, f.task, f.controller)
    return plant


def test_bundled_plants_load_and_build():
    for stem in ("arm_circle", "wheel", "three_link_arm", "diff_drive"):
        spec = bundled_plant(stem)
        plant = build_plant(spec)
        assert plant.n == len(spec.joints) and plant.info.name == stem


def test_one_file_three_specs_each_its_own_object(tmp_path):
    path = _copy(tmp_path, "arm_circle", extra=ARM_TASK + ARM_CONTROLLER)
    f = load_file(path)
    assert isinstance(f.task, TaskSpec) and isinstance(f.controller, ControllerSpec)
    assert f.plant.name == "arm_circle" and f.task.name == "sine"
    # each table loads alone from the same file
    assert load_task(path) == f.task and load_controller(path) == f.controller
    assert load_plant(path) == f.plant
    # The TOML task equals the paper's Example 1 task (apart from its name and source).
    assert dataclasses.replace(f.task, name="example1", source=paper.SOURCE) == paper.EXAMPLE1_TASK


def test_specs_are_immutable_all_the_way_down():
    c = paper.case("case2").controller
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.gains.k0 = 1.0  # type: ignore[misc]
    assert isinstance(c.adaptation.bounds, tuple) and isinstance(c.partition.position, tuple)
    # No shared mutable default: two default specs have equal, immutable bounds.
    a, b = ControllerSpec(), ControllerSpec()
    assert a.adaptation.bounds == () and a.adaptation is not None and hash(a) == hash(b)


def test_default_fuzzy_sets_reproduce_example1():
    """Remark 6.1 defaults from q1_d = sin t give the paper's five q1 and three qd1 sets."""
    spec = bundled_plant("arm_circle")
    case = paper.case("case2")
    bare = dataclasses.replace(case.controller, partition=dataclasses.replace(
        case.controller.partition, position=(), velocity=()))
    default = fuzzy_inputs(spec, case.task, bare)
    printed = fuzzy_inputs(spec, case.task, case.controller)
    for (jd, sd), (jp, sp) in zip(default[0] + default[1], printed[0] + printed[1], strict=True):
        assert jd == jp
        for md, mp in zip(sd.memberships, sp.memberships, strict=True):
            assert (md.shape, md.center, md.slope) == pytest.approx((mp.shape, mp.center, mp.slope))


BAD_FILES = [
    ("arm_circle", {'joints = ["q1", "q2"]': 'jionts = ["q1", "q2"]'}, None,
     r"plant.jionts: unknown field; allowed in \[plant\]"),
    ("arm_circle", {'joints = ["q1", "q2"]': 'joints = ["q1", "q9"]'}, None,
     "plant.joints: arm_circle.xml has no joint named 'q9'"),
    ("arm_circle", {'actuators = ["tau1", "tau2"]': 'actuators = ["tau1", "motor2"]'}, None,
     "plant.actuators: arm_circle.xml has no actuator named 'motor2'"),
    ("arm_circle", {'actuators = ["tau1", "tau2"]': 'actuators = ["tau1"]'}, None,
     r"plant.actuators: Theorem 3.1 needs every joint actuated \(B invertible\): 2 joints, 1 "),
    ("arm_circle", {'free = ["q1"]': 'free = ["q3"]'}, None,
     r"plant.free: free coordinate 'q3' is not one of plant.joints \['q1', 'q2'\]"),
    ("arm_circle", {'free = ["q1"]': 'free = ["q2"]'}, None,
     "plant.free: J2 .* is singular: the free coordinates do not determine the others"),
    ("arm_circle", {'free = ["q1"]': 'free = ["q1", "q2"]'}, None,
     "plant.free: 2 coordinates with 1 constraint rows leave 1 free, but 2 are named"),
    ("arm_circle", {'equalities = ["circle"]': 'equalities = ["ring"]'}, None,
     "plant.constraint.equalities: arm_circle.xml has no equality named 'ring'"),
    ("arm_circle", {'units = "length_squared"': 'units = "furlongs"'}, None,
     "plant.constraint.units: must be one of 'mujoco', 'length_squared', got 'furlongs'"),
    ("arm_circle", {'mjcf = "arm_circle.xml"': 'mjcf = "missing.xml"'}, None,
     "plant.mjcf: file not found"),
    ("arm_circle", {"[plant.constraint]": "[plant.constraint\n"}, None, "not valid TOML"),
    ("arm_circle", {"control_dt = 0.001": "control_dt = true"}, None,
     "plant.control_dt: expected a finite number, got True"),
    ("arm_circle", {"control_dt = 0.001": "control_dt = 0.0015"}, None,
     r"plant.control_dt: control period 0.0015 s must be an integer multiple of the model "
     r"timestep 0.001 s"),
    ("arm_circle", {'name = "arm_circle"': 'name = "../x"'}, None,
     r"plant.name: must be a plain name \(letters, digits, '_', '-', '.', at most 64, no path\), "
     r"got '../x'"),
    ("arm_circle", None, {'<joint name="q2"/>': '<joint name="q2" type="twist"/>'},
     r"plant.mjcf: MuJoCo could not compile arm_circle.xml: [^\n]*twist[^\n]*$"),
    ("arm_circle", None, {'qpos="0 1.5707963267948966"': 'qpos="0 1.2"'},
     r"plant.keyframe: the initial state is off the constraint: \|residual\| = 0.236 > 1e-06 "
     r"\(fix the keyframe, or set plant.constraint.project_initial = true"),
    ("arm_circle", None, {'<motor name="tau2" joint="q2"/>': '<motor name="tau2" joint="q1"/>'},
     "plant.actuators: the actuators do not span every coordinate"),
    ("wheel", {'pairs = [["wheel", "ground"]]': 'pairs = [["wheel", "floor"]]'}, None,
     "plant.contacts.pairs: wheel.xml has no geom named 'floor'"),
    ("wheel", None, {'qpos="0 0 0.999999998812881 0 0"': 'qpos="0 0 1.5 0 0"'},
     "plant.contacts.pairs: geoms 'wheel' and 'ground' are not in contact at t = 0.0000 s"),
    ("wheel", {'actuators = ["tau1", "tau2"]': 'actuators = ["tau1"]'}, None,
     r"plant.actuators: AN2 needs one actuator per free coordinate: 2 free, 1 actuators"),
    ("wheel", {"free = [\"theta\", \"phi\"]": "free = [\"x\", \"phi\"]"}, None,
     "plant.actuators: actuators act on \\['theta'\\], which are not free coordinates"),
    # task and controller tables next to the plant
    ("arm_circle", {"lambda_d = [10.0]": "lambda_d = [10.0, 1.0]"}, None,
     r"task.lambda_d: plant 'arm_circle' has 1 constraint row\(s\): give one desired multiplier "
     r"per row, got 2"),
    ("arm_circle", {"amplitude = [1.0]": "amplitude = [1.0, 2.0]"}, None,
     r"task.reference.omega: needs 2 values \(as amplitude\), got 1"),
    ("arm_circle", {"high = [0.5, 0.25]": "high = [0.5]"}, None,
     r"task.disturbance.low: needs as many values as high \(1\), got 2"),
    ("arm_circle", {"high = [0.5, 0.25]": "high = [0.5, 0.25, 1.0]",
                    "low = [0.0, -0.25]": "low = [0.0, -0.25, 1.0]"}, None,
     r"task.disturbance: needs one value per joint of plant 'arm_circle' \(2: \['q1', 'q2'\]\), "
     r"got 3"),
    ("arm_circle", {"k0 = 20.0": "k0 = -1.0"}, None,
     "controller.gains.k0: must be finite and >= 0, got -1.0"),
    ("arm_circle", {"count = 5": "count = 5.0"}, None,
     r"controller.partition.position.q1.count: expected an integer, got 5.0"),
    ("arm_circle", {"[controller.partition.velocity.q1]": "[controller.partition.velocity.q2]"},
     None, r"controller.partition.velocity.q2: 'q2' is not a free coordinate of plant "
           r"'arm_circle' \['q1'\]"),
    ("arm_circle", {'law = "fuzzy"': 'law = "lqr"'}, None,
     "controller.law: must be one of 'fuzzy', 'pd', 'regressor', 'computed_torque', "
     "'sliding_mode', 'rbf', got 'lqr'"),
    ("arm_circle", {"bounds = { ML = 200.0, CL = 400.0, GL = 200.0, masses = 200.0 }":
                    "bounds = { ML = 200.0, CL = 400.0 }"}, None,
     "controller.adaptation.bounds: the fuzzy law on plant 'arm_circle' needs M_theta for group 'GL'"),
]
BAD_IDS = ["unknown-field", "unknown-joint", "unknown-actuator", "underactuated", "free-not-joint",
           "singular-partition", "too-many-free", "unknown-equality", "bad-units",
           "missing-mjcf", "bad-toml", "bool-as-number", "control-dt-not-multiple", "name-is-path",
           "bad-mjcf", "off-manifold", "dependent-actuators", "unknown-geom", "no-contact",
           "wheel-underactuated", "actuated-dependent", "lambda-d-size", "reference-size",
           "disturbance-halves", "disturbance-size", "negative-gain", "float-count",
           "partition-not-free", "unknown-law", "missing-bound"]


@pytest.mark.parametrize("stem, edit, xml_edit, message", BAD_FILES, ids=BAD_IDS)
def test_mistakes_fail_before_any_simulation_naming_file_and_field(tmp_path, stem, edit, xml_edit,
                                                                   message):
    extra = ARM_TASK + ARM_CONTROLLER if stem == "arm_circle" else ""
    path = _copy(tmp_path, stem, edit, xml_edit, extra)
    with pytest.raises(SpecError, match=message) as err:
        _build_all(path)
    assert str(err.value).startswith(str(path))  # the file is named first
    assert "\n" not in str(err.value)


def test_regressor_only_where_supplied(tmp_path):
    path = _copy(tmp_path, "wheel", {'regressor = "diagonal_inertia"': ""})
    spec = load_plant(path)
    case = paper.case("case7_regressor")
    with pytest.raises(SpecError, match="plant.regressor: plant 'wheel' supplies no regressor"):
        make_approximator(build_plant(spec), case.task, case.controller)


def test_projected_initial_state_lands_on_the_constraint(tmp_path):
    """project_initial solves q2 from q1: start the arm off the circle and let it be projected."""
    path = _copy(tmp_path, "arm_circle", {'geometry = "nominal"':
                                          'geometry = "nominal"\nproject_initial = true'},
                 {'qpos="0 1.5707963267948966"': 'qpos="0.3 1.2"'})
    plant = build_plant(load_plant(path))
    # Newton on the tendon residual converges to rounding; q1 is kept.
    assert abs(plant.data.efc_pos[0]) < 1e-13
    np.testing.assert_allclose(plant.q, [0.3, np.pi / 2], atol=1e-12)


def test_targets_replace_polycoef(tmp_path):
    """plant.constraint.targets sets the tendon length directly (a circle of radius 1.5 m)."""
    path = _copy(tmp_path, "arm_circle", {'geometry = "nominal"':
                                          'geometry = "nominal"\ntargets = [1.5]\n'
                                          'project_initial = true'})
    plant = build_plant(load_plant(path))
    # l^2 = 2 + 2 cos q2 = 1.5^2 on the projected state.
    assert plant.q[1] == pytest.approx(np.arccos((1.5**2 - 2) / 2), abs=1e-12)


def test_generic_run_on_a_user_copy(tmp_path):
    """A copied plant folder with its own task and controller runs without touching Python."""
    path = _copy(tmp_path, "arm_circle", extra=ARM_TASK + ARM_CONTROLLER)
    f = load_file(path)
    rec = simulate(RunSpec(f.plant, f.task, f.controller, "copy", "fuzzy"), duration=0.05)
    assert rec["t"].shape == (50,) and np.all(np.isfinite(rec["lambda"]))
    assert rec.metadata["sources"][str(path)] == path.read_text()  # self-contained


def test_task_file_on_the_wheel_with_pd_from_the_cli(tmp_path):
    """Issue 'done when': a task file that is not part of any plant, on the wheel, law pd."""
    task = tmp_path / "slow_turn.toml"
    task.write_text('[task]\nname = "slow_turn"\nduration = 1.0\n[task.reference]\n'
                    'amplitude = [0.5, 0.3]\nomega = [0.5, 0.5]\n'
                    '[task.disturbance]\nhigh = [0.0, 0.0, 0.1, 0.0]\nlow = [0.0, 0.0, -0.1, 0.0]\n'
                    'period = 1.0\n')
    out = tmp_path / "out"
    assert cli.main(["run", "--plant", "wheel", "--task", str(task), "--controller", "pd",
                     "--no-plots", "--out", str(out)]) == 0
    z = np.load(out / "wheel" / "pd.npz")
    assert z["t"].shape == (1000,)
    np.testing.assert_allclose(z["q_ref"][:, 0], 0.5 * np.sin(0.5 * z["t"]))
    # the disturbance of the task file, not the paper's
    assert set(np.unique(z["d"][:, 2])) == {-0.1, 0.1} and not z["d"][:, 0].any()


def test_controller_file_on_the_three_link_arm_from_the_cli(tmp_path):
    ctrl = tmp_path / "stiff.toml"
    ctrl.write_text('[controller]\nname = "stiff_pd"\nlaw = "pd"\n[controller.gains]\n'
                    'p = 5.0\nk0 = 60.0\nk_lambda = 10.0\n')
    out = tmp_path / "out"
    assert cli.main(["run", "--plant", "three_link_arm", "--controller", str(ctrl),
                     "--duration", "0.5", "--no-plots", "--out", str(out)]) == 0
    z = np.load(out / "three_link_arm" / "stiff_pd.npz")
    import json

    meta = json.loads(str(z["metadata"]))
    assert meta["controller"]["gains"] == {"p": 5.0, "k0": 60.0, "k_lambda": 10.0}
    assert meta["law"] == "pd" and meta["task"]["name"] == "circle_sweep"


def test_law_name_takes_the_plant_files_gains():
    p, t, cs = plant_specs("three_link_arm", None, "all")
    assert [c.law for c in cs] == ["fuzzy", "pd", "sliding_mode", "rbf"]  # no regressor supplied
    assert all(c.gains.k0 == 40.0 for c in cs)
    p, t, cs = plant_specs("arm_circle", None, "pd")  # the paper's plant: Case 2's gains
    assert t == paper.EXAMPLE1_TASK and cs[0].gains == paper.case("case2").controller.gains


def test_copied_three_link_arm_with_new_lengths_and_circle_runs_from_the_cli(tmp_path):
    """The guide's promise: copy the folder, change a link length and the circle, run."""
    src = model_path("three_link_arm/three_link_arm.xml").parent
    dst = tmp_path / "my_arm"
    shutil.copytree(src, dst)
    xml = (dst / "three_link_arm.xml").read_text()
    for old, new in (('<inertial pos="0.6 0 0"', '<inertial pos="0.5 0 0"'),
                     ('fromto="0 0 0 0.6 0 0"', 'fromto="0 0 0 0.5 0 0"'),
                     ('<site name="end_effector" pos="0.6 0 0"', '<site name="end_effector" pos="0.5 0 0"'),
                     ('<site name="center" pos="0.4 0.4 0"', '<site name="center" pos="0.45 0.4 0"')):
        assert old in xml, old
        xml = xml.replace(old, new)
    (dst / "three_link_arm.xml").write_text(xml)
    toml = (dst / "three_link_arm.toml").read_text()
    assert "targets = [0.95]" in toml
    (dst / "three_link_arm.toml").write_text(toml.replace("targets = [0.95]", "targets = [0.9]"))
    out = tmp_path / "out"
    assert cli.main(["run", "--plant", str(dst / "three_link_arm.toml"), "--controller", "fuzzy",
                     "--duration", "1", "--no-plots", "--out", str(out)]) == 0
    rec = np.load(out / "three_link_arm" / "fuzzy.npz")
    # The projected keyframe and the run stay on the new circle (the equality is near rigid).
    assert np.abs(rec["violation"]).max() < 1e-6
    assert np.all(np.isfinite(rec["tau"]))
    l = np.linalg.norm(_end_effector(rec["q"], (1.0, 0.8, 0.5)) - [0.45, 0.4], axis=1)
    np.testing.assert_allclose(l, 0.9, atol=1e-6)


def _end_effector(q, l):
    a = np.cumsum(q, axis=1)
    return sum(li * np.stack([np.cos(a[:, i]), np.sin(a[:, i])], axis=1) for i, li in enumerate(l))


def test_scale_is_model_error_the_controller_does_not_know(tmp_path):
    """[plant.scale] link2.mass = 1.3 scales the MJCF mass; the Case 5 regressor still
    starts from the same measured geometry (it adapts the masses)."""
    path = _copy(tmp_path, "arm_circle", {"[plant.constraint]": "[plant.scale]\nlink2.mass = 1.3\n\n"
                                                                "[plant.constraint]"})
    spec = load_plant(path)
    assert spec.scale == (("link2.mass", 1.3),)
    plant = build_plant(spec)
    assert plant.model.body_mass[2] == pytest.approx(2.6, rel=1e-15)
    bad = _copy(tmp_path, "arm_circle", {"[plant.constraint]": "[plant.scale]\nlink9.mass = 1.3\n\n"
                                                               "[plant.constraint]"})
    with pytest.raises(SpecError, match="plant.scale.link9.mass: arm_circle.xml has no body named 'link9'"):
        build_plant(load_plant(bad))
