"""Replay a recording as a video, headless: the plant, its constraint force and its reference.

    afc-mj render RECORDING.npz [--out run.mp4] [--fps 30] [--camera NAME]
                  [--width 640 --height 480] [--shadows]

Every recording holds the full ``qpos`` of every row and, in its metadata, the plant spec
and the MJCF text it ran, the edited model's for a plant whose model is its MJCF plus edits
(a surface constraint, a Menagerie robot, servos made motors: :func:`recording_model`), so a
recording renders on its own, wherever it was made. Every bundled plant renders. A frame
shows, at the rows nearest to ``t = i / fps``:

* the plant, seen from the model's first named camera (``--camera`` for another; when the
  model has none, a free camera that follows the plant's bodies, and a brighter headlight
  when it has no light). The bundled models have one: ``plane`` for the arms (the
  circle drawn), ``track`` (following the centre of mass) for the rolling and mobile
  plants; panda_wipe has none;
* the constraint force as red arrows, labelled with their magnitude in N: for a holonomic
  plant the force of each tendon equality along the tendon at its last point (the end
  effector; ``lambda_newton``, +f pushes the end effector away along the tendon, as
  ``J^T f``), for a rolling plant the tangential contact force ``lambda = (f_x, f_y)`` of
  each pair at its contact point, for a mobile plant both (its holonomic rows, then its
  wheels' friction, ``contact_force``). A surface's rows (``[plant.constraint.surface]``)
  are tendons from added world sites, so their arrow lies along the surface's normal at
  the held site (a plane's: up, the table or floor pushing the site with lambda > 0); it
  ends at the site instead of starting there when the robot's other bodies lie on that
  side (the Panda's wrist above its flange). Joint, connect and weld equalities get no
  arrow (their force is not a point force along a known line). A caption at the bottom left gives the
  case, the time, the values in the plant's units (e.g. the paper's lambda of
  ``phi = l^2 - r^2`` in Example 1, and the same force in N) and the arrows' common scale:
  ``ARROW_FRACTION`` of the model's extent stands for the median of the run's force
  magnitudes (longer arrows are clipped at twice that; their labels keep the value);
* the reference as a translucent cyan ghost, a little fatter than the plant and a little
  behind it (a halo while the plant tracks, a separate figure where it does not): the plant
  posed with its free coordinates at ``q_ref``. For a holonomic plant the dependent
  coordinates are solved onto the model's (nominal) constraint, so on a perturbed surface
  the ghost stays on the drawn circle while the plant follows the moving one; for a rolling
  plant they are integrated along the reference (``qd = R(q) zd_ref``, explicit Euler at
  the control period from the initial state), and the paths travelled by the plant (red)
  and the ghost (cyan) are drawn on the ground; for a mobile plant every coordinate moves
  by ``qd = L(q) zd_ref`` (the rolling and the holonomic rows at once, :func:`mobile_step`),
  the arm's dependent coordinates then solved back onto its surface, and both paths drawn;
* on a perturbed surface (``task.surface``), the moving circle where it is at the frame's
  time, in magenta (the model's own circle stays at the nominal radius): for a holonomic plant
  whose constraint is a tendon from a fixed point (:func:`surface_radii`).

Rendering is headless: :func:`gl_backend` picks EGL, else OSMesa (``MUJOCO_GL`` when set),
probing each in a subprocess first, so a broken driver gives a one-line error instead of a
crash. Frames are deterministic (the same recording and options give the same bytes).
The ``.mp4`` (H.264, yuv420p) needs the ``[video]`` extra: ``imageio`` and
``imageio-ffmpeg`` (which ships its own ffmpeg).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import mujoco
import numpy as np

from .cli_args import out_path, positive_float
from .files import TEMP_INFIX, quiet_mujoco
from .physics.build import build_plant
from .physics.geometry import GeometryError, efc_jacobian
from .physics.menagerie import is_menagerie
from .physics.mjcf import plant_mjspec
from .physics.surface import PREFIX as SURFACE_PREFIX
from .physics.surface import add_surface
from .physics.surface import rows as surface_rows
from .run.recording import Recording
from .specs.errors import SpecError
from .specs.plant import MobileConstraint, PlantSpec, plant_spec_from_json

# Arrow length of the reference force, as a fraction of model.stat.extent: arms (the arrow
# sits on the circle, inside the view), rolling plants (seen from farther away) and mobile
# plants (the tip's arrow beside an arm a third of the extent long).
ARROW_FRACTION = {"holonomic": 0.2, "nonholonomic": 0.5, "mobile": 0.3}
# translucent cyan: apart from every bundled plant's colours (the diff-drive robot is blue)
GHOST_RGBA = (0.05, 0.9, 0.8, 0.5)
GHOST_RADIUS = 2.5  # ghost capsules (rods) are this much thicker than the plant's,
GHOST_MARGIN = 0.02  # by at most this fraction of the extent (the Panda's links are 0.06 m thick)
GHOST_SCALE = 1.06  # and its other geoms this much larger, so a tracking plant shows a halo
ARROW_RGBA = (0.9, 0.1, 0.1, 1.0)
SURFACE_RGBA = (0.95, 0.35, 0.95, 1.0)  # magenta: the moving surface at the frame's time
SURFACE_POINTS = 96  # segments of the drawn moving circle
PATH_RGBA = {"plant": (0.9, 0.2, 0.2, 1.0), "reference": (0.05, 0.8, 0.7, 1.0)}
CAPTION_LINE_PX = 16  # caption line spacing, pixels (MuJoCo's font at scale 100)
MAX_PATH_POINTS = 400  # points per drawn path (older points are thinned)
_BACKENDS = ("egl", "osmesa")
_PROBE = ("import mujoco; r = mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8); "
          "r.update_scene(mujoco.MjData(r.model)); r.render()")


class RenderError(RuntimeError):
    """Rendering is impossible here or the request is invalid (one-line message)."""


# --------------------------------------------------------------------------- GL backend


def _probe(backend: str) -> str | None:
    """None if a MuJoCo renderer works with ``MUJOCO_GL=backend`` in a fresh process, else why."""
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["MUJOCO_GL"] = backend
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                              text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as err:
        return str(err)
    if done.returncode == 0:
        return None
    lines = [ln for ln in done.stderr.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit status {done.returncode}"


@functools.cache
def gl_backend() -> str:
    """The headless OpenGL backend for ``mujoco.Renderer``, chosen once per process.

    ``MUJOCO_GL`` if set, else ``egl``, else ``osmesa``: the first whose probe renders. It is
    installed in this process even when ``mujoco`` was imported before (MuJoCo reads
    ``MUJOCO_GL`` at import) and exported to child processes. Raises :class:`RenderError`.
    """
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    errors = []
    for backend in (requested,) if requested else _BACKENDS:
        why = _probe(backend)
        if why is None:
            _install(backend)
            return backend
        errors.append(f"MUJOCO_GL={backend}: {' '.join(why.split())}")
    raise RenderError("no headless OpenGL for MuJoCo (" + "; ".join(errors) + "); install EGL "
                      "(libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL")


def _install(backend: str) -> None:
    from mujoco.rendering.classic import gl_context

    if backend in _BACKENDS:
        try:
            context = importlib.import_module(f"mujoco.{backend}").GLContext
        except ImportError as err:
            raise RenderError(f"MUJOCO_GL={backend}: {' '.join(str(err).split())}") from None
        gl_context.GLContext = context  # MuJoCo chose its backend at import time
    os.environ["MUJOCO_GL"] = backend


@functools.cache
def arrow_reach() -> float:
    """How far MuJoCo's renderer draws an arrow geom along its axis, per unit of ``size[2]``
    (the length :func:`mujoco.mjv_connector` sets): measured once per process by drawing one
    under an orthographic camera, then snapped to 1/2 or 1 within 5 %. MuJoCo 4.1's renderer
    draws it to half (its head ends at ``size[2] / 2``), so the painter divides the length
    it wants by this to draw it (the caption's "arrow L m = F N" holds on the frame)."""
    px_per_m, length = 100, 3.0
    xml = (f'<mujoco><visual><global offwidth="{4 * px_per_m}" offheight="{2 * px_per_m}"/>'
           '</visual><worldbody><camera name="top" pos="0 0 10" projection="orthographic" '
           'fovy="2"/></worldbody></mujoco>')
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with mujoco.Renderer(m, 2 * px_per_m, 4 * px_per_m) as r:
        r.update_scene(d, camera="top")
        g = _add_geom(r.scene, int(mujoco.mjtGeom.mjGEOM_ARROW), (1, 1, 1, 1))
        mujoco.mjv_connector(g, int(mujoco.mjtGeom.mjGEOM_ARROW), 0.1, np.array([-length / 2, 0, 0]),
                             np.array([length / 2, 0, 0]))
        cols = np.flatnonzero((r.render().max(axis=2) > 10).any(axis=0))
    if cols.size == 0:
        return 1.0
    reach = (cols.max() + 1 - cols.min()) / px_per_m / length
    return next((k for k in (0.5, 1.0) if abs(reach - k) < 0.05 * k), float(reach))


# --------------------------------------------------------------------------- specs and models


def recording_model(rec: Recording) -> mujoco.MjModel:
    """The model a recording ran.

    A plant whose model is its MJCF file as written: the file's text the recording holds
    (``metadata["sources"]["mjcf"]``), else the file. An edited plant (``metadata["mjcf_edits"]``:
    a surface constraint, a Menagerie robot, servos made motors,
    :func:`afc_mj.physics.mjcf.compile_plant`): the edited model's XML the recording holds
    (``mjcf_edits["mjcf"]``), so it renders without the plant's file; when that text does not
    compile alone (a Menagerie robot's meshes, named relative to its folder), the same edits
    made again from the spec (its file, or the local Menagerie cache). A surface's model is
    then completed by :func:`surface_model`."""
    spec = plant_spec_from_json(rec.metadata["plant"])
    edited = (rec.metadata.get("mjcf_edits") or {}).get("mjcf")
    if edited:
        return _edited_model(spec, edited)
    text = (rec.metadata.get("sources") or {}).get("mjcf")
    path = Path(rec.metadata["plant"]["mjcf"])
    if text:
        try:
            return mujoco.MjModel.from_xml_string(text)
        except ValueError:
            pass  # e.g. an MJCF with file assets: compile it from its folder
    if not path.is_file():
        raise RenderError(f"the recording holds no usable MJCF text and {path} does not exist")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:
        raise RenderError(f"MuJoCo could not compile {path.name}: {' '.join(str(err).split())}") from None


def _edited_model(spec: PlantSpec, text: str | None) -> mujoco.MjModel:
    """The edited model of ``spec`` from ``text`` (its XML), else from the spec itself."""
    s = None
    if text:
        try:
            s = mujoco.MjSpec.from_string(text)
            s.compile()
        except ValueError:
            s = None
    if s is None:
        try:
            s, _ = plant_mjspec(spec)
            if spec.holonomic is not None and spec.holonomic.surface is not None:
                _, s = add_surface(spec, s)
        except (SpecError, OSError, ValueError) as err:
            raise RenderError(f"the recording's edited model does not compile alone and its plant "
                              f"cannot be remade here: {' '.join(str(err).split())}") from None
    if spec.holonomic is not None and spec.holonomic.surface is not None:
        return surface_model(spec, s)
    try:
        return s.compile()
    except ValueError as err:
        raise RenderError(f"MuJoCo could not compile the recording's model: "
                          f"{' '.join(str(err).split())}") from None


def _added(spec: PlantSpec, s: mujoco.MjSpec) -> list:
    """The surface rows of ``spec`` that ``s`` holds (a circle whose site cannot leave its
    plane has one of its two, :func:`afc_mj.physics.surface.add_surface`)."""
    found = surface_rows(spec.holonomic.surface, spec.source)
    return [row for k, row in enumerate(found) if s.site(f"{SURFACE_PREFIX}{k}") is not None]


def surface_model(spec: PlantSpec, s: mujoco.MjSpec) -> mujoco.MjModel:
    """The compiled model of ``s``, ``spec``'s MJCF with its surface added, as the painter needs it.

    * The added world sites are put where :func:`afc_mj.physics.surface.rows` puts them: the
      XML text holds MuJoCo's 6 significant digits, 0.3 mm on the 1e4 m sphere that stands
      for a plane (panda_wipe), while the spec gives them in full; the model is then the one
      the run compiled (``tests/test_render_plants.py``: the constraint's residual at the
      recorded states is the recorded violation).
    * ``model.stat`` (the arrows', the ghost's and the free camera's scale) is the model's
      without those sites: a plane's lies 1e4 m away and would make the extent 1e4 m. It is
      that of a copy with the sites moved onto the held site at ``qpos0`` (inside the plant's
      bounding box), which is MuJoCo's statistic of the unedited MJCF.
    """
    added = _added(spec, s)
    for k, row in enumerate(added):
        s.site(f"{SURFACE_PREFIX}{k}").pos = list(row.centre)
    try:
        model = s.compile()
        d = mujoco.MjData(model)
        mujoco.mj_kinematics(model, d)
        held = d.site(spec.holonomic.surface.site).xpos.copy()
        bare = s.copy()
        for k in range(len(added)):
            bare.site(f"{SURFACE_PREFIX}{k}").pos = list(held)
        stat = bare.compile().stat
    except (ValueError, KeyError) as err:
        raise RenderError(f"MuJoCo could not compile the recording's model: "
                          f"{' '.join(str(err).split())}") from None
    model.stat.extent, model.stat.meansize = stat.extent, stat.meansize
    model.stat.center[:] = stat.center
    return model


def drawn_spec(spec: PlantSpec, model: mujoco.MjModel) -> PlantSpec:
    """The spec the painter builds its plant with on ``model``, the plant's edited model
    (:func:`recording_model`): ``spec`` itself for a plant whose model is its MJCF as written.

    For an edited plant, ``spec`` as that model sees it, so that the plant is built from
    the model alone (the plants remake their edits from the spec's file otherwise, which a
    recording made elsewhere does not have): a surface becomes the equalities it added
    (``afc_surface_<k>``), their targets (:func:`afc_mj.physics.surface.rows`) written into
    ``model.eq_data`` as the plants write them (length minus ``tendon_length0``, MuJoCo's
    offset); ``actuation = "mjcf"`` (the model's servos are motors already), and a
    Menagerie robot's ``mjcf`` names the recording's model."""
    h = spec.holonomic
    edits: dict = {}
    if h is not None and h.surface is not None:
        names = []
        for k, row in enumerate(surface_rows(h.surface, spec.source)):
            e = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"{SURFACE_PREFIX}{k}")
            if e < 0:
                break
            model.eq_data[e, 0] = row.target - float(model.tendon_length0[int(model.eq_obj1id[e])])
            names.append(f"{SURFACE_PREFIX}{k}")
        h = dataclasses.replace(h, surface=None, equalities=tuple(names))
        c = spec.constraint
        edits["constraint"] = (dataclasses.replace(c, holonomic=h)
                               if isinstance(c, MobileConstraint) else h)
    if spec.actuation != "mjcf":
        edits["actuation"] = "mjcf"
    if is_menagerie(str(spec.mjcf)):
        edits["mjcf"] = Path(f"<{spec.name}: the recording's model>")
    return dataclasses.replace(spec, **edits) if edits else spec


