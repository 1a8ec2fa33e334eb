"""Video of the plants whose model is edited (``mjcf_edits``): panda_wipe (a holonomic plant held
on a plane declared in its spec) and mobile_manipulator (``kind = "mobile"``: a rolling base and
the tip's holonomic row). The plant spec is read back from a recording's JSON, the painter's
model is the one the run compiled, the arrows lie along the constraint's normal with a length
proportional to the recorded force, the mobile ghost follows the reference kinematics, and the
frames render through the API and the command line."""

import argparse
import copy
import dataclasses
import math

import mujoco
import numpy as np
import pytest

from afc_mj import render
from afc_mj.physics.mjcf import bundled_plants
from afc_mj.run.commands import plant_specs
from afc_mj.run.recording import Recording, spec_json
from afc_mj.run.runs import RunSpec, simulate
from afc_mj.specs.plant import plant_spec_from_json
from afc_mj.specs.toml import load_plant

W, H = 160, 120
R_WHEEL, B_HALF = 0.1, 0.2  # m, mobile_manipulator.xml's wheels (radius, half the track)


# --------------------------------------------------------------------------- specs from JSON


@pytest.mark.parametrize("name", sorted(bundled_plants()))
def test_plant_spec_round_trips_through_json(name):
    spec = load_plant(bundled_plants()[name])
    assert plant_spec_from_json(spec_json(spec)) == spec
    # the fields no bundled plant sets: model error and motors for servos
    other = dataclasses.replace(spec, scale=(("world.mass", 2.0),), actuation="torque")
    assert plant_spec_from_json(spec_json(other)) == other


# --------------------------------------------------------------------------- recordings


def _record(name: str, law: str, duration: float):
    p, t, (c,) = plant_specs(name, controller=law)
    return simulate(RunSpec(p, t, c, name, law), duration=duration)


@pytest.fixture(scope="module")
def recs():
    return {"panda_wipe": _record("panda_wipe", "pd", 0.1),
            "mobile_manipulator": _record("mobile_manipulator", "pd", 0.1)}


@pytest.fixture(scope="module")
def gl():
    try:
        return render.gl_backend()
    except render.RenderError as err:
        pytest.skip(f"no headless OpenGL here: {err}")


def _plant(rec):
    spec = plant_spec_from_json(rec.metadata["plant"])
    model = render.recording_model(rec)
    return spec, render.build_plant(render.drawn_spec(spec, model), model=model, check=False)


PLANTS = ["panda_wipe", "mobile_manipulator"]


def _elsewhere(rec):
    """``rec`` as if made on another machine: its plant's files do not exist here."""
    meta = copy.deepcopy(rec.metadata)
    meta["plant"]["mjcf"] = "elsewhere/model.xml"
    meta["plant"]["source"] = "elsewhere/plant.toml"
    return Recording(rec.arrays, meta)


@pytest.mark.parametrize("where", ["here", "elsewhere"])
@pytest.mark.parametrize("name", PLANTS)
def test_the_painters_model_is_the_one_the_run_compiled(recs, name, where):
    """At the recorded states the surface's row has the recorded residual (to the 2e-12 m
    precision of a 1e4 m tendon; the XML text alone puts the plane 3e-4 m off on the Panda),
    also where the plant's files do not exist, and the model's extent is the plant's, not
    the far site's 1e4 m."""
    rec = recs[name] if where == "here" else _elsewhere(recs[name])
    spec, plant = _plant(rec)
    m, d = plant.model, plant.data
    assert plant.equalities == ("afc_surface_0",)
    for k in (0, 40, 99):
        d.qpos[:] = rec["qpos"][k]
        mujoco.mj_fwdPosition(m, d)
        rows = np.flatnonzero(d.efc_type[:d.nefc] == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY))
        np.testing.assert_allclose(d.efc_pos[rows], rec["violation"][k], rtol=0, atol=1e-10)
    bare = mujoco.MjModel.from_xml_path(str(load_plant(bundled_plants()[name]).mjcf))
    assert m.stat.extent == pytest.approx(bare.stat.extent, rel=1e-12) and m.stat.extent < 2


