"""A benchmark suite: cells (a bundled plant under one condition) and its version string.

A suite file (``suites/v1.toml``) has a ``[suite]`` table (name, run duration, evaluation
window, CVaR level, the normalizing law, the baselines), an optional ``[quick]`` table (the
tiny version ``--quick`` runs) and one ``[[cell]]`` table per cell::

    [[cell]]
    plant = "arm_circle"          # a bundled plant's name, or a .toml path (relative to the suite)
    condition = "model_error"     # one of CONDITIONS
    name = "model_error"          # optional (default: the condition); the cell's id is plant/name
    bodies = ["link1", "link2"]   # the condition's own fields (CONDITIONS)
    spread = 0.3
    draws = 32
    seed = 1
    metrics = [...]               # optional (default: every metric the plant's kind has)
    duration = 10.0               # optional (default: [suite] duration)

Each cell starts from the plant's own task and controller settings: the plant file's
``[task]`` and ``[controller]``, or the paper's (Case 2 / Case 7) for ``arm_circle`` and
``wheel`` (:func:`afc_mj.run.commands.plant_specs`), with the suite's duration and window.
The condition then changes the task or the plant:

* ``nominal``: nothing.
* ``perturbed_surface`` (equality plants): the surface moves, ``dphi = amplitude sin(omega t)``.
* ``disturbance``: the square waves are multiplied by ``scale``.
* ``model_error``: ``draws`` plants whose bodies' masses and inertias are each multiplied by
  one factor drawn uniformly from ``[1 - spread, 1 + spread]`` (``numpy.random.default_rng(seed)``,
  one row of factors per draw, in ``bodies`` order): ``PlantSpec.scale``, unknown to the laws.
* ``sensor_noise``: Gaussian noise of standard deviations ``q``, ``qd``, ``lam`` on what the
  controller sees (``TaskSpec.noise``, ``seed``); with the optional ``draws`` (default 1), draw
  ``k`` is the same cell with the noise seed ``seed + k`` (the noise's Monte Carlo draws).
* ``saturation``: ``torque_limit`` per actuator (``TaskSpec.torque_limit``).
* ``contact_force``: another desired multiplier ``lambda_d`` (holonomic and unilateral plants).

The ``[suite]`` table's optional ``score`` chooses the combination (:data:`SCORES`):
``"tracking"`` (the default, suite v1's: the tracking ratio to the reference law) or
``"multi_axis"`` (suite v2's: the geometric mean of the tracking, force, effort and smoothness
ratios; :mod:`afc_mj.suite.scorecard`).

The version (:attr:`Suite.version`) is ``<name>-<10 hex digits>``: the SHA-256 of the
canonical JSON of the suite's settings (with the MuJoCo minor version, :func:`engine_version`)
and of every cell with its defaults filled in. A key that v1 does not have (``score``, a
``sensor_noise`` cell's ``draws``) is hashed only when the file gives it, so v1's version does
not move with the fields added after it. Changing
any cell (a value, a metric, the order, a cell more or less) changes it; comments and layout
do not. ``--quick`` and a cell selection run another set of cells, so they have their own
version (the full suite's stays in :attr:`Suite.base_version`).
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ..files import is_path
from ..specs.controller import LAWS
from ..specs.errors import SpecError
from ..specs.toml import read_toml

CONDITIONS: dict[str, dict[str, str]] = {
    "nominal": {},
    "perturbed_surface": {"amplitude": "number", "omega": "number"},
    "disturbance": {"scale": "positive"},
    "model_error": {"bodies": "names", "spread": "fraction", "draws": "count", "seed": "seed"},
    "sensor_noise": {"q": "nonnegative", "qd": "nonnegative", "lam": "nonnegative", "seed": "seed",
                     "draws": "count"},
    "saturation": {"torque_limit": "positives"},
    "contact_force": {"lambda_d": "numbers"},
}
# Optional fields of a condition (absent: not in the cell's params, nor in the version).
OPTIONAL = {("sensor_noise", "draws")}
# Conditions with Monte Carlo draws (``draws``: model errors, noise seeds).
DRAWN = ("model_error", "sensor_noise")
# The ways of combining a cell's metrics into its score (``[suite] score``).
SCORES = ("tracking", "multi_axis")
# Which conditions fit which kind of plant.
CONDITION_KINDS = {
    "perturbed_surface": ("holonomic",),
    "contact_force": ("holonomic", "unilateral"),
}
# Metric -> the plant kinds it applies to, in the scorecard's order.
METRICS: dict[str, tuple[str, ...]] = {
    "rms_err": ("holonomic", "nonholonomic", "unilateral", "mobile"),
    "max_err": ("holonomic", "nonholonomic", "unilateral", "mobile"),
    "force_err": ("holonomic", "unilateral", "mobile"),
    "effort": ("holonomic", "nonholonomic", "unilateral", "mobile"),
    "peak_effort": ("holonomic", "nonholonomic", "unilateral", "mobile"),
    "smoothness": ("holonomic", "nonholonomic", "unilateral", "mobile"),
    "violation": ("holonomic", "unilateral", "mobile"),
    "slip": ("nonholonomic", "mobile"),
    "friction_ratio": ("nonholonomic", "mobile"),
    "failure_rate": ("holonomic", "nonholonomic", "unilateral", "mobile"),
    "cvar_rms_err": ("holonomic", "nonholonomic", "unilateral", "mobile"),
    "contact_fraction": ("unilateral",),
    "max_gap": ("unilateral",),
}
# The metrics of suite v1: a cell of a suite without ``score`` scores these by default (the
# later ones are named in ``metrics`` or come with ``score = "multi_axis"``), so v1's version
# does not move.
V1_METRICS = ("rms_err", "max_err", "force_err", "effort", "failure_rate", "cvar_rms_err",
              "contact_fraction", "max_gap")
DEFAULT_BASELINES = ("fuzzy", "pd", "regressor")  # suite v1's: a suite without ``baselines``
_SUITE_KEYS = {"name", "description", "duration", "window", "alpha", "reference", "baselines", "score"}
_QUICK_KEYS = {"duration", "window", "draws"}
_CELL_KEYS = {"plant", "condition", "name", "metrics", "duration"}


@dataclass(frozen=True)
class Cell:
    """One cell: a plant under one condition, the metrics it scores, its runs' duration and
    evaluation window (s) and its number of draws (Monte Carlo; 1 unless ``model_error``)."""

    plant: str
    condition: str
    name: str
    params: dict[str, Any]
    metrics: tuple[str, ...]
    duration: float
    window: float
    kind: str
    plant_file: str

    @property
    def id(self) -> str:
        return f"{self.plant}/{self.name}"

    @property
    def draws(self) -> int:
        return int(self.params.get("draws", 1)) if self.condition in DRAWN else 1

    def definition(self) -> dict[str, Any]:
        """The canonical definition (what the version hashes)."""
        return {"plant": self.plant, "condition": self.condition, "name": self.name,
                "params": {k: _canon(v) for k, v in sorted(self.params.items())},
                "metrics": list(self.metrics), "duration": self.duration, "window": self.window,
                "draws": self.draws}

    def scale_factors(self) -> list[list[float]]:
        """``model_error``: one row of body factors per draw (module docstring)."""
        if self.condition != "model_error":
            return [[]]
        p = self.params
        rng = np.random.default_rng(int(p["seed"]))
        f = rng.uniform(1.0 - p["spread"], 1.0 + p["spread"], size=(int(p["draws"]), len(p["bodies"])))
        return [[float(x) for x in row] for row in f]


@dataclass(frozen=True)
class Suite:
    """A loaded suite (module docstring)."""

    name: str
    path: Path
    description: str
    duration: float
    window: float
    alpha: float
    reference: str
    baselines: tuple[str, ...]
    cells: tuple[Cell, ...]
    quick: bool = False
    selected: bool = False
    base_version: str = ""
    quick_settings: dict[str, Any] = field(default_factory=dict)
    score_given: str | None = None  # ``[suite] score`` as written (None: absent, "tracking")

    @property
    def score(self) -> str:
        """How a cell's metrics combine into its score (:data:`SCORES`)."""
        return self.score_given or "tracking"

    @property
    def version(self) -> str:
        return suite_version(self.name, self.settings(), self.cells)

    def settings(self) -> dict[str, Any]:
        out = {"name": self.name, "alpha": self.alpha, "reference": self.reference,
               "baselines": list(self.baselines), "quick": self.quick,
               "engine": engine_version()}
        if self.score_given is not None:  # absent in v1: its version stays
            out["score"] = self.score_given
        return out