# --------------------------------------------------------------------------- reference ghost


def _dependent(plant) -> np.ndarray:
    return np.setdiff1d(np.arange(plant.n), plant.free)


def holonomic_pose(plant, qpos: np.ndarray, q_ref: np.ndarray, *, iterations: int = 30) -> np.ndarray:
    """``qpos`` with the free coordinates at ``q_ref`` and the dependent ones solved onto the
    model's equality constraints (Newton from ``qpos``; uses ``plant.data`` as scratch)."""
    m, d = plant.model, plant.data
    dep = _dependent(plant)
    d.qpos[:] = qpos
    d.qpos[plant.qadr[plant.free]] = q_ref
    eq = np.asarray(plant.eq_ids)
    for _ in range(iterations):
        mujoco.mj_fwdPosition(m, d)
        rows = np.flatnonzero((d.efc_type[:d.nefc] == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY))
                              & np.isin(d.efc_id[:d.nefc], eq))
        r = d.efc_pos[rows]
        if rows.size == 0 or np.abs(r).max() < 1e-12:
            break
        J = efc_jacobian(m, d, rows)[:, plant.vadr]
        step, *_ = np.linalg.lstsq(J[:, dep], r, rcond=None)
        d.qpos[plant.qadr[dep]] -= step
    return d.qpos.copy()


