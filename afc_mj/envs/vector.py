"""The ``-v1`` environments, N at once: :class:`VectorLearningEnv` on ``mujoco.batch``.

``gymnasium.make_vec("afc_mj/ArmCircle-v1", num_envs=N, vectorization_mode="vector_entry_point")``
(:func:`vector_env`) steps N lanes of the same :class:`~afc_mj.envs.learning.LearningEnv`
(plant, task, ``frame_skip``, action scale, reward, termination, truncation and observation,
with the same keywords) in one call. The lanes are split into ``nthread`` groups (default 2,
the project's 2 cores), each a one-thread ``mujoco.batch.Batch`` stepped by its own loop in a
thread of its own, as :mod:`afc_mj.run.batched` runs its lanes; per control period a group makes
one ``Batch.step`` of its running lanes and one call of a compiled kernel (the plant's fault
checks, lambda and the violation of the step just taken, the next period's disturbance), and
the groups meet once per env step. Per env step the observation, the reward and ``info`` are
numpy expressions over the N lanes, the same code as the single environment's (:meth:`Features.stacked
<afc_mj.envs.learning.Features.stacked>`, :meth:`LearningEnv.pay
<afc_mj.envs.learning.LearningEnv.pay>`).

**Autoreset**: Gymnasium's default, ``AutoresetMode.NEXT_STEP`` (``metadata["autoreset_mode"]``):
the step after a lane terminated or truncated resets it (its action is ignored) and returns
its reset observation with reward 0 and ``terminated = truncated = False``.

**Reset**: ``reset(seed=s)`` seeds lane ``i`` with ``s + i`` (a list gives one seed per lane), as
:class:`gymnasium.vector.SyncVectorEnv` does; each lane keeps its own generator, and autoresets
draw from it. ``options`` go to every lane as the single environment takes them
(``reset_noise_scale``, ``disturbance_scale``; ``reset_mask``, a bool array ``(N,)``, resets only
those lanes); ``model_error`` > 0 is refused (every lane would need its own plant: use
``vectorization_mode="sync"``). A reset is the single environment's own reset, run lane by lane
on one template :class:`LearningEnv` whose integration state (``mj_getState``) is then copied
into the lane: the reset observation and ``info`` are the single environment's by construction.

**info**: a dict of arrays ``(N, ...)`` with a ``_key`` mask each (every lane after a step; the
lanes reset after a reset), as Gymnasium's vector environments give: ``t``, ``lambda``,
``fault`` (an object array: None, or the single environment's dict with ``cause``, ``t``,
``detail``), the reward's parts and costs, ``constraint_violation``, ``diverged``,
``action_scale``, and ``model_scale`` (``{}``).

**Exactness**: MuJoCo's state is bit-identical to a loop of ``mj_step`` per lane (the batch's
guarantee), so for the same seeds and actions every lane's ``q``, ``qd``, faults, divergence,
terminations and truncations are those of N single environments bit for bit. lambda is read
from ``qfrc_constraint = J^T f`` (:func:`afc_mj.physics.readers.tendon_force`, exact mode:
``mujoco.batch`` binds no ``efc_force``, which the single plant reads): it is ``efc_force`` itself
whenever one float reproduces ``qfrc_constraint``, and 1 ulp from it otherwise (on the arm,
``|J_2| < 1`` lets two neighbouring floats fit in about 38 % of the steps, and the one nearest
the quotient is 1 ulp off about half of those times: :mod:`afc_mj.run.batched`). The
observation's ``lambda - lambda_d`` is float32, so it agrees bit for bit unless such a 1-ulp
difference crosses a float32 rounding boundary; the force's reward and cost (float64) agree to
a few ulps. ``tests/test_gym_vector.py`` checks all of it against single environments.

**The model**: the batch steps the plant's model without the geoms that can never collide
(:func:`lean_model`; on the arm its 72 drawn chords of the circle, the backdrop and the links'
capsules: about a fifth of its MuJoCo step), used only when every field the dynamics read is
the plant's bit for bit; the state is the same, so the comparison above holds for it.

**Engines**: every bundled ``-v1`` plant is batched (``env.engine == "batch"``). Holonomic
plants, when the batch can read their lambda (one one-object tendon equality, MuJoCo's only
constraint row: :func:`afc_mj.run.batched.unbatchable`), ``B = I`` and the surface is fixed:
the arm (``ArmCircle-v1``), and the three-link arm (``ThreeLinkArm-v1``), whose measured
geometry is tested after every control period as its plant does (the batch steps to
``mjSTAGE_VEL``: ``J(q)`` of the new state, its ``singular_partition`` fault). Rolling plants
(``Wheel-v1``, ``DiffDrive-v1``), whose contacts come from a contact sensor per pair on the
batch's model copy (lambda bit for bit; the slip, ``constraint_violation``, to ~1e-19 m/s on
the diff-drive robot, whose plant sums it through numpy's BLAS in another order). Anything else
(another constraint, a moving surface, ``render_mode``) falls back to a
:class:`~gymnasium.vector.SyncVectorEnv` of single environments with a one-line warning
(``env.engine == "sync"``, ``env.engine_reason`` says why).
"""

