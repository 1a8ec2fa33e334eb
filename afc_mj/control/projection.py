"""Projection-modified adaptation laws that keep the weight estimate bounded.

Both laws act on a *raw* update direction ``u = -gamma * Y^T v`` (``v = L xbar2`` for the
holonomic law (22)/(35), ``v = xbar2`` for Corollary 4.1 (47)) and return ``thetadot``.
Writing ``s = v^T Y theta = -(u^T theta) / gamma``:

* :class:`SmoothProjection` is the smoothed law (35) of Remark 3.4. Inside the ball
  ``||theta||^2 <= M`` (or when the raw update points inward, ``s >= 0``) it returns ``u``;
  otherwise it removes a fraction ``(||theta||^2 - M) / delta`` of the outward radial part,
  so that ``theta`` never leaves ``||theta||^2 <= M + delta``.
* :class:`HardProjection` is the standard projection (22)/(45)/(47): on the sphere
  ``||theta||^2 = M`` with an outward raw update it removes the whole radial part.

The laws are integrated with explicit Euler at the control period (:meth:`step`). The
continuous laws keep ``theta`` in the invariant ball exactly; an Euler step can leave it by
``O(dt^2)``, so :meth:`step` rescales such a step back onto the ball's surface (a no-op of
the continuous law) and counts it. Both return whether the projection term was active.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ON_SPHERE = 1.0 - 1e-12  # relative margin of ||theta||^2 = M in the hard projection (22)


@dataclass(frozen=True)
class SmoothProjection:
    """Smoothed projection law (35). ``bound`` is M_theta, ``delta`` the boundary layer width."""

    bound: float
    delta: float

    def __post_init__(self) -> None:
        if not self.bound > 0:
            raise ValueError(f"projection bound M_theta must be > 0, got {self.bound}")
        if not self.delta > 0:
            raise ValueError(f"smoothed projection delta must be > 0, got {self.delta}")

    @property
    def radius_sq(self) -> float:
        """Square radius of the invariant ball, ``M_theta + delta``."""
        return self.bound + self.delta

    def rate(self, theta: np.ndarray, raw: np.ndarray) -> tuple[np.ndarray, bool]:
        """``thetadot`` of (35) for the raw update ``raw = -gamma Y^T v``; and whether it projected."""
        norm_sq = float(theta @ theta)
        outward = float(raw @ theta)  # = -gamma * s, s = v^T Y theta
        if norm_sq <= self.bound or outward <= 0.0:
            return raw, False
        # (35): thetadot = raw + gamma (|theta|^2 - M) s / (delta |theta|^2) theta, gamma s = -outward
        coef = -(norm_sq - self.bound) * outward / (self.delta * norm_sq)
        return raw + coef * theta, True


@dataclass(frozen=True)
class HardProjection:
    """Standard (discontinuous) projection (22)/(45)/(47). ``bound`` is M_theta."""

    bound: float

    def __post_init__(self) -> None:
        if not self.bound > 0:
            raise ValueError(f"projection bound M_theta must be > 0, got {self.bound}")

    @property
    def radius_sq(self) -> float:
        """Square radius of the invariant ball, ``M_theta``."""
        return self.bound

    def rate(self, theta: np.ndarray, raw: np.ndarray) -> tuple[np.ndarray, bool]:
        """``thetadot`` of (22): the raw update, minus its radial part on the sphere when outward."""
        norm_sq = float(theta @ theta)
        outward = float(raw @ theta)
        # After an Euler step is rescaled onto the sphere, ||theta||^2 sits within a few ulps
        # of M; ON_SPHERE counts those as on it, so the branch never hangs on the last bit of
        # a dot product (the compiled kernels sum in another order).
        if norm_sq < self.bound * ON_SPHERE or outward <= 0.0:
            return raw, False
        return raw - (outward / norm_sq) * theta, True


Projection = SmoothProjection | HardProjection


def euler_step(
    theta: np.ndarray, raw: np.ndarray, projection: Projection, dt: float
) -> tuple[np.ndarray, bool]:
    """One explicit-Euler step of the projected law; returns the new ``theta`` and activity.

    ``activity`` is True when the projection term was active or the step had to be pulled
    back onto the invariant ball (see the module docstring).
    """
    rate, active = projection.rate(theta, raw)
    new = theta + dt * rate
    norm_sq = float(new @ new)
    if norm_sq > projection.radius_sq:
        new *= np.sqrt(projection.radius_sq / norm_sq)
        active = True
    return new, active