def rolling_step(plant, qpos: np.ndarray, q_ref: np.ndarray, zd_ref: np.ndarray, dt: float) -> np.ndarray:
    """One explicit Euler step of the reference ghost of a rolling plant: the dependent
    coordinates move by ``dt R(q) zd_ref``, the free ones are set to ``q_ref`` (the value at
    the end of the step). Uses ``plant.data`` as scratch; a lost contact holds the ghost."""
    d = plant.data
    out = qpos.copy()
    d.qpos[:] = qpos
    try:
        qd = plant.R() @ zd_ref
    except SpecError:
        qd = np.zeros(plant.n)
    dep = _dependent(plant)
    out[plant.qadr[dep]] += dt * qd[dep]
    out[plant.qadr[plant.free]] = q_ref
    return out


def mobile_step(plant, qpos: np.ndarray, q_ref: np.ndarray, zd_ref: np.ndarray, dt: float) -> np.ndarray:
    """One explicit Euler step of the reference ghost of a mobile plant: every coordinate
    moves by ``dt L(q) zd_ref`` (``qd = R L_zeta zetad1``, on the rolling and the holonomic
    rows at once, :meth:`afc_mj.physics.mobile.MobilePlant.current_geometry`), the free ones
    (``zeta1``) are set to ``q_ref`` (the value at the end of the step), and the dependent
    actuated ones (the arm's) are solved back onto the holonomic rows, so that the ghost's
    tip stays on its surface instead of drifting with the Euler steps. Uses ``plant.data`` as
    scratch; a lost contact or a singular partition holds the base (the arm still follows)."""
    d = plant.data
    out = qpos.copy()
    d.qpos[:] = qpos
    try:
        qd = plant.current_geometry()["L"] @ zd_ref
    except (SpecError, GeometryError):
        qd = np.zeros(plant.n)
    out[plant.qadr] += dt * qd
    out[plant.qadr[plant.free1]] = q_ref
    return _project_arm(plant, out)


def _project_arm(plant, qpos: np.ndarray) -> np.ndarray:
    """``qpos`` with a mobile plant's dependent actuated coordinates solved onto its
    holonomic rows (the plant's own Newton projection; unchanged where it fails)."""
    plant.data.qpos[:] = qpos
    try:
        plant.project("<reference ghost>", "q_ref")
    except SpecError:
        return qpos.copy()
    return plant.data.qpos.copy()


# --------------------------------------------------------------------------- drawing


def _add_geom(scene: mujoco.MjvScene, kind: int, rgba: Sequence[float]):
    if scene.ngeom >= scene.maxgeom:
        return None
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                        np.asarray(rgba, dtype=np.float32))
    scene.ngeom += 1
    return g


def _label(scene: mujoco.MjvScene, pos: np.ndarray, text: str) -> None:
    g = _add_geom(scene, int(mujoco.mjtGeom.mjGEOM_LABEL), (1, 1, 1, 1))
    if g is not None:
        g.pos[:] = pos
        g.label = text[:99]


def _is_under(m: mujoco.MjModel, body: int, ancestor: int) -> bool:
    """True when ``body`` is ``ancestor`` or one of its descendants."""
    while body > 0:
        if body == ancestor:
            return True
        body = int(m.body_parentid[body])
    return False


