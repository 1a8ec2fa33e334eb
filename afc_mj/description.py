"""Plant descriptions: what the benchmark needs to know about an MJCF plant.

A :class:`PlantDescription` names the parts of an MJCF model once (actuated joints, free
coordinates, the equality constraints or contacts that carry lambda), and carries the
experiment around it: reference, desired force, disturbance, fuzzy partition, gains. It is a
frozen dataclass, built in Python or loaded from a TOML file next to the MJCF
(:func:`load_description`); ``docs/plants.md`` documents the format field by field.

Loading only checks the file itself (types, names of fields, sizes). The checks against the
model (names exist, the free coordinates parametrize the constraint, actuators cover the
free coordinates, the initial state lies on the constraint) run when the plant is built,
:func:`afc_mj.constrained.build_plant`. Every failure raises :class:`PlantError` whose
message names the file, the element and the problem.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from .fuzzy import FuzzySet, Membership


class PlantError(ValueError):
    """A plant description or model is invalid; the message names the element and problem."""


@dataclass(frozen=True)
class SetsSpec:
    """Fuzzy sets on one input: explicit memberships, or ``count`` sets spread over ``range``.

    With ``memberships`` empty and ``range`` None, defaults come from the reference
    (Remark 6.1): position sets over ``offset +- 2 amplitude``, velocity sets over
    ``+- amplitude omega``.
    """

    memberships: tuple[Membership, ...] = ()
    range: tuple[float, float] | None = None
    count: int | None = None


@dataclass(frozen=True)
class FuzzySpec:
    """Fuzzy inputs per free coordinate name: position sets feed ``y_m``, velocity sets ``y_c``."""

    position: dict[str, SetsSpec] = field(default_factory=dict)
    velocity: dict[str, SetsSpec] = field(default_factory=dict)
    default_position_count: int = 5
    default_velocity_count: int = 3


@dataclass(frozen=True)
class GainsSpec:
    """Controller gains: ``p`` (1/s), ``k0``, ``k_lambda``; adaptation ``gamma``; projection.

    ``bounds`` maps a parameter group (``ML``, ``CL``, ``GL``; ``MR``, ``CR``; or ``Theta``
    for one group over all weights) to its ``M_theta``; ``projection`` is ``"smooth"`` (35)
    with boundary layer ``delta`` or ``"hard"`` (22)/(47).
    """

    p: float = 2.0
    k0: float = 20.0
    k_lambda: float = 40.0
    gamma: float = 10.0
    bounds: dict[str, float] = field(default_factory=lambda: {"ML": 200.0, "CL": 400.0,
                                                               "GL": 200.0})
    delta: float = 10.0
    projection: Literal["smooth", "hard"] = "smooth"


@dataclass(frozen=True)
class ReferenceSpec:
    """``c_d(t) = offset + amplitude sin(omega t + phase)`` per free coordinate."""

    amplitude: tuple[float, ...]
    omega: tuple[float, ...]
    phase: tuple[float, ...]
    offset: tuple[float, ...]


@dataclass(frozen=True)
class DisturbanceSpec:
    """Square-wave generalized forces on every coordinate: ``high`` then ``low`` each half period."""

    high: tuple[float, ...]
    low: tuple[float, ...]
    period: float = 2 * math.pi


@dataclass(frozen=True)
class HolonomicSpec:
    """The equality constraints ``phi(q) = 0`` that carry lambda.

    ``units``: ``"mujoco"`` takes MuJoCo's constraint function (the equality's residual) as
    ``phi``, so ``J = efc_J`` and ``lambda = efc_force``; ``"length_squared"`` (tendon or joint
    equalities) takes ``phi = value^2 - target^2`` as in (61), so ``J = 2 value efc_J`` and
    ``lambda = efc_force / (2 value)``.
    ``geometry``: ``"measured"`` gives the controller ``J(q)`` and ``L(q)`` of the current
    state; ``"nominal"`` freezes them at the initial state (the paper's Example 1).
    ``perturbation``: amplitude and omega of ``dphi(t) = a sin(omega t)`` (37), moving the
    first equality's target.
    ``targets``: target values of one-object tendon/joint equalities (tendon length in m,
    joint position in rad), replacing the MJCF's ``polycoef[0]`` (which is an offset from the
    value at ``qpos0``).
    ``project_initial``: solve the dependent coordinates of the keyframe onto the constraint
    at reset (the keyframe's free coordinates are kept).
    """

    equalities: tuple[str, ...]
    lambda_d: tuple[float, ...]
    units: Literal["mujoco", "length_squared"] = "mujoco"
    geometry: Literal["measured", "nominal"] = "measured"
    perturbation: tuple[float, float] = (0.0, 0.0)
    targets: tuple[float, ...] | None = None
    project_initial: bool = False


@dataclass(frozen=True)
class NonholonomicSpec:
    """Rolling contacts: pairs ``(wheel geom, ground geom)``; lambda is their tangential force."""

    contacts: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class PlantDescription:
    """Everything the benchmark needs about a plant (see the module docstring).

    ``joints`` lists the plant's generalized coordinates ``q`` (1-dof joints, the paper's
    order); ``free`` the free coordinates (``q1`` holonomic, ``z`` nonholonomic) by joint name.
    ``regressor`` optionally names a built-in regressor for the ``regressor`` baseline.
    """

    name: str
    mjcf: Path
    kind: Literal["holonomic", "nonholonomic"]
    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    free: tuple[str, ...]
    reference: ReferenceSpec
    disturbance: DisturbanceSpec
    gains: GainsSpec = GainsSpec()
    fuzzy: FuzzySpec = FuzzySpec()
    holonomic: HolonomicSpec | None = None
    nonholonomic: NonholonomicSpec | None = None
    keyframe: str | None = "initial"
    control_dt: float = 1e-3
    duration: float = 20.0
    regressor: str | None = None
    source: str = "<python>"

    def __post_init__(self) -> None:
        _validate(self)

    def with_gains(self, **changes: Any) -> PlantDescription:
        """A copy with some gains replaced."""
        return replace(self, gains=replace(self.gains, **changes))

    @property
    def free_index(self) -> tuple[int, ...]:
        """Positions of the free coordinates in ``q``."""
        return tuple(self.joints.index(f) for f in self.free)

    def fuzzy_inputs(self) -> tuple[list[tuple[int, FuzzySet]], list[tuple[int, FuzzySet]]]:
        """``(position_sets, velocity_sets)`` as (free index, FuzzySet), defaults filled in."""
        ref, spec = self.reference, self.fuzzy
        position, velocity = [], []
        # With no coordinate listed at all, every free coordinate gets default sets on both
        # sides; otherwise only the listed ones take part in the rule grids.
        listed = bool(spec.position or spec.velocity)
        pos_names = list(spec.position) if listed else list(self.free)
        vel_names = list(spec.velocity) if listed else list(self.free)
        for name in pos_names:
            j = self.free.index(name)
            a, c = abs(ref.amplitude[j]), ref.offset[j]
            position.append((j, _sets(spec.position.get(name, SetsSpec()),
                                      (c - 2 * max(a, 0.5), c + 2 * max(a, 0.5)),
                                      spec.default_position_count, 2.0)))
        for name in vel_names:
            j = self.free.index(name)
            v = max(abs(ref.amplitude[j] * ref.omega[j]), 0.5)
            velocity.append((j, _sets(spec.velocity.get(name, SetsSpec()), (-v, v),
                                      spec.default_velocity_count, 1.0)))
        return position, velocity


def _sets(spec: SetsSpec, default_range: tuple[float, float], default_count: int,
          gaussian_scale: float) -> FuzzySet:
    if spec.memberships:
        return FuzzySet(spec.memberships)
    lo, hi = spec.range if spec.range is not None else default_range
    return FuzzySet.uniform(lo, hi, spec.count or default_count, gaussian_scale=gaussian_scale)


def _err(desc_or_source, element: str, problem: str) -> PlantError:
    source = desc_or_source if isinstance(desc_or_source, str) else desc_or_source.source
    return PlantError(f"{source}: {element}: {problem}")


def _finite(values, source, element: str) -> None:
    for v in values:
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _err(source, element, f"expected finite numbers, got {v!r}")


def _validate(d: PlantDescription) -> None:
    if d.kind not in ("holonomic", "nonholonomic"):
        raise _err(d, "plant.kind", f"must be 'holonomic' or 'nonholonomic', got {d.kind!r}")
    if not d.joints:
        raise _err(d, "plant.joints", "at least one joint is needed")
    if len(set(d.joints)) != len(d.joints):
        raise _err(d, "plant.joints", "joint names must be unique")
    for f in d.free:
        if f not in d.joints:
            raise _err(d, "plant.free", f"free coordinate {f!r} is not one of plant.joints "
                                        f"{list(d.joints)}")
    if not d.free or len(set(d.free)) != len(d.free):
        raise _err(d, "plant.free", "name at least one free coordinate, each once")
    k = len(d.free)
    ref = d.reference
    for fld in ("amplitude", "omega", "phase", "offset"):
        vals = getattr(ref, fld)
        if len(vals) != k:
            raise _err(d, f"reference.{fld}", f"needs one value per free coordinate ({k}), "
                                             f"got {len(vals)}")
        _finite(vals, d, f"reference.{fld}")
    n = len(d.joints)
    for fld in ("high", "low"):
        vals = getattr(d.disturbance, fld)
        if len(vals) != n:
            raise _err(d, f"disturbance.{fld}", f"needs one value per joint ({n}), got {len(vals)}")
        _finite(vals, d, f"disturbance.{fld}")
    if not d.disturbance.period > 0:
        raise _err(d, "disturbance.period", f"must be > 0, got {d.disturbance.period}")
    g = d.gains
    _finite([g.p, g.k0, g.k_lambda, g.gamma, g.delta, *g.bounds.values()], d, "gains")
    if g.p <= 0 or g.k0 < 0 or g.k_lambda < 0 or g.gamma <= 0 or g.delta <= 0:
        raise _err(d, "gains", "need p > 0, k0 >= 0, k_lambda >= 0, gamma > 0, delta > 0")
    if any(b <= 0 for b in g.bounds.values()):
        raise _err(d, "gains.bounds", "every M_theta must be > 0")
    if g.projection not in ("smooth", "hard"):
        raise _err(d, "gains.projection", f"must be 'smooth' or 'hard', got {g.projection!r}")
    if not (math.isfinite(d.control_dt) and d.control_dt > 0):
        raise _err(d, "plant.control_dt", f"must be > 0, got {d.control_dt}")
    if not (math.isfinite(d.duration) and d.duration > 0):
        raise _err(d, "plant.duration", f"must be > 0, got {d.duration}")
    for side, sets in (("position", d.fuzzy.position), ("velocity", d.fuzzy.velocity)):
        for name, s in sets.items():
            if name not in d.free:
                raise _err(d, f"fuzzy.{side}.{name}", f"{name!r} is not a free coordinate "
                                                      f"{list(d.free)}")
            if s.range is not None and not (len(s.range) == 2 and s.range[0] < s.range[1]):
                raise _err(d, f"fuzzy.{side}.{name}.range", f"needs [low, high] with low < high, "
                                                            f"got {list(s.range)}")
            if s.count is not None and (not isinstance(s.count, int) or s.count < 2):
                raise _err(d, f"fuzzy.{side}.{name}.count", f"needs an integer >= 2, got {s.count!r}")
    if d.kind == "holonomic":
        h = d.holonomic
        if h is None or not h.equalities:
            raise _err(d, "constraint.equalities", "a holonomic plant names its equality constraints")
        if len(h.lambda_d) != len(h.equalities):
            raise _err(d, "constraint.lambda_d", f"needs one value per equality "
                                                 f"({len(h.equalities)}), got {len(h.lambda_d)}")
        _finite(h.lambda_d, d, "constraint.lambda_d")
        if h.units not in ("mujoco", "length_squared"):
            raise _err(d, "constraint.units", f"must be 'mujoco' or 'length_squared', got {h.units!r}")
        if h.targets is not None and len(h.targets) != len(h.equalities):
            raise _err(d, "constraint.targets", f"needs one value per equality "
                                                f"({len(h.equalities)}), got {len(h.targets)}")
        if not isinstance(h.project_initial, bool):
            raise _err(d, "constraint.project_initial", f"must be true or false, got "
                                                        f"{h.project_initial!r}")
        if h.geometry not in ("measured", "nominal"):
            raise _err(d, "constraint.geometry", f"must be 'measured' or 'nominal', got {h.geometry!r}")
        if len(d.actuators) != n:
            raise _err(d, "plant.actuators", f"Theorem 3.1 needs every joint actuated (B = I): "
                                             f"{n} joints, {len(d.actuators)} actuators")
    else:
        nh = d.nonholonomic
        if nh is None or not nh.contacts:
            raise _err(d, "contacts", "a nonholonomic plant names its rolling contacts")
        if len(d.actuators) != k:
            raise _err(d, "plant.actuators", f"AN2 needs one actuator per free coordinate: "
                                             f"{k} free, {len(d.actuators)} actuators")


# ----------------------------------------------------------------------------- TOML loading

_TOP = {"plant", "constraint", "contacts", "reference", "disturbance", "fuzzy", "gains"}
_PLANT = {"name", "mjcf", "kind", "joints", "actuators", "free", "keyframe", "control_dt",
          "duration", "regressor"}


def _take(table: dict, allowed: set[str], where: str, source: str) -> dict:
    if not isinstance(table, dict):
        raise _err(source, where, "must be a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise _err(source, where, f"unknown field(s) {unknown}; allowed: {sorted(allowed)}")
    return table


def _need(table: dict, key: str, where: str, source: str):
    if key not in table:
        raise _err(source, f"{where}.{key}", "is required")
    return table[key]


def _floats(value, where: str, source: str) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise _err(source, where, f"expected a list of numbers, got {value!r}")
    _finite(value, source, where)
    return tuple(float(v) for v in value)


def _names(value, where: str, source: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _err(source, where, f"expected a list of names, got {value!r}")
    return tuple(value)


def _sets_spec(table: dict, where: str, source: str) -> SetsSpec:
    _take(table, {"sets", "range", "count"}, where, source)
    ms = []
    for i, m in enumerate(table.get("sets", [])):
        _take(m, {"shape", "center", "slope", "label"}, f"{where}.sets[{i}]", source)
        try:
            ms.append(Membership(str(_need(m, "shape", f"{where}.sets[{i}]", source)),
                                 float(_need(m, "center", f"{where}.sets[{i}]", source)),
                                 float(_need(m, "slope", f"{where}.sets[{i}]", source)),
                                 str(m.get("label", ""))))
        except (TypeError, ValueError) as err:
            if isinstance(err, PlantError):
                raise
            raise _err(source, f"{where}.sets[{i}]", str(err)) from None
    rng = table.get("range")
    if rng is not None:
        rng = _floats(rng, f"{where}.range", source)
        if len(rng) != 2:
            raise _err(source, f"{where}.range", f"needs [low, high], got {list(rng)}")
    return SetsSpec(tuple(ms), rng, table.get("count"))


def load_description(path: str | Path) -> PlantDescription:
    """Read a plant description from a TOML file (format: ``docs/plants.md``)."""
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise PlantError(f"{source}: plant description not found")
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise PlantError(f"{source}: not valid TOML: {err}") from None
    _take(doc, _TOP, "top level", source)
    plant = _take(_need(doc, "plant", "file", source), _PLANT, "plant", source)
    kind = _need(plant, "kind", "plant", source)
    mjcf = path.parent / str(_need(plant, "mjcf", "plant", source))
    ref = _take(_need(doc, "reference", "file", source), {"amplitude", "omega", "phase", "offset"},
                "reference", source)
    free = _names(_need(plant, "free", "plant", source), "plant.free", source)
    k = len(free)

    def ref_field(key: str, default: float) -> tuple[float, ...]:
        return _floats(ref[key], f"reference.{key}", source) if key in ref else (default,) * k

    reference = ReferenceSpec(_floats(_need(ref, "amplitude", "reference", source),
                                      "reference.amplitude", source),
                              ref_field("omega", 1.0), ref_field("phase", 0.0),
                              ref_field("offset", 0.0))
    joints = _names(_need(plant, "joints", "plant", source), "plant.joints", source)
    dist = _take(doc.get("disturbance", {}), {"high", "low", "period"}, "disturbance", source)
    zeros = [0.0] * len(joints)
    disturbance = DisturbanceSpec(_floats(dist.get("high", zeros), "disturbance.high", source),
                                  _floats(dist.get("low", zeros), "disturbance.low", source),
                                  float(dist.get("period", 2 * math.pi)))
    gains_t = _take(doc.get("gains", {}), {"p", "k0", "k_lambda", "gamma", "bounds", "delta",
                                           "projection"}, "gains", source)
    gains = GainsSpec()
    changes = {k2: v for k2, v in gains_t.items() if k2 != "bounds"}
    if "bounds" in gains_t:
        b = _take(gains_t["bounds"], {"ML", "CL", "GL", "MR", "CR", "GR", "Theta", "masses", "inertia"},
                  "gains.bounds", source)
        changes["bounds"] = {kk: float(vv) for kk, vv in b.items()}
    try:
        gains = replace(gains, **changes)
    except TypeError as err:
        raise _err(source, "gains", str(err)) from None
    fz = _take(doc.get("fuzzy", {}), {"position", "velocity", "default_position_count",
                                      "default_velocity_count"}, "fuzzy", source)
    fuzzy = FuzzySpec(
        {n: _sets_spec(t, f"fuzzy.position.{n}", source) for n, t in fz.get("position", {}).items()},
        {n: _sets_spec(t, f"fuzzy.velocity.{n}", source) for n, t in fz.get("velocity", {}).items()},
        int(fz.get("default_position_count", 5)), int(fz.get("default_velocity_count", 3)))
    holonomic = nonholonomic = None
    if kind == "holonomic":
        c = _take(_need(doc, "constraint", "file", source),
                  {"equalities", "lambda_d", "units", "geometry", "perturbation", "targets",
                   "project_initial"}, "constraint", source)
        pert = _floats(c.get("perturbation", [0.0, 0.0]), "constraint.perturbation", source)
        if len(pert) != 2:
            raise _err(source, "constraint.perturbation", "needs [amplitude, omega]")
        holonomic = HolonomicSpec(
            _names(_need(c, "equalities", "constraint", source), "constraint.equalities", source),
            _floats(_need(c, "lambda_d", "constraint", source), "constraint.lambda_d", source),
            c.get("units", "mujoco"), c.get("geometry", "measured"), (pert[0], pert[1]),
            _floats(c["targets"], "constraint.targets", source) if "targets" in c else None,
            c.get("project_initial", False))
    elif kind == "nonholonomic":
        c = _take(_need(doc, "contacts", "file", source), {"pairs"}, "contacts", source)
        pairs = _need(c, "pairs", "contacts", source)
        if not isinstance(pairs, list) or not all(
                isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p)
                for p in pairs):
            raise _err(source, "contacts.pairs", "expected a list of [wheel geom, ground geom] pairs")
        nonholonomic = NonholonomicSpec(tuple((p[0], p[1]) for p in pairs))
    try:
        return PlantDescription(
            name=str(_need(plant, "name", "plant", source)), mjcf=mjcf, kind=kind, joints=joints,
            actuators=_names(_need(plant, "actuators", "plant", source), "plant.actuators", source),
            free=free, reference=reference, disturbance=disturbance, gains=gains, fuzzy=fuzzy,
            holonomic=holonomic, nonholonomic=nonholonomic,
            keyframe=plant.get("keyframe", "initial"),
            control_dt=float(plant.get("control_dt", 1e-3)),
            duration=float(plant.get("duration", 20.0)),
            regressor=plant.get("regressor"), source=source)
    except (TypeError, ValueError) as err:
        if isinstance(err, PlantError):
            raise
        raise _err(source, "plant", str(err)) from None
