"""A Gymnasium environment on any afc_mj plant and task (the ``[gym]`` extra).

:class:`ConstrainedEnv` coordinates the same three objects as the run loop
(:func:`afc_mj.run.loop.run`): a plant built from a :class:`~afc_mj.specs.PlantSpec`, the
signals of a :class:`~afc_mj.specs.TaskSpec`, and an agent in place of the controller.
One ``step(action)`` applies ``tau = action`` and the task's disturbance ``d(t)`` for
``frame_skip`` control periods, exactly as the run loop does, so a built-in controller
driven through the environment reproduces ``afc-mj run`` bit for bit
(``tests/test_gym.py``).

Observation (``Box``, float64, unbounded), in this order (``env.unwrapped.layout`` gives
each part's slice):

====================  ==========  =====================================================
part                  length      meaning
====================  ==========  =====================================================
``q``                 n           generalized coordinates, the plant spec's joint order
``qd``                n           their velocities
``lam``               m           constraint force of the last control period, the
                                  plant's lambda units (0 at ``t = 0``, before any step:
                                  the plant reports NaN there)
``q_ref``             kappa       the task's reference of the free coordinates
``qd_ref``            kappa       its derivative
``t``                 1           time, s
====================  ==========  =====================================================

``env.unwrapped.last_observation`` is the same state as an afc_mj
:class:`~afc_mj.protocols.Observation` (with ``qdd_ref``, ``lambda_d`` and the geometry
``J``, ``L``), which is what the built-in laws take.

Action: ``tau``, one entry per actuator (N m or N), in ``[-bound, bound]``: the actuators'
``ctrlrange`` when every one is limited in the MJCF, else ``torque_bound`` (default
:data:`TORQUE_BOUND` = 200 N m, above the peak torques of the paper's runs after start-up,
e.g. 39 N m in Case 2). Actions outside the box are clipped to it; an action of another
shape than ``action_space.shape`` (no broadcasting) or with a non-finite entry raises
``ValueError`` naming the expected shape.

Reward after each step, from the new observation::

    r = -( ||q_free - q_ref||^2 + w_f ||lambda - lambda_d||^2 )

(rad^2, plus ``w_f`` = ``force_weight`` times the force error squared in the plant's
lambda units, only for tasks with a ``lambda_d``, i.e. holonomic plants).

Episodes end by truncation at the task's duration (or ``duration``), and by termination
when the plant reports a fault (``info["fault"]``: cause, time, detail; the plant's
checks: MuJoCo warnings, non-finite state, singular partition, lost contact). After either,
``step`` raises ``RuntimeError`` until ``reset()`` (Gymnasium's rule: an ended episode is
not stepped).

Nothing is random: the initial state is the task's, and ``reset(seed=...)`` only seeds
``self.np_random`` (unused), so every rollout of the same actions is bit-identical.
``render_mode="rgb_array"`` draws the frame of :mod:`afc_mj.render` (the constraint force
as arrows, the reference as a ghost; needs headless OpenGL). ``metadata["render_fps"]`` is
the rate of steps, ``1 / (control_dt frame_skip)``: use ``frame_skip`` (or a wrapper that
renders every k-th step) for a watchable video.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..files import quiet_mujoco
from ..physics.build import build_plant
from ..protocols import Observation
from ..specs.plant import PlantSpec
from ..specs.task import TaskSpec, check_against_plant
from ..tasks import Task

TORQUE_BOUND = 200.0  # N m (or N): action bound when the MJCF's actuators have no ctrlrange
FORCE_WEIGHT = 1e-2  # w_f, per (plant lambda unit)^2: lambda_d = 10 of Example 1 weighs like 1 rad


class ConstrainedEnv(gym.Env):
    """A constrained MuJoCo plant tracking a task, as a Gymnasium environment (module docstring).

    Parameters
    ----------
    plant_spec, task_spec:
        The plant and the task (:func:`afc_mj.run.commands.plant_specs` gives a bundled
        plant's pair).
    frame_skip:
        Control periods per ``step`` (the action is held over them).
    render_mode:
        None or ``"rgb_array"``.
    force_weight:
        ``w_f`` of the reward.
    torque_bound:
        Action bound (N m or N) when the actuators have no ``ctrlrange``.
    duration:
        Episode length (s); default the task's.
    width, height, camera:
        Frame size and camera of ``render()`` (see :class:`afc_mj.render.Painter`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1000}

    def __init__(self, plant_spec: PlantSpec, task_spec: TaskSpec, *, frame_skip: int = 1,
                 render_mode: str | None = None, force_weight: float = FORCE_WEIGHT,
                 torque_bound: float = TORQUE_BOUND, duration: float | None = None,
                 width: int = 640, height: int = 480, camera: str | None = None):
        if int(frame_skip) != frame_skip or frame_skip < 1:
            raise ValueError(f"frame_skip must be a positive integer, got {frame_skip}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        quiet_mujoco()  # MuJoCo's warnings end an episode (info["fault"]), not in MUJOCO_LOG.TXT
        check_against_plant(task_spec, plant_spec)
        self.plant_spec, self.task_spec = plant_spec, task_spec
        self.plant = build_plant(plant_spec)
        self.task = Task(task_spec)
        self.frame_skip = int(frame_skip)
        self.render_mode = render_mode
        self.force_weight = float(force_weight)
        info = self.plant.info
        self.duration = float(task_spec.duration if duration is None else duration)
        self.max_steps = int(round(self.duration / (info.control_dt * self.frame_skip)))
        self.metadata = {**self.metadata, "render_fps": 1.0 / (info.control_dt * self.frame_skip)}
        n, m, k = info.n, info.n_lambda, info.kappa
        sizes = {"q": n, "qd": n, "lam": m, "q_ref": k, "qd_ref": k, "t": 1}
        self.layout: dict[str, slice] = {}
        start = 0
        for name, size in sizes.items():
            self.layout[name] = slice(start, start + size)
            start += size
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(start,), dtype=np.float64)
        low, high = self._action_bounds(float(torque_bound))
        self.action_space = spaces.Box(low, high, dtype=np.float64)
        self._render_args = {"width": width, "height": height, "camera": camera}
        self._painter = None
        self._ghost = None
        self.last_observation: Observation | None = None
        self._steps = 0
        self._ended = False
        self._fault = None

    def _action_bounds(self, bound: float) -> tuple[np.ndarray, np.ndarray]:
        m, ids = self.plant.model, self.plant.actuator_ids
        if len(ids) and bool(np.all(m.actuator_ctrllimited[ids])):
            rng = m.actuator_ctrlrange[ids]
            return rng[:, 0].astype(np.float64), rng[:, 1].astype(np.float64)
        if not (np.isfinite(bound) and bound > 0):
            raise ValueError(f"torque_bound must be a positive number, got {bound}")
        return np.full(len(ids), -bound), np.full(len(ids), bound)

    # --- gymnasium API -----------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.last_observation = self.plant.reset(self.task)
        self._steps = 0
        self._ended = False
        self._fault = None
        self._ghost = None
        if self._painter is not None:
            self._painter.reset_paths()
        if self.render_mode is not None and self.plant_spec.kind == "nonholonomic":
            # the rolling reference ghost: its own plant (R(q) at the ghost's pose), integrated
            # from the initial state as the steps go (afc_mj.render.rolling_step)
            ghost = build_plant(self.plant_spec, check=False)
            qpos = self.plant.data.qpos.copy()
            qpos[ghost.qadr[ghost.free]] = self.last_observation.q_ref
            self._ghost = (ghost, qpos)
        return self._vector(self.last_observation), self._info(self.last_observation)

    def step(self, action):
        if self.last_observation is None:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            raise RuntimeError("the episode has ended (terminated or truncated); call reset() "
                               "before step()")
        tau = self._torque(self._action(action))
        obs = self.last_observation
        for _ in range(self.frame_skip):
            t = obs.t
            nxt = self.plant.step(tau, self.task.disturbance(t))
            if self.render_mode is not None:
                self._advance_ghost(obs, nxt)
            obs = nxt
            self._fault = self.plant.fault()
            if self._fault is not None:
                break
        self.last_observation = obs
        self._steps += 1
        terminated = self._fault is not None
        truncated = not terminated and self._steps >= self.max_steps
        self._ended = terminated or truncated
        return self._vector(obs), self._reward(obs), terminated, truncated, self._info(obs)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from ..render import Painter, holonomic_pose

        if self._painter is None:
            self._painter = Painter(self.plant_spec, **self._render_args)
        painter, plant = self._painter, self.plant
        obs = self.last_observation
        qpos = plant.data.qpos.copy()
        if self.plant_spec.kind == "holonomic":
            forces = np.nan_to_num(np.asarray(plant.readings().get("lambda_newton",
                                                                   np.zeros(plant.n_rows))))
            labels = [f"{f:.1f} N" for f in forces]
            ghost = holonomic_pose(painter.plant, qpos, obs.q_ref)
        else:
            forces = np.nan_to_num(np.asarray(obs.lam, dtype=np.float64))
            labels = [f"{m:.2f} N" for m in np.hypot(forces[0::2], forces[1::2])]
            ghost = self._ghost[1] if self._ghost is not None else None
        lam = ", ".join(f"{v:.3g}" for v in np.nan_to_num(np.asarray(obs.lam, dtype=np.float64)))
        return painter.render(qpos, forces=forces, labels=labels, ghost_qpos=ghost,
                              text=f"{self.plant_spec.name} t = {obs.t:.2f} s | lambda = [{lam}] "
                                   "| cyan: reference")

    def close(self):
        if self._painter is not None:
            self._painter.close()
            self._painter = None

    # --- pieces ----------------------------------------------------------------------

    def _action(self, action) -> np.ndarray:
        """``action`` (float64) clipped to the box; ValueError naming the expected shape
        (no broadcasting: a scalar for a 2-actuator plant is refused) or a non-finite entry."""
        shape = self.action_space.shape
        box = f"in [{self.action_space.low.min():g}, {self.action_space.high.max():g}]"
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action: expected an array of shape {shape} {box} (one per "
                             f"actuator: {', '.join(self.plant_spec.actuators)}), got "
                             f"{type(action).__name__}") from None
        if a.shape != shape:
            raise ValueError(f"action: expected shape {shape} {box} (one per actuator: "
                             f"{', '.join(self.plant_spec.actuators)}), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action: expected finite values, got {a.tolist()}")
        return np.clip(a, self.action_space.low, self.action_space.high)

    def _torque(self, action: np.ndarray) -> np.ndarray:
        """The torques (N m or N) of a checked action: the action itself here."""
        return action

    def _advance_ghost(self, obs: Observation, nxt: Observation) -> None:
        """Integrate the rolling plant's reference ghost over one control period."""
        if self._ghost is None:
            return
        from ..render import rolling_step

        plant, qpos = self._ghost
        self._ghost = (plant, rolling_step(plant, qpos, nxt.q_ref, obs.qd_ref,
                                           self.plant.info.control_dt))

    def _vector(self, obs: Observation) -> np.ndarray:
        lam = np.nan_to_num(np.asarray(obs.lam, dtype=np.float64), nan=0.0)
        return np.concatenate([obs.q, obs.qd, lam, obs.q_ref, obs.qd_ref, [obs.t]]).astype(np.float64)

    def _reward(self, obs: Observation) -> float:
        free = list(self.plant.info.free_index)
        err = np.asarray(obs.q)[free] - obs.q_ref
        r = float(err @ err)
        if obs.lambda_d is not None:
            f = np.nan_to_num(np.asarray(obs.lam, dtype=np.float64)) - obs.lambda_d
            r += self.force_weight * float(f @ f)
        return -r

    def _info(self, obs: Observation) -> dict[str, Any]:
        fault = self._fault
        return {"t": obs.t, "lambda": np.array(obs.lam, dtype=np.float64),
                "fault": None if fault is None else {"cause": fault.cause, "t": fault.t,
                                                     "detail": fault.detail}}


def bundled_env(plant: str, **kwargs) -> ConstrainedEnv:
    """The environment of a bundled plant (``arm_circle``, ``wheel``, ``three_link_arm``,
    ``diff_drive``) with its default task (:func:`afc_mj.run.commands.plant_specs`)."""
    from ..run.commands import plant_specs

    plant_spec, task_spec, _ = plant_specs(plant)
    return ConstrainedEnv(plant_spec, task_spec, **kwargs)