class Painter:
    """Frames of one plant: the state, the constraint-force arrows, the reference ghost.

    Parameters
    ----------
    spec:
        The plant spec; the painter builds its own plant on ``model`` (default: compile
        ``spec.mjcf``, with its edits), so it never touches a simulation's ``MjData``. For
        an edited plant ``model`` is the edited one (:func:`recording_model`), and the plant
        is built with :func:`drawn_spec`, from the model alone.
    width, height:
        Frame size in pixels (even, for H.264).
    camera:
        A camera name of the model; default its first camera, or the free camera.
    force_ref:
        The force (N) drawn as an arrow of ``ARROW_FRACTION * model.stat.extent``; None: the
        first non-zero force drawn.
    shadows:
        Draw shadows (several times slower; off by default).
    """

    def __init__(self, spec: PlantSpec, *, model: mujoco.MjModel | None = None, width: int = 640,
                 height: int = 480, camera: str | None = None, force_ref: float | None = None,
                 shadows: bool = False):
        if width < 2 or height < 2 or width % 2 or height % 2:
            raise RenderError(f"frame size must be even and at least 2 x 2 pixels, got {width} x {height}")
        quiet_mujoco()
        if model is None and spec.holonomic is not None and spec.holonomic.surface is not None:
            model = _edited_model(spec, None)  # its stat without the far sites (surface_model)
        self.plant = build_plant(spec if model is None else drawn_spec(spec, model), model=model,
                                 check=False)
        m = self.model = self.plant.model
        self.kind = spec.kind
        self.surface = None if spec.holonomic is None else spec.holonomic.surface
        for t in range(m.ntendon):  # a surface's tendons run to sites up to 1e4 m away
            if m.tendon(t).name.startswith(SURFACE_PREFIX):
                m.tendon_group[t] = 5  # hidden, as their sites (MjvOption shows groups 0-2)
        self.camera = self._camera(camera)
        if m.nlight == 0:  # no light of its own: a brighter headlight, else a near-black video
            m.vis.headlight.active = 1
            m.vis.headlight.diffuse[:] = np.maximum(m.vis.headlight.diffuse, 0.7)
            m.vis.headlight.ambient[:] = np.maximum(m.vis.headlight.ambient, 0.3)
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
        gl_backend()
        self.reach = arrow_reach()
        font = mujoco.mjtFontScale.mjFONTSCALE_100 if height <= 720 else mujoco.mjtFontScale.mjFONTSCALE_150
        try:
            self.renderer = mujoco.Renderer(m, height, width, font_scale=font)
        except Exception as err:  # the GL context or framebuffer could not be made
            raise RenderError(f"cannot create a MuJoCo renderer: {' '.join(str(err).split())}") from None
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self.option = mujoco.MjvOption()
        self.perturb = mujoco.MjvPerturb()
        self.data = mujoco.MjData(m)
        self.ghost = mujoco.MjData(m)
        self.arrow_length = ARROW_FRACTION[spec.kind] * float(m.stat.extent)
        self.force_ref = force_ref
        self.paths: dict[str, list[np.ndarray]] = {"plant": [], "reference": []}
        self._tendons = self._force_tendons()

    def _camera(self, name: str | None) -> int | mujoco.MjvCamera:
        m = self.model
        if name is None:
            if m.ncam:
                return 0
            # no camera in the model: a free camera that follows the plant's own bodies
            # (MuJoCo's looks at the centre of everything, a far ground plane included)
            cam = mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(m, cam)
            cam.elevation, cam.azimuth = -35.0, 90.0
            self._follow = True
            return cam
        cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cam < 0:
            names = [m.camera(i).name for i in range(m.ncam)]
            raise RenderError(f"--camera: the model has no camera named {name!r} (it has: "
                              f"{', '.join(names) or 'none; omit --camera for the free camera'})")
        return cam

    def _frame_plant(self) -> None:
        """Aim the free camera at the plant's bodies (their mean position; the distance, set
        at the first frame, shows every body and its geoms with a margin)."""
        m, d, cam = self.model, self.data, self.camera
        if getattr(self, "_bodies", None) is None:  # the joints' bodies and everything below
            tops = {int(m.jnt_bodyid[j]) for j in self.plant.joint_ids}
            self._bodies = [b for b in range(1, m.nbody) if any(_is_under(m, b, t) for t in tops)]
        bodies = self._bodies
        pos = d.xpos[bodies]
        centre = pos.mean(axis=0)
        cam.lookat[:] = centre
        if not getattr(self, "_framed", False):
            radius = max(float(np.max(np.linalg.norm(pos - centre, axis=1))), 1e-3)
            reach = max([float(m.geom_rbound[g]) for g in range(m.ngeom)
                         if int(m.geom_bodyid[g]) in bodies] or [0.0])
            cam.distance = 2.5 * (radius + reach)
            self._framed = True

    def _force_tendons(self) -> list[int | None]:
        """Per holonomic constraint row: the tendon whose line carries its force, or None (a
        surface's rows are tendons too: along a plane's normal at the site)."""
        if self.kind == "nonholonomic":
            return []
        m, out = self.model, []
        for e in self.plant.eq_ids:
            t = int(m.eq_type[e])
            if t == int(mujoco.mjtEq.mjEQ_TENDON) and m.eq_obj2id[e] < 0:
                out.append(int(m.eq_obj1id[e]))
            else:
                rows = {int(mujoco.mjtEq.mjEQ_CONNECT): 3, int(mujoco.mjtEq.mjEQ_WELD): 6}.get(t, 1)
                out.extend([None] * rows)
        return out

    def reset_paths(self) -> None:
        self.paths = {"plant": [], "reference": []}
        self._framed = False

    # --- moving surface ------------------------------------------------------------------

    def surface_circle(self, qpos: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, float] | None:
        """The circle of the first equality of a holonomic plant, when it is a one-tendon
        equality whose first point is fixed to the world (the bundled arms): ``(tendon,
        centre, unit normal, length at qpos)``, the normal being the first joint's axis (the
        arm's plane); None for any other constraint."""
        if self.kind != "holonomic" or not self._tendons or self._tendons[0] is None:
            return None
        if self.surface is not None and self.surface.shape not in ("sphere", "circle"):
            return None  # a plane's or a line's tendons run from sites 1e4 m away
        m, d = self.model, self.data
        tendon = self._tendons[0]
        adr, num = int(m.tendon_adr[tendon]), int(m.tendon_num[tendon])
        if num < 2 or int(m.wrap_type[adr]) != int(mujoco.mjtWrap.mjWRAP_SITE):
            return None
        site = int(m.wrap_objid[adr])
        if int(m.body_weldid[m.site_bodyid[site]]) != 0:  # the centre moves with the plant
            return None
        d.qpos[:] = qpos
        mujoco.mj_fwdPosition(m, d)
        joint = int(self.plant.joint_ids[0])
        normal = d.xaxis[joint] / max(np.linalg.norm(d.xaxis[joint]), 1e-12)
        return tendon, d.site_xpos[site].copy(), normal, float(d.ten_length[tendon])

    def _draw_surface(self, scene, centre: np.ndarray, normal: np.ndarray, radius: float) -> None:
        """A circle of ``radius`` (m) about ``centre`` in the plane normal to ``normal``."""
        u = np.cross(normal, [1.0, 0.0, 0.0])
        if np.linalg.norm(u) < 1e-6:
            u = np.cross(normal, [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(normal, u)
        a = np.linspace(0.0, 2 * np.pi, SURFACE_POINTS + 1)
        pts = centre + radius * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
        width = 0.006 * float(self.model.stat.extent)
        for p0, p1 in zip(pts[:-1], pts[1:], strict=True):
            g = _add_geom(scene, int(mujoco.mjtGeom.mjGEOM_CAPSULE), SURFACE_RGBA)
            if g is None:
                return
            mujoco.mjv_connector(g, int(mujoco.mjtGeom.mjGEOM_CAPSULE), width, p0, p1)

    # --- arrows --------------------------------------------------------------------------

    def _arrows(self, forces: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(start point, force vector in N) per drawn force at the state in ``self.data``; an
        arrow that ends at its point (:meth:`_hidden_side`) starts its drawn length before it."""
        out = self._points(forces)
        if self.force_ref is None:
            mags = [np.linalg.norm(f) for _, f, _ in out if np.linalg.norm(f) > 0]
            self.force_ref = float(mags[0]) if mags else None
        return [(p - f / np.linalg.norm(f) * self._length(float(np.linalg.norm(f))) if ends else p, f)
                for p, f, ends in out]

    def _length(self, mag: float) -> float:
        """The drawn length (m) of a force of ``mag`` N: ``arrow_length`` per ``force_ref``,
        clipped at twice ``arrow_length``."""
        return min(self.arrow_length / self.force_ref * mag, 2 * self.arrow_length)

    def _points(self, forces: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, bool]]:
        """(point, force vector in N, whether the arrow ends at the point) per drawn force."""
        d = self.data
        out = []
        for row, tendon in enumerate(self._tendons):  # holonomic rows (none on a rolling plant)
            if tendon is None or row >= len(forces):
                continue
            adr, num = int(d.ten_wrapadr[tendon]), int(d.ten_wrapnum[tendon])
            if num < 2:
                continue
            pts = d.wrap_xpos.reshape(-1, 3)
            p0, p1 = pts[adr + num - 2], pts[adr + num - 1]
            u = (p1 - p0) / max(np.linalg.norm(p1 - p0), 1e-12)
            f = forces[row] * u  # J^T f: +f lengthens the tendon
            out.append((p1.copy(), f, self._hidden_side(tendon, p1, f)))
        if self.kind == "holonomic":
            return out
        forces = forces[len(self._tendons):]  # a mobile plant's wheels follow its tip rows
        pairs = self.plant.pairs
        for k, (a, b) in enumerate(pairs[:len(forces) // 2]):
            for i in range(d.ncon):
                if {int(d.contact.geom1[i]), int(d.contact.geom2[i])} == {a, b}:
                    f = np.array([forces[2 * k], forces[2 * k + 1], 0.0])
                    lift = np.array([0.0, 0.0, 0.02 * float(self.model.stat.extent)])
                    # above the ground, and beside the wheel rather than under it or the body
                    out.append((d.contact.pos[i] + lift + self._beside(a, d.contact.pos[i]), f, False))
                    break
        return out

    def _beside(self, wheel: int, point: np.ndarray) -> np.ndarray:
        """The offset along the wheel's axle (its body's most horizontal hinge: the spin
        joint) that takes ``point`` just past the wheel's side (its widest cylinder, a tyre):
        outward from the robot's centre of mass, or toward the camera for a lone wheel.
        Zero when the wheel's body has no horizontal hinge."""
        m, d = self.model, self.data
        b = int(m.geom_bodyid[wheel])
        hinges = [j for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b] + m.body_jntnum[b]))
                  if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)]
        if not hinges:
            return np.zeros(3)
        axle = min((d.xaxis[j] for j in hinges), key=lambda a: abs(a[2]))
        if abs(axle[2]) > 0.5:
            return np.zeros(3)
        geoms = range(int(m.body_geomadr[b]), int(m.body_geomadr[b] + m.body_geomnum[b]))
        half = max([float(m.geom_size[g][1]) for g in geoms
                    if int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_CYLINDER)], default=0.0)
        root = int(m.body_rootid[b])
        side = float(np.dot(point - d.subtree_com[root], axle))
        if abs(side) < 1e-3 * float(m.stat.extent):  # a lone wheel: the side the camera sees
            side = float(np.dot(np.asarray(self.renderer.scene.camera[0].pos) - point, axle))
        return np.sign(side or 1.0) * (half + 0.03 * float(m.stat.extent)) * axle

    def _hidden_side(self, tendon: int, point: np.ndarray, f: np.ndarray) -> bool:
        """Whether a surface's arrow at its held site ``point`` is drawn ending there (on the
        surface's side) rather than starting there: when the robot's other bodies lie along
        ``f`` within the arrow's length and not along ``-f`` (the Panda's flange presses down
        on the table, the wrist is above it). Any other arrow starts at its point."""
        m, d = self.model, self.data
        mag = float(np.linalg.norm(f))
        if self.surface is None or mag == 0.0 or not m.tendon(tendon).name.startswith(SURFACE_PREFIX):
            return False
        last = int(m.tendon_adr[tendon]) + int(m.tendon_num[tendon]) - 1  # the held site
        body = int(m.site_bodyid[int(m.wrap_objid[last])])
        reach = 2.0 * self.arrow_length
        geom = np.zeros(1, dtype=np.int32)

        def blocked(v: np.ndarray) -> bool:
            dist = mujoco.mj_ray(m, d, point, v, None, 1, body, geom)
            return 0.0 <= dist < reach

        u = f / mag
        return blocked(u) and not blocked(-u)

    def _draw_arrows(self, scene, arrows, labels: Sequence[str]) -> None:
        if self.force_ref is None:
            mags = [np.linalg.norm(f) for _, f in arrows if np.linalg.norm(f) > 0]
            if not mags:
                return
            self.force_ref = float(mags[0])
        width = 0.02 * float(self.model.stat.extent)
        labels = list(labels)
        for i, (p, f) in enumerate(arrows):
            mag = float(np.linalg.norm(f))
            if not np.isfinite(mag) or mag == 0.0:
                continue
            text = labels[i] if i < len(labels) else f"{mag:.3g} N"  # unlabelled: the magnitude
            tip = p + f / mag * self._length(mag)
            g = _add_geom(scene, int(mujoco.mjtGeom.mjGEOM_ARROW), ARROW_RGBA)
            if g is None:
                return
            mujoco.mjv_connector(g, int(mujoco.mjtGeom.mjGEOM_ARROW), width, p, tip)
            g.size[2] /= self.reach  # drawn from p to tip (arrow_reach)
            _label(scene, 0.5 * (p + tip), text)  # the text runs right of its point

    # --- ghost and paths -----------------------------------------------------------------

    def _draw_ghost(self, scene, qpos: np.ndarray) -> None:
        """The model's moving geoms at ``qpos``, translucent, a little fatter and a little
        behind the plant (away from the camera): a halo around the plant while it tracks,
        a separate figure where it does not."""
        m, g = self.model, self.ghost
        g.qpos[:] = qpos
        mujoco.mj_kinematics(m, g)
        mujoco.mj_comPos(m, g)
        mujoco.mj_tendon(m, g)
        n0 = scene.ngeom
        mujoco.mjv_addGeoms(m, g, self.option, self.perturb, int(mujoco.mjtCatBit.mjCAT_DYNAMIC), scene)
        shift = np.asarray(scene.camera[0].forward, dtype=float) * 0.02 * float(m.stat.extent)
        capsule = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
        for i in range(n0, scene.ngeom):
            geom = scene.geoms[i]
            geom.rgba[:] = GHOST_RGBA
            geom.pos[:] = np.asarray(geom.pos) + shift
            if geom.type == capsule:  # scene capsules: size = (radius, radius, half-length)
                r = np.asarray(geom.size[:2])
                geom.size[:2] = np.minimum(r * GHOST_RADIUS, r + GHOST_MARGIN * float(m.stat.extent))
            elif geom.type < int(mujoco.mjtGeom.mjNGEOMTYPES):
                geom.size[:] = np.asarray(geom.size) * GHOST_SCALE
            geom.label = ""

    def _path_point(self, data: mujoco.MjData) -> np.ndarray:
        """Ground point under the first rolling pair's body (its path is drawn)."""
        body = int(self.model.geom_bodyid[self.plant.pairs[0][0]])
        p = data.xpos[body].copy()
        p[2] = 0.005 * float(self.model.stat.extent)  # just above the ground plane z = 0
        return p

    def _draw_paths(self, scene) -> None:
        for name, pts in self.paths.items():
            if len(pts) > MAX_PATH_POINTS:
                pts[:] = pts[::2]
            for a, b in zip(pts[:-1], pts[1:], strict=True):
                g = _add_geom(scene, int(mujoco.mjtGeom.mjGEOM_LINE), PATH_RGBA[name])
                if g is None:
                    return
                mujoco.mjv_connector(g, int(mujoco.mjtGeom.mjGEOM_LINE), 2.0, a, b)

    # --- one frame -----------------------------------------------------------------------

    def render(self, qpos: np.ndarray, *, forces: np.ndarray | None = None,
               labels: Sequence[str] = (), ghost_qpos: np.ndarray | None = None,
               text: str | Sequence[str] = (),
               surface: tuple[np.ndarray, np.ndarray, float] | None = None) -> np.ndarray:
        """One frame ``(height, width, 3)`` uint8 of the plant at ``qpos``.

        ``forces``: per constraint row, N (holonomic: tendon force; rolling: ``f_x, f_y``
        per pair), drawn as arrows labelled by ``labels``; ``ghost_qpos``: the reference
        pose; ``text``: caption lines at the bottom left (the first at the bottom);
        ``surface``: ``(centre, normal, radius)`` of a moving circle to draw (m).
        """
        m, d = self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_fwdPosition(m, d)  # kinematics, tendons, contacts, tracking cameras
        if getattr(self, "_follow", False):
            self._frame_plant()
        r = self.renderer
        r.update_scene(d, camera=self.camera, scene_option=self.option)
        scene = r.scene
        if self.kind != "holonomic":
            self.paths["plant"].append(self._path_point(d))
            if ghost_qpos is not None:
                self.ghost.qpos[:] = ghost_qpos
                mujoco.mj_kinematics(m, self.ghost)
                self.paths["reference"].append(self._path_point(self.ghost))
            self._draw_paths(scene)
        if surface is not None:
            self._draw_surface(scene, *surface)
        if ghost_qpos is not None:
            self._draw_ghost(scene, ghost_qpos)
        if forces is not None:
            self._draw_arrows(scene, self._arrows(np.nan_to_num(np.asarray(forces, dtype=float))), labels)
        if text:
            self._caption(scene, [text] if isinstance(text, str) else list(text))
        return r.render()

    def _caption(self, scene, lines: Sequence[str]) -> None:
        """Text lines at the bottom left of the frame, the first at the bottom."""
        cam = scene.camera[0]
        fwd, up = np.asarray(cam.forward, dtype=float), np.asarray(cam.up, dtype=float)
        right = np.cross(fwd, up)
        near = float(cam.frustum_near)
        tan_v = float(cam.frustum_top) / near
        dist = 20.0 * near  # in front of everything (labels are depth-tested)
        eye = 0.5 * (np.asarray(scene.camera[0].pos) + np.asarray(scene.camera[1].pos))  # not one eye
        aspect = self.renderer.width / self.renderer.height
        step = 2.0 * CAPTION_LINE_PX / self.renderer.height  # of the half-height
        for i, line in enumerate(lines):
            v = -0.92 + 0.02 + i * step
            pos = (eye + dist * fwd + v * dist * tan_v * up
                   - 0.97 * dist * tan_v * aspect * right)
            _label(scene, pos, line)

    def close(self) -> None:
        self.renderer.close()


