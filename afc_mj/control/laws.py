"""Tracking controllers of the paper, as small classes with explicit state.

Every controller follows :class:`afc_mj.protocols.Controller`: ``reset()``, then once per
control period ``tau = ctrl.control(obs)`` with an :class:`afc_mj.protocols.Observation`
(``q, qd`` shape ``(n,)``, ``lam`` shape ``(m,)``, the task's reference of the free
coordinates, and the geometry ``J``, ``L`` the plant supplies). Controllers never see
MuJoCo objects.

* :class:`HolonomicController`: Theorem 3.1, eq. (23),
  ``tau = Y1 theta1 - k0 E xbar2 - J^T lambda_c`` with the projection-modified update
  ``thetadot = Proj[-gamma Y1^T L xbar2]`` ((22), (35) or per-block (54)-(56)). With an
  approximator of :mod:`afc_mj.control.approximator` it is the adaptive fuzzy law (Cases
  1-3), with a regressor of :mod:`afc_mj.control.regressors` the law of Remark 3.5 (Case 5);
  with ``approximator=None`` the robust part alone (Case 4).
* :class:`NonholonomicController`: Corollary 4.1, eqs. (47)-(48),
  ``tau = (R^T B)^{-1} (Y2 theta2 - k0 xbar2)``, ``thetadot = Proj[-gamma Y2^T xbar2]``.
* :class:`MobileController`: both at once (a rolling base with a holonomic constraint):
  Theorem 3.1's law on the coordinates ``zeta`` the rolling leaves free, then
  ``tau = (R^T B)^{-1} u`` as in (48).

Two options configure the field's standard baselines on the same classes
(:mod:`afc_mj.control.build`): ``theta_init``, the weights :meth:`reset` restores (with an
approximator that lists no parameter groups nothing adapts, so ``Y theta_init`` is a fixed
model: the computed-torque law), and ``sliding``, a switching term
``- eta E sat(xbar2 / phi)`` (``- eta sat(xbar2 / phi)`` inside ``(R^T B)^{-1}`` for the
rolling law), ``sat`` the clip to ``[-1, 1]`` per component: the sliding-mode law with a
boundary layer (Slotine & Li 1991, ch. 7).

Errors, as in (16): ``xbar1 = q1 - q1_d``, ``xbar2 = qd1 - qd1_d + p xbar1``, and the known
signals of Sec. V, ``zeta1 = qdd1_d - p (qd1 - qd1_d)``, ``zeta2 = qd1_d - p xbar1``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..protocols import DiagnosticField, Observation
from ..specs.controller import Gains, SlidingSpec
from .approximator import Approximator
from .force import ForceFeedback
from .projection import euler_step


class _AdaptiveTracking:
    """Shared state, error signals and diagnostics of both laws."""

    def __init__(self, *, free: Sequence[int], gains: Gains, approximator: Approximator | None,
                 dt: float, theta_init: np.ndarray | None = None,
                 sliding: SlidingSpec | None = None):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"control period dt must be > 0, got {dt}")
        if not (np.isfinite(gains.p) and gains.p > 0 and np.isfinite(gains.k0) and gains.k0 >= 0):
            raise ValueError(f"need p > 0 and k0 >= 0, got p = {gains.p}, k0 = {gains.k0}")
        self.free = np.asarray(free, dtype=int)
        self.gains, self.approximator, self.dt = gains, approximator, dt
        self.groups = approximator.groups if approximator is not None else ()
        n_params = approximator.n_params if approximator is not None else 0
        self.theta_init = np.zeros(n_params) if theta_init is None else np.array(theta_init, dtype=float)
        if self.theta_init.shape != (n_params,):
            raise ValueError(f"theta_init must have shape {(n_params,)}, got {self.theta_init.shape}")
        self.theta = self.theta_init.copy()
        if sliding is not None and not (sliding.eta > 0 and sliding.phi > 0):
            raise ValueError(f"need eta > 0 and phi > 0, got eta = {sliding.eta}, phi = {sliding.phi}")
        self.sliding = sliding
        self.projection_active = np.zeros(len(self.groups), dtype=bool)
        self.xbar1 = np.zeros(len(self.free))
        self.xbar2 = np.zeros(len(self.free))
        names = tuple(g.name for g in self.groups)
        self.diagnostics_schema = {
            "theta_norm_sq": DiagnosticField("weight units^2", names),
            "projection_active": DiagnosticField("1 if the group's projection acted", names),
        } if self.groups else {}

    @property
    def rule_count(self) -> int:
        """Fuzzy IF-THEN rules of the approximator (0 without a fuzzy one)."""
        return int(getattr(self.approximator, "rule_count", 0))

    def reset(self, theta0: np.ndarray | None = None) -> None:
        """Restore the initial state; ``theta0`` defaults to ``theta_init``, zero unless given
        (Sec. VI: ``theta(0) = 0``)."""
        if theta0 is None:
            self.theta = self.theta_init.copy()
        else:
            theta0 = np.asarray(theta0, dtype=float)
            if theta0.shape != self.theta.shape:
                raise ValueError(f"theta0 must have shape {self.theta.shape}, got {theta0.shape}")
            self.theta = theta0.copy()
        self.projection_active[:] = False

    def group_norms_sq(self) -> np.ndarray:
        """``||theta_g||^2`` per parameter group, shape ``(len(groups),)``."""
        return np.array([float(self.theta[g.index] @ self.theta[g.index]) for g in self.groups])

    def diagnostics(self) -> dict[str, np.ndarray]:
        """``theta_norm_sq`` and ``projection_active`` per parameter group (when adaptive)."""
        if not self.groups:
            return {}
        return {"theta_norm_sq": self.group_norms_sq(),
                "projection_active": self.projection_active.copy()}

    def _errors(self, obs: Observation):
        q_d, qd_d, qdd_d = obs.q_ref, obs.qd_ref, obs.qdd_ref
        q1, qd1 = obs.q[self.free], obs.qd[self.free]
        p = self.gains.p
        xbar1 = q1 - q_d
        xbar2 = qd1 - qd_d + p * xbar1
        zeta1 = qdd_d - p * (qd1 - qd_d)
        zeta2 = qd_d - p * xbar1
        self.xbar1, self.xbar2 = xbar1, xbar2
        return q1, qd1, xbar2, zeta1, zeta2

    def _switching(self, xbar2: np.ndarray) -> np.ndarray:
        """``eta sat(xbar2 / phi)``, shape ``(kappa,)`` (only with ``sliding``)."""
        return self.sliding.eta * np.clip(xbar2 / self.sliding.phi, -1.0, 1.0)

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
        ``p``, ``k0`` (``k_lambda`` lives in ``force``).
    force:
        The force feedback ``lambda_c`` (:class:`afc_mj.control.force.ForceFeedback`).
    n_rows:
        Number ``m`` of constraint rows (length of ``lambda``).
    approximator:
        ``Y1`` and its parameter groups, or ``None`` for the robust part alone (Case 4).
    dt:
        Control period (s) used to integrate the update law.
    theta_init:
        Weights at reset, shape ``(n_params,)``; zero by default.
    sliding:
        ``eta``, ``phi`` of the switching term ``- eta E sat(xbar2 / phi)``, or ``None``.

    ``tau`` is the generalized force of (23) on ``q``; the holonomic plant applies ``B^-1``
    (the identity for the bundled arms, whose motors have unit gear).

    ``J`` (m x n) and ``L`` (n x kappa) come with every observation: the plant supplies the
    current geometry or, with ``geometry = "nominal"``, the initial one (Example 1's
    ``L = [1, 0]^T``, ``J = [0, -2]``, also under a perturbed surface).
    """

    def __init__(self, *, free: Sequence[int], gains: Gains, force: ForceFeedback, n: int,
                 n_rows: int, approximator: Approximator | None, dt: float,
                 theta_init: np.ndarray | None = None, sliding: SlidingSpec | None = None):
        super().__init__(free=free, gains=gains, approximator=approximator, dt=dt,
                         theta_init=theta_init, sliding=sliding)
        kappa = len(self.free)
        if n_rows + kappa != n:
            raise ValueError(f"inconsistent sizes: {n} coordinates, {n_rows} constraint rows, "
                             f"{kappa} free coordinates")
        self.n, self.n_rows = n, n_rows
        self.E = np.zeros((n, kappa))
        self.E[self.free, np.arange(kappa)] = 1.0
        self.force = force
        self.lambda_c = np.zeros(n_rows)
        self.diagnostics_schema = {**self.diagnostics_schema,
                                   "lambda_c": DiagnosticField("plant lambda units")}

    def reset(self, theta0: np.ndarray | None = None) -> None:
        super().reset(theta0)
        self.force.reset(self.n_rows)
        self.lambda_c = np.zeros(self.n_rows)

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Those of the adaptive part, plus the force command ``lambda_c`` of (23)."""
        return {**super().diagnostics(), "lambda_c": self.lambda_c}

    def control(self, obs: Observation) -> np.ndarray:
        """Torque ``tau`` of (23), shape ``(n,)``; then advances ``theta`` by one period."""
        q1, qd1, xbar2, zeta1, zeta2 = self._errors(obs)
        self.lambda_c = self.force.command(obs.lam, obs.lambda_d)
        if self.sliding is None:
            tau = -self.gains.k0 * (self.E @ xbar2) - obs.J.T @ self.lambda_c
        else:
            tau = (-self.gains.k0 * (self.E @ xbar2) - self.E @ self._switching(xbar2)
                   - obs.J.T @ self.lambda_c)
        if self.approximator is not None:
            Y = self.approximator.regressor(q1, qd1, zeta1, zeta2)
            tau += Y @ self.theta
            self._adapt(Y, obs.L @ xbar2)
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
    theta_init, sliding:
        As for :class:`HolonomicController`; the switching term is ``- eta sat(xbar2 / phi)``
        in ``u``, before ``(R^T B)^{-1}``.
    """

    def __init__(self, *, free: Sequence[int], gains: Gains, approximator: Approximator | None,
                 dt: float, RtB_inv: np.ndarray | None = None,
                 theta_init: np.ndarray | None = None, sliding: SlidingSpec | None = None):
        super().__init__(free=free, gains=gains, approximator=approximator, dt=dt,
                         theta_init=theta_init, sliding=sliding)
        kappa = len(self.free)
        self.RtB_inv = np.eye(kappa) if RtB_inv is None else np.asarray(RtB_inv, dtype=float)
        if self.RtB_inv.shape != (kappa, kappa):
            raise ValueError(f"(R^T B)^-1 must be {kappa}x{kappa}, got {self.RtB_inv.shape}")

    def control(self, obs: Observation) -> np.ndarray:
        """Torque ``tau`` of (48), shape ``(kappa,)``; then advances ``theta`` by one period."""
        q1, qd1, xbar2, zeta1, zeta2 = self._errors(obs)
        u = -self.gains.k0 * xbar2
        if self.sliding is not None:
            u = u - self._switching(xbar2)
        if self.approximator is not None:
            Y = self.approximator.regressor(q1, qd1, zeta1, zeta2)
            u = u + Y @ self.theta
            self._adapt(Y, xbar2)
        return self.RtB_inv @ u


