"""Plant descriptions: loading, and the load-time checks with their exact messages.

A plant file with a mistake must fail when it is loaded or built, with a PlantError that
names the file, the element and the problem (docs/plants.md lists them), never later.
"""

import shutil
from pathlib import Path

import numpy as np
import pytest

from afc_mj import factory
from afc_mj.constrained import build_plant
from afc_mj.description import PlantError, load_description
from afc_mj.experiment import simulate_plant
from afc_mj.plant import model_path


def _copy(tmp_path: Path, stem: str, edit=None, xml_edit=None) -> Path:
    """Copy a bundled plant (MJCF + TOML) into tmp_path, applying text edits."""
    xml = model_path(f"{stem}.xml").read_text()
    toml = model_path(f"{stem}.toml").read_text()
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


def test_bundled_descriptions_load_and_build():
    for stem in ("arm_circle", "wheel"):
        desc = load_description(model_path(f"{stem}.toml"))
        plant = build_plant(desc)
        assert plant.n == len(desc.joints)


def test_default_fuzzy_sets_reproduce_example1(tmp_path):
    """Remark 6.1 defaults from q1_d = sin t give the paper's five q1 and three qd1 sets."""
    text = model_path("arm_circle.toml").read_text()
    text = text[:text.index("# Fig. 5(a), (b)")]
    path = tmp_path / "arm_circle.toml"
    path.write_text(text)
    shutil.copy(model_path("arm_circle.xml"), tmp_path)
    default = load_description(path).fuzzy_inputs()
    printed = load_description(model_path("arm_circle.toml")).fuzzy_inputs()
    for (jd, sd), (jp, sp) in zip(default[0] + default[1], printed[0] + printed[1], strict=True):
        assert jd == jp
        for md, mp in zip(sd.memberships, sp.memberships, strict=True):
            assert (md.shape, md.center, md.slope) == pytest.approx((mp.shape, mp.center, mp.slope))


BAD_FILES = [
    ("arm_circle", {'joints = ["q1", "q2"]': 'jionts = ["q1", "q2"]'}, None,
     r"plant: unknown field\(s\) \['jionts'\]"),
    ("arm_circle", {'joints = ["q1", "q2"]': 'joints = ["q1", "q9"]'}, None,
     "plant.free|plant.joints: arm_circle.xml has no joint named 'q9'"),
    ("arm_circle", {'actuators = ["tau1", "tau2"]': 'actuators = ["tau1", "motor2"]'}, None,
     "plant.actuators: arm_circle.xml has no actuator named 'motor2'"),
    ("arm_circle", {'actuators = ["tau1", "tau2"]': 'actuators = ["tau1"]'}, None,
     r"plant.actuators: Theorem 3.1 needs every joint actuated \(B = I\): 2 joints, 1 actuators"),
    ("arm_circle", {'free = ["q1"]': 'free = ["q3"]'}, None,
     r"plant.free: free coordinate 'q3' is not one of plant.joints \['q1', 'q2'\]"),
    ("arm_circle", {'free = ["q1"]': 'free = ["q2"]', "[fuzzy.position.q1]": "[fuzzy.position.q2]",
                    "[fuzzy.velocity.q1]": "[fuzzy.velocity.q2]"}, None,
     "plant.free: J2 .* is singular: the free coordinates do not determine the others"),
    ("arm_circle", {'free = ["q1"]': 'free = ["q1", "q2"]',
                    "amplitude = [1.0]": "amplitude = [1.0, 1.0]",
                    "omega = [1.0]": "omega = [1.0, 1.0]", "phase = [0.0]": "phase = [0.0, 0.0]",
                    "offset = [0.0]": "offset = [0.0, 0.0]"}, None,
     "plant.free: 2 coordinates with 1 constraint rows leave 1 free, but 2 are named"),
    ("arm_circle", {'equalities = ["circle"]': 'equalities = ["ring"]'}, None,
     "constraint.equalities: arm_circle.xml has no equality named 'ring'"),
    ("arm_circle", {"lambda_d = [10.0]": "lambda_d = [10.0, 1.0]"}, None,
     r"constraint.lambda_d: needs one value per equality \(1\), got 2"),
    ("arm_circle", {"amplitude = [1.0]": "amplitude = [1.0, 2.0]"}, None,
     r"reference.amplitude: needs one value per free coordinate \(1\), got 2"),
    ("arm_circle", {"high = [0.5, 0.25]": "high = [0.5]"}, None,
     r"disturbance.high: needs one value per joint \(2\), got 1"),
    ("arm_circle", {"k0 = 20.0": "k0 = -1.0"}, None, "gains: need p > 0, k0 >= 0"),
    ("arm_circle", {'units = "length_squared"': 'units = "furlongs"'}, None,
     "constraint.units: must be 'mujoco' or 'length_squared', got 'furlongs'"),
    ("arm_circle", {'mjcf = "arm_circle.xml"': 'mjcf = "missing.xml"'}, None,
     "plant.mjcf: file not found"),
    ("arm_circle", {"[reference]": "[reference\n"}, None, "not valid TOML"),
    ("arm_circle", None, {'<joint name="q2"/>': '<joint name="q2" type="twist"/>'},
     r"plant.mjcf: MuJoCo could not compile arm_circle.xml: [^\n]*twist[^\n]*$"),
    ("arm_circle", {"[fuzzy.velocity.q1]": "[fuzzy.velocity.q2]"}, None,
     r"fuzzy.velocity.q2: 'q2' is not a free coordinate \['q1'\]"),
    ("arm_circle", {'shape = "gaussian", center = 0.0, slope = 1.0':
                    'shape = "triangle", center = 0.0, slope = 1.0'}, None,
     r"fuzzy.velocity.q1.sets\[1\]: membership shape must be 'sigmoid' or 'gaussian'"),
    ("arm_circle", None, {'qpos="0 1.5707963267948966"': 'qpos="0 1.2"'},
     r"plant.keyframe: the initial state is off the constraint: \|residual\| = 0.236 > 1e-06 "
     r"\(fix the keyframe, or set constraint.project_initial = true"),
    ("arm_circle", None, {'<motor name="tau2" joint="q2"/>': '<motor name="tau2" joint="q1"/>'},
     "plant.actuators: the actuators do not span every coordinate"),
    ("wheel", {'pairs = [["wheel", "ground"]]': 'pairs = [["wheel", "floor"]]'}, None,
     "contacts.pairs: wheel.xml has no geom named 'floor'"),
    ("wheel", None, {'qpos="0 0 0.999999998812881 0 0"': 'qpos="0 0 1.5 0 0"'},
     "contacts.pairs: geoms 'wheel' and 'ground' are not in contact at t = 0.0000 s"),
    ("wheel", {'actuators = ["tau1", "tau2"]': 'actuators = ["tau1"]'}, None,
     r"plant.actuators: AN2 needs one actuator per free coordinate: 2 free, 1 actuators"),
    ("wheel", {"free = [\"theta\", \"phi\"]": "free = [\"x\", \"phi\"]"}, None,
     "plant.actuators: actuators act on \\['theta'\\], which are not free coordinates"),
]