# --------------------------------------------------------------------------- recordings


def frame_rows(t: np.ndarray, fps: float, dt: float) -> np.ndarray:
    """Row indices nearest to ``i / fps`` for ``i = 0, 1, ...`` up to the last row."""
    if not (math.isfinite(fps) and fps > 0):
        raise RenderError(f"--fps must be a positive number, got {fps}")
    n = len(t)
    if n == 0:
        raise RenderError("the recording has no rows")
    count = int(math.floor((n - 1) * dt * fps + 1e-9)) + 1
    return np.minimum(np.rint(np.arange(count) / (fps * dt)).astype(int), n - 1)


def _forces(rec: Recording) -> tuple[np.ndarray | None, np.ndarray | None, list[list[str]], list[str]]:
    """Forces to draw (N, per row: a holonomic plant's rows, a rolling plant's ``f_x, f_y``
    per pair, a mobile plant's rows then its pairs), the drawn arrows' magnitudes (N, per
    row and arrow), their short labels, and a caption line per row with the values in the
    plant's units."""
    n = len(rec["t"])
    spec = plant_spec_from_json(rec.metadata["plant"])
    parts = []  # (forces, magnitudes, labels, lines), each per row
    if spec.kind != "nonholonomic":
        part = _row_forces(rec, spec)
        if part is None:
            return None, None, [[]] * n, [""] * n
        parts.append(part)
    if spec.kind != "holonomic":  # the wheels' friction: a mobile plant's contact_force
        lam = np.nan_to_num(rec["lambda" if spec.kind == "nonholonomic" else "contact_force"])
        wheels = [pair[0] for pair in spec.rolling.contacts]
        mags = np.hypot(lam[:, 0::2], lam[:, 1::2])
        parts.append((lam, mags, [[f"{m:.2f} N" for m in row] for row in mags],
                      [", ".join(f"{w}: lambda = ({r[2 * k]:.2f}, {r[2 * k + 1]:.2f}) N"
                                 for k, w in enumerate(wheels)) for r in lam]))
    forces = np.hstack([p[0] for p in parts])
    mags = np.hstack([p[1] for p in parts])
    labels = [sum((p[2][k] for p in parts), []) for k in range(n)]
    lines = [" | ".join(p[3][k] for p in parts) for k in range(n)]
    return forces, mags, labels, lines