def test_panda_ghost_lies_on_the_table(recs):
    """The holonomic ghost: the free joints at q_ref, joint4 solved onto the plane (the
    flange's height that of the plane's centre, to the 1e4 m sphere's 5e-7 m at 0.1 m)."""
    rec = recs["panda_wipe"]
    spec, plant = _plant(rec)
    centre = spec.holonomic.surface.centre
    for k in (0, 99):
        q = render.holonomic_pose(plant, rec["qpos"][k], rec["q_ref"][k])
        np.testing.assert_array_equal(q[plant.qadr[plant.free]], rec["q_ref"][k])
        plant.data.qpos[:] = q
        mujoco.mj_fwdPosition(plant.model, plant.data)
        p = plant.data.site("end_effector").xpos
        assert abs(p[2] - centre[2]) < 1e-6 and np.hypot(*(p[:2] - centre[:2])) < 0.1


def test_mobile_ghost_follows_the_reference_kinematics(recs):
    """Explicit Euler of the diff drive along the reference wheel rates (xd = r/2 (thl + thr)
    cos psi, psid = r / (2 b) (thr - thl)), the free coordinates at q_ref, the tip on the floor."""
    rec = recs["mobile_manipulator"]
    _, plant = _plant(rec)
    dt = float(rec.metadata["control_dt"])
    q_ref, qd_ref = rec["q_ref"], rec["qd_ref"]
    q = rec["qpos"][0].copy()
    q[plant.qadr[plant.free1]] = q_ref[0]
    x = y = psi = 0.0
    x0, y0, psi0 = (q[plant.model.joint(j).qposadr[0]] for j in ("x", "y", "psi"))
    for k in range(len(q_ref) - 1):
        thl, thr = qd_ref[k][:2]
        x += dt * R_WHEEL / 2 * (thl + thr) * math.cos(psi0 + psi)
        y += dt * R_WHEEL / 2 * (thl + thr) * math.sin(psi0 + psi)
        psi += dt * R_WHEEL / (2 * B_HALF) * (thr - thl)
        q = render.mobile_step(plant, q, q_ref[k + 1], qd_ref[k], dt)
    base = [q[plant.model.joint(j).qposadr[0]] for j in ("x", "y", "psi")]
    np.testing.assert_allclose(base, [x0 + x, y0 + y, psi0 + psi], atol=1e-12)
    assert abs(x) > 1e-5  # the base did move
    np.testing.assert_array_equal(q[plant.qadr[plant.free1]], q_ref[-1])
    plant.data.qpos[:] = q
    mujoco.mj_fwdPosition(plant.model, plant.data)
    assert abs(plant.data.site("tip").xpos[2]) < 1e-9  # the ghost's tip on the floor


# --------------------------------------------------------------------------- frames


@pytest.mark.parametrize("name", PLANTS)
def test_frames_render(gl, recs, name):
    frames = list(render.frames(recs[name], fps=30, width=W, height=H))
    assert len(frames) == 3  # t = 0, 1/30, 2/30 s of a 0.1 s run
    for f in frames:
        assert f.shape == (H, W, 3) and f.dtype == np.uint8
        assert f.std() > 10  # not a blank frame


def _arrows(painter) -> list:
    s = painter.renderer.scene
    return [s.geoms[i] for i in range(s.ngeom) if s.geoms[i].type == mujoco.mjtGeom.mjGEOM_ARROW]


def _axis(g) -> np.ndarray:
    return np.asarray(g.mat).reshape(3, 3)[:, 2]  # an arrow runs along its frame's z axis


@pytest.mark.parametrize("name", PLANTS)
def test_tip_arrow_lies_along_the_normal_with_the_recorded_force(gl, recs, name):
    """The arrow of the surface's row is vertical (the plane's normal, up: the floor or table
    pushes the site up with lambda > 0), touches the held site, and its length is
    ARROW_FRACTION of the extent per force_ref, proportional to the recorded force."""
    rec = recs[name]
    spec = plant_spec_from_json(rec.metadata["plant"])
    painter = render.Painter(spec, model=render.recording_model(rec), width=W, height=H,
                             force_ref=10.0)
    k = 60
    f = float(rec["lambda_newton"][k][0])
    assert f > 1.0
    forces = render._forces(rec)[0][k]
    site = spec.holonomic.surface.site
    try:
        lengths = []
        for scale in (0.5, 1.0):
            painter.render(rec["qpos"][k], forces=scale * forces)
            tip = _arrows(painter)[0]
            p = np.asarray(painter.data.site(site).xpos)
            start, axis = np.asarray(tip.pos), _axis(tip)
            length = float(tip.size[2]) * painter.reach  # what MuJoCo draws (arrow_reach)
            np.testing.assert_allclose(axis, [0, 0, 1], atol=1e-4)
            # the Panda's arrow ends at the flange (its wrist lies above); the base's starts at the tip
            touch = start + length * axis if name == "panda_wipe" else start
            np.testing.assert_allclose(touch, p, atol=1e-9)
            lengths.append(length)
        expect = render.ARROW_FRACTION[spec.kind] * painter.model.stat.extent * f / 10.0
        np.testing.assert_allclose(lengths, [0.5 * expect, expect], rtol=1e-6)
    finally:
        painter.close()


