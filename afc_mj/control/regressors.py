"""Classical regressors ``F = Y theta`` of the regressor-adaptive baselines (Remark 3.5).

Each takes the plant's measured constants (never Example 1's nominal numbers) and lists one
parameter group, or none with ``projection=None``: fixed parameters, nothing adapts (the
computed-torque law). Built by name from ``PlantSpec.regressor`` (:mod:`afc_mj.control.build`).
"""

from __future__ import annotations

import numpy as np

from .approximator import ParameterGroup
from .projection import Projection


def _groups(name: str, n: int, gamma: float, projection: Projection | None):
    return () if projection is None else (ParameterGroup(name, slice(0, n), gamma, projection),)


class ArmRegressor:
    """Classical regressor of Case 5 for Example 1: ``F = Y(q1, qd1, zeta1, zeta2) [m1, m2]^T``.

    From (60) restricted to the circle ``q2 = q2*`` (reduced form (9)) with
    ``zeta1 = qdd_d - p (qd1 - qd_d)``, ``zeta2 = qd_d - p (q1 - q_d)``::

        Y11 = l1^2 zeta1 + l1 g cos q1
        Y12 = (l1^2 + l2^2 + 2 l1 l2 cos q2*) zeta1 + l1 g cos q1 + l2 g cos(q1 + q2*)
        Y21 = 0
        Y22 = (l2^2 + l1 l2 cos q2*) zeta1 + l1 l2 sin q2* qd1 zeta2 + l2 g cos(q1 + q2*)

    With ``l1 = l2 = 1`` this is the paper's ``Y11 ... Y14``, with ``Y14``'s middle term
    multiplying ``zeta2`` (the printed formula repeats ``zeta1`` there, a typo: the term is
    ``C_L zeta2`` with ``C_L = [0, C12(q2*) qd1]^T``). Shape ``(2, 2)``.
    """

    def __init__(self, *, l1: float, l2: float, q2_star: float, g: float, gamma: float,
                 projection: Projection | None):
        self.l1, self.l2, self.q2s, self.g = l1, l2, q2_star, g
        self.n_params = 2
        self.groups = _groups("masses", 2, gamma, projection)

    def regressor(
        self, q1: np.ndarray, qd1: np.ndarray, zeta1: np.ndarray, zeta2: np.ndarray
    ) -> np.ndarray:
        l1, l2, c2, s2, g = self.l1, self.l2, np.cos(self.q2s), np.sin(self.q2s), self.g
        a, v, z1, z2 = q1[0], qd1[0], zeta1[0], zeta2[0]
        c1, c12 = np.cos(a), np.cos(a + self.q2s)
        return np.array([
            [l1**2 * z1 + l1 * g * c1,
             (l1**2 + l2**2 + 2 * l1 * l2 * c2) * z1 + l1 * g * c1 + l2 * g * c12],
            [0.0, (l2**2 + l1 * l2 * c2) * z1 + l1 * l2 * s2 * v * z2 + l2 * g * c12],
        ])


class DiagonalInertiaRegressor:
    """Regressor of a plant whose reduced dynamics are ``diag(Theta) zdd`` (Example 2).

    For the wheel ``R^T H = diag(m + I_theta, I_phi) zeta1`` (``R^T C_R = 0``, ``G = 0``), so
    ``Y = diag(zeta1)`` and ``Theta = [m + I_theta, I_phi]``. Shape ``(kappa, kappa)``.
    """

    def __init__(self, *, n_free: int, gamma: float, projection: Projection | None):
        self.n_params = n_free
        self.groups = _groups("inertia", n_free, gamma, projection)

    def regressor(
        self, q1: np.ndarray, qd1: np.ndarray, zeta1: np.ndarray, zeta2: np.ndarray
    ) -> np.ndarray:
        return np.diag(zeta1)