def _row_names(rec: Recording, spec: PlantSpec, count: int) -> list[str]:
    """Caption names of the holonomic rows: the equalities, or for a surface the held site
    and the row (``end_effector (plane)``)."""
    names = rec.metadata["arrays"]["lambda"].get("labels") or [""] * count
    h = spec.holonomic
    if h is not None and h.surface is not None:
        rows = surface_rows(h.surface, spec.source)
        names = [f"{h.surface.site} ({rows[int(e[len(SURFACE_PREFIX):])].what})"
                 if e.startswith(SURFACE_PREFIX) and e[len(SURFACE_PREFIX):].isdigit()
                 and int(e[len(SURFACE_PREFIX):]) < len(rows) else e for e in names]
    return list(names)[:count]


def _row_forces(rec: Recording, spec: PlantSpec):
    """The holonomic rows' part of :func:`_forces`, or None when no force in N is recorded."""
    unit = rec.unit("lambda")
    newton = rec["lambda_newton"] if "lambda_newton" in rec else (
        rec["lambda"] if unit.startswith("N") else None)
    if newton is None:
        return None
    newton, lam, same = np.nan_to_num(newton), np.nan_to_num(rec["lambda"]), unit.startswith("N")
    names = _row_names(rec, spec, newton.shape[1])
    labels = [[f"{f:.1f} N" for f in row] for row in newton]
    lines = [", ".join(f"{e}: {f:.2f} N" if same else f"{e}: lambda = {v:.3f} ({unit}) = {f:.2f} N"
                       for e, v, f in zip(names, lr, nr, strict=True))
             for lr, nr in zip(lam, newton, strict=True)]
    return newton, np.abs(newton), labels, lines


