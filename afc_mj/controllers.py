"""Tracking controllers of the paper, as small classes with explicit state.

Every controller is called once per control period as ``tau = ctrl.control(t, q, qd, lam)``
with plain arrays: ``q, qd`` the plant's generalized coordinates and velocities (shape
``(n,)``, paper order), ``lam`` the latest measured constraint multiplier (shape ``(m,)``,
paper units; ignored by the nonholonomic laws). Controllers never see MuJoCo objects.

* :class:`HolonomicController`: Theorem 3.1, eq. (23),
  ``tau = Y1 theta1 - k0 E xbar2 - J^T lambda_c`` with the projection-modified update
  ``thetadot = Proj[-gamma Y1^T L xbar2]`` ((22), (35) or per-block (54)-(56)). With an
  approximator of :mod:`afc_mj.approximator` it is the adaptive fuzzy law (Cases 1-3) or the
  regressor law of Remark 3.5 (Case 5); with ``approximator=None`` it is the robust part
  alone (Case 4).
* :class:`NonholonomicController`: Corollary 4.1, eqs. (47)-(48),
  ``tau = (R^T B)^{-1} (Y2 theta2 - k0 xbar2)``, ``thetadot = Proj[-gamma Y2^T xbar2]``.

Errors, as in (16): ``xbar1 = q1 - q1_d``, ``xbar2 = qd1 - qd1_d + p xbar1``, and the known
signals of Sec. V, ``zeta1 = qdd1_d - p (qd1 - qd1_d)``, ``zeta2 = qd1_d - p xbar1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .approximator import Approximator
from .force import ForceFeedback
from .projection import euler_step
from .signals import Reference


@dataclass(frozen=True)
class Gains:
    """Robust-part gains: ``p`` (1/s) of (16) and ``k0`` of (23)/(48)."""

    p: float
    k0: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.p) and self.p > 0):
            raise ValueError(f"gain p must be > 0, got {self.p}")
        if not (np.isfinite(self.k0) and self.k0 >= 0):
            raise ValueError(f"gain k0 must be >= 0, got {self.k0}")


class _AdaptiveTracking:
    """Shared state and error signals of both laws."""

    def __init__(self, *, free: Sequence[int], gains: Gains, reference: Reference,
                 approximator: Approximator | None, dt: float):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"control period dt must be > 0, got {dt}")
        self.free = np.asarray(free, dtype=int)
        self.gains, self.reference, self.approximator, self.dt = gains, reference, approximator, dt
        self.groups = approximator.groups if approximator is not None else ()
        n_params = approximator.n_params if approximator is not None else 0
        self.theta = np.zeros(n_params)
        self.projection_active = np.zeros(len(self.groups), dtype=bool)
        self.xbar1 = np.zeros(len(self.free))
        self.xbar2 = np.zeros(len(self.free))
        self.q_ref = np.zeros(len(self.free))  # q1_d and qd1_d of the last call
        self.qd_ref = np.zeros(len(self.free))

    def reset(self, theta0: np.ndarray | None = None) -> None:
        """Restore the initial state; ``theta0`` defaults to zero (Sec. VI: ``theta(0) = 0``)."""
        if theta0 is None:
            self.theta = np.zeros_like(self.theta)
        else:
            theta0 = np.asarray(theta0, dtype=float)
            if theta0.shape != self.theta.shape:
                raise ValueError(f"theta0 must have shape {self.theta.shape}, got {theta0.shape}")
            self.theta = theta0.copy()
        self.projection_active[:] = False

    def group_norms_sq(self) -> np.ndarray:
        """``||theta_g||^2`` per parameter group, shape ``(len(groups),)``."""
        return np.array([float(self.theta[g.index] @ self.theta[g.index]) for g in self.groups])

    def _errors(self, t: float, q: np.ndarray, qd: np.ndarray):
        q_d, qd_d, qdd_d = self.reference(t)
        q1, qd1 = q[self.free], qd[self.free]
        p = self.gains.p
        xbar1 = q1 - q_d
        xbar2 = qd1 - qd_d + p * xbar1
        zeta1 = qdd_d - p * (qd1 - qd_d)
        zeta2 = qd_d - p * xbar1
        self.xbar1, self.xbar2, self.q_ref, self.qd_ref = xbar1, xbar2, q_d, qd_d
        return q1, qd1, xbar2, zeta1, zeta2

    def _adapt(self, Y: np.ndarray, v: np.ndarray) -> None:
        """Euler step of ``thetadot = Proj[-gamma Y^T v]`` per group."""
        grad = Y.T @ v
        for k, g in enumerate(self.groups):
            raw = -g.gamma * grad[g.index]
            self.theta[g.index], self.projection_active[k] = euler_step(
                self.theta[g.index], raw, g.projection, self.dt
            )


class HolonomicController(_AdaptiveTracking):
    """Hybrid motion/force law of Theorem 3.1, eq. (23).

    Parameters
    ----------
    free:
        Indices of the free coordinates ``q^1`` in ``q`` (length ``kappa = n - m``).
    gains:
        ``p``, ``k0``.
    force:
        The force feedback ``lambda_c`` (:class:`afc_mj.force.ForceFeedback`).
    reference:
        ``q1_d(t)`` and derivatives.
    L, J:
        ``L(q^1)`` of (8), shape ``(n, kappa)``, and ``J(q)``, shape ``(m, n)``, of the
        surface the controller assumes (Example 1: ``L = [1, 0]^T``, ``J = [0, -2]``, the
        nominal circle, also under a perturbed surface).
    approximator:
        ``Y1`` and its parameter groups, or ``None`` for the robust part alone (Case 4).
    dt:
        Control period (s) used to integrate the update law.
    """

    def __init__(self, *, free: Sequence[int], gains: Gains, force: ForceFeedback,
                 reference: Reference, L: np.ndarray, J: np.ndarray,
                 approximator: Approximator | None, dt: float):
        super().__init__(free=free, gains=gains, reference=reference,
                         approximator=approximator, dt=dt)
        self.L = np.asarray(L, dtype=float)
        self.J = np.atleast_2d(np.asarray(J, dtype=float))
        n, kappa = self.L.shape
        if kappa != len(self.free) or self.J.shape[1] != n or self.J.shape[0] + kappa != n:
            raise ValueError(
                f"inconsistent geometry: L is {self.L.shape}, J is {self.J.shape}, "
                f"{len(self.free)} free coordinates"
            )
        self.E = np.zeros((n, kappa))
        self.E[self.free, np.arange(kappa)] = 1.0
        self.force = force
        self.lambda_c = np.zeros(self.J.shape[0])

    def reset(self, theta0: np.ndarray | None = None) -> None:
        super().reset(theta0)
        self.force.reset(self.J.shape[0])
        self.lambda_c = np.zeros(self.J.shape[0])

    def control(self, t: float, q: np.ndarray, qd: np.ndarray, lam: np.ndarray, *,
                J: np.ndarray | None = None, L: np.ndarray | None = None) -> np.ndarray:
        """Torque ``tau`` of (23), shape ``(n,)``; then advances ``theta`` by one period.

        ``J`` (m x n) and ``L`` (n x kappa) of the current state replace the constructor's
        constant geometry when given (plants with ``geometry = "measured"``).
        """
        J = self.J if J is None else J
        L = self.L if L is None else L
        q1, qd1, xbar2, zeta1, zeta2 = self._errors(t, q, qd)
        self.lambda_c = self.force.command(t, lam)
        tau = -self.gains.k0 * (self.E @ xbar2) - J.T @ self.lambda_c
        if self.approximator is not None:
            Y = self.approximator.regressor(q1, qd1, zeta1, zeta2)
            tau += Y @ self.theta
            self._adapt(Y, L @ xbar2)
        return tau


class NonholonomicController(_AdaptiveTracking):
    """Adaptive fuzzy law of Corollary 4.1, eqs. (47)-(48).

    Parameters
    ----------
    free:
        Indices of ``z`` in ``q`` (Example 2: ``theta, phi`` at 2, 3).
    RtB_inv:
        ``(R^T B)^{-1}``, shape ``(kappa, kappa)`` (Example 2: identity).
    approximator:
        ``Y2`` (outputs ``kappa``) and its groups, or ``None`` for the PD part alone.
    """

    def __init__(self, *, free: Sequence[int], gains: Gains, reference: Reference,
                 approximator: Approximator | None, dt: float,
                 RtB_inv: np.ndarray | None = None):
        super().__init__(free=free, gains=gains, reference=reference,
                         approximator=approximator, dt=dt)
        kappa = len(self.free)
        self.RtB_inv = np.eye(kappa) if RtB_inv is None else np.asarray(RtB_inv, dtype=float)
        if self.RtB_inv.shape != (kappa, kappa):
            raise ValueError(f"(R^T B)^-1 must be {kappa}x{kappa}, got {self.RtB_inv.shape}")

    def control(self, t: float, q: np.ndarray, qd: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Torque ``tau`` of (48), shape ``(kappa,)``; then advances ``theta`` by one period."""
        q1, qd1, xbar2, zeta1, zeta2 = self._errors(t, q, qd)
        u = -self.gains.k0 * xbar2
        if self.approximator is not None:
            Y = self.approximator.regressor(q1, qd1, zeta1, zeta2)
            u = u + Y @ self.theta
            self._adapt(Y, xbar2)
        return self.RtB_inv @ u
