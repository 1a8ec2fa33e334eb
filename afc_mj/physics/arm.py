"""Example 1: two-link arm whose end effector is held on a circle (``models/arm_circle.xml``).

Closed forms of the paper (eqs. (60), (61)) live here as :class:`ArmParameters` methods;
they are the test oracle for the MuJoCo plant. The plant itself is the generic
:class:`afc_mj.physics.holonomic.HolonomicPlant` of ``models/arm_circle.toml``:

* the tendon equality ``circle`` keeps ``l(q) = |end effector - joint 1|`` at its target
  ``r_t(t) = sqrt(r^2 + dphi(t))``; MuJoCo's row has residual ``l - r_t`` (m), Jacobian
  ``dl/dq`` and force ``f`` (N, along the tendon, ``qfrc_constraint = (dl/dq)^T f``);
* the paper's constraint is ``phi(q) = l^2 - r^2 - dphi(t)`` (61)/(37), so
  ``J = dphi/dq = 2 l dl/dq`` and the paper's multiplier is ``lambda = f / (2 l)``
  (``J^T lambda = (dl/dq)^T f``). ``lambda_d = 10`` means ``f = 20 sqrt(2)`` N.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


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


def two_link_constants(plant) -> dict[str, float]:
    """``l1``, ``l2`` (m), ``q2_star`` (rad) and ``g`` (m/s^2) of a two-link arm, measured
    from its MJCF for the Case 5 regressor (Remark 3.5).

    ``l1`` is the distance between the two joints' anchors and ``l2`` from the second joint
    to the last site of the constraint's tendon (the end effector), both at ``qpos0``;
    ``q2_star`` is the second joint's angle at the plant's keyframe (on the circle);
    ``g`` is ``|gravity|``.
    """
    m = plant.model
    if plant.n != 2:
        raise ValueError(f"the two_link_arm regressor needs a 2-joint plant, {plant.spec.name!r} "
                         f"has {plant.n}")
    d = mujoco.MjData(m)
    mujoco.mj_fwdPosition(m, d)
    a1, a2 = d.xanchor[plant.joint_ids[0]], d.xanchor[plant.joint_ids[1]]
    tendon = int(m.eq_obj1id[plant.eq_ids[0]])
    last = int(m.tendon_adr[tendon] + m.tendon_num[tendon] - 1)
    end = d.site_xpos[int(m.wrap_objid[last])]
    l1, l2 = float(np.linalg.norm(a2 - a1)), float(np.linalg.norm(end - a2))
    if plant.keyframe is not None:
        mujoco.mj_resetDataKeyframe(m, d, plant.keyframe)
    q2 = float(d.qpos[plant.qadr[1]])
    return {"l1": l1, "l2": l2, "q2_star": q2, "g": float(np.linalg.norm(m.opt.gravity))}