from __future__ import annotations

import copy
import math
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import batch_space
from mujoco import batch as mjbatch
from numba import vectorize

from ..physics.geometry import GeometryError, holonomic_L
from ..physics.holonomic import PARTITION_COND_MAX
from ..physics.mjcf import plant_mjspec
from ..physics.mjplant import BAD_WARNINGS
from ..run.batch_kernels import LOST_CONTACT, RUNNING, SINGULAR, WARNING
from ..run.batched import unbatchable
from ..tasks import Task
from .learning import LearningEnv, learning_env
from .vector_kernels import holonomic_period, rolling_period

NTHREAD = 2  # threads of the batch: the project's 2-core machine
MUJOCO_ERROR = -1  # fault code of a lane MuJoCo raised an error in (the batch's SimulationError)

_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION


@vectorize(["float64(float64)"])
def _exp(x):
    # math.exp as numba compiles it: the single environment's math.exp bit for bit (numpy's exp
    # is not: its SIMD loop differs in the last bit for a few % of arguments)
    return math.exp(x)


def _contact_constants(plant, model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Per rolling pair: its sensor's address in ``sensordata``, the wheel's root body (for
    ``subtree_com``) and which plant coordinates move the wheel (the dofs of its body chain), as
    :mod:`afc_mj.run.batched` reads them."""
    adr, roots, chains = [], [], []
    for k, (a, _) in enumerate(plant.spec.rolling.contacts):
        adr.append(int(model.sensor_adr[model.sensor(f"{SENSOR_PREFIX}{k}").id]))
        body = int(model.geom_bodyid[model.geom(a).id])
        roots.append(int(model.body_rootid[body]))
        while body and not model.body_dofnum[body]:
            body = int(model.body_parentid[body])
        dofs = set()
        if body:
            j = int(model.body_dofadr[body] + model.body_dofnum[body] - 1)
            while j >= 0:
                dofs.add(j)
                j = int(model.dof_parentid[j])
        chains.append([1 if int(v) in dofs else 0 for v in plant.vadr])
    return {"sens_adr": np.array(adr, dtype=np.int64), "root": np.array(roots, dtype=np.int64),
            "chain": np.array(chains, dtype=np.int64)}


def why_not_batched(env: LearningEnv) -> str | None:
    """Why :class:`VectorLearningEnv` cannot batch this (reset) environment, or None."""
    plant = env.plant
    if env.render_mode is not None:
        return "render_mode is set (the batch does not render)"
    if plant.spec.kind == "nonholonomic":
        if any(i is None for i in plant.contact_indices()):
            return "a rolling pair does not touch at the initial state"
        return None
    reason = unbatchable(plant)
    if reason is not None:
        return reason
    if not plant.B_is_identity:
        return "the input matrix B is not the identity"
    if env.task.surface_moves:
        return "the task's surface moves"
    return None


# Model fields that may differ between the plant's model and the copy the batch steps
# (lean_model): the removed geoms' own fields, the names' addresses, the bodies' geom ranges and
# bounding volumes, and dof_length, which only sleeping reads (lean_model requires it disabled).
# Sensor fields are compared on the plant's own sensors (the copy's contact sensors follow).
_LEAN_FIELDS = ("geom_", "name_", "names", "bvh_", "_sizes", "body_geomadr", "body_geomnum",
                "body_bvhadr", "body_bvhnum", "dof_length")
SENSOR_PREFIX = "afc_vector_contact_"
_CONTACT_BITS = 123  # found force dist pos normal tangent (mjtConDataField bits)


def lean_model(plant) -> tuple[mujoco.MjModel, int]:
    """The model the batch steps, and how many geoms it dropped.

    The plant's model without the geoms that can never collide (``contype = conaffinity =
    0``: the arm's 72 drawn chords of the circle, its backdrop, its links' capsules), whose
    poses MuJoCo would otherwise compute in every step (about a fifth of the arm's step), and,
    for a rolling plant, with a MuJoCo contact sensor per pair (``found force dist pos normal
    tangent``, geom1 the wheel), as :mod:`afc_mj.run.batched` reads the contacts. The copy is
    used only if it equals the plant's model in every field but :data:`_LEAN_FIELDS` (masses,
    inertias and everything ``mj_setConst`` derives from them, bit for bit) and no fluid forces
    or sleeping read the geoms; else the copy keeps every geom (0 dropped), and a holonomic
    plant's is its own model. ValueError when a rolling plant's copy cannot be made equal."""
    m = plant.model
    opt = m.opt
    rolling = plant.spec.kind == "nonholonomic"
    lean_ok = not (plant.spec.scale or opt.density or opt.viscosity
                   or opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_SLEEP))
    for lean in (True, False)[0 if lean_ok else 1:]:
        if not lean and not rolling:
            break
        try:
            spec = plant_mjspec(plant.spec)[0]
            drop = [g for g in spec.geoms if g.contype == 0 and g.conaffinity == 0] if lean else []
            if lean and not drop and not rolling:
                break
            for g in drop:
                spec.delete(g)
            if rolling:
                for k, (a, b) in enumerate(plant.spec.rolling.contacts):
                    spec.add_sensor(name=f"{SENSOR_PREFIX}{k}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                                    objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=a,
                                    reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=b,
                                    intprm=[_CONTACT_BITS, 0, 1])
            copied = spec.compile()
        except (ValueError, mujoco.FatalError):  # something refers to a dropped geom
            continue
        if _same_dynamics(m, copied):
            return copied, len(drop)
    if rolling:
        raise ValueError("the model with contact sensors differs from the plant's")
    return copy.copy(m), 0


def _same_dynamics(m: mujoco.MjModel, copied: mujoco.MjModel) -> bool:
    """Whether ``copied`` (its ``eq_data`` set to ``m``'s) equals ``m`` but in
    :data:`_LEAN_FIELDS` and in sensors after ``m``'s."""
    if copied.eq_data.shape != m.eq_data.shape:
        return False
    copied.eq_data[:] = m.eq_data  # the plant's targets (written at reset)
    for name in dir(m):
        a = getattr(m, name, None)
        if not isinstance(a, np.ndarray) or name.startswith(_LEAN_FIELDS):
            continue
        b = getattr(copied, name, None)
        if isinstance(b, np.ndarray) and name.startswith("sensor_"):
            b = b[:len(a)]
        if not isinstance(b, np.ndarray) or a.shape != b.shape or a.tobytes() != b.tobytes():
            return False
    return all(getattr(m.stat, k) == getattr(copied.stat, k) for k in ("meaninertia", "meanmass"))


class _Group:
    """Consecutive lanes ``[lo, hi)`` on one one-thread ``Batch``, with its bound fields."""

    def __init__(self, batch: mjbatch.Batch, lo: int, hi: int, rolling: bool):
        self.batch, self.lo, self.hi, self.n = batch, lo, hi, hi - lo
        self.state, self.warning = batch.state, batch.warning
        self.qpos, self.qvel, self.ctrl = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl")
        if rolling:
            self.sensordata, self.cdof = batch.bind("sensordata"), batch.bind("cdof")
            self.subcom = batch.bind("subtree_com")
        else:
            self.qfrc_c, self.ten_J = batch.bind("qfrc_constraint"), batch.bind("ten_J")
            self.ten_len, self.nefc = batch.bind("ten_length"), batch.bind("nefc")
        self.args: tuple | None = None  # the kernel's arguments (VectorLearningEnv._kernel_args)
        self.physics = 0  # control periods simulated
        self.errors: dict[int, str] = {}  # MuJoCo's message per lane it raised in


class SyncLearningEnvs(SyncVectorEnv):
    """:class:`~gymnasium.vector.SyncVectorEnv` of ``-v1`` environments whose ``info["fault"]``
    is an object array of each lane's ``None`` or fault dict, as :class:`VectorLearningEnv`
    gives it. Gymnasium merges a dict value key by key, which fails once a lane's ``None`` came
    first (``AttributeError``) and scatters a dict that came first into per-key arrays."""

    def _add_info(self, vector_infos: dict[str, Any], env_info: dict[str, Any],
                  env_num: int) -> dict[str, Any]:
        rest = {k: v for k, v in env_info.items() if k != "fault"}
        out = super()._add_info(vector_infos, rest, env_num)
        if "fault" in env_info:
            faults = out.get("fault")
            if faults is None:
                faults = np.full(self.num_envs, None, dtype=object)
            mask = out.get("_fault", np.zeros(self.num_envs, dtype=bool))
            faults[env_num], mask[env_num] = env_info["fault"], True
            out["fault"], out["_fault"] = faults, mask
        return out


def vector_env(num_envs: int = 1, plant: str = "arm_circle", *, nthread: int = NTHREAD,
               max_episode_steps: int | None = None, **kwargs) -> VectorEnv:
    """The ``vector_entry_point`` of the ``-v1`` ids: a :class:`VectorLearningEnv` of
    ``num_envs`` lanes of :func:`~afc_mj.envs.learning.learning_env` ``(plant, **kwargs)``, or,
    for an environment the batch cannot step (:func:`why_not_batched`), a
    :class:`SyncLearningEnvs` of them with a one-line warning (``engine == "sync"``,
    ``engine_reason``). ``max_episode_steps`` truncates as Gymnasium's ``TimeLimit``."""
    _check_num_envs(num_envs)
    probe = learning_env(plant, **kwargs)
    probe.reset(seed=0)
    reason = why_not_batched(probe)
    if reason is None:
        try:
            return VectorLearningEnv(probe, num_envs, nthread=nthread,
                                     max_episode_steps=max_episode_steps)
        except _Unbatchable as err:
            reason = str(err)
    probe.close()
    warnings.warn(f"afc_mj vector env: {plant}: not batched ({reason}); stepping "
                  f"{num_envs} single environments in a SyncVectorEnv", stacklevel=2)

    def make():
        env = learning_env(plant, **kwargs)
        return gym.wrappers.TimeLimit(env, max_episode_steps) if max_episode_steps else env

    env = SyncLearningEnvs([make for _ in range(num_envs)])
    env.engine, env.engine_reason = "sync", reason
    return env


class _Unbatchable(ValueError):
    """The environment cannot be batched (the message says why)."""


def _check_num_envs(num_envs) -> None:
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs: expected a positive integer, got {num_envs!r}")


class VectorLearningEnv(VectorEnv):
    """N lanes of one :class:`LearningEnv` on ``mujoco.batch`` (module docstring).

    Parameters
    ----------
    env:
        The template environment, reset (:func:`vector_env` makes it): its plant, task and
        every setting are the lanes'; it runs each lane's reset and is never stepped.
    num_envs:
        Lanes (N >= 1).
    nthread:
        Threads of the batch (default :data:`NTHREAD`; results do not depend on it).
    max_episode_steps:
        Truncate at this many steps as Gymnasium's ``TimeLimit`` (None: the environment's own
        ``duration`` only).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    engine = "batch"
    engine_reason = None

    def __init__(self, env: LearningEnv, num_envs: int, *, nthread: int = NTHREAD,
                 max_episode_steps: int | None = None):
        _check_num_envs(num_envs)
        if isinstance(nthread, bool) or not isinstance(nthread, (int, np.integer)) or nthread < 1:
            raise ValueError(f"nthread: expected a positive integer, got {nthread!r}")
        if max_episode_steps is not None and (not isinstance(max_episode_steps, (int, np.integer))
                                              or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps: expected a positive integer or None, got "
                             f"{max_episode_steps!r}")
        reason = why_not_batched(env)
        if reason is not None:
            raise _Unbatchable(reason)
        self._env = env
        N = self.num_envs = int(num_envs)
        self.single_observation_space = env.observation_space
        self.single_action_space = env.action_space
        self.observation_space = batch_space(env.observation_space, N)
        self.action_space = batch_space(env.action_space, N)
        self.metadata = {**self.metadata, "render_fps": env.metadata["render_fps"]}
        self.render_mode = None
        plant = env.plant
        self.frame_skip, self.dt, self.substeps = env.frame_skip, plant.control_dt, plant.substeps
        self.max_steps = env.max_steps
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.action_scale = env.action_scale.copy()
        self.features = env.features
        self.layout = env.layout
        # The batch steps the template's model as its reset left it (the equality's target in
        # eq_data), lean (lean_model); the lanes differ only in their state. ``nthread`` groups
        # of consecutive lanes, each a one-thread Batch stepped by its own loop in a thread of
        # its own (Batch.step and the kernel release the GIL), meet once per env step.
        m = plant.model
        try:
            lean, self.dropped_geoms = lean_model(plant)
        except ValueError as err:
            raise _Unbatchable(str(err)) from None
        self.nthread = min(int(nthread), N)
        bounds = np.linspace(0, N, self.nthread + 1).round().astype(int)
        self.rolling = plant.spec.kind == "nonholonomic"
        self._groups = [_Group(mjbatch.Batch(lean, int(hi - lo), 1), int(lo), int(hi), self.rolling)
                        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
        self._pool = (ThreadPoolExecutor(self.nthread - 1, thread_name_prefix="afc-vector")
                      if self.nthread > 1 else None)
        b = self._groups[0].batch

        def off(name):  # a state component's offset in a row
            return (b.bind(name).ctypes.data - b.state.ctypes.data) // b.state.itemsize

        self._cfg = dict(
            warn_ids=np.array(BAD_WARNINGS, dtype=np.int64), qpos0=off("qpos"), nq=m.nq,
            qvel0=off("qvel"), nv=m.nv, qfrc0=off("qfrc_applied"),
            vadr=np.asarray(plant.vadr, dtype=np.int64))
        if self.rolling:
            self._cfg.update(_contact_constants(plant, lean))
        else:
            e = plant.eq_ids[0]
            tendon = int(m.eq_obj1id[e])
            self._cfg.update(
                tendon=tendon, rowadr=int(m.ten_J_rowadr[tendon]), nnz=int(m.ten_J_rownnz[tendon]),
                colind=np.ascontiguousarray(m.ten_J_colind, dtype=np.int64),
                lsq=plant.spec.holonomic.units == "length_squared",
                target=float(plant.target(0.0)), len0=float(m.tendon_length0[tendon]),
                eqd0=float(m.eq_data[e, 0]),
                dep=int(np.setdiff1d(np.arange(plant.n), plant.free)[0]))
        self._qadr, self._act = np.asarray(plant.qadr), np.asarray(plant.actuator_ids)
        self._free = env.features.free
        # Signals of every control step k of an episode (t = k dt), by the task's own functions.
        K = self.max_steps * self.frame_skip
        self._K = K
        ref = [env.task.reference(k * self.dt) for k in range(K + 1)]
        self._q_ref = np.array([r[0] for r in ref])
        self._qd_ref = np.array([r[1] for r in ref])
        lam_d = env.task.lambda_d(0.0)
        self._lam_d = None if lam_d is None else np.asarray(lam_d, dtype=np.float64)
        self._dists: dict[Any, int] = {}
        self._dist = np.zeros((0, K, len(plant.vadr)))
        # Per lane.
        self._rngs: list[np.random.Generator | None] = [None] * N
        self._ksteps = np.zeros(N, dtype=np.int64)
        self._steps = np.zeros(N, dtype=np.int64)
        self._run = np.zeros(N, dtype=np.bool_)
        self._fault = np.zeros((N, 3), dtype=np.int64)
        self._warn0 = np.zeros((N, len(BAD_WARNINGS)), dtype=np.int64)
        self._dist_idx = np.zeros(N, dtype=np.int64)
        m_rows = plant.n_rows
        self._lam = np.full((N, m_rows), np.nan)
        # the violation of the holonomic row, or the slip (world x, y) of each rolling pair
        self._viol = np.full((N, m_rows), np.nan)
        self._qd_start = np.zeros((N, len(plant.vadr)))
        # measured geometry: the step's own ten_J, ten_length and nefc (the batch leaves the new
        # state's), from each lane's reset on
        self.measured = not self.rolling and plant.spec.holonomic.geometry == "measured"
        d = plant.data
        self._J_start = np.zeros((N, d.ten_J.size if self.measured else 0))
        self._len_start = np.zeros((N, d.ten_length.size if self.measured else 0))
        self._nefc_start = np.zeros(N, dtype=np.int64)
        self._stage = mujoco.mjtStage.mjSTAGE_VEL if self.measured else mujoco.mjtStage.mjSTAGE_NONE
        self._last_action = np.zeros((N, len(self.action_scale)))
        self._autoreset = np.zeros(N, dtype=np.bool_)
        self._obs = np.zeros((N, env.features.size), dtype=np.float32)
        self._state_row = np.empty(mujoco.mj_stateSize(m, _INTEGRATION))
        self._started = False

    @property
    def physics_steps(self) -> int:
        """Control periods simulated so far, summed over the lanes (for benchmarks)."""
        return sum(g.physics for g in self._groups)

    def batch_of(self, lane: int) -> tuple[mjbatch.Batch, int]:
        """The ``mujoco.batch.Batch`` that steps ``lane`` and its row there (to read or edit the
        lane's state between steps: ``batch.bind("qvel")[row]``)."""
        for g in self._groups:
            if g.lo <= lane < g.hi:
                return g.batch, lane - g.lo
        raise IndexError(f"lane {lane} of {self.num_envs}")

    # --- gymnasium API -----------------------------------------------------------------

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None):
        if self.closed:
            raise RuntimeError("the vector env is closed")
        N = self.num_envs
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (N,) or not mask.any():
                raise ValueError(f"options.reset_mask: expected a bool array of shape ({N},) with "
                                 f"a True, got {mask.dtype} {mask.shape}")
            if not self._started and not mask.all():
                raise ValueError("options.reset_mask: the first reset resets every lane")
        spread = options.get("model_error", 0.0)
        if isinstance(spread, (int, float)) and not isinstance(spread, bool) and spread > 0:
            raise ValueError("options.model_error: the batched vector env runs one plant for "
                             "every lane; use vectorization_mode='sync' for model error")
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + i for i in range(N)]
        else:
            seeds = list(seed)
            if len(seeds) != N:
                raise ValueError(f"seed: expected None, an int or {N} seeds, got {len(seeds)}")
        lanes = np.flatnonzero(mask) if mask is not None else np.arange(N)
        if isinstance(seed, (int, np.integer)):
            self._np_random, self._np_random_seed = seeding.np_random(int(seed))
        infos = self._reset_lanes(lanes, [seeds[i] for i in lanes], options)
        self._autoreset[lanes] = False
        self._started = True
        info = self._gather(infos, lanes, None)
        return self._obs.copy(), info

    def step(self, actions):
        if self.closed:
            raise RuntimeError("the vector env is closed")
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = self._action(actions)
        resetting = np.flatnonzero(self._autoreset)
        stepping = ~self._autoreset
        self._run[:] = stepping
        self._fault[stepping] = 0
        self._last_action[stepping] = a[stepping]
        tau = a * self.action_scale
        for g in self._groups:
            rows = np.flatnonzero(stepping[g.lo:g.hi])
            g.ctrl[np.ix_(rows, self._act)] = tau[g.lo + rows]
        # the first group in this thread, the others in the pool's
        futures = [self._pool.submit(self._simulate, g) for g in self._groups[1:]]
        try:
            self._simulate(self._groups[0])
        finally:
            for fut in futures:
                fut.result()
        self._steps[stepping] += 1
        faulted = stepping & (self._fault[:, 0] != RUNNING)
        t = self._ksteps * self.dt
        qpos, qvel = self._stacked("qpos"), self._stacked("qvel")
        q, qd = qpos[:, self._qadr], qvel[:, self._cfg["vadr"]]
        q_ref, qd_ref = self._q_ref[self._ksteps], self._qd_ref[self._ksteps]
        e = q[:, self._free] - q_ref
        with np.errstate(invalid="ignore"):
            diverged = stepping & ~faulted & (np.max(np.abs(e), axis=1) > self._env.divergence)
        terminated = faulted | diverged
        truncated = stepping & ~terminated & (self._steps >= self.max_steps)
        if self.max_episode_steps is not None:
            truncated |= stepping & (self._steps >= self.max_episode_steps)
        obs = self.features.stacked(t, q, qd, self._lam, q_ref, qd_ref, self._lam_d)
        self._obs[stepping] = obs[stepping]
        info, reward = self._step_info(t, q, q_ref, diverged)
        infos = self._reset_lanes(resetting, [None] * len(resetting), {})
        self._autoreset = terminated | truncated
        reward[resetting] = 0.0
        return (self._obs.copy(), reward, terminated, truncated,
                self._gather(infos, resetting, info))

    def close_extras(self, **kwargs: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown()
        self._groups = []
        self._env.close()

    # --- pieces ----------------------------------------------------------------------

    def _simulate(self, g: _Group) -> None:
        """The ``frame_skip`` control periods of group ``g``'s running lanes: per period one
        ``Batch.step`` and one kernel call (:func:`afc_mj.envs.vector_kernels.holonomic_period`)."""
        run = self._run[g.lo:g.hi]
        if not run.any():
            return
        self._kernel(g, False, True)
        ids = None if run.all() else np.flatnonzero(run).astype(np.int32)
        for p in range(self.frame_skip):
            if ids is not None and ids.size == 0:
                break
            try:
                g.batch.step(ids, nstep=self.substeps, stage=self._stage)
            except mjbatch.SimulationError as err:
                for r in np.asarray(err.ids, dtype=int):
                    i = g.lo + r
                    run[r] = False
                    self._fault[i] = (MUJOCO_ERROR, 0, 0)
                    self._ksteps[i] += 1
                    self._lam[i] = self._viol[i] = np.nan
                    g.errors[i] = g.batch.error(int(r))
                g.physics += len(err.ids)
                ids = np.flatnonzero(run).astype(np.int32)
            g.physics += g.n if ids is None else len(ids)
            if self._kernel(g, True, p < self.frame_skip - 1):
                ids = np.flatnonzero(run).astype(np.int32)

    def _kernel(self, g: _Group, measure: bool, apply: bool) -> int:
        if g.args is None:
            g.args = self._kernel_args(g)
        return (rolling_period if self.rolling else holonomic_period)(measure, apply, *g.args)

    def _kernel_args(self, g: _Group) -> tuple:
        """The kernel's arguments after ``measure, apply`` for group ``g``: views of the per-lane
        arrays (made once: the arrays stay in place, but ``self._dist``, which grows with each
        new disturbance, and then clears every group's ``args``)."""
        c, sl = self._cfg, slice(g.lo, g.hi)
        if self.rolling:
            return (self._run[sl], self._ksteps[sl], self._fault[sl], g.state, g.warning,
                    self._warn0[sl], c["warn_ids"], c["qpos0"], c["nq"], c["qvel0"], c["nv"],
                    g.sensordata, c["sens_adr"], g.cdof, g.subcom, c["root"], c["chain"],
                    self._qd_start[sl], self._lam[sl], self._viol[sl], c["qfrc0"], c["vadr"],
                    self._dist, self._dist_idx[sl])
        return (self._run[sl], self._ksteps[sl], self._fault[sl], g.state, g.warning,
                self._warn0[sl], c["warn_ids"], c["qpos0"], c["nq"], c["qvel0"], c["nv"], g.nefc,
                g.qfrc_c, g.ten_J, g.ten_len, c["tendon"], c["rowadr"], c["nnz"], c["colind"],
                c["lsq"], c["target"], c["len0"], c["eqd0"], self._lam[sl], self._viol[sl],
                c["qfrc0"], c["vadr"], self._dist, self._dist_idx[sl], self.measured,
                self._J_start[sl], self._len_start[sl], self._nefc_start[sl], c["dep"],
                PARTITION_COND_MAX)

    def _stacked(self, name: str) -> np.ndarray:
        """A bound field of every lane, ``(N, ...)``."""
        parts = [getattr(g, name) for g in self._groups]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def _action(self, actions) -> np.ndarray:
        """The actions ``(N, n_act)`` as float64, clipped to [-1, 1] as the single environment
        clips them; ValueError for another shape, a non-numeric dtype or a non-finite entry."""
        shape = self.action_space.shape
        arr = np.asarray(actions) if not isinstance(actions, np.ndarray) else actions
        if arr.dtype.kind not in "fiub":
            raise ValueError(f"actions: expected real numbers, shape {shape} in [-1, 1], got "
                             f"dtype {arr.dtype}")
        if arr.shape != shape:
            raise ValueError(f"actions: expected shape {shape} (num_envs, actuators "
                             f"{', '.join(self._env.plant_spec.actuators)}), got shape {arr.shape}")
        a = arr.astype(np.float64)
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
            raise ValueError(f"actions: expected finite values, lane(s) {bad.tolist()} are not")
        space = self.single_action_space
        return np.clip(a, space.low, space.high)

    def _disturbance(self, spec) -> int:
        """The row of ``self._dist`` holding this disturbance at every control step."""
        if spec not in self._dists:
            d = Task(self._env.task_spec).disturbance
            table = np.array([d(k * self.dt) for k in range(self._K)]).reshape(self._K, -1)
            self._dist = np.ascontiguousarray(np.concatenate([self._dist, table[None]]))
            self._dists[spec] = len(self._dists)
            for g in self._groups:
                g.args = None
        return self._dists[spec]

    def _reset_lanes(self, lanes, seeds, options) -> list[dict]:
        """Reset ``lanes`` through the template environment's own reset; their observations
        into ``self._obs``; returns their reset ``info``."""
        env, infos = self._env, []
        d = env.plant.data
        for i, seed in zip(lanes, seeds, strict=True):
            env.np_random = self._rngs[i] if self._rngs[i] is not None else seeding.np_random()[0]
            obs, info = env.reset(seed=seed, options=options)
            self._rngs[i] = env.np_random
            mujoco.mj_getState(env.plant.model, d, self._state_row, _INTEGRATION)
            batch, r = self.batch_of(int(i))
            batch.state[r] = self._state_row
            batch.warning[r, :, 0] = d.warning.lastinfo
            batch.warning[r, :, 1] = d.warning.number
            self._warn0[i] = d.warning.number[list(BAD_WARNINGS)]
            if self.measured:
                self._J_start[i] = d.ten_J.ravel()
                self._len_start[i] = d.ten_length
                self._nefc_start[i] = d.nefc
            self._dist_idx[i] = self._disturbance(env.task_spec.disturbance)
            self._ksteps[i] = self._steps[i] = 0
            self._lam[i] = self._viol[i] = np.nan
            self._last_action[i] = 0.0
            self._obs[i] = obs
            infos.append(info)
        return infos

    def _step_info(self, t, q, q_ref, diverged):
        """``info`` (arrays over every lane) and the reward of the lanes just stepped."""
        env, N = self._env, self.num_envs
        e = self.features.wrap(q[:, self._free] - q_ref)
        force = self._lam_d is not None
        f = np.nan_to_num(self._lam) - self._lam_d if force else np.zeros((N, 0))
        costs = {"cost_tracking": np.sum(e * e, axis=1), "cost_force": np.sum(f * f, axis=1),
                 "cost_effort": np.mean(np.square(self._last_action), axis=1)}
        pay = {k: np.broadcast_to(v, (N,)).astype(np.float64)
               for k, v in env.pay(costs, force, exp=_exp).items()}
        reward = pay["reward_tracking"] + pay["reward_force"] + pay["reward_effort"]
        v = self._viol
        with np.errstate(invalid="ignore"):
            violation = np.where(np.all(np.isfinite(v), axis=1), np.max(np.abs(v), axis=1), np.nan)
        fault = np.full(N, None, dtype=object)
        for i in np.flatnonzero(self._fault[:, 0] != RUNNING):
            fault[i] = self._fault_dict(i)
        info = {"t": t, "lambda": self._lam.copy(), "fault": fault, **costs, **pay,
                "constraint_violation": violation, "diverged": diverged.copy(),
                "action_scale": np.tile(self.action_scale, (N, 1))}
        return info, reward

    def _fault_dict(self, i: int) -> dict:
        code, arg, _ = (int(x) for x in self._fault[i])
        t = int(self._ksteps[i]) * self.dt - self.dt  # the plant's time - control_dt
        if code == MUJOCO_ERROR:
            errors = {k: v for g in self._groups for k, v in g.errors.items()}
            return {"cause": "mujoco_error", "t": t,
                    "detail": errors.get(i) or "MuJoCo raised an error"}
        if code == WARNING:
            w = BAD_WARNINGS[arg]
            return {"cause": "mujoco_warning", "t": t,
                    "detail": f"MuJoCo rejected the state or controls ({mujoco.mjtWarning(w).name}: "
                              "it would reset or zero them)"}
        if code == SINGULAR:
            return {"cause": "singular_partition", "t": int(self._ksteps[i]) * self.dt,  # plant's time
                    "detail": self._singular(i)}
        if code == LOST_CONTACT:
            a, b = self._env.plant_spec.rolling.contacts[arg]
            return {"cause": "lost_contact", "t": t,
                    "detail": f"geoms {a!r} and {b!r} are not in contact"}
        return {"cause": "nonfinite_state", "t": t, "detail": "qpos or qvel is not finite"}

    def _singular(self, i: int) -> str:
        """The plant's message for lane ``i``'s singular partition, from ``J`` of its state."""
        c, plant = self._cfg, self._env.plant
        batch, r = self.batch_of(i)
        tj = batch.bind("ten_J")[r].ravel()
        s = 2.0 * float(batch.bind("ten_length")[r][c["tendon"]]) if c["lsq"] else 1.0
        J = np.zeros((1, plant.n))
        for p in range(c["rowadr"], c["rowadr"] + c["nnz"]):
            J[0, np.flatnonzero(c["vadr"] == c["colind"][p])] = s * tj[p]
        try:
            holonomic_L(J, plant.free, cond_max=PARTITION_COND_MAX)
        except GeometryError as err:
            return str(err)
        return "J2 is singular (the vector env's check)"

    def _gather(self, infos: list[dict], lanes, step_info: dict | None) -> dict:
        """One ``info``: the step's arrays with the reset ``infos`` of ``lanes`` written in, and a
        ``_key`` mask per key (every lane has every key)."""
        N = self.num_envs
        if step_info is None:
            step_info = {}
        out = dict(step_info)
        for i, info in zip(lanes, infos, strict=True):
            for k, v in info.items():
                if k == "model_scale":
                    continue
                if k not in out:
                    out[k] = (np.full(N, None, dtype=object) if v is None or isinstance(v, dict)
                              else np.zeros((N, *np.shape(v)), dtype=np.asarray(v).dtype))
                out[k][i] = v
        out["model_scale"] = {}
        mask = np.ones(N, dtype=np.bool_)
        if not step_info:  # a reset: only the lanes reset have an info
            mask = np.zeros(N, dtype=np.bool_)
            mask[lanes] = True
        for k in list(out):
            out[f"_{k}"] = mask.copy()
        return out
