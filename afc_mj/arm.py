"""Example 1: two-link arm whose end effector is held on a circle (``models/arm_circle.xml``).

Closed forms of the paper (eqs. (60), (61)) live here as :class:`ArmParameters` methods;
they serve as the test oracle for the MuJoCo plant and to set up the controllers.
:class:`ArmCirclePlant` reads the constraint from MuJoCo:

* the tendon equality ``circle`` keeps ``l(q) = |end effector - joint 1|`` at its target
  ``r_t(t) = sqrt(r^2 + dphi(t))``; MuJoCo's row has residual ``l - r_t`` (m), Jacobian
  ``dl/dq`` and force ``f`` (N, along the tendon, ``qfrc_constraint = (dl/dq)^T f``);
* the paper's constraint is ``phi(q) = l^2 - r^2 - dphi(t)`` (61)/(37), so
  ``J = dphi/dq = 2 l dl/dq`` and the paper's multiplier is ``lambda = f / (2 l)``
  (``J^T lambda = (dl/dq)^T f``). ``lambda_d = 10`` means ``f = 20 sqrt(2)`` N.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from .plant import MjPlant, load_model, model_path


@dataclass(frozen=True)
class ArmParameters:
    """Nominal parameters of Example 1 (kg, m, m/s^2)."""

    m1: float = 1.0
    m2: float = 2.0
    l1: float = 1.0
    l2: float = 1.0
    r: float = float(np.sqrt(2.0))
    g: float = 9.8

    @property
    def q2_star(self) -> float:
        """Elbow angle on the circle, ``acos((r^2 - l1^2 - l2^2) / (2 l1 l2))`` (pi/2 here)."""
        return float(np.arccos((self.r**2 - self.l1**2 - self.l2**2) / (2 * self.l1 * self.l2)))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` of (60), shape ``(2, 2)``."""
        m1, m2, l1, l2 = self.m1, self.m2, self.l1, self.l2
        c2 = np.cos(q[1])
        m11 = (m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * c2
        m12 = m2 * l2**2 + m2 * l1 * l2 * c2
        return np.array([[m11, m12], [m12, m2 * l2**2]])

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``C(q, qd)`` of (60), shape ``(2, 2)``."""
        c12 = self.m2 * self.l1 * self.l2 * np.sin(q[1])
        return np.array([[-c12 * qd[1], -c12 * (qd[0] + qd[1])], [c12 * qd[0], 0.0]])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``G(q)`` of (60), shape ``(2,)`` (N m)."""
        m1, m2, l1, l2, g = self.m1, self.m2, self.l1, self.l2, self.g
        c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
        return np.array([(m1 + m2) * l1 * g * c1 + m2 * l2 * g * c12, m2 * l2 * g * c12])

    def phi(self, q: np.ndarray, dphi: float = 0.0) -> float:
        """Constraint (61)/(37): ``l1^2 + l2^2 + 2 l1 l2 cos q2 - r^2 - dphi`` (m^2)."""
        return float(self.l1**2 + self.l2**2 + 2 * self.l1 * self.l2 * np.cos(q[1]) - self.r**2 - dphi)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """``J(q) = dphi/dq = [0, -2 l1 l2 sin q2]``, shape ``(1, 2)`` (m^2/rad)."""
        return np.array([[0.0, -2 * self.l1 * self.l2 * np.sin(q[1])]])

    def reduced_multiplier(self, q1: float, qd1: float, tau: np.ndarray, d: np.ndarray) -> float:
        """``lambda`` from the reduced model (9) on the nominal circle, given ``tau`` and ``d``.

        Row 1 of (9) has no ``J^T lambda`` (``J1 = 0``): ``M11 qdd1 + G1 = tau1 + d1``.
        Row 2 then gives ``lambda = (M12 qdd1 + C12 qd1^2 + G2 - tau2 - d2) / J2``.
        """
        q = np.array([q1, self.q2_star])
        M, G = self.mass_matrix(q), self.gravity(q)
        qdd1 = (tau[0] + d[0] - G[0]) / M[0, 0]
        c12 = self.m2 * self.l1 * self.l2 * np.sin(self.q2_star)
        J2 = self.jacobian(q)[0, 1]
        return float((M[1, 0] * qdd1 + c12 * qd1**2 + G[1] - tau[1] - d[1]) / J2)


class ArmCirclePlant(MjPlant):
    """The MuJoCo arm of Example 1 with its circular equality constraint.

    Parameters
    ----------
    params:
        Nominal parameters (used only for ``r``: the circle the model is built for).
    surface_perturbation:
        ``dphi(t)`` of (37) in m^2 (``None``: fixed surface). The equality's target length is
        moved to ``sqrt(r^2 + dphi)`` before every MuJoCo step, evaluated at the end of that
        step (the discrete integrator enforces the constraint on the end-of-step state).
    """

    joints = ("q1", "q2")
    actuators = ("tau1", "tau2")

    def __init__(self, model: mujoco.MjModel | None = None, *, params: ArmParameters = ArmParameters(),
                 surface_perturbation: Callable[[float], float] | None = None,
                 control_dt: float | None = None):
        model = load_model(model_path("arm_circle.xml")) if model is None else model
        super().__init__(model, joints=self.joints, actuators=self.actuators, control_dt=control_dt)
        self.params = params
        self.eq_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "circle")
        self.tendon_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, "radius")
        if self.eq_id < 0 or self.tendon_id < 0:
            raise KeyError("arm model needs equality 'circle' on tendon 'radius'")
        self.length0 = float(model.tendon_length0[self.tendon_id])
        self.surface_perturbation = surface_perturbation
        self._row = -1

    def target_length(self, t: float) -> float:
        """Target end-effector distance ``sqrt(r^2 + dphi(t))`` (m)."""
        dphi = 0.0 if self.surface_perturbation is None else self.surface_perturbation(t)
        return float(np.sqrt(self.params.r**2 + dphi))

    def before_step(self, t_next: float) -> None:
        if self.surface_perturbation is not None:
            self.model.eq_data[self.eq_id, 0] = self.target_length(t_next) - self.length0

    def reset(self, **kwargs) -> None:
        self.model.eq_data[self.eq_id, 0] = self.target_length(0.0) - self.length0
        super().reset(**kwargs)
        rows = np.flatnonzero((self.data.efc_type == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY))
                              & (self.data.efc_id == self.eq_id))
        if rows.size != 1:
            raise RuntimeError(f"expected one constraint row for equality 'circle', found {rows.size}")
        self._row = int(rows[0])
        self._measured = False

    @property
    def length(self) -> float:
        """Current end-effector distance ``l(q)`` (m)."""
        return float(self.data.ten_length[self.tendon_id])

    @property
    def force_newton(self) -> float:
        """Constraint force along the tendon over the last step, ``efc_force`` (N)."""
        return float(self.data.efc_force[self._row])

    @property
    def multiplier(self) -> np.ndarray:
        """The paper's ``lambda`` for ``J = dphi/dq`` (61), shape ``(1,)``: ``f / (2 l)``.

        ``efc_force`` and ``ten_length`` are both those of the state at the start of the
        last MuJoCo step. Before the first step there is no measurement: NaN.
        """
        if not self._measured:
            return np.array([np.nan])
        return np.array([self.force_newton / (2.0 * self.length)])

    def step(self, tau: np.ndarray, d: np.ndarray) -> None:
        super().step(tau, d)
        self._measured = True

    def violation(self, t: float) -> float:
        """Distance of the end effector from the (possibly moving) circle, ``l - r_t(t)`` (m).

        Uses ``ten_length``, i.e. the state at the start of the last step, taken at time ``t``.
        """
        return self.length - self.target_length(t)

    def phi(self, t: float) -> float:
        """The paper's residual ``phi(q) = l^2 - r^2 - dphi(t)`` (m^2), same state as :meth:`violation`."""
        return self.length**2 - self.target_length(t) ** 2

    def jqd(self) -> float:
        """``J(q) qd = 2 l dl/dt`` (m^2/s) at the state of the last constraint evaluation."""
        return 2.0 * self.length * float(self.data.ten_velocity[self.tendon_id])

    def readings(self, t: float) -> dict[str, np.ndarray]:
        """Constraint readings of the last period (state at ``t``): force in N, residuals."""
        return {
            "lambda_newton": np.array([self.force_newton]),
            "violation": np.array([self.violation(t)]),
            "phi": np.array([self.phi(t)]),
            "jqd": np.array([self.jqd()]),
        }
