"""Study figures a reader can read (issue 18, section 4): units on the axes, a log axis over
values that barely change still has labelled ticks and its points inside the frame, a
symlog axis over values >= 0 has no negative tick, and the box plot's title counts the runs
that are in the table (not the study's nominal samples)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from afc_mj.study import summary  # noqa: E402
from afc_mj.study.cli_study import bundled_studies  # noqa: E402
from afc_mj.study.spec import load_study  # noqa: E402


@pytest.fixture(scope="module")
def k_lambda():
    return load_study(bundled_studies()["k_lambda"])  # arm_circle: two hinges q1, q2


def test_units_of_the_columns(k_lambda, tmp_path):
    units = summary.coordinate_units(k_lambda)
    assert units == {"q1": "rad", "q2": "rad"}  # models/arm_circle.xml: hinge joints
    assert summary.metric_unit("rms_err_q1_last", units) == "rad"
    assert summary.metric_unit("max_err_q2", units) == "rad"
    assert summary.metric_unit("failure_rate", units) == "1"
    # arm_circle's lambda is the paper's multiplier of phi = l^2 - r^2, not newtons
    assert summary.metric_unit("rms_force_err_last", units, k_lambda) == "lambda units"
    # the wheel's x and y are slide joints (m), theta and phi hinges (rad)
    wheel = tmp_path / "w.toml"
    wheel.write_text('[study]\nname = "w"\nplant = "wheel"\ncontrollers = ["pd"]\n')
    assert summary.coordinate_units(load_study(wheel)) == {"x": "m", "y": "m", "theta": "rad",
                                                           "phi": "rad"}


@pytest.mark.parametrize("values", [[0.2855, 0.2856, 0.28555], [0.3, 0.3, 0.3], [0.5, 1.2, 2.0]],
                         ids=["barely-changing", "constant", "within-a-decade"])
def test_a_log_axis_within_a_decade_has_labelled_ticks_and_room(values):
    fig, ax = plt.subplots()
    ax.plot([1, 2, 3], values, "o-")
    ax.set_yscale("log")
    summary._readable_log_axis(ax, "log")
    fig.canvas.draw()
    lo, hi = ax.get_ylim()
    assert lo < min(values) and max(values) < hi  # no point on the frame
    labels = [t.get_text() for t in ax.get_yticklabels() if lo <= t.get_position()[1] <= hi]
    assert labels and all(labels)
    assert len(set(labels)) == len(labels)  # ticks read apart
    plt.close(fig)


def test_a_symlog_axis_over_nonnegative_values_has_no_negative_tick():
    fig, ax = plt.subplots()
    x = np.array([0.0, 0.5, 1, 2, 5, 10, 20, 40, 80, 160])
    ax.plot(x, np.ones_like(x))
    ax.set_xscale("symlog", linthresh=1.0)
    summary._nonnegative_symlog_x(ax, x)
    fig.canvas.draw()
    lo, hi = ax.get_xlim()
    assert -1 < lo < 0 and hi > 160
    assert all(t >= 0 for t in ax.get_xticks() if lo <= t <= hi)
    plt.close(fig)


def test_box_plot_title_counts_the_runs_in_the_table(tmp_path):
    path = tmp_path / "mc.toml"
    path.write_text('[study]\nname = "mc"\nplant = "wheel"\ncontrollers = ["pd"]\nsamples = 350\n'
                    '[[draw]]\npaths = ["controller.gains.p"]\nuniform = [1.0, 2.0]\n')
    study = load_study(path)
    rows = [{"group": "pd", "controller": "pd", "status": "complete", "rms_err_theta_last": str(v)}
            for v in (0.1, 0.2, 0.3)]  # 3 of the 350 runs are in the table (a --limit)
    titles = []

    def save(fig, p):
        titles.append(fig._suptitle.get_text())
        plt.close(fig)
        return p

    gs = summary.groups(study, rows)
    with plt.rc_context():
        summary._boxes(study, gs, ["rms_err_theta_last"], tmp_path, ["pd"], plt, save)
    assert titles == ["mc: 3 run(s) per controller (whiskers 5-95 %)"]


def test_figures_in_print_formats(tmp_path):
    """``--format png,pdf,svg``: each figure in the three formats (by their magic bytes), the
    PNG at the print resolution (300 dpi: pHYs of 11811 px/m)."""
    import struct

    from afc_mj import cli

    study = tmp_path / "s.toml"
    study.write_text('[study]\nname = "s"\nplant = "wheel"\ncontrollers = ["pd"]\nduration = 0.05\n'
                     'engine = "reference"\n[grid]\ncontroller.gains.p = [1.0, 2.0]\n')
    out = tmp_path / "out"
    assert cli.main(["study", str(study), "--out", str(out), "--workers", "1", "--no-progress",
                     "--format", "png,pdf,svg"]) == 0
    pngs = sorted((out / "figures").glob("*.png"))
    assert pngs
    for png in pngs:
        data = png.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        i = data.index(b"pHYs")
        ppm_x, ppm_y, unit = struct.unpack(">IIB", data[i + 4:i + 13])
        assert unit == 1 and abs(ppm_x - 300 / 0.0254) < 2 and ppm_x == ppm_y
        assert png.with_suffix(".pdf").read_bytes()[:5] == b"%PDF-"
        assert b"<svg" in png.with_suffix(".svg").read_bytes()[:2000]


# ----------------------------------------------------------------------------- video


def test_the_moving_surface_is_drawn_where_it_is(tmp_path):
    """Example 1's perturbed run (dphi = 0.2 sin 3t m^2 on phi = l^2 - r^2, r = sqrt(2) m, the
    circle about the base at the origin in the z = 0 plane): the frame at t = 0.5 s draws a
    circle of radius sqrt(2 + 0.2 sin 1.5) = 1.4831 m (tolerance 1e-6 m: the segments'
    vertices lie on it exactly, up to rounding)."""
    import math

    from afc_mj import cli, render
    from afc_mj.run.recording import Recording

    out = tmp_path / "out"
    assert cli.main(["run", "example1", "--out", str(out), "--duration", "0.55", "--no-plots",
                     "--jobs", "1"]) == 0
    rec = Recording.load(out / "example1" / "case2_perturbed.npz")
    spec = render.plant_spec_from_json(rec.metadata["plant"])
    try:
        painter = render.Painter(spec, model=render.recording_model(rec), width=320, height=240)
    except render.RenderError as err:
        pytest.skip(str(err))
    k = int(np.argmin(np.abs(rec["t"] - 0.5)))
    (centre, normal, radius), = render.surface_radii(painter, rec, np.array([k]))
    t = float(rec["t"][k])
    assert abs(radius - math.sqrt(2 + 0.2 * math.sin(3 * t))) < 1e-6
    assert np.allclose(centre, 0.0, atol=1e-12) and np.allclose(np.abs(normal), [0, 0, 1])
    fixed = Recording.load(out / "example1" / "case2.npz")  # a fixed surface: nothing drawn
    assert render.surface_radii(painter, fixed, np.array([k])) is None

    def magenta(img):
        r, g, b = (img[..., i].astype(int) for i in range(3))
        return int(np.sum((r > 150) & (b > 150) & (g < 120)))

    plain = painter.render(rec["qpos"][k])
    drawn = painter.render(rec["qpos"][k], surface=(centre, normal, radius))
    painter.close()
    assert magenta(drawn) > magenta(plain) + 100  # the circle, a few hundred pixels long


def test_contact_arrows_start_beside_the_wheels(tmp_path):
    """The diff-drive robot's contact arrows start past each tyre's side (tyres: cylinders
    0.015 m half-wide on the wheel bodies, models/diff_drive/diff_drive.xml), outward from
    the robot, so the chassis does not hide them."""
    from afc_mj import cli, render
    from afc_mj.run.recording import Recording

    out = tmp_path / "out"
    assert cli.main(["run", "--plant", "diff_drive", "--controller", "pd", "--out", str(out),
                     "--duration", "0.05", "--no-plots", "--jobs", "1"]) == 0
    rec = Recording.load(out / "diff_drive" / "pd.npz")
    spec = render.plant_spec_from_json(rec.metadata["plant"])
    try:
        painter = render.Painter(spec, model=render.recording_model(rec), width=64, height=48)
    except render.RenderError as err:
        pytest.skip(str(err))
    painter.render(rec["qpos"][-1])  # poses the model (and the camera)
    m, d = painter.model, painter.data
    arrows = painter._arrows(np.array([1.0, 0.0, 1.0, 0.0]))
    assert len(arrows) == 2
    chassis = d.subtree_com[m.body_rootid[m.geom_bodyid[painter.plant.pairs[0][0]]]]
    for (start, _), (wheel, _) in zip(arrows, painter.plant.pairs, strict=True):
        centre = d.xpos[m.geom_bodyid[wheel]]
        axle = d.xaxis[m.body_jntadr[m.geom_bodyid[wheel]]]
        beyond = abs(float(np.dot(start - centre, axle)))
        assert beyond > 0.015  # past the tyre's side
        assert np.dot(start - chassis, axle) * np.dot(centre - chassis, axle) > 0  # outward
    painter.close()


def test_a_model_without_camera_or_light_is_framed_and_lit(tmp_path):
    """A user's MJCF with no camera and no light, its arm 8.5 m from the origin: the frame
    shows the arm (its rods cover > 0.5 % of the pixels by MuJoCo's segmentation; MuJoCo's
    own free camera, aimed at the centre of the whole model, shows it on ~0.06 %)."""
    from dataclasses import replace
    from pathlib import Path

    from afc_mj import render
    from afc_mj.run.commands import plant_specs

    root = Path(__file__).resolve().parents[1]
    xml = (root / "models" / "arm_circle.xml").read_text()
    assert xml.count('<body name="link1" pos="0 0 0">') == 1
    lines = [ln for ln in xml.splitlines() if "<camera" not in ln and "<light" not in ln]
    text = "\n".join(lines).replace('<body name="link1" pos="0 0 0">', '<body name="link1" pos="6 6 0">')
    (tmp_path / "a.xml").write_text(text)
    plant, _, _ = plant_specs("arm_circle")
    try:
        painter = render.Painter(replace(plant, mjcf=tmp_path / "a.xml"), width=160, height=120)
    except render.RenderError as err:
        pytest.skip(str(err))
    m = painter.model
    assert m.ncam == 0 and m.nlight == 0 and m.vis.headlight.active
    frame = painter.render(np.array([0.0, 1.5707963]))
    r = painter.renderer
    r.enable_segmentation_rendering()
    r.update_scene(painter.data, camera=painter.camera, scene_option=painter.option)
    seg = r.render()[..., 0]
    r.disable_segmentation_rendering()
    arm = [g for g in range(m.ngeom) if m.geom_bodyid[g] in (m.body("link1").id, m.body("link2").id)]
    painter.close()
    assert np.isin(seg, arm).mean() > 0.005
    assert frame.max() > 100  # lit: the rods are not black
