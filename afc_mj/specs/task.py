"""``TaskSpec``: what to track and what disturbs: the reference of the free coordinates, the
desired multiplier, the disturbance, a moving constraint surface, the initial state, the
duration and the evaluation window. Nothing about the plant's parts or the law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .errors import check_name, spec_error


@dataclass(frozen=True)
class ReferenceSpec:
    """``c_d(t) = offset + amplitude sin(omega t + phase)`` per free coordinate (rad or m)."""

    amplitude: tuple[float, ...]
    omega: tuple[float, ...]
    phase: tuple[float, ...]
    offset: tuple[float, ...]


@dataclass(frozen=True)
class DisturbanceSpec:
    """Square waves on every coordinate (N m or N): ``high`` on the first half of each
    ``period`` (s), ``low`` on the second."""

    high: tuple[float, ...]
    low: tuple[float, ...]
    period: float = 2 * math.pi


@dataclass(frozen=True)
class SurfaceSpec:
    """``dphi(t) = amplitude sin(omega t)`` (37): the first equality's target moves
    (amplitude in the constraint's units of phi, omega in rad/s). Zero amplitude: fixed."""

    amplitude: float = 0.0
    omega: float = 0.0

    @property
    def moving(self) -> bool:
        return self.amplitude != 0.0


@dataclass(frozen=True)
class InitialState:
    """Free coordinates ``q`` and velocities ``qd`` at ``t = 0`` (None: the keyframe's).

    The plant completes the state: holonomic plants solve the dependent coordinates on the
    (possibly moving) surface and take the dependent velocities that keep ``J qd`` equal to
    the surface's rate; rolling plants keep the keyframe's dependent positions and take
    ``qd = R zd``.
    """

    q: tuple[float, ...] | None = None
    qd: tuple[float, ...] | None = None


@dataclass(frozen=True)
class NoiseSpec:
    """Gaussian measurement noise added to what the controller sees (Remark 3.3's practical
    concerns): standard deviations ``q`` (rad or m), ``qd`` (rad/s or m/s), ``lam`` (the
    plant's lambda units), drawn from ``numpy.random.default_rng(seed)`` in a fixed order
    (q, qd, lam) every control step."""

    q: float = 0.0
    qd: float = 0.0
    lam: float = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        return bool(self.q or self.qd or self.lam)


@dataclass(frozen=True)
class TaskSpec:
    """What to track and what disturbs (module docstring).

    ``lambda_d``: desired multiplier, one value per constraint row, in the plant's lambda
    units (holonomic plants; None otherwise). ``duration`` (s). ``window``: length (s) of the
    evaluation window at the end of the run (the ``*_last`` metrics); None means one
    disturbance period. Realism (:mod:`afc_mj.realism`): ``noise`` on the measurements;
    ``delay``: the torque computed at step k is applied at step k + delay (zero before);
    ``torque_limit``: each actuator's command is clipped to +-limit (N m or N, one per
    actuator) or, with ``"mjcf"``, to the MJCF's ``ctrlrange``.
    """

    name: str
    reference: ReferenceSpec
    disturbance: DisturbanceSpec
    lambda_d: tuple[float, ...] | None = None
    surface: SurfaceSpec = field(default_factory=SurfaceSpec)
    initial: InitialState = field(default_factory=InitialState)
    duration: float = 20.0
    window: float | None = None
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    delay: int = 0
    torque_limit: tuple[float, ...] | str | None = None
    source: str = "<python>"

    def __post_init__(self) -> None:
        _check(self)

    @property
    def evaluation_window(self) -> float:
        """Length (s) of the evaluation window: ``window``, else the disturbance period."""
        return self.disturbance.period if self.window is None else self.window


# Largest magnitude of the reference's and the surface's values, velocities and
# accelerations: MuJoCo's mjMAXVAL (1e10), beyond which it rejects a state or a control.
MAX_VALUE = 1e10
MAX_DELAY = 1_000_000  # control steps (the delay line holds one observation per step)
MAX_SEED = 2**63 - 1  # seeds fit in int64


def _finite(values, src: str, where: str, *, bounded: bool = False) -> None:
    """Finite numbers; ``bounded``: also within MAX_VALUE (the reference and the surface,
    whose derivatives the laws use; a huge disturbance or initial speed is left to the run,
    which stops at MuJoCo's warning with a named fault)."""
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise spec_error(src, where, f"expected finite numbers, got {v!r}")
        if bounded and abs(v) > MAX_VALUE:
            raise spec_error(src, where, f"{v:g} exceeds {MAX_VALUE:g} in magnitude (MuJoCo's "
                             "mjMAXVAL: it rejects larger states and controls)")


def _sinusoid(a: float, w: float, src: str, where: str, what: str) -> None:
    """``a sin(w t)``: its velocity ``a w`` and acceleration ``a w^2`` stay within MAX_VALUE."""
    for name, v in (("a velocity", abs(a) * abs(w)), ("an acceleration", abs(a) * w * w)):
        if not v <= MAX_VALUE:  # inf or above
            raise spec_error(src, where, f"{what} gives {name} of {v:.3g}, above {MAX_VALUE:g} "
                             "(MuJoCo's mjMAXVAL); lower the amplitude or omega")


def _check(t: TaskSpec) -> None:
    src = t.source
    check_name(src, "task.name", t.name, reserved=False)
    r = t.reference
    k = len(r.amplitude)
    if k == 0:
        raise spec_error(src, "task.reference.amplitude", "needs one value per free coordinate")
    for fld in ("amplitude", "omega", "phase", "offset"):
        vals = getattr(r, fld)
        if len(vals) != k:
            raise spec_error(src, f"task.reference.{fld}", f"needs {k} values (as amplitude), "
                             f"got {len(vals)}")
        _finite(vals, src, f"task.reference.{fld}", bounded=True)
    for i, (a, w) in enumerate(zip(r.amplitude, r.omega, strict=True)):
        _sinusoid(a, w, src, "task.reference.omega", f"amplitude[{i}] = {a:g} with omega[{i}] = {w:g}")
    d = t.disturbance
    if len(d.high) != len(d.low):
        raise spec_error(src, "task.disturbance.low", f"needs as many values as high "
                         f"({len(d.high)}), got {len(d.low)}")
    _finite(d.high, src, "task.disturbance.high")
    _finite(d.low, src, "task.disturbance.low")
    if isinstance(d.period, bool) or not (math.isfinite(d.period) and d.period > 0):
        raise spec_error(src, "task.disturbance.period", f"must be > 0 s, got {d.period}")
    if t.lambda_d is not None:
        _finite(t.lambda_d, src, "task.lambda_d")
    _finite((t.surface.amplitude, t.surface.omega), src, "task.surface", bounded=True)
    _sinusoid(t.surface.amplitude, t.surface.omega, src, "task.surface.omega",
              f"amplitude {t.surface.amplitude:g} with omega {t.surface.omega:g}")
    for fld in ("q", "qd"):
        vals = getattr(t.initial, fld)
        if vals is not None:
            if len(vals) != k:
                raise spec_error(src, f"task.initial.{fld}", f"needs one value per free "
                                 f"coordinate ({k}), got {len(vals)}")
            _finite(vals, src, f"task.initial.{fld}")
    if isinstance(t.duration, bool) or not isinstance(t.duration, (int, float)) or not (
            math.isfinite(t.duration) and t.duration > 0):
        raise spec_error(src, "task.duration", f"must be a positive number of seconds, got "
                         f"{t.duration}")
    if t.window is not None and (isinstance(t.window, bool) or not (math.isfinite(t.window)
                                                                    and t.window > 0)):
        raise spec_error(src, "task.window", f"must be a positive number of seconds, got {t.window}")
    n = t.noise
    for fld in ("q", "qd", "lam"):
        v = getattr(n, fld)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
            raise spec_error(src, f"task.noise.{fld}", f"must be a standard deviation >= 0, got {v!r}")
        if v > MAX_VALUE:
            raise spec_error(src, f"task.noise.{fld}", f"{v:g} exceeds {MAX_VALUE:g}")
    if isinstance(n.seed, bool) or not isinstance(n.seed, int) or not 0 <= n.seed <= MAX_SEED:
        raise spec_error(src, "task.noise.seed", f"must be an integer in 0..2^63-1, got {n.seed!r}")
    if isinstance(t.delay, bool) or not isinstance(t.delay, int) or t.delay < 0:
        raise spec_error(src, "task.delay", f"must be an integer number of control steps >= 0, "
                         f"got {t.delay!r}")
    if t.delay > MAX_DELAY:
        raise spec_error(src, "task.delay", f"{t.delay} control steps is beyond the limit of "
                         f"{MAX_DELAY:,} (the delay line holds one observation per step)")
    lim = t.torque_limit
    if isinstance(lim, str):
        if lim != "mjcf":
            raise spec_error(src, "task.torque_limit", f"expected a list of limits or 'mjcf', got {lim!r}")
    elif lim is not None:
        _finite(lim, src, "task.torque_limit")
        if not lim or min(lim) <= 0:
            raise spec_error(src, "task.torque_limit", f"limits must be > 0, got {list(lim)}")


def check_against_plant(task: TaskSpec, plant) -> None:
    """Sizes that need both specs: reference per free coordinate, disturbance per joint,
    lambda_d per constraint row (``n_rows``: rows of the built plant, or None to skip)."""
    k, n = len(plant.free), len(plant.joints)
    if len(task.reference.amplitude) != k:
        raise spec_error(task.source, "task.reference", f"needs one value per free coordinate "
                         f"of plant {plant.name!r} ({k}: {list(plant.free)}), got "
                         f"{len(task.reference.amplitude)}")
    if len(task.disturbance.high) != n:
        raise spec_error(task.source, "task.disturbance", f"needs one value per joint of plant "
                         f"{plant.name!r} ({n}: {list(plant.joints)}), got "
                         f"{len(task.disturbance.high)}")
    lim = task.torque_limit
    if isinstance(lim, tuple) and len(lim) != len(plant.actuators):
        raise spec_error(task.source, "task.torque_limit", f"needs one limit per actuator of plant "
                         f"{plant.name!r} ({len(plant.actuators)}: {list(plant.actuators)}), got {len(lim)}")
    if plant.kind == "holonomic" and task.lambda_d is None:
        raise spec_error(task.source, "task.lambda_d", f"plant {plant.name!r} is holonomic: give "
                         "the desired multiplier, one value per constraint row")
    if plant.kind == "nonholonomic":
        if task.lambda_d is not None:
            raise spec_error(task.source, "task.lambda_d", f"plant {plant.name!r} is "
                             "nonholonomic: its contact force is not controlled, remove lambda_d")
        if task.surface.moving:
            raise spec_error(task.source, "task.surface", f"plant {plant.name!r} has no "
                             "equality surface to perturb")