def _force_ref(mags: np.ndarray) -> float | None:
    mags = mags[np.isfinite(mags) & (mags > 0)]
    # the median: a start-up transient (the wheel's 12 N against 0.5 N after it) would make
    # every later arrow a few pixels long; larger forces are clipped at twice the length
    return float(np.median(mags)) if mags.size else None


def surface_radii(painter: Painter, rec: Recording, rows: np.ndarray) -> list | None:
    """Per frame row, ``(centre, normal, radius)`` of the moving circle of a perturbed run
    (``task.surface``: ``dphi(t) = a sin(omega t)``), or None (no moving surface, or a
    constraint that is not a circle about a fixed point, :meth:`Painter.surface_circle`).

    The run starts on the constraint with ``dphi(0) = 0``, so the tendon's length at row 0 is
    the nominal radius ``r``; at time t the surface is ``l^2 = r^2 + dphi`` for
    ``units = "length_squared"`` (the paper's phi = l^2 - r^2), ``l = r + dphi`` otherwise."""
    surface = (rec.metadata.get("task") or {}).get("surface") or {}
    a, w = float(surface.get("amplitude") or 0.0), float(surface.get("omega") or 0.0)
    if a == 0.0:
        return None
    circle = painter.surface_circle(rec["qpos"][0])
    if circle is None:
        return None
    _, centre, normal, r = circle
    squared = rec.metadata["plant"]["constraint"].get("units") == "length_squared"
    out = []
    for k in rows:
        dphi = a * math.sin(w * float(rec["t"][k]))
        radius = math.sqrt(max(r * r + dphi, 0.0)) if squared else r + dphi
        out.append((centre, normal, radius))
    return out


def ghost_poses(painter: Painter, rec: Recording, rows: np.ndarray) -> np.ndarray:
    """Reference poses ``(len(rows), nq)`` at ``rows`` (module docstring)."""
    plant, qpos = painter.plant, rec["qpos"]
    if painter.kind == "holonomic":
        return np.array([holonomic_pose(plant, qpos[k], rec["q_ref"][k]) for k in rows])
    dt = float(rec.metadata["control_dt"])
    wanted = {int(k): i for i, k in enumerate(rows)}
    out = np.empty((len(rows), qpos.shape[1]))
    q_ref, qd_ref = rec["q_ref"], rec["qd_ref"]
    mobile = painter.kind == "mobile"
    g = qpos[0].copy()
    g[plant.qadr[plant.free1 if mobile else plant.free]] = q_ref[0]
    if mobile:
        g = _project_arm(plant, g)
    step = mobile_step if mobile else rolling_step
    last = int(rows.max())
    for k in range(last + 1):
        if k in wanted:
            out[[i for i, r in enumerate(rows) if r == k]] = g
        if k < last:
            g = step(plant, g, q_ref[k + 1], qd_ref[k], dt)
    return out


def frames(rec: Recording, *, fps: float = 30.0, width: int = 640, height: int = 480,
           camera: str | None = None, shadows: bool = False) -> Iterator[np.ndarray]:
    """The frames ``(height, width, 3)`` uint8 of a recording at ``fps`` (module docstring)."""
    spec = plant_spec_from_json(rec.metadata["plant"])
    dt = float(rec.metadata["control_dt"])
    rows = frame_rows(rec["t"], fps, dt)
    forces, mags, labels, lines = _forces(rec)
    painter = Painter(spec, model=recording_model(rec), width=width, height=height, camera=camera,
                      shadows=shadows, force_ref=None if mags is None else _force_ref(mags))
    try:
        circles = surface_radii(painter, rec, rows)
        ghosts = ghost_poses(painter, rec, rows)
        scale = ("" if painter.force_ref is None else
                 f" | arrow {painter.arrow_length:.2f} m = {painter.force_ref:.3g} N")
        name = f"{rec.metadata.get('case') or rec.metadata.get('controller_class', '')}"
        t = rec["t"]
        for i, k in enumerate(rows):
            yield painter.render(rec["qpos"][k], forces=None if forces is None else forces[k],
                                 labels=labels[k], ghost_qpos=ghosts[i],
                                 surface=None if circles is None else circles[i],
                                 text=[f"{name} t = {t[k]:.2f} s{scale} | cyan: reference"
                                       f"{'' if circles is None else ' | magenta: surface'}", lines[k]])
    finally:
        painter.close()


def _imageio():
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401 (the ffmpeg binary imageio writes mp4 with)
    except ImportError:
        raise RenderError("video output needs the [video] extra: pip install 'afc_mj[video]' "
                          "(imageio, imageio-ffmpeg)") from None
    return imageio


PROGRESS_EVERY = 5.0  # s between progress lines of a video being rendered


