"""A chattering sliding-mode law: high gain buys tracking, and suite v2 charges for it.

    afc-mj evaluate docs/examples/chattering.py:Chattering --suite v2 --out results/chatter

The law of issue 16: the classic sliding-mode controller (Utkin 1977; Slotine & Li, *Applied
Nonlinear Control*, 1991, Sec. 7.1, eq. 7.8 with the boundary layer of Sec. 7.2 left out) on the
paper's sliding variable. With the free coordinates q1, their reference q_d and p of (16),

    s   = xbar2 = (qd1 - qd_d) + p (q1 - q_d)                      (the sliding surface s = 0)
    u   = -k0 s - K sign(s)                                         (per free coordinate)

holonomic plants (the arms, the ring): tau = E u - J^T lambda_c, with E the free columns and
lambda_c the force feedback of (23) (``ForceFeedback``, the plant's k_lambda), as the PD law;
rolling plants: tau = (R^T B)^-1 u.

``K = SWITCH k0`` with the plant's k0 (N m s/rad) and SWITCH = 1 rad/s: a switching torque of
the size of the PD term at a velocity error of 1 rad/s, far above what the disturbances need.
With no boundary layer, sign(s) flips as soon as s crosses zero, which the sampled loop makes
happen every control step: the torque alternates by 2K from step to step. The tracking error is
small (the sampled sliding mode holds |s| ~ K dt / inertia), so v1's tracking-only score
rewards it; its effort and its smoothness (RMS change of tau per step) are many times PD's,
and suite v2's geometric mean over the axes scores it worse than the fuzzy law
(``tests/test_scorecard_v2.py``).
"""

from __future__ import annotations

import numpy as np

from afc_mj.control.force import ForceFeedback

SWITCH = 1.0  # rad/s: K = SWITCH k0, the switching gain (module docstring)


class Chattering:
    """Sliding mode with sign(s) and a high gain, no boundary layer (module docstring)."""

    def __init__(self, plant, task_spec, controller_spec):
        info = plant.info
        self.free = list(info.free_index)
        g = controller_spec.gains
        self.p, self.k0 = g.p, g.k0
        self.K = SWITCH * g.k0
        self.holonomic = info.kind == "holonomic"
        if self.holonomic:
            n, kappa = len(info.joints), len(self.free)
            self.E = np.zeros((n, kappa))
            self.E[self.free, np.arange(kappa)] = 1.0
            self.force = ForceFeedback(g.k_lambda)
            self.m = info.n_lambda
        else:
            self.RtB_inv = np.linalg.inv(info.B[self.free])
        self.reset()

    def reset(self):
        if self.holonomic:
            self.force.reset(self.m)

    def control(self, obs):
        e = obs.q[self.free] - obs.q_ref
        s = (obs.qd[self.free] - obs.qd_ref) + self.p * e
        u = -self.k0 * s - self.K * np.sign(s)
        if not self.holonomic:
            return self.RtB_inv @ u
        return self.E @ u - obs.J.T @ self.force.command(obs.lam, obs.lambda_d)
