"""``ControllerSpec``: a law by name, its gains, its fuzzy partition, its adaptation
(update gain, projection, bounds) and the sliding-mode law's switching term. Nothing about
the plant's parts or the task. :data:`TUNABLE` lists what ``afc-mj tune`` may change per law,
:func:`with_field` changes one of those fields.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

from ..control.fuzzy import Membership
from .errors import check_name, spec_error

# The built-in laws (afc_mj.control.build documents each): the paper's fuzzy law, its robust
# part alone, the regressor-adaptive law of Remark 3.5, and the field's standard baselines.
LAWS = ("fuzzy", "pd", "regressor", "computed_torque", "sliding_mode", "rbf")
Law = Literal["fuzzy", "pd", "regressor", "computed_torque", "sliding_mode", "rbf"]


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
class SlidingSpec:
    """Switching term of the ``sliding_mode`` law: ``eta sat(xbar2 / phi)`` per free coordinate.

    ``eta`` (the plant's generalized-force units, N m or N): the switching gain, the force the
    law can hold against the unmodelled ``L^T (M L zeta1 + C L zeta2 + G + d)``; ``phi``
    (rad/s, the units of ``xbar2``): the boundary layer's half-width, inside which the term is
    the linear ``(eta / phi) xbar2`` and the tracking error is at most ``phi / p``.

    The bundled plants' values follow one rule (``docs/plants.md``): ``eta`` about 1.1 times
    the largest ``|L^T (G + M L zeta1 + d)|`` along the reference, and ``phi`` so that the
    layer's gain moves ``xbar2`` by at most half of itself per control period,
    ``(k0 + eta / phi) dt / a_min <= 0.5`` (``a_min`` the smallest eigenvalue of ``L^T M L``
    or ``A_R``; the sampled loop's limit is 2). The defaults are Example 1's arm
    (``arm_circle``, ``arm_ring``): ``|L^T G| <= sqrt(3^2 + 2^2) 9.8 = 35.3`` N m, ``M11 zeta1
    <~ 5`` N m, ``d1 <= 0.5`` N m, so eta = 45 N m; ``a_min = M11 = 5`` kg m^2, k0 = 20, dt =
    1 ms: phi = 0.02 rad/s gives 0.45.
    """

    eta: float = 45.0  # N m (torque units of the plant)
    phi: float = 0.02  # rad/s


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
    """A built-in law (one of :data:`LAWS`) and its settings.

    ``force_mode``: the realization of lambda_c (``afc_mj.control.force``). ``name`` labels
    the run (default: the law). ``sliding`` is used by ``sliding_mode`` only; ``adaptation``
    by the adaptive laws (``fuzzy``, ``regressor``, ``rbf``); ``partition`` by ``fuzzy`` and
    ``rbf`` (whose centres are the fuzzy sets' centres).
    """

    law: Law = "fuzzy"
    gains: Gains = field(default_factory=Gains)
    adaptation: AdaptationSpec = field(default_factory=AdaptationSpec)
    partition: PartitionSpec = field(default_factory=PartitionSpec)
    sliding: SlidingSpec = field(default_factory=SlidingSpec)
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
                               ("adaptation.delta", a.delta, positive),
                               ("sliding.eta", c.sliding.eta, positive),
                               ("sliding.phi", c.sliding.phi, positive)):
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


# law -> ((field path, low, high), ...): the fields afc-mj tune may change, as factors on the
# plant's own value ("factor" = value / the plant's value, drawn log-uniformly in [low, high]).
# The plant's own value is its [controller] table's (or the paper's case for arm_circle and
# wheel). Ranges: p within 4x either way (p sets the error dynamics xbar2 = e' + p e, and the
# fuzzy sets' default ranges assume the reference's time scale); k0, k_lambda, gamma, eta and
# phi within 10x (one decade either way; k0 above 10x breaks the sampled loop's limit
# k0 dt / A_R < 2 on diff_drive). gains.k_lambda only matters on holonomic plants (the rolling
# laws have no force feedback): a tuner should leave it out there.
_GAINS = (("gains.p", 0.25, 4.0), ("gains.k0", 0.1, 10.0), ("gains.k_lambda", 0.1, 10.0))
_GAMMA = (("adaptation.gamma", 0.1, 10.0),)
TUNABLE: dict[str, tuple[tuple[str, float, float], ...]] = {
    "fuzzy": _GAINS + _GAMMA,
    "pd": _GAINS,
    "regressor": _GAINS + _GAMMA,
    "computed_torque": _GAINS,
    "sliding_mode": _GAINS + (("sliding.eta", 0.1, 10.0), ("sliding.phi", 0.1, 10.0)),
    "rbf": _GAINS + _GAMMA,
}


def with_field(spec: ControllerSpec, path: str, value: float) -> ControllerSpec:
    """``spec`` with the number at ``path`` (``"gains.k0"``, ``"sliding.eta"``, ...: a table of
    :class:`ControllerSpec` and one of its fields) set to ``value``; checked as a new spec.

    Raises :class:`SpecError` naming ``path`` when it names no numeric field of a table.
    """
    table, _, name = path.partition(".")
    sub = getattr(spec, table, None) if table in {f.name for f in dataclasses.fields(spec)} else None
    numeric = ({f.name for f in dataclasses.fields(sub) if f.type in ("float", float)}
               if dataclasses.is_dataclass(sub) else set())
    if name not in numeric:
        known = ", ".join(sorted({p for law in TUNABLE.values() for p, _, _ in law}))
        raise spec_error(spec.source, f"controller.{path}", f"not a numeric field of a "
                         f"controller table (tunable: {known})")
    return dataclasses.replace(spec, **{table: dataclasses.replace(sub, **{name: value})})
