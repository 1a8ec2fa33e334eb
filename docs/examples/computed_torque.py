"""Computed torque with the nominal model: a law that is not in the paper, scored by the suite.

    afc-mj evaluate docs/examples/computed_torque.py:ComputedTorque --suite v1 --out results/ct

``ComputedTorque(plant, task_spec, controller_spec)`` is the factory (the protocol of
``afc_mj.run.runs.simulate(..., factory=...)``): it builds one controller for a built plant.
The model it inverts is the *nominal* one, the plant's MJCF as written: the suite's model
error (``PlantSpec.scale``) is unknown to it, as to the built-in laws.

Holonomic plants (the arms on their circles and the ring). With M(q) and h(q, qd) = C qd + G
from the nominal MJCF at the measured state, the constraint's J and L from the observation,

    v      = clip(qdd_ref + kd (qd_ref - qd1) + kp (q_ref - q1), +-V_MAX)    (free coordinates)
    qdd_d  = L v - J^+ (Jdot qd)                 (a joint acceleration on the constraint)
    tau    = M qdd_d + h - J^T lambda_c

with lambda_c the force feedback of (23) (``ForceFeedback``, the plant's k_lambda). On the
constraint ``L^T J^T = 0``, so L^T M L (qdd1 - v) = L^T d: with the exact model the error obeys
e'' + kd e' + kp e = (disturbance only). ``Jdot qd`` is a backward difference of the
observed J over one control period (zero for the paper's nominal J).

Rolling plants (the wheel, the robot). qd = R z': the reduced dynamics are
A z'' = R^T B tau + R^T d with A = R^T M R, constant for both bundled rolling plants (and
R^T C_R = 0, README of each); A is computed once from the nominal model at the keyframe, and

    tau = (R^T B)^-1 A v,    v = clip(zdd_ref + kd (zd_ref - zd) + kp (z_ref - z), +-V_MAX).

Gains: kp = OMEGA^2, kd = 2 OMEGA (critically damped error, OMEGA = 10 rad/s on every plant).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from afc_mj.control.force import ForceFeedback
from afc_mj.physics.build import build_plant
from afc_mj.physics.mjcf import load_model

OMEGA = 10.0  # rad/s: natural frequency of the tracking error, critically damped
# rad/s^2: bound on each commanded acceleration v. The paper's wheel starts 1 rad and 1 rad/s
# off its reference; unbounded, v would ask 60 N m of the axle at t = 0, beyond the friction
# (mu N = 39 N at the 1 m radius), and the wheel would slide off. The bound only acts at start-up.
V_MAX = 10.0


class ComputedTorque:
    """Computed torque on the nominal model (module docstring); one instance per run."""

    def __init__(self, plant, task_spec, controller_spec):
        info = plant.info
        self.free = list(info.free_index)
        self.kp, self.kd = OMEGA**2, 2.0 * OMEGA
        self.dt = info.control_dt
        self.holonomic = info.kind == "holonomic"
        if self.holonomic:
            # The nominal model: the MJCF compiled afresh, without the suite's scale factors.
            self.model = load_model(plant.spec.mjcf)
            self.data = mujoco.MjData(self.model)
            self.qadr, self.vadr = plant.qadr, plant.vadr
            self.M = np.zeros((self.model.nv, self.model.nv))
            self.ix = np.ix_(self.vadr, self.vadr)
            self.force = ForceFeedback(controller_spec.gains.k_lambda)
            self.m = info.n_lambda
        else:
            nominal = build_plant(dataclasses.replace(plant.spec, scale=()))  # at its keyframe
            R = nominal.R()
            M = np.zeros((nominal.model.nv, nominal.model.nv))
            mujoco.mj_fullM(nominal.model, nominal.data, M)
            v = nominal.vadr
            self.A = R.T @ M[np.ix_(v, v)] @ R
            self.RtB_inv = np.linalg.inv(info.B[self.free])
        self.reset()

    def reset(self):
        self.J_prev = None
        if self.holonomic:
            self.force.reset(self.m)

    def _v(self, obs):
        e = obs.q_ref - obs.q[self.free]
        ed = obs.qd_ref - obs.qd[self.free]
        return np.clip(obs.qdd_ref + self.kd * ed + self.kp * e, -V_MAX, V_MAX)

    def control(self, obs):
        v = self._v(obs)
        if not self.holonomic:
            return self.RtB_inv @ (self.A @ v)
        d = self.data
        d.qpos[self.qadr] = obs.q
        d.qvel[self.vadr] = obs.qd
        mujoco.mj_fwdPosition(self.model, d)
        mujoco.mj_fwdVelocity(self.model, d)
        mujoco.mj_fullM(self.model, d, self.M)
        M = self.M[self.ix]
        h = d.qfrc_bias[self.vadr]
        J = obs.J
        qdd = obs.L @ v
        if self.J_prev is not None and not np.array_equal(J, self.J_prev):
            Jdot_qd = (J - self.J_prev) @ obs.qd / self.dt
            qdd -= J.T @ np.linalg.solve(J @ J.T, Jdot_qd)  # J^+ (Jdot qd)
        self.J_prev = J.copy()
        lam_c = self.force.command(obs.lam, obs.lambda_d)
        return M @ qdd + h - J.T @ lam_c