@pytest.mark.parametrize(
    "stem, edit, xml_edit, message", BAD_FILES,
    ids=["unknown-field", "unknown-joint", "unknown-actuator", "underactuated", "free-not-joint",
         "singular-partition", "too-many-free", "unknown-equality", "lambda-d-size",
         "reference-size", "disturbance-size", "negative-gain", "bad-units", "missing-mjcf",
         "bad-toml", "bad-mjcf", "fuzzy-not-free", "bad-membership", "off-manifold", "dependent-actuators",
         "unknown-geom", "no-contact", "wheel-underactuated", "actuated-dependent"])
def test_mistakes_fail_at_load_time_naming_element_and_problem(tmp_path, stem, edit, xml_edit,
                                                                message):
    path = _copy(tmp_path, stem, edit, xml_edit)
    with pytest.raises(PlantError, match=message) as err:
        build_plant(load_description(path))
    assert str(err.value).startswith(str(path))  # the file is named first


def test_regressor_only_where_supplied(tmp_path):
    path = _copy(tmp_path, "wheel", {'regressor = "diagonal_inertia"': ""})
    desc = load_description(path)
    with pytest.raises(PlantError, match="plant.regressor: plant 'wheel' supplies no regressor"):
        factory.make_approximator(desc, "regressor")
    with pytest.raises(PlantError, match="unknown controller 'lqr'"):
        factory.make_approximator(desc, "lqr")


def test_projected_initial_state_lands_on_the_constraint(tmp_path):
    """project_initial solves q2 from q1: start the arm off the circle and let it be projected."""
    path = _copy(tmp_path, "arm_circle", {'geometry = "nominal"':
                                          'geometry = "nominal"\nproject_initial = true'},
                 {'qpos="0 1.5707963267948966"': 'qpos="0.3 1.2"'})
    plant = build_plant(load_description(path))
    plant.reset()
    # Newton on the tendon residual converges to rounding; q1 is kept.
    assert abs(plant.data.efc_pos[0]) < 1e-13
    np.testing.assert_allclose(plant.q, [0.3, np.pi / 2], atol=1e-12)


def test_targets_replace_polycoef(tmp_path):
    """constraint.targets sets the tendon length directly (here a circle of radius 1.5 m)."""
    path = _copy(tmp_path, "arm_circle", {'geometry = "nominal"':
                                          'geometry = "nominal"\ntargets = [1.5]\n'
                                          'project_initial = true'})
    plant = build_plant(load_description(path))
    plant.reset()
    # l^2 = 2 + 2 cos q2 = 1.5^2 on the projected state.
    assert plant.q[1] == pytest.approx(np.arccos((1.5**2 - 2) / 2), abs=1e-12)


def test_generic_run_on_a_user_copy(tmp_path):
    """A copied plant folder runs end to end without touching Python."""
    path = _copy(tmp_path, "arm_circle")
    rec = simulate_plant(load_description(path), "fuzzy", duration=0.05)
    assert rec["t"].shape == (50,) and np.all(np.isfinite(rec["lambda"]))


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
    from afc_mj import cli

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
