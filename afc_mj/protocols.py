"""The three interfaces the run loop coordinates: :class:`Plant`, :class:`Observation`,
:class:`Controller` (dm_control's Physics / Task / Environment split, as protocols).

* A :class:`Plant` owns MuJoCo. ``reset(task)`` puts it in the task's initial state and
  returns the first :class:`Observation`; ``step(tau, d)`` holds the torque ``tau`` and the
  disturbance ``d`` (generalized forces of (3)) for one control period and returns the next
  observation; ``fault()`` says whether the last step left the plant unusable (the plant
  decides, not the loop); ``readings()`` gives named extra arrays to record; ``state()`` the
  full ``qpos``/``qvel`` of the model (for replay).
* An :class:`Observation` is everything a controller may use at one control step.
* A :class:`Controller` has ``reset()`` and ``control(obs) -> tau``, and optionally
  ``diagnostics()`` (named arrays recorded every step) with ``diagnostics_schema``
  (their units and column labels). It never sees ``MjModel``/``MjData``.

Arrays may carry a leading batch axis (``q`` of shape ``(N, n)`` for ``N`` simulations);
the single-simulation loop :func:`afc_mj.run.loop.run` uses shape ``(n,)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True, slots=True)
class Observation:
    """What a controller sees at control step time ``t`` (s).

    ``q``, ``qd``: generalized coordinates/velocities in the plant spec's joint order, shape
    ``(n,)`` (rad or m, rad/s or m/s). ``lam``: the constraint force MuJoCo computed over the
    previous control period, shape ``(m,)`` in the plant's lambda units (NaN at ``t = 0``,
    before any step). ``q_ref``, ``qd_ref``, ``qdd_ref``: the task's reference of the free
    coordinates and its derivatives, shape ``(kappa,)``. ``lambda_d``: the task's desired
    multiplier, shape ``(m,)`` (holonomic tasks; else None). ``J`` ``(m, n)`` and ``L``
    ``(n, kappa)`` of (8) for holonomic plants, ``R`` ``(n, kappa)`` of (11): the geometry
    the plant supplies (measured at the current state, or frozen at
    the initial state with ``geometry = "nominal"``); None when not supplied (the rolling
    plants do not supply ``R`` per step: it costs a contact Jacobian and a least-squares
    solve, and the built-in laws need only the constant ``(R^T B)^-1``).
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    lam: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    lambda_d: np.ndarray | None = None
    J: np.ndarray | None = None
    L: np.ndarray | None = None
    R: np.ndarray | None = None


@dataclass(frozen=True)
class Fault:
    """Why a plant can no longer be trusted: at time ``t`` (s), a ``cause`` and a detail.

    Causes: ``mujoco_warning`` (MuJoCo rejected the state or controls), ``nonfinite_state``,
    ``singular_partition`` (J2 of (8) near singular), ``lost_contact`` (a rolling pair
    stopped touching), ``bad_torque`` (the controller's output; raised by the loop).
    """

    t: float
    cause: str
    detail: str

    def __str__(self) -> str:
        return f"{self.cause} at t = {self.t:.4f} s: {self.detail}"


@dataclass(frozen=True)
class PlantInfo:
    """Static facts about a built plant, for controller factories and recordings.

    ``joints``/``actuators``/``free`` name the parts (spec order); ``free_index`` gives the
    positions of the free coordinates in ``q``; ``n_lambda`` is the length of ``lam`` with
    ``lambda_labels`` and ``lambda_unit``; ``B`` (n x r) maps actuator controls to
    generalized forces on ``q``; ``control_dt`` and ``timestep`` in s.
    """

    name: str
    kind: str
    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    free: tuple[str, ...]
    free_index: tuple[int, ...]
    n_lambda: int
    lambda_labels: tuple[str, ...]
    lambda_unit: str
    control_dt: float
    timestep: float
    B: np.ndarray = field(repr=False)
    # The unit of each coordinate of q ("rad" for a hinge, "m" for a slide) and of each
    # actuator's input ("N m", "N", or "" for a transmission other than a joint).
    coordinate_units: tuple[str, ...] = ()
    actuator_units: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def kappa(self) -> int:
        return len(self.free)


@runtime_checkable
class Plant(Protocol):
    """A constrained MuJoCo plant seen through arrays (module docstring)."""

    info: PlantInfo

    def reset(self, task) -> Observation: ...

    def step(self, tau: np.ndarray, d: np.ndarray) -> Observation: ...

    def fault(self) -> Fault | None: ...

    def readings(self) -> Mapping[str, np.ndarray]: ...

    def state(self) -> tuple[np.ndarray, np.ndarray]: ...


@runtime_checkable
class Controller(Protocol):
    """A tracking law: ``reset()`` then ``tau = control(obs)`` once per control period.

    ``tau`` has one entry per actuator of the plant spec (N m or N). Optional:
    ``diagnostics() -> {name: array}`` recorded every step, and ``diagnostics_schema``
    ``{name: DiagnosticField}`` with their units and labels.
    """

    def reset(self) -> None: ...

    def control(self, obs: Observation) -> np.ndarray: ...


@dataclass(frozen=True)
class DiagnosticField:
    """Unit and per-column labels of one diagnostic array of a controller."""

    unit: str
    labels: tuple[str, ...] = ()
