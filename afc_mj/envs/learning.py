"""An environment made for learning: :class:`LearningEnv`, the ``-v1`` environments.

:class:`~afc_mj.envs.gym_env.ConstrainedEnv` (the ``-v0`` ids) is the exact one: raw torques,
an unbounded quadratic cost, time in the observation, nothing random. It is the right tool to
drive a model-based law through Gymnasium, and hostile to a learning agent. ``LearningEnv`` runs
the same plant, task and step (the run loop's order: torque and disturbance held over the control
period, the plant's fault checks) and changes only what the agent sees and is paid:

**Action**: ``a`` in ``[-1, 1]^n_act`` (float32), ``tau = a * action_scale`` (N m or N per
actuator; ``info["action_scale"]``). The bundled plants' scales (:data:`ACTION_SCALES`) are
about 1.5 times the peak torque of the plant's own fuzzy law after start-up, rounded up to a
power of two: ``a * scale`` is then exact, so an agent that outputs ``tau / scale`` applies
``tau`` bit for bit (``tests/test_gym_learning.py`` reproduces ``afc-mj run`` this way). A
plant of your own takes its actuators' ``ctrlrange`` when every one is limited, else
``action_scale`` must be given.

**Observation** (float32, in this order; ``env.unwrapped.layout`` gives each part's slice):

==============  ===========  ===========================================================
part            length       meaning
==============  ===========  ===========================================================
``err``         kappa        ``q_free - q_ref``, wrapped to ``(-pi, pi]`` on hinges (rad;
                             m on slides)
``derr``        kappa        ``qd_free - qd_ref`` (rad/s or m/s)
``cos``         hinges       ``cos q`` of every hinge joint, the plant spec's joint order
``sin``         hinges       ``sin q`` of the same joints
``qd``          n            every joint velocity
``force_err``   m            ``lambda - lambda_d`` (holonomic plants only; the plant's
                             lambda units, 0 before the first step)
``phase``       2 kappa + 2  ``cos``, ``sin`` of each reference's phase ``omega_j t +
                             phase_j``, then of the disturbance's ``2 pi t / period``
==============  ===========  ===========================================================

No raw time and no raw slide positions: the rolling plants are invariant to a translation on
the floor, and the reference and the square-wave disturbance are periodic, so the phases carry
all the time dependence the dynamics has.

**Reward** (bounded, in ``[-w_u, 1 + w_f]``), from the new state::

    r = exp(-(|e| / s_e)^2) + w_f exp(-(|lambda - lambda_d| / s_f)^2) - w_u mean(a^2)

with ``e`` the wrapped error, ``s_e`` = ``tracking_scale`` (default 0.5 rad),
``s_f`` = ``force_scale`` (default 10 % of ``|lambda_d|``, at least 1), ``w_f`` =
``force_weight`` (0.5; the term is absent without ``lambda_d``) and ``w_u`` =
``effort_weight`` (0.05). ``info`` holds the parts (``reward_tracking``, ``reward_force``,
``reward_effort``), the costs they come from (``cost_tracking`` = ``|e|^2``, ``cost_force``
= ``|lambda - lambda_d|^2``, ``cost_effort`` = ``mean(a^2)``) and ``constraint_violation``:
the largest ``|violation|`` of the constraint rows (holonomic; the constraint's own units) or
the largest contact slip (rolling plants, m/s).

**Episodes** last ``duration`` (default 10 s) in steps of ``frame_skip`` control periods
(default 10: 100 actions per second on the bundled plants); ``max_episode_steps`` of the
registered spec is the same number. They terminate at a plant fault (``info["fault"]``) and at
divergence: an unwrapped tracking error beyond ``divergence`` (default 2 pi: a full turn away
from the reference; ``info["diverged"]``).

**Reset**: ``reset(seed=...)`` draws the initial free coordinates and velocities uniformly in
``+- reset_noise_scale`` (default 0.1, rad and rad/s) around the task's initial state (a
holonomic plant completes its dependent coordinates on the constraint), from
``self.np_random``. ``options``: ``{"model_error": s}`` multiplies every body's mass and
inertia by a factor drawn from ``U[1 - s, 1 + s]`` (a new plant, unknown to the agent; ``info``
has the factors), ``{"disturbance_scale": k}`` multiplies the square waves, and
``{"reset_noise_scale": x}`` overrides the draw's width for this episode. The same seed gives
the same episode.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from gymnasium import spaces

from ..physics.build import build_plant
from ..protocols import Observation, PlantInfo
from ..specs.plant import PlantSpec
from ..specs.task import DisturbanceSpec, InitialState, TaskSpec
from ..tasks import Task
from .gym_env import ConstrainedEnv

# N m per unit action, per actuator of the bundled plants: about 1.5 x the peak torque of the
# plant's fuzzy law after its first second (its default task, 20 s), rounded up to a power of
# two so that a * scale is exact. Peaks measured with afc-mj run --plant P --controller fuzzy:
# arm_circle 40.5 / 43.2; wheel 3.2 / 1.5 (its start-up, 1 rad off the reference, asks 23 and
# 40: an agent starts nearer, reset_noise_scale); three_link_arm 35.5 / 12.2 / 5.7; diff_drive
# 0.109 / 0.074 (a random action of the old +-200 N m box lost its contact in 2 steps).
ACTION_SCALES: dict[str, tuple[float, ...]] = {
    "arm_circle": (64.0, 64.0),
    "wheel": (8.0, 4.0),
    "three_link_arm": (64.0, 32.0, 16.0),
    "diff_drive": (0.25, 0.125),
}
TRACKING_SCALE = 0.5  # rad: s_e, wide enough that an agent 1 rad off still sees which way is better
FORCE_WEIGHT = 0.5  # w_f: holding the force is worth half of tracking
EFFORT_WEIGHT = 0.05  # w_u: full action on every actuator costs 5 % of the best step's pay
RESET_NOISE_SCALE = 0.1  # rad and rad/s around the task's initial state
DIVERGENCE = 2 * math.pi  # rad: an unwrapped error of a full turn ends the episode
FRAME_SKIP = 10  # control periods per action: 10 ms on the bundled plants
DURATION = 10.0  # s per episode


def _positive(name: str, v, *, zero: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or v < 0 or (v == 0 and not zero):
        raise ValueError(f"{name}: expected a finite number {'>= 0' if zero else '> 0'}, got {v!r}")
    return float(v)


class Features:
    """The ``-v1`` observation of an :class:`~afc_mj.protocols.Observation` (the module
    docstring's table), for the environment and for a learned policy run as a controller
    (:mod:`afc_mj.envs.policy`): built from the plant's :class:`~afc_mj.protocols.PlantInfo`
    (hinges are the coordinates in rad) and the task spec (the reference's frequencies and
    phases, the disturbance's period)."""

    def __init__(self, info: PlantInfo, task_spec: TaskSpec):
        self.free = np.array(info.free_index, dtype=int)
        self.hinges = np.array([k for k, u in enumerate(info.coordinate_units) if u == "rad"],
                               dtype=int)
        self.free_hinge = np.isin(self.free, self.hinges)
        ref = task_spec.reference
        self.omega, self.phase = np.array(ref.omega, float), np.array(ref.phase, float)
        self.period = float(task_spec.disturbance.period)
        k, n, h = info.kappa, info.n, len(self.hinges)
        sizes = {"err": k, "derr": k, "cos": h, "sin": h, "qd": n,
                 "force_err": info.n_lambda if task_spec.lambda_d else 0, "phase": 2 * k + 2}
        self.layout: dict[str, slice] = {}
        start = 0
        for name, size in sizes.items():
            self.layout[name] = slice(start, start + size)
            start += size
        self.size = start

    def bounds(self) -> np.ndarray:
        """``high`` of the observation box (``low = -high``): 1 for cos, sin and phases, pi
        for a hinge's wrapped error, unbounded otherwise."""
        high = np.full(self.size, np.inf, dtype=np.float32)
        for part in ("cos", "sin", "phase"):
            high[self.layout[part]] = 1.0
        high[self.layout["err"]] = np.where(self.free_hinge, np.float32(math.pi), np.inf)
        return high

    def wrap(self, e: np.ndarray) -> np.ndarray:
        """An error of the free coordinates (``(..., kappa)``), wrapped to (-pi, pi] on hinges."""
        return np.where(self.free_hinge, np.angle(np.exp(1j * e)), e)

    def wrapped_error(self, obs: Observation) -> np.ndarray:
        """``q_free - q_ref`` (kappa,), wrapped to (-pi, pi] on hinges."""
        return self.wrap(np.asarray(obs.q, dtype=np.float64)[self.free] - obs.q_ref)

    @staticmethod
    def force_error(obs: Observation) -> np.ndarray | None:
        """``lambda - lambda_d`` (m,), 0 where lambda is NaN (before the first step); None
        without ``lambda_d``."""
        if obs.lambda_d is None:
            return None
        return np.nan_to_num(np.asarray(obs.lam, dtype=np.float64)) - obs.lambda_d

    def __call__(self, obs: Observation) -> np.ndarray:
        lam_d = None if obs.lambda_d is None else np.asarray(obs.lambda_d)
        return self.stacked(np.array([obs.t]), np.asarray(obs.q)[None], np.asarray(obs.qd)[None],
                            np.asarray(obs.lam, dtype=np.float64)[None],
                            np.asarray(obs.q_ref)[None], np.asarray(obs.qd_ref)[None], lam_d)[0]

    def stacked(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray, lam: np.ndarray,
                q_ref: np.ndarray, qd_ref: np.ndarray, lambda_d: np.ndarray | None) -> np.ndarray:
        """The observations ``(N, size)`` (float32) of ``N`` states: ``t`` (N,), ``q``, ``qd``
        (N, n), ``lam`` (N, m; NaN counts as 0), ``q_ref``, ``qd_ref`` (N, kappa), ``lambda_d``
        (m,) or None (the vector environment's batch; one state is ``N = 1``)."""
        t = np.asarray(t, dtype=np.float64)[:, None]
        q = np.asarray(q, dtype=np.float64)
        phase = np.concatenate([self.omega * t + self.phase, 2 * math.pi * t / self.period], axis=1)
        f = (np.nan_to_num(lam) - lambda_d if lambda_d is not None
             else np.zeros((len(t), 0)))
        parts = [self.wrap(q[:, self.free] - q_ref), np.asarray(qd)[:, self.free] - qd_ref,
                 np.cos(q[:, self.hinges]), np.sin(q[:, self.hinges]), qd, f,
                 np.cos(phase[:, :-1]), np.sin(phase[:, :-1]), np.cos(phase[:, -1:]),
                 np.sin(phase[:, -1:])]
        return np.concatenate(parts, axis=1).astype(np.float32)


class LearningEnv(ConstrainedEnv):
    """A constrained plant for learning agents (module docstring).

    Parameters beyond :class:`ConstrainedEnv`'s: ``action_scale`` (one per actuator, or one
    number; default the actuators' ``ctrlrange``, or :data:`ACTION_SCALES` for a bundled
    plant), ``reset_noise_scale``, ``tracking_scale``, ``force_scale``, ``force_weight``,
    ``effort_weight``, ``divergence``; ``camera_name`` as Gymnasium's MuJoCo environments
    name it.
    """

    def __init__(self, plant_spec: PlantSpec, task_spec: TaskSpec, *,
                 action_scale=None, frame_skip: int = FRAME_SKIP, duration: float = DURATION,
                 reset_noise_scale: float = RESET_NOISE_SCALE,
                 tracking_scale: float = TRACKING_SCALE, force_scale: float | None = None,
                 force_weight: float = FORCE_WEIGHT, effort_weight: float = EFFORT_WEIGHT,
                 divergence: float = DIVERGENCE, render_mode: str | None = None,
                 width: int = 640, height: int = 480, camera_name: str | None = None):
        super().__init__(plant_spec, task_spec, frame_skip=frame_skip, render_mode=render_mode,
                         duration=_positive("duration", duration), width=width, height=height,
                         camera=camera_name)
        self.reset_noise_scale = _positive("reset_noise_scale", reset_noise_scale, zero=True)
        self.tracking_scale = _positive("tracking_scale", tracking_scale)
        self.force_weight = _positive("force_weight", force_weight, zero=True)
        self.effort_weight = _positive("effort_weight", effort_weight, zero=True)
        self.divergence = _positive("divergence", divergence)
        lam_d = task_spec.lambda_d
        self.force_scale = (_positive("force_scale", force_scale) if force_scale is not None
                            else max(1.0, 0.1 * float(np.max(np.abs(lam_d)))) if lam_d else 1.0)
        self.action_scale = self._scale(action_scale)
        ones = np.ones(len(self.action_scale), dtype=np.float32)
        self.action_space = spaces.Box(-ones, ones, dtype=np.float32)
        self.features = Features(self.plant.info, task_spec)
        self._free = self.features.free
        self.layout = self.features.layout
        high = self.features.bounds()
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self._base_plant_spec, self._base_task_spec = plant_spec, task_spec
        self._scale_factors: dict[str, float] = {}
        self._diverged = False
        self._last_action = np.zeros(len(self.action_scale))

    def _scale(self, action_scale) -> np.ndarray:
        n_act = len(self.plant.actuator_ids)
        if action_scale is None:
            lo, hi = self.action_space.low, self.action_space.high  # ctrlrange, if any
            m, ids = self.plant.model, self.plant.actuator_ids
            if len(ids) and bool(np.all(m.actuator_ctrllimited[ids])):
                return np.maximum(np.abs(lo), np.abs(hi)).astype(np.float64)
            if self.plant_spec.name in ACTION_SCALES:
                return np.array(ACTION_SCALES[self.plant_spec.name], dtype=np.float64)
            raise ValueError(f"action_scale: plant {self.plant_spec.name!r} has actuators without "
                             "ctrlrange; give action_scale (N m or N per unit action)")
        s = np.broadcast_to(np.asarray(action_scale, dtype=np.float64), (n_act,)).copy() \
            if np.ndim(action_scale) == 0 else np.asarray(action_scale, dtype=np.float64)
        if s.shape != (n_act,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValueError(f"action_scale: expected one positive number or {n_act} (one per "
                             f"actuator), got {np.asarray(action_scale).tolist()}")
        return s

    # --- gymnasium API -----------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        unknown = set(options) - {"model_error", "disturbance_scale", "reset_noise_scale"}
        if unknown:
            raise ValueError(f"options: unknown key(s) {sorted(unknown)}; known: model_error, "
                             "disturbance_scale, reset_noise_scale")
        noise = _positive("options.reset_noise_scale",
                          options.get("reset_noise_scale", self.reset_noise_scale), zero=True)
        spread = _positive("options.model_error", options.get("model_error", 0.0), zero=True)
        if spread >= 1:
            raise ValueError(f"options.model_error: expected a spread in [0, 1), got {spread}")
        dscale = _positive("options.disturbance_scale", options.get("disturbance_scale", 1.0),
                           zero=True)
        # seeds self.np_random; builds nothing yet
        import gymnasium as gym

        gym.Env.reset(self, seed=seed)
        rng = self.np_random
        plant_spec = self._base_plant_spec
        self._scale_factors = {}
        if spread > 0:
            bodies = [self.plant.model.body(b).name for b in range(1, self.plant.model.nbody)]
            bodies = [b for b in bodies if b and self.plant.model.body(b).mass[0] > 0]
            f = rng.uniform(1 - spread, 1 + spread, size=len(bodies))
            self._scale_factors = {b: float(x) for b, x in zip(bodies, f, strict=True)}
            plant_spec = dataclasses.replace(plant_spec, scale=tuple(
                (f"{b}.{part}", x) for b, x in self._scale_factors.items()
                for part in ("mass", "inertia")))
        if plant_spec is not self.plant_spec:  # a new draw, or back to the nominal plant
            self.plant_spec = plant_spec
            self.plant = build_plant(plant_spec)
        task = self._base_task_spec
        if dscale != 1.0:
            d = task.disturbance
            task = dataclasses.replace(task, disturbance=DisturbanceSpec(
                high=tuple(dscale * x for x in d.high), low=tuple(dscale * x for x in d.low),
                period=d.period))
        if noise > 0:
            nominal = self.plant.reset(Task(task))
            q0, qd0 = np.asarray(nominal.q)[self._free], np.asarray(nominal.qd)[self._free]
            k = len(self._free)
            task = dataclasses.replace(task, initial=InitialState(
                q=tuple(float(x) for x in q0 + rng.uniform(-noise, noise, k)),
                qd=tuple(float(x) for x in qd0 + rng.uniform(-noise, noise, k))))
        self.task_spec = task
        self.task = Task(task)
        self._diverged = False
        self._last_action = np.zeros(len(self.action_scale))
        _, info = super().reset()
        return self._vector(self.last_observation), self._info(self.last_observation)

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        if not terminated:
            e = np.asarray(self.last_observation.q)[self._free] - self.last_observation.q_ref
            self._diverged = bool(np.max(np.abs(e)) > self.divergence)
            if self._diverged:
                terminated, truncated, self._ended = True, False, True
        info = self._info(self.last_observation)
        return obs, self._reward(self.last_observation), terminated, truncated, info

    # --- pieces ----------------------------------------------------------------------

    def _torque(self, action: np.ndarray) -> np.ndarray:
        """``tau = a * action_scale`` of the checked action ``a`` (clipped to [-1, 1])."""
        self._last_action = action
        return action * self.action_scale

    def _vector(self, obs: Observation) -> np.ndarray:
        return self.features(obs)

    def _parts(self, obs: Observation) -> dict[str, float]:
        e = self.features.wrapped_error(obs)
        f = self.features.force_error(obs)
        costs = {"cost_tracking": float(e @ e), "cost_force": float(f @ f) if f is not None else 0.0,
                 "cost_effort": float(np.mean(np.square(self._last_action)))}
        return {**costs, **self.pay(costs, f is not None)}

    def pay(self, costs: dict, force: bool, exp=math.exp) -> dict:
        """The reward's parts from its costs (module docstring; numbers, or arrays with an
        ``exp`` that maps them as ``math.exp`` does: the vector environment's batch)."""
        return {"reward_tracking": exp(-costs["cost_tracking"] / self.tracking_scale**2),
                "reward_force": (self.force_weight * exp(-costs["cost_force"] / self.force_scale**2)
                                 if force else 0.0),
                "reward_effort": -self.effort_weight * costs["cost_effort"]}

    def _reward(self, obs: Observation) -> float:
        p = self._parts(obs)
        return p["reward_tracking"] + p["reward_force"] + p["reward_effort"]

    def _violation(self) -> float:
        r = self.plant.readings()
        key = "violation" if "violation" in r else "slip" if "slip" in r else None
        if key is None:
            return 0.0
        v = np.asarray(r[key], dtype=np.float64)
        return float(np.max(np.abs(v))) if v.size and np.all(np.isfinite(v)) else float("nan")

    def _info(self, obs: Observation) -> dict[str, Any]:
        info = super()._info(obs)
        info.update(self._parts(obs))
        info["constraint_violation"] = self._violation()
        info["diverged"] = self._diverged
        info["action_scale"] = self.action_scale.copy()
        info["model_scale"] = dict(self._scale_factors)
        return info


def learning_env(plant: str = "arm_circle", **kwargs) -> LearningEnv:
    """The learning environment of a bundled plant (or a plant ``.toml`` path) with its
    default task (:func:`afc_mj.run.commands.plant_specs`)."""
    from ..run.commands import plant_specs

    plant_spec, task_spec, _ = plant_specs(plant)
    return LearningEnv(plant_spec, task_spec, **kwargs)