def test_wheel_arrows_show_the_recorded_friction(gl, recs):
    """A mobile plant's wheels get rolling arrows after the tip's: horizontal, along each
    pair's recorded friction force, and the base's path is drawn (a red line per frame step)."""
    rec = recs["mobile_manipulator"]
    spec = plant_spec_from_json(rec.metadata["plant"])
    painter = render.Painter(spec, model=render.recording_model(rec), width=W, height=H)
    forces, mags, labels, _ = render._forces(rec)
    k = 60
    try:
        for row in (k - 1, k):
            painter.render(rec["qpos"][row], forces=forces[row], labels=labels[row],
                           ghost_qpos=rec["qpos"][row])
        arrows = _arrows(painter)
        assert len(arrows) == 3  # the tip and two wheels
        friction = rec["contact_force"][k].reshape(2, 2)
        for g, fxy in zip(arrows[1:], friction, strict=True):
            np.testing.assert_allclose(_axis(g), np.append(fxy, 0) / np.hypot(*fxy), atol=1e-6)
        assert len(painter.paths["plant"]) == 2 and len(painter.paths["reference"]) == 2
        assert mags.shape == (len(rec["t"]), 3)
    finally:
        painter.close()


def test_command_line_renders_the_edited_plants(gl, recs, tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    parser = argparse.ArgumentParser(prog="afc-mj")
    render.add_render_parser(parser.add_subparsers(dest="command", required=True))
    for name in PLANTS:
        recs[name].save(tmp_path / f"{name}.npz")
        args = parser.parse_args(["render", str(tmp_path / f"{name}.npz"), "--fps", "20",
                                  "--width", str(W), "--height", str(H)])
        assert render.render_command(args) == 0, capsys.readouterr().err
        assert (tmp_path / f"{name}.mp4").stat().st_size > 0


def _pixel(painter, x: np.ndarray) -> np.ndarray:
    """(column, row) of world point ``x`` in the painter's last frame (its scene's camera)."""
    cam = painter.renderer.scene.camera[0]
    fwd, up = np.asarray(cam.forward, dtype=float), np.asarray(cam.up, dtype=float)
    right = np.cross(fwd, up)
    v = x - 0.5 * (np.asarray(cam.pos) + np.asarray(painter.renderer.scene.camera[1].pos))
    tan_v = float(cam.frustum_top) / float(cam.frustum_near)
    w, h = painter.renderer.width, painter.renderer.height
    z = float(fwd @ v)
    return np.array([w / 2 * (1 + (right @ v) / z / (tan_v * w / h)), h / 2 * (1 - (up @ v) / z / tan_v)])


def test_the_drawn_arrow_spans_its_length(gl, recs):
    """On the frame, the Panda's arrow runs from its tail (its length below the flange's
    point) up into the flange: the pixels it covers span from the tail's projection to the
    flange capsule's lowest point (its radius below the point, where the flange hides the
    tip) to 3 px (MuJoCo's renderer draws an arrow geom to half its size, which the painter
    makes up for: else the tail would lie half the length higher)."""
    rec = recs["panda_wipe"]
    spec = plant_spec_from_json(rec.metadata["plant"])
    painter = render.Painter(spec, model=render.recording_model(rec), width=320, height=240,
                             force_ref=5.0)
    k = 60
    try:
        plain = painter.render(rec["qpos"][k]).astype(int)
        drawn = painter.render(rec["qpos"][k], forces=rec["lambda_newton"][k], labels=[""])
        p = np.asarray(painter.data.site("end_effector").xpos)
        f = float(rec["lambda_newton"][k][0])
        length = min(painter.arrow_length * f / 5.0, 2 * painter.arrow_length)
        cap = float(painter.model.geom("link7_flange").size[0])  # m, the capsule's radius
        top, bottom = _pixel(painter, p - [0, 0, cap]), _pixel(painter, p - [0, 0, length])
    finally:
        painter.close()
    rows = np.flatnonzero((np.abs(drawn.astype(int) - plain).max(axis=2) > 30).any(axis=1))
    assert bottom[1] - top[1] > 40  # a long arrow on the frame
    assert abs(rows.min() - top[1]) < 3 and abs(rows.max() - bottom[1]) < 3
