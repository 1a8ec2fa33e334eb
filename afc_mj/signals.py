"""Reference trajectories and disturbances of Sec. VI, as functions of time.

A :class:`Reference` returns the desired free coordinates and their first two derivatives
(``q_d, qd_d, qdd_d``, each shape ``(kappa,)``); a disturbance returns the generalized force
``d(t)`` of (3) in the plant's coordinates (shape ``(n,)``, N or N m).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Reference(Protocol):
    """Desired motion of the free coordinates."""

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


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

    def __post_init__(self) -> None:
        n = len(self.amplitude)
        if n == 0 or not (len(self.omega) == len(self.phase) == len(self.offset) == n):
            raise ValueError("reference amplitude, omega, phase and offset need one entry per coordinate")
        if not np.all(np.isfinite(np.r_[self.amplitude, self.omega, self.phase, self.offset])):
            raise ValueError("reference parameters must be finite")

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, w = np.asarray(self.amplitude), np.asarray(self.omega)
        arg = w * t + np.asarray(self.phase)
        s, c = np.sin(arg), np.cos(arg)
        return np.asarray(self.offset) + a * s, a * w * c, -a * w * w * s


@dataclass(frozen=True)
class SquareWaveDisturbance:
    """Square waves of period ``period``: ``d_i = high_i`` on the first half-period, else ``low_i``.

    Example 1: ``d1 = 0.5 / 0``, ``d2 = 0.25 / -0.25`` with period ``2 pi``.
    Example 2 adds ``d3 = -d2``, ``d4 = -d1``.
    """

    high: tuple[float, ...]
    low: tuple[float, ...]
    period: float = 2 * np.pi

    def __post_init__(self) -> None:
        if len(self.high) != len(self.low):
            raise ValueError("square wave needs the same number of high and low values")
        if not self.period > 0:
            raise ValueError(f"square-wave period must be > 0, got {self.period}")

    def __call__(self, t: float) -> np.ndarray:
        first_half = (t % self.period) < 0.5 * self.period
        return np.array(self.high if first_half else self.low, dtype=float)


def no_disturbance(n: int):
    """A zero disturbance on ``n`` coordinates."""
    zero = np.zeros(n)

    def d(t: float) -> np.ndarray:
        return zero

    return d


def constant(values: Sequence[float]):
    """A constant signal (for instance ``lambda_d = 10``)."""
    v = np.asarray(values, dtype=float)

    def f(t: float) -> np.ndarray:
        return v

    return f