def _canon(v):
    return [_canon(x) for x in v] if isinstance(v, tuple | list) else v


def engine_version() -> str:
    """The physics engine the scores come from: ``"mujoco-<major>.<minor>"``.

    Part of the suite's version, so scores from different MuJoCo minor versions (whose solvers
    may step differently) never share a version; patch releases are taken as comparable.
    """
    major, minor = mujoco.__version__.split(".")[:2]
    return f"mujoco-{major}.{minor}"


def suite_version(name: str, settings: dict[str, Any], cells) -> str:
    blob = json.dumps({"settings": settings, "cells": [c.definition() for c in cells]},
                      sort_keys=True, separators=(",", ":"))
    return f"{name}-{hashlib.sha256(blob.encode()).hexdigest()[:10]}"


def suites_folder() -> Path:
    """The bundled suites: the package ``afc_mj.suites`` when installed, else ``suites/``."""
    try:
        return Path(str(resources.files("afc_mj.suites")))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "suites"


def bundled_suites() -> dict[str, Path]:
    folder = suites_folder()
    return {p.stem: p for p in sorted(folder.glob("*.toml"))} if folder.is_dir() else {}


def resolve_suite(text: str | Path) -> Path:
    """A suite file from a bundled suite's name (``v1``) or a ``.toml`` path."""
    s = str(text)
    if is_path(s):
        return Path(s)
    known = bundled_suites()
    if s in known:
        return known[s]
    raise SpecError(f"{s}: --suite: no bundled suite of that name (known: {', '.join(known) or 'none'}; "
                    "or give a .toml path)")