class MobileController:
    """Theorem 3.1 in the coordinates ``zeta`` the rolling leaves free, for a mobile plant
    (a rolling base with a holonomic constraint, :mod:`afc_mj.physics.mobile`;
    ``models/mobile_manipulator/README.md`` derives it).

    The rolling gives ``qd = R zetad`` (Corollary 4.1's ``R``, ``R[zeta] = I``); premultiplied
    by ``R^T`` the dynamics (3) lose the rolling forces (PN3) and read, in ``zeta``,
    ``A_R zetadd + R^T C_R zetad + R^T G = u + J_zeta^T lambda + R^T d`` with
    ``u = R^T B tau`` and ``J_zeta = J_h R``: a holonomic system (9) of ``zeta`` whose
    constraint rows are ``J_zeta``. ``inner`` is Theorem 3.1's law (23) on it (a
    :class:`HolonomicController` over ``n = kappa_r`` coordinates with ``free`` the positions
    of ``zeta1`` in ``zeta``, or its compiled twin): it sees ``zeta``, ``zetad``,
    ``J = J_zeta`` and ``L = L_zeta``, and returns ``u = Y1 theta - k0 E xbar2 -
    J_zeta^T lambda_c``; then ``tau = (R^T B)^{-1} u`` as in (48).

    Parameters
    ----------
    zeta:
        Indices of the actuated coordinates ``zeta`` in ``q`` (``kappa_r`` of them).
    inner:
        The law on ``zeta`` (a controller with ``reset``, ``control`` and optionally
        ``diagnostics``).
    RtB_inv:
        ``(R^T B)^{-1}`` (``kappa_r x kappa_r``; the identity for unit-gear motors on ``zeta``).

    The observation must carry ``J`` (``J_h``, m x n), ``R`` (n x kappa_r) and ``L``
    (``R L_zeta``, n x kappa), as the mobile plant supplies them: ``J_zeta = J R`` and
    ``L_zeta = L[zeta]`` (``R[zeta] = I``).
    """

    def __init__(self, *, zeta: Sequence[int], inner, RtB_inv: np.ndarray):
        self.zeta = np.asarray(zeta, dtype=int)
        self.inner = inner
        self.RtB_inv = np.asarray(RtB_inv, dtype=float)
        k = len(self.zeta)
        if self.RtB_inv.shape != (k, k):
            raise ValueError(f"(R^T B)^-1 must be {k}x{k}, got {self.RtB_inv.shape}")
        self.diagnostics_schema = dict(getattr(inner, "diagnostics_schema", {}))

    @property
    def rule_count(self) -> int:
        """The inner law's fuzzy rules (0 without a fuzzy approximator)."""
        return int(getattr(self.inner, "rule_count", 0))

    def reset(self) -> None:
        self.inner.reset()

    def diagnostics(self) -> dict[str, np.ndarray]:
        """The inner law's (``theta_norm_sq``, ``projection_active``, ``lambda_c``)."""
        return self.inner.diagnostics() if hasattr(self.inner, "diagnostics") else {}

    def control(self, obs: Observation) -> np.ndarray:
        """``tau = (R^T B)^{-1} u``, shape ``(kappa_r,)``, ``u`` the inner law's on ``zeta``."""
        z = self.zeta
        inner_obs = Observation(obs.t, obs.q[z], obs.qd[z], obs.lam, obs.q_ref, obs.qd_ref,
                                obs.qdd_ref, obs.lambda_d, J=obs.J @ obs.R, L=obs.L[z])
        return self.RtB_inv @ np.asarray(self.inner.control(inner_obs), dtype=float)
