"""``ControllerSpec``: a law by name, its gains, its fuzzy partition and its adaptation
(update gain, projection, bounds). Nothing about the plant's parts or the task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from ..control.fuzzy import Membership
from .errors import check_name, spec_error

LAWS = ("fuzzy", "pd", "regressor")


@dataclass(frozen=True)
class Gains:
    """``p`` (1/s) of (16), ``k0`` of (23)/(48), ``k_lambda`` of (23) (holonomic only)."""

    p: float = 2.0
    k0: float = 20.0
    k_lambda: float = 40.0


@dataclass(frozen=True)
class AdaptationSpec:
    """Update law ``thetadot = Proj[-gamma Y^T v]``: gain ``gamma``, ``projection`` ``"smooth"``
    (35) with boundary layer ``delta`` or ``"hard"`` (22)/(47), and ``bounds``: ``M_theta``
    per parameter group, as ``(group, bound)`` pairs (``ML``, ``CL``, ``GL``; ``MR``, ``CR``,
    ``GR``; ``Theta`` for one group over all fuzzy weights; ``masses`` or ``inertia`` for the
    regressors)."""

    gamma: float = 10.0
    projection: Literal["smooth", "hard"] = "smooth"
    delta: float = 10.0
    bounds: tuple[tuple[str, float], ...] = ()

    def bound(self, group: str) -> float | None:
        return dict(self.bounds).get(group)


@dataclass(frozen=True)
class SetsSpec:
    """Fuzzy sets on one input: explicit ``memberships``, or ``count`` sets over ``range``.

    With neither, defaults come from the task's reference (Remark 6.1): position sets over
    ``offset +- 2 max(amplitude, 0.5)``, velocity sets over ``+- max(amplitude omega, 0.5)``.
    """

    memberships: tuple[Membership, ...] = ()
    range: tuple[float, float] | None = None
    count: int | None = None


@dataclass(frozen=True)
class PartitionSpec:
    """Fuzzy inputs by free-coordinate name: position sets feed ``y_m``, velocity sets ``y_c``.

    With nothing listed, every free coordinate gets default sets on both sides (counts
    ``default_position_count`` / ``default_velocity_count``); otherwise only the listed
    coordinates take part in the rule grids.
    """

    position: tuple[tuple[str, SetsSpec], ...] = ()
    velocity: tuple[tuple[str, SetsSpec], ...] = ()
    default_position_count: int = 5
    default_velocity_count: int = 3


@dataclass(frozen=True)
class ControllerSpec:
    """A built-in law (``fuzzy``, ``pd``, ``regressor``) and its settings.

    ``force_mode``: the realization of lambda_c (``afc_mj.control.force``). ``name`` labels
    the run (default: the law).
    """

    law: Literal["fuzzy", "pd", "regressor"] = "fuzzy"
    gains: Gains = field(default_factory=Gains)
    adaptation: AdaptationSpec = field(default_factory=AdaptationSpec)
    partition: PartitionSpec = field(default_factory=PartitionSpec)
    force_mode: Literal["implicit", "literal"] = "implicit"
    name: str = ""
    source: str = "<python>"

    def __post_init__(self) -> None:
        _check(self)

    @property
    def label(self) -> str:
        return self.name or self.law


# Fuzzy sets on one input at most (the rule-count limit of afc_mj.control.build refuses
# most partitions far below it; this one keeps a count from reaching numpy as a size).
MAX_SETS = 1_000_000


def _check(c: ControllerSpec) -> None:
    src = c.source
    if c.law not in LAWS:
        raise spec_error(src, "controller.law", f"unknown law {c.law!r}; known: {', '.join(LAWS)}")
    if c.name:
        check_name(src, "controller.name", c.name)
    g, a = c.gains, c.adaptation
    positive, nonneg = (lambda v: v > 0, "> 0"), (lambda v: v >= 0, ">= 0")
    for fld, v, (ok, want) in (("gains.p", g.p, positive), ("gains.k0", g.k0, nonneg),
                               ("gains.k_lambda", g.k_lambda, nonneg),
                               ("adaptation.gamma", a.gamma, positive),
                               ("adaptation.delta", a.delta, positive)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and ok(v)):
            raise spec_error(src, f"controller.{fld}", f"must be finite and {want}, got {v!r}")
    if a.projection not in ("smooth", "hard"):
        raise spec_error(src, "controller.adaptation.projection", f"must be 'smooth' or 'hard', "
                         f"got {a.projection!r}")
    for name, b in a.bounds:
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not (math.isfinite(b) and b > 0):
            raise spec_error(src, f"controller.adaptation.bounds.{name}", f"M_theta must be > 0, "
                             f"got {b}")
    if c.force_mode not in ("implicit", "literal"):
        raise spec_error(src, "controller.force_mode", f"must be 'implicit' or 'literal', got "
                         f"{c.force_mode!r}")
    p = c.partition
    for fld in ("default_position_count", "default_velocity_count"):
        v = getattr(p, fld)
        if isinstance(v, bool) or not isinstance(v, int) or v < 2:
            raise spec_error(src, f"controller.partition.{fld}", f"needs an integer >= 2, got {v!r}")
        if v > MAX_SETS:
            raise spec_error(src, f"controller.partition.{fld}", f"{v} sets is beyond the limit "
                             f"of {MAX_SETS:,} per input")
    for side, sets in (("position", p.position), ("velocity", p.velocity)):
        for name, s in sets:
            where = f"controller.partition.{side}.{name}"
            if s.range is not None and not (len(s.range) == 2 and s.range[0] < s.range[1]):
                raise spec_error(src, f"{where}.range", f"needs [low, high] with low < high, got "
                                 f"{list(s.range)}")
            if s.count is not None and (isinstance(s.count, bool) or not isinstance(s.count, int)
                                        or s.count < 2):
                raise spec_error(src, f"{where}.count", f"needs an integer >= 2, got {s.count!r}")
            if s.count is not None and s.count > MAX_SETS:
                raise spec_error(src, f"{where}.count", f"{s.count} sets is beyond the limit of "
                                 f"{MAX_SETS:,} per input")
