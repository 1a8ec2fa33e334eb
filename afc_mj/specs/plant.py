"""``PlantSpec``: an MJCF model and the names of its parts (joints, actuators, free
coordinates, the constraint that carries lambda). Nothing about what to track or how.

Checks that need only the spec run here; the checks against the model (names exist, the
free coordinates parametrize the constraint, the keyframe lies on it) run when the plant is
built (:func:`afc_mj.physics.build.build_plant`). ``docs/plants.md`` documents every field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from .errors import check_name, spec_error


def _not_number(v) -> bool:
    return isinstance(v, bool) or not isinstance(v, (int, float))


SURFACES = ("sphere", "circle", "plane", "line")


@dataclass(frozen=True)
class SurfaceConstraint:
    """A site of the robot held on a surface, declared against an unmodified MJCF
    (:mod:`afc_mj.physics.surface` adds the rows MuJoCo needs to its own copy).

    ``site``: the MJCF site held; ``shape``: ``"sphere"`` (``centre``, ``radius``),
    ``"circle"`` (``centre``, ``normal`` of its plane, ``radius``), ``"plane"`` (a point
    ``centre`` on it, ``normal``) or ``"line"`` (a point ``centre`` on it, ``direction``); world
    coordinates in m. ``solref``/``solimp``: the added equalities' (MuJoCo's defaults if
    None).
    """

    site: str
    shape: Literal["sphere", "circle", "plane", "line"]
    centre: tuple[float, float, float]
    radius: float | None = None
    normal: tuple[float, float, float] | None = None
    direction: tuple[float, float, float] | None = None
    solref: tuple[float, float] | None = None
    solimp: tuple[float, ...] | None = None


@dataclass(frozen=True)
class HolonomicConstraint:
    """Equality constraints ``phi(q) = 0`` that carry lambda (Sec. II-C1).

    ``units``: ``"mujoco"`` takes MuJoCo's constraint residual as ``phi`` (``J = efc_J``,
    ``lambda = efc_force``); ``"length_squared"`` (one-object tendon or joint equalities)
    takes ``phi = value^2 - target^2`` as in (61) (``J = 2 value efc_J``,
    ``lambda = efc_force / (2 value)``).
    ``geometry``: ``"measured"`` supplies ``J(q)``, ``L(q)`` of the current state in every
    observation; ``"nominal"`` freezes them at the initial state (Example 1's ``L = [1, 0]^T``).
    ``targets``: target values (tendon length m, joint position rad) replacing the MJCF's
    ``polycoef[0]`` (an offset from the value at ``qpos0``).
    ``project_initial``: solve the dependent coordinates onto the constraint at reset.
    ``surface``: instead of ``equalities``, a site held on a surface
    (:class:`SurfaceConstraint`); the plant names the equalities it adds.
    """

    equalities: tuple[str, ...] = ()
    units: Literal["mujoco", "length_squared"] = "mujoco"
    geometry: Literal["measured", "nominal"] = "measured"
    targets: tuple[float, ...] | None = None
    project_initial: bool = False
    surface: SurfaceConstraint | None = None


@dataclass(frozen=True)
class RollingConstraint:
    """Rolling contacts: ``(wheel geom, ground geom)`` pairs; lambda is their tangential force."""

    contacts: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class MobileConstraint:
    """Both kinds at once (``kind = "mobile"``): rolling contacts (``rolling``) and a holonomic
    constraint (``holonomic``) on the coordinates the rolling leaves free
    (:mod:`afc_mj.physics.mobile`, ``models/mobile_manipulator/README.md``)."""

    holonomic: HolonomicConstraint
    rolling: RollingConstraint


@dataclass(frozen=True)
class PlantSpec:
    """An MJCF plant with its parts named once.

    ``joints``: the generalized coordinates ``q`` (1-dof joints, in this order); ``free``:
    the free coordinates (``q^1`` holonomic, ``z`` nonholonomic) by joint name;
    ``actuators``: receive ``tau`` in this order; ``keyframe``: the initial state (None:
    ``qpos0``); ``control_dt``: control period (s), an integer multiple of the MJCF timestep;
    ``regressor``: the built-in regressor (:data:`afc_mj.control.build.REGRESSORS`) that fits
    this plant, for the ``regressor`` baseline, or None. ``scale``: model error, as
    ``("<body>.mass" | "<body>.inertia", factor)`` pairs applied to the compiled MJCF (the
    controllers do not know them). ``actuation``: ``"mjcf"`` (the actuators as written) or
    ``"torque"`` (position servos made motors, :mod:`afc_mj.physics.menagerie`). ``mjcf`` may
    name a MuJoCo Menagerie robot, ``menagerie:<robot>[/<entry>]``. ``source``: the file it
    came from.
    """

    name: str
    mjcf: Path
    kind: Literal["holonomic", "nonholonomic", "mobile"]
    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    free: tuple[str, ...]
    constraint: HolonomicConstraint | RollingConstraint | MobileConstraint
    keyframe: str | None = "initial"
    control_dt: float = 1e-3
    regressor: str | None = None
    scale: tuple[tuple[str, float], ...] = ()
    actuation: Literal["mjcf", "torque"] = "mjcf"
    source: str = "<python>"

    def __post_init__(self) -> None:
        _check(self)

    @property
    def free_index(self) -> tuple[int, ...]:
        """Positions of the free coordinates in ``q``."""
        return tuple(self.joints.index(f) for f in self.free)

    @property
    def holonomic(self) -> HolonomicConstraint | None:
        """The holonomic constraint (of a holonomic plant, or the holonomic part of a mobile one)."""
        if isinstance(self.constraint, MobileConstraint):
            return self.constraint.holonomic
        return self.constraint if isinstance(self.constraint, HolonomicConstraint) else None

    @property
    def rolling(self) -> RollingConstraint | None:
        """The rolling contacts (of a nonholonomic plant, or the rolling part of a mobile one)."""
        if isinstance(self.constraint, MobileConstraint):
            return self.constraint.rolling
        return self.constraint if isinstance(self.constraint, RollingConstraint) else None


#: The kinds of plant: Theorem 3.1's, Corollary 4.1's, and both at once (afc_mj.physics.mobile).
KINDS = ("holonomic", "nonholonomic", "mobile")

#: The names of the built-in regressors (their functions: :data:`afc_mj.control.build.REGRESSORS`).
REGRESSOR_NAMES = ("two_link_arm", "diagonal_inertia")


def _check(p: PlantSpec) -> None:
    src = p.source
    check_name(src, "plant.name", p.name)
    if p.actuation not in ("mjcf", "torque"):
        raise spec_error(src, "plant.actuation", f"must be 'mjcf' or 'torque', got {p.actuation!r}")
    if p.regressor is not None and p.regressor not in REGRESSOR_NAMES:
        raise spec_error(src, "plant.regressor", f"unknown regressor {p.regressor!r}; known: "
                         f"{', '.join(REGRESSOR_NAMES)}")
    if p.kind not in KINDS:
        raise spec_error(src, "plant.kind", f"must be 'holonomic', 'nonholonomic' or 'mobile', "
                         f"got {p.kind!r}")
    if not p.joints or len(set(p.joints)) != len(p.joints):
        raise spec_error(src, "plant.joints", "name at least one joint, each once")
    if not p.free or len(set(p.free)) != len(p.free):
        raise spec_error(src, "plant.free", "name at least one free coordinate, each once")
    for f in p.free:
        if f not in p.joints:
            raise spec_error(src, "plant.free", f"free coordinate {f!r} is not one of plant.joints "
                             f"{list(p.joints)}")
    if not p.actuators or len(set(p.actuators)) != len(p.actuators):
        raise spec_error(src, "plant.actuators", "name at least one actuator, each once")
    if _not_number(p.control_dt) or not (p.control_dt > 0 and p.control_dt < float("inf")):
        raise spec_error(src, "plant.control_dt", f"must be a positive number of seconds, got "
                         f"{p.control_dt}")
    for key, f in p.scale:
        body, _, fld = key.rpartition(".")
        if not body or fld not in ("mass", "inertia"):
            raise spec_error(src, f"plant.scale.{key}", "expected '<body>.mass' or '<body>.inertia'")
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not (0 < f < float("inf")):
            raise spec_error(src, f"plant.scale.{key}", f"a scale factor must be > 0, got {f!r}")
    n, k = len(p.joints), len(p.free)
    if p.kind == "mobile":
        _check_mobile(p)
    elif p.kind == "holonomic":
        c = p.constraint
        if not isinstance(c, HolonomicConstraint):
            raise spec_error(src, "plant.constraint", "a holonomic plant names its equality "
                             "constraints ([plant.constraint] equalities = [...])")
        _check_holonomic(src, c)
        if len(p.actuators) != n:
            raise spec_error(src, "plant.actuators", f"Theorem 3.1 needs every joint actuated "
                             f"(B invertible): {n} joints, {len(p.actuators)} actuators")
    else:
        c = p.constraint
        if not isinstance(c, RollingConstraint) or not c.contacts:
            raise spec_error(src, "plant.contacts", "a nonholonomic plant names its rolling "
                             "contacts ([plant.contacts] pairs = [[wheel, ground], ...])")
        if len(p.actuators) != k:
            raise spec_error(src, "plant.actuators", f"AN2 needs one actuator per free "
                             f"coordinate: {k} free, {len(p.actuators)} actuators")


def _check_mobile(p: PlantSpec) -> None:
    """A mobile plant: both tables, the holonomic one as the plant supports it (MuJoCo's
    units, no targets: :mod:`afc_mj.physics.mobile`), and more actuators than free
    coordinates (the actuated coordinates zeta are the free ones plus one dependent per
    holonomic row; their count is checked against the rows when the plant is built)."""
    src, c = p.source, p.constraint
    if not isinstance(c, MobileConstraint) or not c.rolling.contacts:
        raise spec_error(src, "plant.kind", "a mobile plant has both [plant.contacts] (its "
                         "rolling contacts) and [plant.constraint] (its holonomic constraint)")
    _check_holonomic(src, c.holonomic)
    if c.holonomic.units != "mujoco":
        raise spec_error(src, "plant.constraint.units", "a mobile plant takes MuJoCo's units "
                         f"('mujoco'), got {c.holonomic.units!r}")
    if c.holonomic.targets is not None:
        raise spec_error(src, "plant.constraint.targets", "a mobile plant keeps the MJCF's "
                         "targets (or its surface's)")
    if c.holonomic.geometry != "measured":
        raise spec_error(src, "plant.constraint.geometry", "a mobile plant measures its geometry "
                         f"('measured'; R(q) changes with the heading), got {c.holonomic.geometry!r}")
    if len(p.actuators) <= len(p.free):
        raise spec_error(src, "plant.actuators", f"a mobile plant actuates every free coordinate "
                         f"and one dependent per holonomic row: {len(p.free)} free, "
                         f"{len(p.actuators)} actuators")


def _check_holonomic(src: str, c: HolonomicConstraint) -> None:
    if c.surface is not None:
        _check_surface(src, c)
    elif not c.equalities:
        raise spec_error(src, "plant.constraint.equalities", "name at least one equality "
                         "(or declare a surface: [plant.constraint.surface])")
    if c.units not in ("mujoco", "length_squared"):
        raise spec_error(src, "plant.constraint.units", f"must be 'mujoco' or "
                         f"'length_squared', got {c.units!r}")
    if c.geometry not in ("measured", "nominal"):
        raise spec_error(src, "plant.constraint.geometry", f"must be 'measured' or "
                         f"'nominal', got {c.geometry!r}")
    if c.targets is not None and len(c.targets) != len(c.equalities):
        raise spec_error(src, "plant.constraint.targets", f"needs one value per equality "
                         f"({len(c.equalities)}), got {len(c.targets)}")


def _vector(src: str, field: str, v) -> None:
    if (not isinstance(v, tuple) or len(v) != 3 or any(_not_number(x) for x in v)
            or not all(abs(x) < float("inf") for x in v)):
        raise spec_error(src, field, f"expected 3 finite numbers (m), got {v!r}")


def _check_surface(src: str, c: HolonomicConstraint) -> None:
    f = "plant.constraint.surface"
    s = c.surface
    if c.equalities:
        raise spec_error(src, "plant.constraint.equalities", "give equalities or a surface, not both")
    if c.targets is not None:
        raise spec_error(src, "plant.constraint.targets", "a surface sets its own targets (radius)")
    check_name(src, f"{f}.site", s.site)
    if s.shape not in SURFACES:
        raise spec_error(src, f"{f}.shape", f"must be one of {', '.join(SURFACES)}, got {s.shape!r}")
    _vector(src, f"{f}.centre", s.centre)
    needs = {"sphere": ("radius",), "circle": ("radius", "normal"), "plane": ("normal",),
             "line": ("direction",)}[s.shape]
    for name in ("radius", "normal", "direction"):
        value = getattr(s, name)
        if name in needs and value is None:
            raise spec_error(src, f"{f}.{name}", f"a {s.shape} needs {name}")
        if name not in needs and value is not None:
            raise spec_error(src, f"{f}.{name}", f"a {s.shape} has no {name}")
    if s.radius is not None and (_not_number(s.radius) or not (0 < s.radius < float("inf"))):
        raise spec_error(src, f"{f}.radius", f"must be a positive number of m, got {s.radius!r}")
    for name in ("normal", "direction"):
        v = getattr(s, name)
        if v is not None:
            _vector(src, f"{f}.{name}", v)
            if not any(v):
                raise spec_error(src, f"{f}.{name}", "must not be the zero vector")
    if s.solref is not None and (len(s.solref) != 2 or any(_not_number(x) for x in s.solref)):
        raise spec_error(src, f"{f}.solref", f"expected 2 numbers, got {s.solref!r}")
    if s.solimp is not None and (not 3 <= len(s.solimp) <= 5 or any(_not_number(x) for x in s.solimp)):
        raise spec_error(src, f"{f}.solimp", f"expected 3 to 5 numbers, got {s.solimp!r}")


def check_timestep(p: PlantSpec) -> None:
    """The MJCF's ``<option timestep>`` is a positive, finite number of seconds, checked
    before the plant is built (the control period is a multiple of it). Compiles the model;
    a model that does not compile is left to the build, which names MuJoCo's error."""
    import math

    import mujoco

    try:
        model = mujoco.MjModel.from_xml_path(str(p.mjcf))
    except (ValueError, OSError):
        return
    dt = float(model.opt.timestep)
    if not (math.isfinite(dt) and dt > 0):
        raise spec_error(str(p.mjcf), "option timestep", f"must be a positive number of seconds, "
                         f"got {dt:g}")


# --- from JSON: the inverse of afc_mj.run.recording.spec_json for a plant spec ------------------


def _tuple(v) -> tuple | None:
    return None if v is None else tuple(v)


def _surface_from_json(s: dict | None) -> SurfaceConstraint | None:
    if s is None:
        return None
    return SurfaceConstraint(site=s["site"], shape=s["shape"], centre=tuple(s["centre"]),
                             radius=s.get("radius"), normal=_tuple(s.get("normal")),
                             direction=_tuple(s.get("direction")), solref=_tuple(s.get("solref")),
                             solimp=_tuple(s.get("solimp")))


def _holonomic_from_json(c: dict) -> HolonomicConstraint:
    return HolonomicConstraint(equalities=tuple(c.get("equalities") or ()),
                               units=c.get("units", "mujoco"), geometry=c.get("geometry", "measured"),
                               targets=_tuple(c.get("targets")),
                               project_initial=bool(c.get("project_initial", False)),
                               surface=_surface_from_json(c.get("surface")))


def _rolling_from_json(c: dict) -> RollingConstraint:
    return RollingConstraint(contacts=tuple(tuple(pair) for pair in c["contacts"]))


def constraint_from_json(c: dict) -> HolonomicConstraint | RollingConstraint | MobileConstraint:
    """The constraint of a plant spec's JSON form, told apart by its fields: ``holonomic`` and
    ``rolling`` (:class:`MobileConstraint`), ``contacts`` (:class:`RollingConstraint`), else
    :class:`HolonomicConstraint` (its ``equalities`` or its ``surface``)."""
    if not isinstance(c, dict):
        raise TypeError(f"plant.constraint: expected an object, got {type(c).__name__}")
    if "holonomic" in c or "rolling" in c:
        return MobileConstraint(holonomic=_holonomic_from_json(c["holonomic"]),
                                rolling=_rolling_from_json(c["rolling"]))
    if "contacts" in c:
        return _rolling_from_json(c)
    return _holonomic_from_json(c)


def plant_spec_from_json(d: dict) -> PlantSpec:
    """The :class:`PlantSpec` of its JSON form (a recording's ``metadata["plant"]``): the
    inverse of :func:`afc_mj.run.recording.spec_json`, ``plant_spec_from_json(spec_json(s)) ==
    s`` for every spec (lists back to tuples, ``mjcf`` back to a ``Path``).

    Every constraint type (equalities, a surface, rolling contacts, both for a mobile plant),
    ``scale``, ``actuation``, ``regressor`` and ``source``; fields a recording made before
    them lacks take their defaults (``source``: ``"<recording>"``). Raises ``KeyError`` (a
    required field missing), ``TypeError``/``ValueError`` (a malformed one) or
    :class:`~afc_mj.specs.errors.SpecError` (a spec the checks refuse)."""
    return PlantSpec(name=d["name"], mjcf=Path(d["mjcf"]), kind=d["kind"],
                     joints=tuple(d["joints"]), actuators=tuple(d["actuators"]),
                     free=tuple(d["free"]), constraint=constraint_from_json(d["constraint"]),
                     keyframe=d.get("keyframe", "initial"), control_dt=float(d["control_dt"]),
                     regressor=d.get("regressor"),
                     scale=tuple((str(k), f) for k, f in (d.get("scale") or ())),
                     actuation=d.get("actuation", "mjcf"), source=d.get("source", "<recording>"))
