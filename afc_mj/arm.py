"""Example 1: two-link arm whose end effector is held on a circle (``models/arm_circle.xml``).

Closed forms of the paper (eqs. (60), (61)) live here as :class:`ArmParameters` methods;
they serve as the test oracle for the MuJoCo plant and to set up the controllers.
:class:`ArmCirclePlant` reads the constraint from MuJoCo (through the generic
:class:`afc_mj.constrained.HolonomicPlant` and ``models/arm_circle.toml``):

* the tendon equality ``circle`` keeps ``l(q) = |end effector - joint 1|`` at its target
  ``r_t(t) = sqrt(r^2 + dphi(t))``; MuJoCo's row has residual ``l - r_t`` (m), Jacobian
  ``dl/dq`` and force ``f`` (N, along the tendon, ``qfrc_constraint = (dl/dq)^T f``);
* the paper's constraint is ``phi(q) = l^2 - r^2 - dphi(t)`` (61)/(37), so
  ``J = dphi/dq = 2 l dl/dq`` and the paper's multiplier is ``lambda = f / (2 l)``
  (``J^T lambda = (dl/dq)^T f``). ``lambda_d = 10`` means ``f = 20 sqrt(2)`` N.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .constrained import HolonomicPlant
from .description import PlantDescription, load_description
from .plant import model_path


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


class ArmCirclePlant(HolonomicPlant):
    """The MuJoCo arm of Example 1: ``models/arm_circle.xml`` + ``models/arm_circle.toml``.

    A :class:`afc_mj.constrained.HolonomicPlant` (lambda in the paper's units, ``J`` and
    ``L`` from MuJoCo) that also names the arm's parts: the tendon ``radius`` and the
    equality ``circle``.

    Parameters
    ----------
    surface_perturbation:
        ``dphi(t)`` of (37) in m^2 (``None``: the description's, a fixed circle by default).
        The target length moves to ``sqrt(r^2 + dphi)`` before every MuJoCo step, evaluated at
        the end of that step (the discrete integrator enforces the end-of-step state).
    control_dt:
        Control period (s), default the description's 1 ms.
    description:
        Another description of the same model (default: the bundled one).
    """

    def __init__(self, *, surface_perturbation: Callable[[float], float] | None = None,
                 control_dt: float | None = None, description: PlantDescription | None = None):
        desc = description or load_description(model_path("arm_circle.toml"))
        if control_dt is not None:
            desc = replace(desc, control_dt=control_dt)
        super().__init__(desc, surface_perturbation=surface_perturbation)
        self.eq_id = self.eq_ids[0]
        self.tendon_id = int(self.model.eq_obj1id[self.eq_id])

    @property
    def length(self) -> float:
        """End-effector distance ``l(q)`` (m) at the state of the last constraint evaluation."""
        return float(self.data.ten_length[self.tendon_id])

    def target_length(self, t: float) -> float:
        """Target end-effector distance ``sqrt(r^2 + dphi(t))`` (m)."""
        return self.target(t)

    @property
    def force_newton(self) -> float:
        """Constraint force along the tendon over the last period, ``efc_force`` (N)."""
        return float(self.readings(self.time)["lambda_newton"][0])

    def violation(self, t: float) -> float:
        """``l - r_t(t)`` (m) for the state at the start of the last step, taken at time ``t``."""
        return self.length - self.target(t)

    def phi(self, t: float) -> float:
        """The paper's residual ``phi(q) = l^2 - r^2 - dphi(t)`` (m^2), same state as :meth:`violation`."""
        return self.length**2 - self.target(t) ** 2