def render_recording(rec: Recording, out: str | Path, *, fps: float = 30.0, width: int = 640,
                     height: int = 480, camera: str | None = None, shadows: bool = False,
                     report=None) -> Path:
    """Write the video of ``rec`` to ``out`` (``.mp4``, H.264) atomically; the path.

    ``report(line)``: progress (frames done, elapsed, ETA) every :data:`PROGRESS_EVERY` s.
    Raises :class:`RenderError` (no GL backend, no ``[video]`` extra, a bad camera or size).
    """
    quiet_mujoco()
    imageio = _imageio()
    out = Path(out)
    if out.suffix.lower() != ".mp4":
        raise RenderError(f"--out: the video must be an .mp4 file, got {out}")
    if out.is_dir():
        raise RenderError(f"{out}: --out: is a folder; expected an .mp4 file")
    check_renderable(rec, out, camera=camera)
    for parent in out.parents:  # nothing is made for a video that cannot be written
        if parent.exists():
            if not parent.is_dir():
                raise RenderError(f"{out}: --out: lies under the file {parent}")
            break
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RenderError(f"{out}: --out: cannot create its folder ({err.strerror or err})") from None
    tmp = out.with_name(f".{out.name}{TEMP_INFIX}{os.getpid()}.mp4")
    try:
        writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    pixelformat="yuv420p", macro_block_size=2, quality=7,
                                    ffmpeg_log_level="error",
                                    output_params=["-movflags", "+faststart"])
        total = len(frame_rows(rec["t"], fps, float(rec.metadata["control_dt"])))
        t0 = last = time.perf_counter()
        try:
            for i, frame in enumerate(frames(rec, fps=fps, width=width, height=height,
                                             camera=camera, shadows=shadows), 1):
                writer.append_data(frame)
                now = time.perf_counter()
                if report is not None and now - last >= PROGRESS_EVERY and i < total:
                    last = now
                    eta = (now - t0) / i * (total - i)
                    report(f"[render] {out.name}: {i}/{total} frames, {now - t0:.0f} s elapsed, "
                           f"ETA {eta:.0f} s")
        finally:
            writer.close()
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def render_folder(folder: str | Path, **options) -> list[Path]:
    """Render every recording ``folder/*.npz`` to ``folder/<name>.mp4``; the videos.

    ``options``: those of :func:`render_recording` (``fps``, ``width``, ``height``,
    ``camera``, ``shadows``, ``report``: also a line per finished video). Raises
    :class:`RenderError`.
    """
    videos = []
    paths = sorted(Path(folder).glob("*.npz"))
    report = options.get("report")
    for k, path in enumerate(paths, 1):
        videos.append(render_recording(_load(path), path.with_suffix(".mp4"), **options))
        if report is not None:
            report(f"[render {k}/{len(paths)}] {videos[-1]}")
    return videos


def _load(path: Path) -> Recording:
    """Read a recording and check what a video needs; :class:`RenderError` naming the file
    and what is wrong (a truncated file, metadata that is not an object, a missing or
    malformed plant spec, arrays of the wrong shape, no rows)."""
    path = Path(path)
    if not path.is_file():
        raise RenderError(f"{path}: file not found")
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k != "metadata"}
            if "metadata" not in z.files:
                raise RenderError(f"{path}: not a recording: no 'metadata' entry")
            metadata = json.loads(str(z["metadata"]))
    except RenderError:
        raise
    except Exception as err:  # noqa: BLE001 (a truncated zip, a pickle, bad JSON, ...)
        raise RenderError(f"{path}: not a recording (truncated or not an .npz of afc-mj?): "
                          f"{type(err).__name__}: {' '.join(str(err).split())}"[:300]) from None
    if not isinstance(metadata, dict):
        raise RenderError(f"{path}: metadata: expected a JSON object, got {type(metadata).__name__}")
    rec = Recording(arrays, metadata)
    for need in ("qpos", "t", "q_ref"):
        if need not in rec:
            raise RenderError(f"{path}: the recording has no {need!r} array (made before "
                              "recordings held the full state?)")
    if not isinstance(metadata.get("plant"), dict) or "control_dt" not in metadata:
        raise RenderError(f"{path}: the recording's metadata has no plant spec")
    try:
        dt = float(metadata["control_dt"])
    except (TypeError, ValueError):
        dt = float("nan")
    if not (math.isfinite(dt) and dt > 0):
        raise RenderError(f"{path}: metadata.control_dt: expected a positive number of seconds, "
                          f"got {metadata['control_dt']!r}")
    try:
        plant_spec_from_json(metadata["plant"])
    except (KeyError, TypeError, ValueError, AttributeError, SpecError) as err:
        what = f"missing field {err.args[0]!r}" if isinstance(err, KeyError) else " ".join(str(err).split())
        raise RenderError(f"{path}: metadata.plant: not a plant spec ({what})") from None
    t, qpos, q_ref = rec["t"], rec["qpos"], rec["q_ref"]
    if t.ndim != 1 or len(t) == 0:
        raise RenderError(f"{path}: t: the recording has no rows (shape {t.shape})")
    for name, a in (("qpos", qpos), ("q_ref", q_ref)):
        if a.ndim != 2 or len(a) != len(t):
            raise RenderError(f"{path}: {name}: expected shape ({len(t)}, ...) (one row per t), "
                              f"got {a.shape}")
    return rec


def check_renderable(rec: Recording, path: Path | str, *, camera: str | None = None) -> None:
    """What :func:`render_recording` checks before it writes anything: the model compiles,
    ``qpos`` has its width, the camera exists, headless OpenGL works."""
    model = recording_model(rec)
    nq = rec["qpos"].shape[1]
    if nq != model.nq:
        raise RenderError(f"{path}: qpos: expected {model.nq} columns (the model's nq), got {nq}")
    if camera is not None and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        names = [model.camera(i).name for i in range(model.ncam)]
        raise RenderError(f"--camera: the model has no camera named {camera!r} (it has: "
                          f"{', '.join(names) or 'none; omit --camera for the free camera'})")
    gl_backend()


# --------------------------------------------------------------------------- command line


def _even_pixels(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 2 or value % 2 or value > 8192:
        raise argparse.ArgumentTypeError(f"must be an even number of pixels in 2..8192, got {text!r}")
    return value


def add_render_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``afc-mj render`` to an ``argparse`` subparsers object; the new parser."""
    p = subparsers.add_parser("render", help="replay a recording (.npz) as a video (.mp4), headless",
                              description=__doc__.split("\n\n")[0] + " (needs the [video] extra)")
    p.add_argument("recording", type=Path, help="a recording (.npz) written by afc-mj run")
    p.add_argument("--out", type=out_path, default=None,
                   help="the video (.mp4; default: the recording's path with .mp4)")
    p.add_argument("--fps", type=positive_float, default=30.0,
                   help="frames per simulated second (default: 30; real time)")
    p.add_argument("--camera", default=None,
                   help="a camera of the model (default: its first, e.g. 'plane' or 'track')")
    p.add_argument("--width", type=_even_pixels, default=640, help="pixels (even; default: 640)")
    p.add_argument("--height", type=_even_pixels, default=480, help="pixels (even; default: 480)")
    p.add_argument("--shadows", action="store_true", help="draw shadows (several times slower)")
    return p


def render_command(args: argparse.Namespace) -> int:
    """Run ``afc-mj render`` for parsed ``args``; the exit status (2 and one line on errors)."""
    try:
        out = args.out or args.recording.with_suffix(".mp4")
        render_recording(_load(args.recording), out, fps=args.fps, width=args.width,
                         height=args.height, camera=args.camera, shadows=args.shadows,
                         report=lambda line: print(line, file=sys.stderr, flush=True))
    except (RenderError, SpecError) as err:
        print(f"afc-mj: error: {err}", file=sys.stderr)
        return 2
    print(f"video in {out}")
    return 0
