"""The closed loop: read the plant, call the controller, apply, step, record.

:func:`run` only coordinates (dm_control's ``Environment`` pattern): the plant owns MuJoCo,
the controller owns the law, :class:`Recording` owns the arrays.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from . import __version__

ProgressFn = Callable[[float], None]


@dataclass
class Recording:
    """Time series of one run: ``arrays[name]`` has shape ``(N, ...)``, one row per control step.

    Row ``k`` holds the state at ``t[k] = k dt``, the torque and disturbance applied over
    ``[t[k], t[k] + dt)`` and the constraint force MuJoCo computed for that interval.
    ``metadata`` holds the parameters and versions (JSON-serializable).
    """

    arrays: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (``.npz``): every array plus ``metadata`` as a JSON string.

        Load with numpy alone: ``z = np.load(path); json.loads(str(z["metadata"]))``.
        """
        path = Path(path)
        if path.suffix != ".npz":  # numpy appends it; return the file actually written
            path = path.with_name(path.name + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, metadata=np.array(json.dumps(self.metadata, indent=1)),
                            **self.arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Recording:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k != "metadata"}
            metadata = json.loads(str(z["metadata"]))
        return cls(arrays, metadata)


class SimulationDiverged(RuntimeError):
    """The closed loop produced non-finite torques or MuJoCo reported unstable accelerations."""


def run(plant, controller, *, duration: float, disturbance: Callable[[float], np.ndarray],
        q0: np.ndarray | None = None, qd0: np.ndarray | None = None,
        lambda_d: Callable[[float], np.ndarray] | None = None,
        reference: Callable[[float], tuple] | None = None,
        progress: ProgressFn | None = None, metadata: dict[str, Any] | None = None) -> Recording:
    """Simulate ``duration`` seconds of the closed loop and return the recording.

    Parameters
    ----------
    plant:
        An :class:`afc_mj.plant.MjPlant` subclass with ``multiplier``, ``readings(t)`` and
        ``geometry()`` (extra keyword arrays for the controller, e.g. ``J`` and ``L``).
    controller:
        Object with ``reset()``, ``control(t, q, qd, lam, **geometry) -> tau`` and ``free``
        (indices of the free coordinates in ``q``). The package's controllers also expose
        ``q_ref``/``qd_ref`` (recorded), ``lambda_c``, and their parameter ``groups``
        (``theta_norm_sq``, ``projection_active``); a controller without them is recorded
        without those arrays. See README.md, "Your own controller".
    duration:
        Simulated time (s), > 0.
    disturbance:
        ``d(t)``, shape ``(n,)``, applied as generalized forces on ``q``.
    q0, qd0:
        Initial coordinates/velocities overriding the model's keyframe.
    lambda_d:
        Desired multiplier ``lambda_d(t)``, recorded for holonomic plants.
    reference:
        ``(q_d, qd_d, qdd_d)(t)`` of the free coordinates, recorded as ``q_ref``/``qd_ref``;
        default: the controller's own ``q_ref``/``qd_ref`` after each call.
    progress:
        Called with the fraction done, about every 2 % of the run.
    """
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    dt = plant.control_dt
    steps = int(round(duration / dt))
    if steps < 1:
        raise ValueError(f"duration {duration} s is shorter than one control period {dt} s")
    plant.reset(q=q0, qd=qd0)
    controller.reset()
    warnings = plant.data.warning
    bad = (int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADCTRL),
           int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL))
    warn_before = [int(warnings[w].number) for w in bad]
    lam = plant.multiplier
    free = np.asarray(controller.free, dtype=int)
    groups = getattr(controller, "groups", ())
    n_groups = len(groups)
    has_lambda_c = hasattr(controller, "lambda_c")
    buf: dict[str, np.ndarray] = {}

    def put(name: str, k: int, value) -> None:
        if name not in buf:
            value = np.asarray(value)
            buf[name] = np.empty((steps, *value.shape), dtype=value.dtype)
        buf[name][k] = value

    every = max(1, steps // 50)
    for k in range(steps):
        t = k * dt
        q, qd = plant.q.copy(), plant.qd.copy()
        tau = controller.control(t, q, qd, lam, **plant.geometry())
        if not np.all(np.isfinite(tau)):
            raise SimulationDiverged(f"controller returned non-finite torque at t = {t:.4f} s")
        d = disturbance(t)
        plant.step(tau, d)
        if any(int(warnings[w].number) != n0 for w, n0 in zip(bad, warn_before, strict=True)):
            raise SimulationDiverged(
                f"MuJoCo rejected the state or controls at t = {t:.4f} s (bad accelerations, "
                "controls, positions or velocities: it would reset or zero them)"
            )
        lam = plant.multiplier
        put("t", k, t)
        put("q", k, q)
        put("qd", k, qd)
        if reference is not None:
            q_d, qd_d, _ = reference(t)
        else:
            q_d, qd_d = controller.q_ref, controller.qd_ref
        put("q_ref", k, q_d)
        put("qd_ref", k, qd_d)
        put("q_free", k, q[free])
        put("qd_free", k, qd[free])
        put("tau", k, tau)
        put("d", k, d)
        put("lambda", k, lam)
        if lambda_d is not None:
            put("lambda_d", k, lambda_d(t))
            if has_lambda_c:
                put("lambda_c", k, controller.lambda_c)
        for name, value in plant.readings(t).items():
            put(name, k, value)
        if n_groups:
            put("theta_norm_sq", k, controller.group_norms_sq())
            put("projection_active", k, controller.projection_active)
        if progress is not None and (k % every == 0 or k == steps - 1):
            progress((k + 1) / steps)
    meta = {
        "afc_mj_version": __version__,
        "mujoco_version": mujoco.__version__,
        "control_dt": dt,
        "physics_timestep": plant.timestep,
        "duration": steps * dt,
        "steps": steps,
        "parameter_groups": [g.name for g in groups],
    }
    meta.update(metadata or {})
    return Recording(buf, meta)
