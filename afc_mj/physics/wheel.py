"""Example 2: a vertical wheel rolling without slipping on a plane (``models/wheel.xml``).

Paper coordinates ``q = [x, y, theta, phi]`` (contact point, rolling angle, heading), the
free coordinates ``z = [theta, phi]``. MuJoCo has no velocity-level equality constraint, so
the rolling constraints ``xd = thetad cos phi``, ``yd = thetad sin phi`` (r = 1) come from
Coulomb friction at a single sphere-plane contact, and ``lambda = [lambda1, lambda2]`` of
Example 2 is the tangential contact force on the wheel in world x and y (N). Closed forms
of the paper are :class:`WheelParameters` methods (test oracle); the plant is the generic
:class:`afc_mj.physics.rolling.NonholonomicPlant` of ``models/wheel.toml``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WheelParameters:
    """Nominal parameters of Example 2: ``m`` (kg), ``I_theta``, ``I_phi`` (kg m^2), ``r`` (m)."""

    m: float = 2.0
    i_theta: float = 1.0
    i_phi: float = 1.0
    r: float = 1.0

    @staticmethod
    def R(q: np.ndarray) -> np.ndarray:
        """``R(q)`` of Example 2, shape ``(4, 2)``: ``qd = R(q) zd``."""
        c, s = np.cos(q[3]), np.sin(q[3])
        return np.array([[c, 0.0], [s, 0.0], [1.0, 0.0], [0.0, 1.0]])

    def slip(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Rolling residual ``[xd - r thetad cos phi, yd - r thetad sin phi]`` (m/s), i.e. J(q) qd."""
        return np.array([qd[0] - self.r * qd[2] * np.cos(q[3]),
                         qd[1] - self.r * qd[2] * np.sin(q[3])])

    def reduced_inertia(self) -> np.ndarray:
        """``A_R = R^T M R = diag(m + I_theta, I_phi)`` (PN1), shape ``(2, 2)``."""
        return np.diag([self.m + self.i_theta, self.i_phi])

    def reduced_acceleration(self, q: np.ndarray, tau: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``zdd`` from (41): ``A_R zdd = R^T (B tau + d)`` (``R^T C_R = 0``, ``G = 0`` here)."""
        rhs = self.R(q).T @ d + tau
        return np.linalg.solve(self.reduced_inertia(), rhs)

    def multiplier(self, q: np.ndarray, qd: np.ndarray, zdd: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``lambda`` from rows 1-2 of (12): ``m (thetadd cos phi - thetad phid sin phi) - d1``, ..."""
        c, s = np.cos(q[3]), np.sin(q[3])
        th_d, ph_d = qd[2], qd[3]
        return np.array([
            self.m * (zdd[0] * c - th_d * ph_d * s) - d[0],
            self.m * (zdd[0] * s + th_d * ph_d * c) - d[1],
        ])
