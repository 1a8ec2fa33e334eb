"""TOML files to specs. A file may hold any of the tables ``[plant]``, ``[task]``,
``[controller]``; each loads into its own spec (``docs/plants.md`` documents every field).

Every mistake raises :class:`afc_mj.specs.errors.SpecError` with one line naming the file,
the dotted field and what is expected. Nothing is coerced: booleans are not numbers, counts
are integers, unknown fields are errors.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..control.fuzzy import Membership
from .controller import LAWS, AdaptationSpec, ControllerSpec, Gains, PartitionSpec, SetsSpec, SlidingSpec
from .errors import SpecError, spec_error
from .plant import (
    KINDS,
    SURFACES,
    HolonomicConstraint,
    MobileConstraint,
    PlantSpec,
    RollingConstraint,
    SurfaceConstraint,
)
from .task import DisturbanceSpec, InitialState, NoiseSpec, ReferenceSpec, SurfaceSpec, TaskSpec


class _Table:
    """One TOML table with its dotted path, handing out typed fields."""

    def __init__(self, data: Any, where: str, source: str, allowed: set[str]):
        self.where, self.source = where, source
        if not isinstance(data, dict):
            raise spec_error(source, where, f"must be a table, got {data!r}")
        unknown = sorted(set(data) - allowed)
        if unknown:
            at = unknown[0] if where == "file" else f"{where}.{unknown[0]}"
            raise spec_error(source, at, f"unknown field; allowed in "
                             f"[{where}]: {', '.join(sorted(allowed))}")
        self.data = data

    def _at(self, key: str) -> str:
        return key if self.where == "file" else f"{self.where}.{key}"

    def has(self, key: str) -> bool:
        return key in self.data

    def err(self, key: str, problem: str) -> SpecError:
        return spec_error(self.source, self._at(key), problem)

    def _get(self, key: str, default, required: bool):
        if key not in self.data:
            if required:
                raise self.err(key, "is required")
            return default, False
        return self.data[key], True

    def table(self, key: str, allowed: set[str], *, required: bool = False) -> _Table | None:
        v, found = self._get(key, None, required)
        return _Table(v, self._at(key), self.source, allowed) if found else None


    def number(self, key: str, default=None, *, required: bool = False) -> float:
        v, found = self._get(key, default, required)
        if not found:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.err(key, f"expected a finite number, got {v!r}")
        return float(v)

    def integer(self, key: str, default=None, *, required: bool = False) -> int:
        v, found = self._get(key, default, required)
        if found and (isinstance(v, bool) or not isinstance(v, int)):
            raise self.err(key, f"expected an integer, got {v!r}")
        return v

    def boolean(self, key: str, default: bool) -> bool:
        v, found = self._get(key, default, False)
        if found and not isinstance(v, bool):
            raise self.err(key, f"expected true or false, got {v!r}")
        return v

    def string(self, key: str, default=None, *, required: bool = False, choices=None) -> str:
        v, found = self._get(key, default, required)
        if not found:
            return v
        if not isinstance(v, str) or not v:
            raise self.err(key, f"expected a non-empty string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.err(key, f"must be one of {', '.join(repr(c) for c in choices)}, got {v!r}")
        return v

    def numbers(self, key: str, default=None, *, required: bool = False) -> tuple[float, ...]:
        v, found = self._get(key, default, required)
        if not found:
            return v
        if not isinstance(v, list) or not v:
            raise self.err(key, f"expected a non-empty list of numbers, got {v!r}")
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise self.err(key, f"expected finite numbers, got {x!r}")
        return tuple(float(x) for x in v)

    def names(self, key: str, *, required: bool = True) -> tuple[str, ...]:
        v, found = self._get(key, None, required)
        if not found:
            return ()
        if not isinstance(v, list) or not v or not all(isinstance(x, str) and x for x in v):
            raise self.err(key, f"expected a non-empty list of names, got {v!r}")
        return tuple(v)


def read_toml(path: str | Path) -> tuple[dict, str]:
    """The parsed document and its source name; one-line errors for missing or bad files."""
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise SpecError(f"{source}: file not found")
    try:
        return tomllib.loads(path.read_text()), source
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"{source}: not valid TOML: {' '.join(str(err).split())}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SpecError(f"{source}: cannot read: {err}") from None


_TOP = {"plant", "task", "controller"}


def _document(path: str | Path) -> tuple[_Table, Path, str]:
    doc, source = read_toml(path)
    return _Table(doc, "file", source, _TOP), Path(path), source


# ----------------------------------------------------------------------------- plant

_PLANT = {"name", "mjcf", "kind", "joints", "actuators", "free", "keyframe", "control_dt",
          "regressor", "constraint", "contacts", "scale", "actuation"}
MENAGERIE = "menagerie:"  # an mjcf naming a MuJoCo Menagerie robot (afc_mj.physics.menagerie)


def parse_plant(doc: _Table, path: Path) -> PlantSpec:
    t = doc.table("plant", _PLANT, required=True)
    kind = t.string("kind", required=True, choices=KINDS)
    if kind == "holonomic":
        if t.has("contacts"):
            raise t.err("contacts", "a holonomic plant has [plant.constraint], not contacts")
        constraint: HolonomicConstraint | RollingConstraint | MobileConstraint = _holonomic(t)
    elif kind == "nonholonomic":
        if t.has("constraint"):
            raise t.err("constraint", "a nonholonomic plant has [plant.contacts], not constraint")
        constraint = _rolling(t)
    else:  # both: the rolling base and the holonomic constraint (afc_mj.physics.mobile)
        if not (t.has("constraint") and t.has("contacts")):
            raise t.err("contacts" if t.has("constraint") else "constraint",
                        "a mobile plant has both [plant.contacts] and [plant.constraint]")
        constraint = MobileConstraint(holonomic=_holonomic(t), rolling=_rolling(t))
    keyframe = t.data.get("keyframe", "initial")
    if keyframe is not False:
        keyframe = t.string("keyframe", "initial")
    else:
        keyframe = None
    mjcf = t.string("mjcf", required=True)
    return PlantSpec(
        name=t.string("name", required=True),
        mjcf=Path(mjcf) if mjcf.startswith(MENAGERIE) else path.parent / mjcf,
        actuation=t.string("actuation", "mjcf", choices=("mjcf", "torque")),
        kind=kind, joints=t.names("joints"), actuators=t.names("actuators"),
        free=t.names("free"), constraint=constraint, keyframe=keyframe,
        control_dt=t.number("control_dt", 1e-3), regressor=t.string("regressor"),
        scale=_scale(t), source=t.source)


def _holonomic(t: _Table) -> HolonomicConstraint:
    c = t.table("constraint", {"equalities", "units", "geometry", "targets",
                               "project_initial", "surface"}, required=True)
    surface = None
    if c.has("surface"):
        u = c.table("surface", {"site", "shape", "centre", "radius", "normal", "direction",
                                "solref", "solimp"}, required=True)
        surface = SurfaceConstraint(
            site=u.string("site", required=True),
            shape=u.string("shape", required=True, choices=SURFACES),
            centre=u.numbers("centre", required=True), radius=u.number("radius", None),
            normal=u.numbers("normal"), direction=u.numbers("direction"),
            solref=u.numbers("solref"), solimp=u.numbers("solimp"))
    return HolonomicConstraint(
        equalities=c.names("equalities", required=surface is None),
        units=c.string("units", "mujoco", choices=("mujoco", "length_squared")),
        geometry=c.string("geometry", "measured", choices=("measured", "nominal")),
        targets=c.numbers("targets"),
        project_initial=c.boolean("project_initial", False), surface=surface)


def _rolling(t: _Table) -> RollingConstraint:
    c = t.table("contacts", {"pairs"}, required=True)
    pairs = c.data.get("pairs")
    if not isinstance(pairs, list) or not pairs or not all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) and x for x in p)
            for p in pairs):
        raise c.err("pairs", f"expected a list of [wheel geom, ground geom] pairs, got {pairs!r}")
    return RollingConstraint(tuple((p[0], p[1]) for p in pairs))


def _scale(t: _Table) -> tuple[tuple[str, float], ...]:
    raw = t.data.get("scale", {})
    if not isinstance(raw, dict):
        raise t.err("scale", f"must be a table of '<body>.mass' = factor, got {raw!r}")
    s = _Table(raw, "plant.scale", t.source, set(raw))
    out = []
    for body, v in raw.items():
        if isinstance(v, dict):  # `link1.mass = 1.3` parses as a nested table
            inner = _Table(v, f"plant.scale.{body}", t.source, {"mass", "inertia"})
            out += [(f"{body}.{fld}", inner.number(fld)) for fld in v]
        else:
            out.append((body, s.number(body)))
    return tuple(out)


# ----------------------------------------------------------------------------- task

_TASK = {"name", "duration", "window", "lambda_d", "reference", "disturbance", "surface", "initial",
         "noise", "delay", "torque_limit"}


def parse_task(doc: _Table, default_name: str) -> TaskSpec:
    t = doc.table("task", _TASK, required=True)
    r = t.table("reference", {"amplitude", "omega", "phase", "offset"}, required=True)
    amp = r.numbers("amplitude", required=True)
    k = len(amp)
    reference = ReferenceSpec(amp, r.numbers("omega", (1.0,) * k), r.numbers("phase", (0.0,) * k),
                              r.numbers("offset", (0.0,) * k))
    d = t.table("disturbance", {"high", "low", "period"}, required=True)
    disturbance = DisturbanceSpec(d.numbers("high", required=True), d.numbers("low", required=True),
                                  d.number("period", 2 * math.pi))
    s = t.table("surface", {"amplitude", "omega"})
    surface = SurfaceSpec() if s is None else SurfaceSpec(s.number("amplitude", required=True),
                                                          s.number("omega", required=True))
    i = t.table("initial", {"q", "qd"})
    initial = InitialState() if i is None else InitialState(i.numbers("q"), i.numbers("qd"))
    nz = t.table("noise", {"q", "qd", "lam", "seed"})
    noise = NoiseSpec() if nz is None else NoiseSpec(nz.number("q", 0.0), nz.number("qd", 0.0),
                                                     nz.number("lam", 0.0), nz.integer("seed", 0))
    lim = t.data.get("torque_limit")
    torque_limit = lim if isinstance(lim, str) else t.numbers("torque_limit")
    return TaskSpec(name=t.string("name", default_name), reference=reference,
                    disturbance=disturbance, lambda_d=t.numbers("lambda_d"), surface=surface,
                    initial=initial, duration=t.number("duration", 20.0),
                    window=t.number("window"), noise=noise, delay=t.integer("delay", 0),
                    torque_limit=torque_limit, source=t.source)


# ----------------------------------------------------------------------------- controller

_CONTROLLER = {"name", "law", "force_mode", "gains", "adaptation", "partition", "sliding"}
_BOUND_GROUPS = {"ML", "CL", "GL", "MR", "CR", "GR", "Theta", "masses", "inertia"}


def _sets(t: _Table) -> SetsSpec:
    ms = []
    raw = t.data.get("sets", [])
    if t.has("sets") and (not isinstance(raw, list) or not raw):
        raise t.err("sets", f"expected a non-empty list of membership tables, got {raw!r}")
    for j, m in enumerate(raw):
        mt = _Table(m, f"{t.where}.sets[{j}]", t.source, {"shape", "center", "slope", "label"})
        try:
            ms.append(Membership(mt.string("shape", required=True, choices=("sigmoid", "gaussian")),
                                 mt.number("center", required=True),
                                 mt.number("slope", required=True), mt.string("label", "")))
        except SpecError:
            raise
        except ValueError as err:
            raise spec_error(t.source, mt.where, str(err)) from None
    rng = t.numbers("range")
    if rng is not None and len(rng) != 2:
        raise t.err("range", f"needs [low, high], got {list(rng)}")
    if ms and (rng is not None or t.has("count")):
        raise t.err("sets", "give either explicit sets or range/count, not both")
    return SetsSpec(tuple(ms), rng, t.integer("count"))


def parse_controller(doc: _Table, default_law: str | None = None) -> ControllerSpec:
    t = doc.table("controller", _CONTROLLER, required=True)
    g = t.table("gains", {"p", "k0", "k_lambda"})
    gains = Gains() if g is None else Gains(g.number("p", Gains.p), g.number("k0", Gains.k0),
                                            g.number("k_lambda", Gains.k_lambda))
    a = t.table("adaptation", {"gamma", "projection", "delta", "bounds"})
    adaptation = AdaptationSpec()
    if a is not None:
        b = a.table("bounds", _BOUND_GROUPS)
        bounds = () if b is None else tuple((k, b.number(k)) for k in b.data)
        adaptation = AdaptationSpec(a.number("gamma", AdaptationSpec.gamma),
                                    a.string("projection", "smooth", choices=("smooth", "hard")),
                                    a.number("delta", AdaptationSpec.delta), bounds)
    p = t.table("partition", {"position", "velocity", "default_position_count",
                              "default_velocity_count"})
    partition = PartitionSpec()
    if p is not None:
        sides = {}
        for side in ("position", "velocity"):
            s = p.table(side, set(p.data.get(side, {}) if isinstance(p.data.get(side), dict) else ()))
            sides[side] = () if s is None else tuple(
                (name, _sets(_Table(v, f"{s.where}.{name}", s.source, {"sets", "range", "count"})))
                for name, v in s.data.items())
        partition = PartitionSpec(sides["position"], sides["velocity"],
                                  p.integer("default_position_count", 5),
                                  p.integer("default_velocity_count", 3))
    sl = t.table("sliding", {"eta", "phi"})
    sliding = SlidingSpec() if sl is None else SlidingSpec(sl.number("eta", SlidingSpec.eta),
                                                           sl.number("phi", SlidingSpec.phi))
    law = t.string("law", default_law, required=default_law is None, choices=LAWS)
    return ControllerSpec(law=law, gains=gains, adaptation=adaptation, partition=partition,
                          sliding=sliding,
                          force_mode=t.string("force_mode", "implicit",
                                              choices=("implicit", "literal")),
                          name=t.string("name", ""), source=t.source)


# ----------------------------------------------------------------------------- files


@dataclass(frozen=True)
class SpecFile:
    """The specs one TOML file holds (each None when its table is absent) and its text."""

    path: Path
    text: str
    plant: PlantSpec | None
    task: TaskSpec | None
    controller: ControllerSpec | None


def load_file(path: str | Path) -> SpecFile:
    """Every table of one TOML file, each loaded into its spec."""
    doc, p, _ = _document(path)
    stem = p.stem
    return SpecFile(
        path=p, text=p.read_text(),
        plant=parse_plant(doc, p) if doc.has("plant") else None,
        task=parse_task(doc, stem) if doc.has("task") else None,
        controller=parse_controller(doc, "fuzzy") if doc.has("controller") else None)


def _one(path, table: str):
    f = load_file(path)
    spec = getattr(f, table)
    if spec is None:
        raise SpecError(f"{path}: {table}: the file has no [{table}] table")
    return spec


def load_plant(path: str | Path) -> PlantSpec:
    """The ``[plant]`` table of a TOML file."""
    return _one(path, "plant")


def load_task(path: str | Path) -> TaskSpec:
    """The ``[task]`` table of a TOML file."""
    return _one(path, "task")


def load_controller(path: str | Path) -> ControllerSpec:
    """The ``[controller]`` table of a TOML file (``law`` defaults to ``fuzzy``)."""
    return _one(path, "controller")