# ----------------------------------------------------------------------------- checks


def _err(src: str, where: str, problem: str) -> SpecError:
    return SpecError(f"{src}: {where}: {problem}")


def _number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)


def _check_value(src: str, where: str, kind: str, v):
    if kind in ("number", "positive", "nonnegative", "fraction"):
        if not _number(v):
            raise _err(src, where, f"expected a finite number, got {v!r}")
        v = float(v)
        if kind == "positive" and not v > 0:
            raise _err(src, where, f"must be > 0, got {v}")
        if kind == "nonnegative" and not v >= 0:
            raise _err(src, where, f"must be >= 0, got {v}")
        if kind == "fraction" and not 0 < v < 1:
            raise _err(src, where, f"must be in (0, 1), got {v}")
        return v
    if kind in ("count", "seed"):
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if kind == "count" else 0):
            raise _err(src, where, f"expected an integer >= {1 if kind == 'count' else 0}, got {v!r}")
        return v
    if kind == "names":
        if not isinstance(v, list) or not v or not all(isinstance(x, str) and x for x in v):
            raise _err(src, where, f"expected a non-empty list of names, got {v!r}")
        return tuple(v)
    if kind in ("numbers", "positives"):
        if not isinstance(v, list) or not v or not all(_number(x) for x in v):
            raise _err(src, where, f"expected a non-empty list of finite numbers, got {v!r}")
        if kind == "positives" and min(v) <= 0:
            raise _err(src, where, f"limits must be > 0, got {v}")
        return tuple(float(x) for x in v)
    raise AssertionError(kind)


