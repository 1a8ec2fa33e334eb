"""Example 2: a vertical wheel rolling without slipping on a plane (``models/wheel.xml``).

Paper coordinates ``q = [x, y, theta, phi]`` (contact point, rolling angle, heading), the
free coordinates ``z = [theta, phi]``. MuJoCo has no velocity-level equality constraint, so
the rolling constraints ``xd = thetad cos phi``, ``yd = thetad sin phi`` (r = 1) come from
Coulomb friction at a single sphere-plane contact, and ``lambda = [lambda1, lambda2]`` of
Example 2 is the tangential contact force on the wheel in world x and y (N). Closed forms
of the paper are :class:`WheelParameters` methods (test oracle).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .plant import MjPlant, load_model, model_path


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


class WheelPlant(MjPlant):
    """The MuJoCo wheel of Example 2 with its rolling contact.

    ``multiplier`` is ``lambda = [lambda1, lambda2]`` (N), the friction force on the wheel over
    the last period; :meth:`readings` adds the normal force, the slip velocity at the contact
    and ``|lambda| / (mu N)`` (1 is the edge of the friction cone).
    """

    joints = ("x", "y", "theta", "phi")
    actuators = ("tau1", "tau2")

    def __init__(self, model: mujoco.MjModel | None = None, *,
                 params: WheelParameters = WheelParameters(), control_dt: float | None = None):
        model = load_model(model_path("wheel.xml")) if model is None else model
        super().__init__(model, joints=self.joints, actuators=self.actuators, control_dt=control_dt)
        self.params = params
        self.wheel_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "wheel")
        self.ground_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ground")
        if self.wheel_geom < 0 or self.ground_geom < 0:
            raise KeyError("wheel model needs geoms named 'wheel' and 'ground'")
        self._wrench = np.zeros(6)
        self._q_pre = np.zeros(4)
        self._qd_pre = np.zeros(4)
        self._measured = False

    def reset(self, **kwargs) -> None:
        super().reset(**kwargs)
        self._measured = False

    def step(self, tau: np.ndarray, d: np.ndarray) -> None:
        self._q_pre, self._qd_pre = self.q.copy(), self.qd.copy()
        super().step(tau, d)
        self._measured = True

    def contact_force(self) -> tuple[np.ndarray, float, float]:
        """World force on the wheel at the ground contact and its friction coefficient.

        ``(f_world (3,), normal force (N), mu)``; zeros if the wheel is off the ground.
        ``mj_contactForce`` gives the force of geom1 on geom2 in the contact frame, whose
        rows are stored in ``contact.frame``.
        """
        data = self.data
        for i in range(data.ncon):
            con = data.contact[i]
            pair = (con.geom1, con.geom2)
            if self.wheel_geom not in pair or self.ground_geom not in pair:
                continue
            mujoco.mj_contactForce(self.model, data, i, self._wrench)
            f = con.frame.reshape(3, 3).T @ self._wrench[:3]
            if con.geom1 == self.wheel_geom:
                f = -f
            return f, float(self._wrench[0]), float(con.friction[0])
        return np.zeros(3), 0.0, float("nan")

    @property
    def multiplier(self) -> np.ndarray:
        """``lambda = [lambda1, lambda2]`` (N) over the last period; NaN before the first step."""
        if not self._measured:
            return np.full(2, np.nan)
        return self.contact_force()[0][:2]

    def slip(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Slip velocity of the contact point, ``[xd - r thetad cos phi, yd - r thetad sin phi]`` (m/s)."""
        r = self.params.r
        return np.array([qd[0] - r * qd[2] * np.cos(q[3]), qd[1] - r * qd[2] * np.sin(q[3])])

    def readings(self, t: float) -> dict[str, np.ndarray]:
        """Contact readings of the last period; the slip at the state at its start (time ``t``)."""
        f, normal, mu = self.contact_force()
        ratio = np.hypot(f[0], f[1]) / (mu * normal) if normal > 0 else np.inf
        return {
            "normal_force": np.array(normal),
            "slip": self.slip(self._q_pre, self._qd_pre),
            "friction_ratio": np.array(ratio),
        }
