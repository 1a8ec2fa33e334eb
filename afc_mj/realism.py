"""Realism around any controller (Remark 3.3's practical concerns): measurement noise, a
control delay and actuator saturation, as one small wrapper (Gymnasium's habit: wrappers,
not flags in the loop). The task spec says which apply (:class:`afc_mj.specs.TaskSpec`:
``noise``, ``delay``, ``torque_limit``); the control period is the plant spec's
``control_dt`` (an integer multiple of the MJCF timestep).

What it does to the recorded arrays: ``q``, ``qd`` and ``lambda`` stay the plant's true
values (the noise only reaches the controller); ``tau`` is the torque applied to the plant
(delayed and clipped); ``tau_command`` records what the controller returned at that step.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

from .protocols import DiagnosticField, Observation
from .specs.errors import SpecError
from .specs.task import TaskSpec


def torque_bounds(plant, task: TaskSpec) -> tuple[np.ndarray, np.ndarray] | None:
    """``(low, high)`` per actuator from ``task.torque_limit`` (None: no saturation)."""
    lim = task.torque_limit
    if lim is None:
        return None
    if lim == "mjcf":
        m, ids = plant.model, plant.actuator_ids
        if not np.all(m.actuator_ctrllimited[ids]):
            names = [a for a, i in zip(plant.spec.actuators, ids, strict=True)
                     if not m.actuator_ctrllimited[i]]
            raise SpecError(f"{task.source}: task.torque_limit: 'mjcf' needs ctrlrange on every "
                            f"actuator; {names} of {plant.spec.mjcf.name} have none")
        r = m.actuator_ctrlrange[ids]
        return r[:, 0].copy(), r[:, 1].copy()
    high = np.asarray(lim, dtype=float)
    return -high, high


def needed(task: TaskSpec) -> bool:
    return task.noise.active or task.delay > 0 or task.torque_limit is not None


class Realism:
    """Noise on the observation, then the controller, then delay, then saturation."""

    def __init__(self, inner, plant, task: TaskSpec):
        self.inner, self.task = inner, task
        self.bounds = torque_bounds(plant, task)
        self.n_act = len(plant.spec.actuators)
        self.rule_count = getattr(inner, "rule_count", 0)
        schema = dict(getattr(inner, "diagnostics_schema", {}))
        schema["tau_command"] = DiagnosticField("N m or N (controller output before delay and "
                                                "saturation)", tuple(plant.spec.actuators))
        self.diagnostics_schema = schema
        self._inner_diag = getattr(inner, "diagnostics", None)
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self.rng = np.random.default_rng(self.task.noise.seed)
        self.queue: deque[np.ndarray] = deque([np.zeros(self.n_act)] * self.task.delay)
        self.tau_command = np.zeros(self.n_act)

    def _noisy(self, obs: Observation) -> Observation:
        nz = self.task.noise
        if not nz.active:
            return obs
        r = self.rng
        return replace(obs, q=obs.q + nz.q * r.standard_normal(obs.q.shape),
                       qd=obs.qd + nz.qd * r.standard_normal(obs.qd.shape),
                       lam=obs.lam + nz.lam * r.standard_normal(obs.lam.shape))

    def control(self, obs: Observation) -> np.ndarray:
        cmd = np.asarray(self.inner.control(self._noisy(obs)), dtype=float)
        self.tau_command = cmd
        if self.task.delay:
            self.queue.append(cmd)
            cmd = self.queue.popleft()
        if self.bounds is not None:
            cmd = np.clip(cmd, *self.bounds)
        return cmd

    def diagnostics(self) -> dict[str, np.ndarray]:
        out = dict(self._inner_diag()) if self._inner_diag is not None else {}
        out["tau_command"] = self.tau_command
        return out