def _table(src: str, where: str, data, allowed: set[str]) -> dict:
    if not isinstance(data, dict):
        raise _err(src, where, f"must be a table, got {data!r}")
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise _err(src, f"{where}.{unknown[0]}", f"unknown field; allowed in [{where}]: "
                   f"{', '.join(sorted(allowed))}")
    return data


def plant_kind(plant_file: str) -> str:
    """``holonomic``, ``nonholonomic``, ``unilateral`` or ``mobile`` (a rolling base with a
    holonomic constraint, :mod:`afc_mj.physics.mobile`) for a plant (name or path)."""
    from ..physics.unilateral import is_unilateral
    from ..run.commands import bundled_plant

    spec = bundled_plant(plant_file)
    return "unilateral" if is_unilateral(spec) else spec.kind


def _cell(src: str, k: int, raw, base_dir: Path, duration: float, window: float,
          default_metrics: tuple[str, ...] = V1_METRICS) -> Cell:
    where = f"cell[{k}]"
    if not isinstance(raw, dict):
        raise _err(src, where, f"must be a table, got {raw!r}")
    cond = raw.get("condition")
    if cond not in CONDITIONS:
        raise _err(src, f"{where}.condition", f"expected one of {', '.join(CONDITIONS)}, got {cond!r}")
    _table(src, where, raw, _CELL_KEYS | set(CONDITIONS[cond]))
    plant = raw.get("plant")
    if not isinstance(plant, str) or not plant:
        raise _err(src, f"{where}.plant", f"expected a bundled plant's name or a .toml path, got {plant!r}")
    plant_file = plant
    if is_path(plant):
        plant_file = str((base_dir / plant).resolve())
    try:
        kind = plant_kind(plant_file)
    except SpecError as err:
        raise _err(src, f"{where}.plant", str(err)) from None
    allowed = CONDITION_KINDS.get(cond)
    if allowed and kind not in allowed:
        raise _err(src, f"{where}.condition", f"{cond!r} needs a {' or '.join(allowed)} plant; "
                   f"{plant!r} is {kind}")
    params = {}
    for key, vkind in CONDITIONS[cond].items():
        if key not in raw and (cond, key) in OPTIONAL:
            continue
        if key not in raw:
            raise _err(src, f"{where}.{key}", f"is required for condition {cond!r}")
        params[key] = _check_value(src, f"{where}.{key}", vkind, raw[key])
    name = raw.get("name", cond)
    if not isinstance(name, str) or not name or "/" in name or "\\" in name:
        raise _err(src, f"{where}.name", f"expected a plain name, got {name!r}")
    if "metrics" in raw:
        metrics = _check_value(src, f"{where}.metrics", "names", raw["metrics"])
        for m in metrics:
            if m not in METRICS:
                raise _err(src, f"{where}.metrics", f"unknown metric {m!r}; known: {', '.join(METRICS)}")
            if kind not in METRICS[m]:
                raise _err(src, f"{where}.metrics", f"{m!r} does not apply to a {kind} plant")
    else:
        metrics = tuple(m for m, kinds in METRICS.items() if kind in kinds and m in default_metrics)
    dur = _check_value(src, f"{where}.duration", "positive", raw["duration"]) if "duration" in raw \
        else duration
    plant_label = Path(plant).stem if plant_file != plant else plant
    return Cell(plant=plant_label, condition=cond, name=name, params=params, metrics=tuple(metrics),
                duration=dur, window=min(window, dur), kind=kind, plant_file=plant_file)


