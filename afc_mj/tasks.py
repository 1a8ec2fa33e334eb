"""A task at run time: the signals of a :class:`afc_mj.specs.TaskSpec` as functions of time.

The reference returns the desired free coordinates and their first two derivatives
(``q_d, qd_d, qdd_d``, each shape ``(kappa,)``); the disturbance the generalized force
``d(t)`` of (3) on ``q`` (shape ``(n,)``, N m or N); the surface ``dphi(t)`` of (37) and
its rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .specs.task import TaskSpec


@dataclass(frozen=True)
class SinusoidReference:
    """``q_d,i(t) = offset_i + amplitude_i sin(omega_i t + phase_i)`` and its derivatives.

    Example 1: ``q1_d = sin t``. Example 2: ``theta_d = sin t``, ``phi_d = cos t``
    (``phase = pi/2``).
    """

    amplitude: tuple[float, ...]
    omega: tuple[float, ...]
    phase: tuple[float, ...]
    offset: tuple[float, ...]

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, w = np.asarray(self.amplitude), np.asarray(self.omega)
        arg = w * t + np.asarray(self.phase)
        s, c = np.sin(arg), np.cos(arg)
        return np.asarray(self.offset) + a * s, a * w * c, -a * w * w * s


@dataclass(frozen=True)
class SquareWaveDisturbance:
    """``d_i = high_i`` on the first half of each period (``0 <= t mod T < T/2``), else ``low_i``.

    Example 1: ``d1 = 0.5 / 0``, ``d2 = 0.25 / -0.25`` with ``T = 2 pi``.
    """

    high: tuple[float, ...]
    low: tuple[float, ...]
    period: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "_high", np.array(self.high, dtype=float))
        object.__setattr__(self, "_low", np.array(self.low, dtype=float))

    def __call__(self, t: float) -> np.ndarray:
        first_half = (t % self.period) < 0.5 * self.period
        return (self._high if first_half else self._low).copy()


class Task:
    """The signals of a task spec (module docstring)."""

    def __init__(self, spec: TaskSpec):
        self.spec = spec
        r, d = spec.reference, spec.disturbance
        self.reference = SinusoidReference(r.amplitude, r.omega, r.phase, r.offset)
        self.disturbance = SquareWaveDisturbance(d.high, d.low, d.period)
        self._lambda_d = None if spec.lambda_d is None else np.array(spec.lambda_d, dtype=float)

    def lambda_d(self, t: float) -> np.ndarray | None:
        """Desired multiplier (constant), shape ``(m,)``, or None."""
        return self._lambda_d

    @property
    def surface_moves(self) -> bool:
        return self.spec.surface.moving

    def surface(self, t: float) -> tuple[float, float]:
        """``(dphi(t), dphi'(t))`` of (37), in the constraint's units of phi (and per s)."""
        a, w = self.spec.surface.amplitude, self.spec.surface.omega
        return a * np.sin(w * t), a * w * np.cos(w * t)
