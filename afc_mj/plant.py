"""MuJoCo plants: an MJCF model plus a thin class that names its parts.

:class:`MjPlant` owns ``MjModel``/``MjData``. It resolves joints and actuators by name once,
exposes the paper's generalized coordinates ``q, qd`` (shape ``(n,)``) as arrays, applies the
torques ``tau`` (``ctrl``) and the disturbance ``d`` of (3) (``qfrc_applied``) and advances
the physics by one control period (an integer number of MuJoCo steps).

Subclasses add the constraint readings: :class:`afc_mj.arm.ArmCirclePlant` (holonomic,
equality constraint), :class:`afc_mj.wheel.WheelPlant` (rolling contact).
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

_ONE_DOF = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def model_path(name: str) -> Path:
    """Path of a bundled model file (``"arm_circle.xml"``) in the ``models/`` folder."""
    path = Path(str(resources.files("afc_mj.models").joinpath(name)))
    if not path.is_file():
        raise FileNotFoundError(f"no bundled model named {name!r} (looked for {path})")
    return path


def load_model(path: str | Path) -> mujoco.MjModel:
    """Compile an MJCF file, with a one-line error naming the file on failure."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"file not found: {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:  # MuJoCo reports XML/compile errors as ValueError
        one_line = " ".join(str(err).split())  # MuJoCo's message spans lines
        raise ValueError(f"MuJoCo could not compile {path.name}: {one_line}") from None


def _resolve(model: mujoco.MjModel, obj: mujoco.mjtObj, names: Sequence[str], kind: str) -> np.ndarray:
    ids = []
    for name in names:
        i = mujoco.mj_name2id(model, obj, name)
        if i < 0:
            raise KeyError(f"model {model_name(model)!r} has no {kind} named {name!r}")
        ids.append(i)
    return np.asarray(ids, dtype=int)


def model_name(model: mujoco.MjModel) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MODEL, 0) or "<unnamed>"


class MjPlant:
    """A MuJoCo model seen through the paper's coordinates.

    Parameters
    ----------
    model:
        Compiled model.
    joints:
        Names of the 1-dof joints (hinge/slide) whose ``qpos``/``qvel`` are ``q``/``qd``, in
        the paper's order.
    actuators:
        Names of the actuators receiving ``tau``, in order.
    control_dt:
        Control period (s); must be an integer multiple of the model timestep.
    keyframe:
        Name of the keyframe giving the initial state (``None``: ``qpos0``, at rest).
    """

    def __init__(self, model: mujoco.MjModel, *, joints: Sequence[str], actuators: Sequence[str],
                 control_dt: float | None = None, keyframe: str | None = "initial"):
        self.model = model
        self.data = mujoco.MjData(model)
        self.joint_ids = _resolve(model, mujoco.mjtObj.mjOBJ_JOINT, joints, "joint")
        for name, j in zip(joints, self.joint_ids, strict=True):
            if int(model.jnt_type[j]) not in _ONE_DOF:
                raise ValueError(f"joint {name!r} must be a hinge or slide joint")
        self.actuator_ids = _resolve(model, mujoco.mjtObj.mjOBJ_ACTUATOR, actuators, "actuator")
        self.qadr = model.jnt_qposadr[self.joint_ids]
        self.vadr = model.jnt_dofadr[self.joint_ids]
        self.timestep = float(model.opt.timestep)
        if control_dt is None:
            control_dt = self.timestep
        ratio = control_dt / self.timestep
        self.substeps = int(round(ratio))
        if self.substeps < 1 or abs(ratio - self.substeps) > 1e-9 * max(1.0, ratio):
            raise ValueError(
                f"control period {control_dt} s must be an integer multiple of the model "
                f"timestep {self.timestep} s"
            )
        self.control_dt = self.substeps * self.timestep
        self.keyframe = None
        if keyframe is not None:
            self.keyframe = int(_resolve(model, mujoco.mjtObj.mjOBJ_KEY, [keyframe], "keyframe")[0])
        self.time = 0.0
        self._steps = 0

    @property
    def n(self) -> int:
        """Number of generalized coordinates ``q`` seen by the controller."""
        return len(self.joint_ids)

    def reset(self, *, q: np.ndarray | None = None, qd: np.ndarray | None = None) -> None:
        """Reset to the keyframe (or ``qpos0``), overriding ``q``/``qd`` if given; runs ``mj_forward``."""
        if self.keyframe is None:
            mujoco.mj_resetData(self.model, self.data)
        else:
            mujoco.mj_resetDataKeyframe(self.model, self.data, self.keyframe)
        if q is not None:
            self.data.qpos[self.qadr] = np.asarray(q, dtype=float)
        if qd is not None:
            self.data.qvel[self.vadr] = np.asarray(qd, dtype=float)
        self.time = 0.0
        self._steps = 0
        self.data.time = 0.0
        mujoco.mj_forward(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        """Generalized coordinates, shape ``(n,)``."""
        return self.data.qpos[self.qadr]

    @property
    def qd(self) -> np.ndarray:
        """Generalized velocities, shape ``(n,)``."""
        return self.data.qvel[self.vadr]

    def geometry(self) -> dict[str, np.ndarray]:
        """Arrays passed to the controller as keywords each step (none by default)."""
        return {}

    def before_step(self, t_next: float) -> None:
        """Hook for subclasses: update time-varying model data for the step ending at ``t_next``."""

    def step(self, tau: np.ndarray, d: np.ndarray) -> None:
        """Hold torques ``tau`` (actuator order) and disturbance ``d`` (``(n,)``, on ``q``) for one period."""
        self.data.ctrl[self.actuator_ids] = tau
        self.data.qfrc_applied[self.vadr] = d
        for _ in range(self.substeps):
            self.before_step(self.data.time + self.timestep)
            mujoco.mj_step(self.model, self.data)
        self._steps += 1
        self.time = self._steps * self.control_dt