def load_suite(text: str | Path, *, quick: bool = False) -> Suite:
    """Load and check a suite (a bundled name or a path); ``quick``: its ``[quick]`` version."""
    path = resolve_suite(text)
    doc, src = read_toml(path)
    _table(src, "file", doc, {"suite", "quick", "cell"})
    if "suite" not in doc:
        raise _err(src, "suite", "the file has no [suite] table")
    s = _table(src, "suite", doc["suite"], _SUITE_KEYS)
    name = s.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise _err(src, "suite.name", f"expected a non-empty string, got {name!r}")
    duration = _check_value(src, "suite.duration", "positive", s.get("duration", 10.0))
    window = _check_value(src, "suite.window", "positive", s.get("window", 2 * math.pi))
    alpha = _check_value(src, "suite.alpha", "fraction", s.get("alpha", 0.9))
    reference = s.get("reference", "pd")
    if reference not in LAWS:
        raise _err(src, "suite.reference", f"expected one of {', '.join(LAWS)}, got {reference!r}")
    baselines = _check_value(src, "suite.baselines", "names", s.get("baselines", list(DEFAULT_BASELINES)))
    score = s.get("score")
    if score is not None and score not in SCORES:
        raise _err(src, "suite.score", f"expected one of {', '.join(SCORES)}, got {score!r}")
    for b in baselines:
        if b not in LAWS:
            raise _err(src, "suite.baselines", f"expected built-in laws ({', '.join(LAWS)}), got {b!r}")
    if reference not in baselines:
        raise _err(src, "suite.reference", f"{reference!r} must be one of the baselines {list(baselines)}")
    q = _table(src, "quick", doc.get("quick", {}), _QUICK_KEYS)
    quick_settings = {"duration": _check_value(src, "quick.duration", "positive", q.get("duration", 0.3)),
                      "window": _check_value(src, "quick.window", "positive", q.get("window", 0.1)),
                      "draws": _check_value(src, "quick.draws", "count", q.get("draws", 2))}
    raw_cells = doc.get("cell", [])
    if not isinstance(raw_cells, list) or not raw_cells:
        raise _err(src, "cell", "the suite has no [[cell]] tables")
    default_metrics = tuple(METRICS) if score == "multi_axis" else V1_METRICS
    cells = [_cell(src, k, c, path.parent, duration, window, default_metrics)
             for k, c in enumerate(raw_cells)]
    seen: dict[str, int] = {}
    for k, c in enumerate(cells):
        if c.id in seen:
            raise _err(src, f"cell[{k}].name", f"cell id {c.id!r} is also cell[{seen[c.id]}]'s; give a "
                       "distinct name")
        seen[c.id] = k
    suite = Suite(name=name, path=path, description=str(s.get("description", "")), duration=duration,
                  window=window, alpha=alpha, reference=reference, baselines=tuple(baselines),
                  cells=tuple(cells), quick_settings=quick_settings, score_given=score)
    suite = replace(suite, base_version=suite.version)
    return make_quick(suite) if quick else suite


def make_quick(suite: Suite) -> Suite:
    """The suite's tiny version: ``[quick]`` duration and window, at most ``[quick]`` draws."""
    q = suite.quick_settings
    cells = []
    for c in suite.cells:
        params = dict(c.params)
        if c.condition in DRAWN and "draws" in params:
            params["draws"] = min(int(params["draws"]), int(q["draws"]))
        cells.append(replace(c, params=params, duration=q["duration"],
                             window=min(q["window"], q["duration"])))
    return replace(suite, cells=tuple(cells), quick=True)


def select(suite: Suite, patterns: list[str] | None = None, limit: int | None = None) -> Suite:
    """The cells whose id matches one of ``patterns`` (fnmatch), then the first ``limit``."""
    cells = list(suite.cells)
    if patterns:
        cells = [c for c in cells if any(fnmatch.fnmatchcase(c.id, p) for p in patterns)]
        if not cells:
            raise SpecError(f"{','.join(patterns)}: --cells: matches no cell of suite {suite.name!r} "
                            f"(ids look like {suite.cells[0].id!r})")
    if limit is not None:
        cells = cells[:limit]
    return replace(suite, cells=tuple(cells), selected=suite.selected or len(cells) != len(suite.cells))
