"""The batched engine: N runs of one plant stepped together on ``mujoco.batch``.

:func:`simulate_batch` runs N :class:`~afc_mj.run.runs.RunSpec` of the same plant MJCF and
the same law structure on ``mujoco.batch.Batch`` objects (bit-identical to a plain loop of
``mj_step`` per simulation), with per control period in Python only one ``Batch.step`` call
and one numba kernel over the running simulations (:mod:`afc_mj.run.batch_kernels`: the
readings, the faults, the observation, the controller's own kernel step, realism, ``ctrl``,
the recording). ``nthread`` lanes (one ``Batch`` of one thread and one loop each, in as many
Python threads; ``Batch.step`` and the kernels release the GIL) run side by side with no
per-step synchronization between them. It returns, per run, the :class:`Recording` that
:func:`afc_mj.run.runs.simulate` (``engine="compiled"``) returns for that run alone: the same
arrays (names, order, shapes, dtypes, rows), the same metadata
(:func:`afc_mj.run.loop.run_metadata`, :func:`afc_mj.run.health.apply`), the same faults.

What may differ between the runs of a batch: the plant's ``scale`` (mass and inertia
factors), ``targets`` and keyframe, the task (reference, disturbance, lambda_d, moving
surface, initial state, noise sizes and seed, delay, torque limit), the controller's gains,
force mode, projection, gamma, bounds and membership functions. What may not (a
:class:`ValueError` names the first difference; split the runs or simulate them alone): the
MJCF, the plant's kind, joints, actuators, free coordinates, constraint, units, geometry mode
and control period, the number of steps, and the law's structure (law, rule grid, block
layout, parameter groups). Each run is set up by the single-run code itself
(``build_plant``, ``plant.reset``, ``build_controller``): its initial integration state, its
model fields (every field of its plant's model that differs from the MJCF's,
``Batch.expand``-ed and copied: the scaled masses and inertias with what ``mj_setConst``
derived from them, the equality's target) and its controller's arrays are the single run's,
by construction (``Batch.set_const`` on expanded masses gives the same fields; it is not
needed since the single-run code already ran ``mj_setConst``).

Exactness. MuJoCo's state is bit-identical to a plain loop (the batch's guarantee); the
reference, disturbance and moving-surface targets are computed before the loop by the same
numpy expressions as :class:`afc_mj.tasks.Task` and the plant (checked on sample rows at
setup; a mismatch falls back to evaluating every row through them); the noise is each run's
own stream (``default_rng(noise.seed)``, drawn in blocks of rows, the same numbers); the
controller runs its own kernel on its own arrays. What remains is how lambda and the plant
readings are read, since ``efc_force`` and ``mjData.contact`` live in MuJoCo's arena and
cannot be bound:

* Holonomic plants (one one-object tendon equality, MuJoCo's only constraint row: ``nefc ==
  1``, checked every step, else the sim fails with cause ``unreadable_lambda`` and should be
  simulated alone): ``qfrc_constraint = fl(J_j f)`` per dof with ``J`` the tendon's ``ten_J``
  row (:data:`BATCH_FIELDS`). ``simulate`` runs such runs on the fused loop of
  :mod:`afc_mj.run.fast` unless the task has realism options, and that loop reads ``f = (J .
  qfrc) / (J . J)``; the batch reads the same quotient, so these runs are bit for bit. Runs
  with realism go through the reference loop, whose lambda is ``efc_force``: for those the
  kernel returns the float ``f`` that reproduces every ``qfrc_j``, which is ``efc_force``
  whenever only one float does. That holds in every step measured for ``three_link_arm``
  (three nonzero ``J_j``: bit for bit), but for ``arm_circle`` ``J1 = 0`` and ``|J2| = 0.707
  < 1`` let two neighbouring floats fit in ~38 % of the steps (5 s of Case 2); the one
  nearest the quotient is then 1 ulp off ``efc_force`` about half of the time. The force
  law feeds lambda back, so an Example 1 run with realism agrees with its single run to
  rounding only (measured: <= 7.4e-10 of each array's scale over 20 s, Cases 1-3 and the
  perturbed surface with noise or delay; the quotient alone would be exact in ~44 % of the
  steps, 2 ulps off at most).
* Rolling plants: a MuJoCo contact sensor per pair (``found force dist pos normal
  tangent``, added to a copy of the model; every other field equal) gives each contact's
  force, frame, position and depth; lambda, the normal force, the friction ratio and the
  slip (``mj_jac``'s formula on ``cdof``/``subtree_com`` with the start-of-step ``qd``)
  follow with the plant's formulas, bit for bit for the bundled wheel and diff-drive robot
  (the fused loop reads them the same way; the nonholonomic law does not use lambda). The
  one exception: under the reference loop (realism options) the plant sums the slip through
  numpy's BLAS call, whose order the kernel does not reproduce for 5 coordinates (the
  diff-drive robot: <= 4.2e-17 m/s measured, every row). For the wheel, lambda also equals
  ``qfrc_constraint[x, y]`` bit for bit; for the diff-drive robot ``qfrc_constraint`` on the
  chassis sums three contacts (two wheels and the caster) and cannot be split per contact,
  hence the sensors.

Failures: a sim that faults as the plant would (``mujoco_warning``, ``nonfinite_state``,
``singular_partition``, ``lost_contact``, ``bad_torque``), that MuJoCo raises an error in
(``mujoco_error`` from ``Batch.status``/``error``, where the single run would raise), or
whose lambda becomes unreadable (``unreadable_lambda``) stops with its recording up to the
fault, status ``failed`` and the fault (time, cause, detail) in its metadata, as the single
run's ``RunFailed.recording``; the others go on.

Recording options: ``record`` keeps only the named arrays, ``decimate = k`` rows ``0, k, 2k,
...`` of them (``metadata["recorded"]``, ``metadata["decimate"]``; ``metadata["arrays"]``
lists the kept ones). The health flags are computed from full-rate arrays before, but metrics
recomputed from a decimated recording differ from full-rate ones: ``metrics=True`` returns
the :func:`afc_mj.report.metrics.run_metrics` row of every run from its full-rate arrays.
Memory: 8 bytes x N x steps x (kept columns + the full-rate columns the health flags and,
with ``metrics``, the metrics read), plus two 256-step blocks of every recorded column.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import time
from collections import OrderedDict
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from .. import realism
from ..control.build import build_controller
from ..control.compiled import CompiledHolonomicController, CompiledNonholonomicController
from ..physics.build import build_plant
from ..physics.geometry import GeometryError, holonomic_L
from ..physics.holonomic import PARTITION_COND_MAX, HolonomicPlant
from ..physics.mjcf import compile_plant, plant_mjspec
from ..physics.mjplant import BAD_WARNINGS
from ..specs.task import check_against_plant
from ..tasks import Task
from . import batch_kernels as BK
from . import fast, health, loop
from .recording import Recording, sources, spec_json
from .runs import RunSpec

__all__ = ["simulate_batch", "benchmark_batch", "benchmark_monte_carlo", "BATCH_FIELDS"]

_SENSOR_PREFIX = "_afc_batch_contact_"
_CONTACT_BITS = 123  # found force dist pos normal tangent (mjtConDataField bits)
_NOISE_BLOCK = 1024  # rows of noise drawn per refill
_BLOCK_STEPS = 256  # steps per block of the time-major record buffers

# Array names the kernels record (in the loop's order), per plant kind.
_KERNEL_SHARED = ("q", "qd", "qpos", "qvel", "tau", "lambda")
_READINGS = {"holonomic": ("lambda_newton", "jqd", "violation", "phi"),
             "nonholonomic": ("normal_force", "slip", "friction_ratio")}
_SLOT = {"q": BK.R_Q, "qd": BK.R_QD, "qpos": BK.R_QPOS, "qvel": BK.R_QVEL, "tau": BK.R_TAU,
         "lambda": BK.R_LAM, "theta_norm_sq": BK.R_TNORM, "projection_active": BK.R_ACTIVE,
         "tau_command": BK.R_TAUCMD, "lambda_newton": BK.R_LAMN, "jqd": BK.R_JQD,
         "violation": BK.R_VIOL, "phi": BK.R_PHI, "lambda_c": BK.R_LAMC,
         "normal_force": BK.R_NORMAL, "slip": BK.R_SLIP, "friction_ratio": BK.R_RATIO}
# Full-rate arrays the health flags read, and those run_metrics reads.
_HEALTH = {"holonomic": ("violation",), "nonholonomic": ("friction_ratio", "slip", "normal_force")}
_METRICS = ("q", "lambda", "tau", "violation", "slip", "friction_ratio", "projection_active")

#: The fields a batch binds (outputs) per plant kind, for the record.
BATCH_FIELDS = {"holonomic": ("qfrc_constraint", "ten_J", "ten_length", "nefc"),
                "nonholonomic": ("sensordata", "cdof", "subtree_com")}


# --- per-run setup ---------------------------------------------------------------------------


@dataclass
class _Prep:
    """One run, set up by the single-run code: what the batch needs from its plant,
    controller and task (the plant itself is not kept)."""

    index: int
    run: RunSpec
    task: Task
    steps: int
    dt: float
    meta: dict[str, Any]
    state: np.ndarray
    warning: np.ndarray
    model_fields: dict[str, np.ndarray]
    ctrl: dict[str, np.ndarray]
    diag_names: tuple[str, ...]
    structure: list[tuple[str, Any]]
    lam_d: np.ndarray | None = None
    J0: np.ndarray | None = None
    L0: np.ndarray | None = None
    binv: np.ndarray | None = None
    hconst: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target_key: tuple | None = None
    ten_J0: np.ndarray | None = None
    ten_len0: np.ndarray | None = None
    nefc0: int = 0
    mu: np.ndarray | None = None
    bounds: tuple[np.ndarray, np.ndarray] | None = None
    reference_loop: bool = False
    alone: str | None = None  # why this run goes to the single-run engine instead, or None
    extra: dict[str, Any] = field(default_factory=dict)


class _Models:
    """Compiled MJCF models by path (the base every run's plant copies), and small caches."""

    def __init__(self):
        self.base: dict[str, mujoco.MjModel] = {}
        self.plants: OrderedDict = OrderedDict()
        self.sources: dict[tuple, dict] = {}
        self.diffs: dict[Any, dict[str, np.ndarray]] = {}
        self.surfaces: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self.plant0 = None

    def model(self, spec) -> mujoco.MjModel:
        """The plant's model before model error (``compile_plant``: the MJCF, or its edited
        copy for a surface constraint or a Menagerie robot), compiled once per spec."""
        key = dataclasses.replace(spec, scale=(), source="")
        if key not in self.base:
            self.base[key] = compile_plant(spec)[0]
        return self.base[key]

    def plant(self, spec):
        """A built plant of ``spec`` (a few kept, so runs that differ only in the task or the
        controller build it once); fresh plants are built exactly as ``simulate`` builds them."""
        if spec in self.plants:
            self.plants.move_to_end(spec)
            return self.plants[spec]
        plant = build_plant(spec, model=copy.copy(self.model(spec)))
        self.plants[spec] = plant
        while len(self.plants) > 4:
            self.plants.popitem(last=False)
        return plant

    def batch_model(self, spec) -> mujoco.MjModel:
        """The model the batch steps: the MJCF's, plus a contact sensor per pair when rolling."""
        key = ("batch", dataclasses.replace(spec, scale=(), source=""))
        if key not in self.base:
            self.base[key] = _augmented_model(spec) if spec.kind == "nonholonomic" else self.model(spec)
        return self.base[key]

    def run_sources(self, run: RunSpec) -> dict:
        key = (str(run.plant.mjcf), run.plant.source, run.task.source, run.controller.source)
        if key not in self.sources:
            self.sources[key] = sources(run.plant, run.task, run.controller)
        return dict(self.sources[key])


_ARRAY_FIELDS = tuple(sorted(f for f in mjbatch.MODEL_FIELDS if not f.startswith("opt.")))
_OPTION_FIELDS = tuple(sorted(f[4:] for f in mjbatch.MODEL_FIELDS if f.startswith("opt.")))


def _model_diff(base: mujoco.MjModel, model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every expandable array field of ``model`` whose bytes differ from ``base``'s (copies)."""
    for name in _OPTION_FIELDS:
        if np.asarray(getattr(base.opt, name)).tobytes() != np.asarray(getattr(model.opt, name)).tobytes():
            raise ValueError(f"simulate_batch: the plant changed model option {name}; the batched "
                             "engine copies only array fields")
    out = {}
    for name in _ARRAY_FIELDS:
        a, b = getattr(base, name), getattr(model, name)
        if a.shape != b.shape:
            raise ValueError(f"simulate_batch: model field {name} changed shape")
        if a.tobytes() != b.tobytes():
            out[name] = b.copy()
    return out


def _steps(run: RunSpec, dt: float, duration: float | None) -> int:
    d = run.task.duration if duration is None else duration
    if not (np.isfinite(d) and d > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {d}")
    steps = int(round(d / dt))
    if steps < 1:
        raise ValueError(f"duration {d} s is shorter than one control period {dt} s")
    return steps


def _structure_ctrl(arrays: dict[str, np.ndarray]) -> list[tuple[str, Any]]:
    return [("the law's structure (approximator kind, rule grid and block layout)",
             tuple(arrays["spec"].tolist())),
            ("the fuzzy inputs (coordinates and set counts)", tuple(map(tuple, arrays["inputs"].tolist()))),
            ("the shape of the membership table", arrays["coef"].shape),
            ("the parameter groups", tuple((int(a), int(b)) for a, b, _ in arrays["groups_i"])),
            ("the work size of the kernel", arrays["work"].shape)]


def _prepare(index: int, run: RunSpec, duration: float | None, models: _Models) -> _Prep:
    check_against_plant(run.task, run.plant)
    spec = run.plant
    plant = models.plant(spec)
    if spec.kind not in _READINGS:  # no batch kernel for its kind: the single-run engine runs it
        dt = plant.info.control_dt
        return _Prep(index, run, Task(run.task), _steps(run, dt, duration), dt, {}, np.zeros(0),
                     np.zeros((0, 2), dtype=np.int32), {}, {}, (), [], alone=unbatchable(plant))
    controller = build_controller(plant, run.task, run.controller, engine="compiled")
    if not isinstance(controller, (CompiledHolonomicController, CompiledNonholonomicController)):
        raise ValueError(f"simulate_batch: run {index} ({run.case}): no compiled controller")
    wrapped = realism.Realism(controller, plant, run.task) if realism.needed(run.task) else controller
    task = Task(run.task)
    info = plant.info
    dt = info.control_dt
    steps = _steps(run, dt, duration)
    obs0 = plant.reset(task)
    wrapped.reset()
    extra = {"example": run.example, "case": run.case, "law": run.controller.law,
             "controller": spec_json(run.controller), "engine": "compiled", "loop": "batched",
             "sources": models.run_sources(run)}
    meta = loop.run_metadata(plant, wrapped, task, 0, extra, None)
    m = plant.model
    state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(m, plant.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    warning = np.stack([np.asarray(plant.data.warning.lastinfo), np.asarray(plant.data.warning.number)],
                       axis=1).astype(np.int32)
    if spec not in models.diffs:
        diff = _model_diff(models.model(spec), m)
        diff.pop("eq_data", None)
        models.diffs[spec] = diff
    diff = dict(models.diffs[spec])
    if spec.kind == "holonomic":
        diff["eq_data"] = m.eq_data.copy()  # the plant writes its targets there at every reset
    arrays = {k: (None if v is None else np.array(v, copy=True))
              for k, v in controller.kernel_arrays().items()}
    diag = tuple(wrapped.diagnostics()) if hasattr(wrapped, "diagnostics") else ()
    structure = [("plant.mjcf", str(spec.mjcf)), ("plant.kind", spec.kind), ("plant.joints", spec.joints),
                 ("plant.actuators", spec.actuators), ("plant.free", spec.free),
                 ("plant.control_dt", dt), ("plant.substeps", plant.substeps), ("steps", steps)]
    p = _Prep(index, run, task, steps, dt, meta, state, warning, diff, arrays, diag, structure)
    p.bounds = realism.torque_bounds(plant, run.task) if run.task.torque_limit is not None else None
    # simulate() runs the fused loop of afc_mj.run.fast where it can, else the reference loop;
    # their holonomic lambda readings differ (quotient vs efc_force), so each sim reads its own.
    p.reference_loop = fast.unsupported(plant, wrapped, task) is not None
    if spec.kind == "holonomic":
        _prepare_holonomic(p, plant, obs0, models)
    else:
        _prepare_rolling(p, plant)
    p.structure += _structure_ctrl(arrays)
    return p


def _prepare_holonomic(p: _Prep, plant, obs0, models: _Models) -> None:
    spec, m, d = plant.spec, plant.model, plant.data
    h = spec.holonomic
    p.alone = unbatchable(plant)
    if p.alone is not None:
        return
    e = plant.eq_ids[0]
    p.structure += [("plant.constraint.equalities", h.equalities), ("plant.constraint.surface", h.surface),
                    ("plant.actuation", spec.actuation), ("plant.constraint.units", h.units),
                    ("plant.constraint.geometry", h.geometry),
                    ("the input matrix B (B = I or not)", plant.B_is_identity)]
    p.lam_d = np.array(p.task.lambda_d(0.0), dtype=float)
    p.J0, p.L0 = np.array(obs0.J, dtype=float), np.array(obs0.L, dtype=float)
    p.binv = np.array(plant.B_inv, dtype=float)
    length0 = float(plant.value_at_qpos0(0))
    p.hconst = (float(plant.base_target(0)), float(m.tendon_length0[int(m.eq_obj1id[e])]),
                float(m.eq_data[e, 0]))
    if p.task.surface_moves:
        s = p.run.task.surface
        p.target_key = (s.amplitude, s.omega, float(plant.base_target(0)), length0, h.units, p.steps)
        if p.target_key not in models.surfaces:
            models.surfaces[p.target_key] = _surface_tables(plant, p.task, p.steps, plant.substeps,
                                                            plant.timestep, p.dt, length0)
    p.ten_J0 = d.ten_J.copy()
    p.ten_len0 = d.ten_length.copy()
    p.nefc0 = int(d.nefc)
    p.extra = {"eq": e, "tendon": int(m.eq_obj1id[e])}


def unbatchable(plant) -> str | None:
    """Why the batched engine cannot read lambda of this holonomic plant (then its runs go to
    the single-run engine, :func:`afc_mj.run.runs.simulate`), or None. ``mujoco.batch`` binds
    no ``efc_*`` array, so the batch reads lambda from ``qfrc_constraint``, which is ``J^T
    lambda`` of the plant's rows only while they are MuJoCo's only rows."""
    m = plant.model
    if plant.spec.kind == "mobile":
        return ("a mobile plant's lambda is efc_force of its equality rows beside the wheels' "
                "contact rows (mujoco.batch binds no efc_force to tell them apart), and its law "
                "needs R(q) of every step: no batch kernel computes them")
    if type(plant) is not HolonomicPlant:
        return (f"the batched engine reads lambda of equality rows; a {type(plant).__name__}'s "
                "comes from contact rows")
    if plant.n_rows != 1 or len(plant.eq_ids) != 1:
        return (f"the batched engine reads lambda of one one-row equality; this plant has "
                f"{plant.n_rows} rows")
    e = plant.eq_ids[0]
    if int(m.eq_type[e]) != int(mujoco.mjtEq.mjEQ_TENDON) or m.eq_obj2id[e] >= 0:
        return ("the batched engine reads lambda of a one-object tendon equality (from ten_J and "
                "qfrc_constraint)")
    if not np.all(m.eq_data[e, 1:5] == 0):
        return "the equality's polycoef[1:] is not zero (its efc_J row is then not ten_J)"
    if not plant.sole_rows():
        return ("the model can make constraint rows beside the plant's (limits, contacts, other "
                "equalities or friction loss), and mujoco.batch binds no efc_force to tell them apart")
    if int(plant.data.nefc) != 1:
        return (f"MuJoCo has {int(plant.data.nefc)} constraint rows at the initial state, not only "
                "the equality's")
    return None


def _prepare_rolling(p: _Prep, plant) -> None:
    spec, d = plant.spec, plant.data
    p.structure += [("plant.contacts.pairs", spec.rolling.contacts)]
    mu = []
    for k, i in enumerate(plant.contact_indices()):
        if i is None:
            a, b = spec.rolling.contacts[k]
            raise ValueError(f"simulate_batch: plant {spec.name!r}: geoms {a!r} and {b!r} do not touch "
                             "at the initial state (the friction coefficient is read there)")
        mu.append(float(d.contact.friction[i][0]))
    p.mu = np.array(mu)


def _check_compatible(preps: list[_Prep]) -> None:
    first = preps[0]
    for p in preps[1:]:
        for (label, a), (label_b, b) in zip(first.structure, p.structure, strict=False):
            if label != label_b or a != b:
                raise ValueError(f"simulate_batch: runs {first.index} ({first.run.case!r}) and {p.index} "
                                 f"({p.run.case!r}) cannot share a batch: they differ in {label} ({a!r} vs "
                                 f"{b!r}); batch them separately or simulate them alone")
        if len(first.structure) != len(p.structure):
            raise ValueError(f"simulate_batch: runs {first.index} and {p.index} cannot share a batch: their "
                             "plants are of different kinds")


# --- tables computed before the loop ----------------------------------------------------------


def _reference_table(task: Task, steps: int, dt: float):
    """``(q_d, qd_d, qdd_d)`` rows ``k`` at ``t = k dt``, as :class:`SinusoidReference`."""
    ref = task.reference
    t = np.arange(steps) * dt
    a, w = np.asarray(ref.amplitude), np.asarray(ref.omega)
    arg = w * t[:, None] + np.asarray(ref.phase)
    s, c = np.sin(arg), np.cos(arg)
    tables = [np.asarray(ref.offset) + a * s, a * w * c, -a * w * w * s]
    if not _agrees(lambda k: ref(k * dt), tables, steps):
        tables = [np.array(x) for x in zip(*(ref(k * dt) for k in range(steps)), strict=True)]
    return tables


def _disturbance_table(task: Task, steps: int, dt: float, n: int) -> np.ndarray:
    dist = task.disturbance
    t = np.arange(steps) * dt
    first = (t % dist.period) < 0.5 * dist.period
    table = np.where(first[:, None], np.asarray(dist.high, dtype=float), np.asarray(dist.low, dtype=float))
    table = np.ascontiguousarray(table.reshape(steps, n))
    if not _agrees(lambda k: (dist(k * dt),), [table], steps):
        table = np.array([dist(k * dt) for k in range(steps)])
    return table


def _agrees(fn, tables, steps: int) -> bool:
    """Whether the vectorized ``tables`` equal ``fn(k)`` bit for bit on sample rows."""
    rows = sorted({0, 1, 2, 3, steps // 3, steps // 2, steps - 2, steps - 1} & set(range(steps)))
    rows += list(np.random.default_rng(0).integers(0, steps, 16))
    for k in rows:
        for table, value in zip(tables, fn(int(k)), strict=True):
            if not np.array_equal(table[k], value):
                return False
    return True


def _surface_tables(plant, task: Task, steps: int, substeps: int, timestep: float, dt: float,
                    length0: float):
    """``(targets of the rows, eq_data values before every MuJoCo step)`` of a moving surface,
    as :meth:`HolonomicPlant.target` and ``before_substep`` compute them (``plant`` reset on
    ``task``)."""
    s = task.spec.surface
    amplitude, omega, base = s.amplitude, s.omega, plant.base_target(0)
    lsq = plant.spec.holonomic.units == "length_squared"

    def target(t):
        dphi = amplitude * np.sin(omega * t)
        return np.sqrt(base**2 + dphi) if lsq else base + dphi

    t_rows = np.arange(1, steps + 1) * dt - dt  # plant.time - control_dt of each row
    rows = target(t_rows)
    t_next = np.add.accumulate(np.full(steps * substeps, timestep))  # data.time + timestep
    eq = target(t_next) - length0
    sample = sorted({0, 1, steps // 2, steps - 1})
    if not all(rows[r] == plant.target(float(t_rows[r])) for r in sample) or not all(
            eq[j] == plant.target(float(t_next[j])) - length0 for j in sample):
        rows = np.array([plant.target(float(t)) for t in t_rows])
        eq = np.array([plant.target(float(t)) - length0 for t in t_next])
    return rows, eq


def _solve_is_reciprocal() -> int:
    """Whether ``numpy.linalg.solve`` of a 1 x 1 system multiplies by the reciprocal of the
    pivot (OpenBLAS' trsm does) rather than divides: 1, 0, or -1 if it does neither."""
    rng = np.random.default_rng(1)
    recip = div = True
    for _ in range(200):
        a, b = rng.standard_normal(2)
        x = np.linalg.solve(np.array([[a]]), np.array([[b, 3 * b]]))[0]
        recip &= bool(x[0] == b * (1.0 / a) and x[1] == (3 * b) * (1.0 / a))
        div &= bool(x[0] == b / a and x[1] == (3 * b) / a)
    return 1 if recip else 0 if div else -1


# --- the engine -------------------------------------------------------------------------------


class _Names:
    """The arrays of these runs, those to keep (``record``), and the rate each kernel array is
    recorded at: 1 for those the health flags (and, with ``metrics``, the metrics) read at full
    rate, ``decimate`` for the other kept ones."""

    def __init__(self, preps: list[_Prep], record, decimate: int, metrics: bool):
        kind = preps[0].run.plant.kind
        diag: list[str] = []
        for p in preps:
            diag += [d for d in p.diag_names if d not in diag]
        self.all = ["t", "q", "qd", "q_ref", "qd_ref", "tau", "d", "lambda", "qpos", "qvel"]
        if kind == "holonomic":
            self.all.append("lambda_d")
        self.all += list(_READINGS.get(kind, ())) + diag
        if record is None:
            self.wanted = set(self.all)
        else:
            if isinstance(record, str):
                raise ValueError("simulate_batch: record: give a list of array names, not one string")
            self.wanted = set(record)
            unknown = sorted(self.wanted - set(self.all))
            if unknown:
                raise ValueError(f"simulate_batch: record: unknown array(s) {unknown}; these runs record "
                                 f"{self.all}")
        full = set(_HEALTH.get(kind, ())) | (set(_METRICS) if metrics else set())
        self.rate: dict[str, int] = {}
        for name in list(_KERNEL_SHARED) + list(_READINGS.get(kind, ())) + diag:
            if name in full:
                self.rate[name] = 1
            elif name in self.wanted:
                self.rate[name] = decimate


def _augmented_model(spec) -> mujoco.MjModel:
    """The MJCF with one contact sensor per rolling pair (geom1 = the wheel)."""
    s = plant_mjspec(spec)[0]
    for k, (a, b) in enumerate(spec.rolling.contacts):
        s.add_sensor(name=f"{_SENSOR_PREFIX}{k}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                     objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=a, reftype=mujoco.mjtObj.mjOBJ_GEOM,
                     refname=b, intprm=[_CONTACT_BITS, 0, 1])
    return s.compile()


def _threads(nthread: int) -> int:
    if nthread > 0:
        return nthread
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class _Engine:
    """One lane: a ``Batch`` (one thread) of some of the runs, stepped by this engine's loop.

    :func:`simulate_batch` runs ``nthread`` lanes in as many Python threads; ``Batch.step`` and
    the kernels release the GIL, so the lanes run in parallel without any per-step
    synchronization between them (a sim's numbers do not depend on its lane).
    """

    def __init__(self, preps: list[_Prep], models: _Models, names: _Names, decimate: int, metrics: bool):
        self.preps, self.models = preps, models
        first = preps[0]
        self.kind = first.run.plant.kind
        self.N = len(preps)
        self.steps = first.steps
        self.dt = first.dt
        plant0 = models.plant0
        self.plant0 = plant0
        self.n, self.kappa = plant0.n, len(plant0.free)
        self.nact = len(plant0.actuator_ids)
        self.m = plant0.n_rows
        self.substeps = plant0.substeps
        self.timestep = plant0.timestep
        self.decimate = decimate
        self.metrics = metrics
        self.batch_model = models.batch_model(first.run.plant)
        self.all_names, self.wanted, self.rate = names.all, names.wanted, names.rate
        # Block length (steps) of the time-major record buffers: a multiple of the decimation.
        self.block = decimate * max(1, _BLOCK_STEPS // decimate)
        self.dec = np.zeros(BK.N_RECORDS + 1, dtype=np.int64)
        self.dec[BK.N_RECORDS] = self.block
        for name, rate in self.rate.items():
            self.dec[_SLOT[name]] = rate

    # --- setup ----------------------------------------------------------------------------------

    def _stack(self, key: str, dtype=float) -> np.ndarray:
        return np.ascontiguousarray(np.stack([np.asarray(p.ctrl[key]) for p in self.preps]), dtype=dtype)

    def _build(self) -> None:
        N, n, m, kappa, nact = self.N, self.n, self.m, self.kappa, self.nact
        preps, plant0 = self.preps, self.plant0
        bm = self.batch_model
        # Model fields the runs changed: the same in every sim -> into the lane's model; else
        # expanded (the batch copies each sim's row into the model before each of its calls).
        fields = sorted({f for p in preps for f in p.model_fields})
        moving = any(p.target_key is not None for p in preps)
        shared, per_sim = {}, []
        for f in fields:
            vals = [p.model_fields.get(f) for p in preps]
            if (vals[0] is not None and not (f == "eq_data" and moving)
                    and all(v is not None and v.tobytes() == vals[0].tobytes() for v in vals)):
                shared[f] = vals[0]
            else:
                per_sim.append(f)
        if shared:
            bm = copy.copy(bm)
            for f, v in shared.items():
                getattr(bm, f)[...] = v
        b = self.batch = mjbatch.Batch(bm, N, 1)
        if b.nstate != preps[0].state.shape[0]:
            raise ValueError("simulate_batch: the batch's state size differs from the plant's")
        for f in per_sim:
            arr = b.expand(f)
            for i, p in enumerate(preps):
                if f in p.model_fields:
                    arr[i] = p.model_fields[f]
        self.eq_data = b.expand("eq_data") if moving else np.zeros((N, 1, 1))
        b.state[:] = np.stack([p.state for p in preps])
        b.warning[:] = np.stack([p.warning for p in preps])
        self.warn0 = np.ascontiguousarray(b.warning[:, list(BAD_WARNINGS), 1], dtype=np.int64)
        self.warn_ids = np.array(BAD_WARNINGS, dtype=np.int64)
        self.state = b.state
        def off(name):  # offset of a state component in a row, from its view of b.state
            return (b.bind(name).ctypes.data - b.state.ctypes.data) // b.state.itemsize
        self.cfg = np.zeros(BK.C_SIZE, dtype=np.int64)
        cfg = self.cfg
        cfg[BK.C_N], cfg[BK.C_KAPPA], cfg[BK.C_M] = n, kappa, m
        cfg[BK.C_NQ], cfg[BK.C_NV], cfg[BK.C_NACT], cfg[BK.C_STEPS] = bm.nq, bm.nv, nact, self.steps
        cfg[BK.C_QPOS], cfg[BK.C_QVEL] = off("qpos"), off("qvel")
        cfg[BK.C_CTRL], cfg[BK.C_QFRC] = off("ctrl"), off("qfrc_applied")
        cfg[BK.C_SUBSTEPS] = self.substeps
        self.qadr = np.asarray(plant0.qadr, dtype=np.int64)
        self.vadr = np.asarray(plant0.vadr, dtype=np.int64)
        self.act = np.asarray(plant0.actuator_ids, dtype=np.int64)
        self.free = np.asarray(plant0.free, dtype=np.int64)
        # Controller arrays, one row per sim.
        c0 = preps[0].ctrl
        self.spec = np.ascontiguousarray(c0["spec"], dtype=np.int64)
        self.inputs = np.ascontiguousarray(c0["inputs"], dtype=np.int64)
        self.law = self._stack("law")
        self.coef = self._stack("coef")
        self.groups_i = self._stack("groups_i", np.int64)
        self.groups_f = self._stack("groups_f")
        self.theta = self._stack("theta")
        self.active = self._stack("active", np.bool_)
        self.work = self._stack("work")
        # Task tables (shared by the runs with the same spec).
        self.idx = np.zeros((N, BK.I_SIZE), dtype=np.int64)
        refs: dict[Any, int] = {}
        dists: dict[Any, int] = {}
        ref_tables: list = []
        dist_tables: list = []
        for i, p in enumerate(preps):
            rs, ds = p.run.task.reference, p.run.task.disturbance
            if rs not in refs:
                refs[rs] = len(ref_tables)
                ref_tables.append(_reference_table(p.task, self.steps, self.dt))
            if ds not in dists:
                dists[ds] = len(dist_tables)
                dist_tables.append(_disturbance_table(p.task, self.steps, self.dt, n))
            self.idx[i, BK.I_REF] = refs[rs]
            self.idx[i, BK.I_DIST] = dists[ds]
        self.ref_tables, self.dist_tables = ref_tables, dist_tables
        self.q_ref = np.ascontiguousarray(np.stack([t[0] for t in ref_tables]))
        self.qd_ref = np.ascontiguousarray(np.stack([t[1] for t in ref_tables]))
        self.qdd_ref = np.ascontiguousarray(np.stack([t[2] for t in ref_tables]))
        self.dist = np.ascontiguousarray(np.stack(dist_tables))
        # Realism.
        width = 2 * n + m
        self.noisy = [i for i, p in enumerate(preps) if p.run.task.noise.active]
        self.nstd = np.zeros((N, 3))
        for i in self.noisy:
            nz = preps[i].run.task.noise
            self.nstd[i] = (nz.q, nz.qd, nz.lam)
            self.idx[i, BK.I_NOISE] = 1
        self.rngs = {i: np.random.default_rng(preps[i].run.task.noise.seed) for i in self.noisy}
        block = min(_NOISE_BLOCK, self.steps) if self.noisy else 1
        cfg[BK.C_NOISE_BLOCK] = block
        self.noise = np.zeros((N if self.noisy else 1, block, width))
        dmax = max(p.run.task.delay for p in preps)
        self.delay_buf = np.zeros((N, max(dmax, 1), nact))
        self.limits = np.zeros((N, 2, nact))
        for i, p in enumerate(preps):
            self.idx[i, BK.I_DELAY] = p.run.task.delay
            self.idx[i, BK.I_EXACT] = int(p.reference_loop)
            if p.bounds is not None:
                self.idx[i, BK.I_LIMIT] = 1
                self.limits[i, 0], self.limits[i, 1] = p.bounds
        # State buffers, scratch and faults.
        self.qcur = np.zeros((N, n))
        self.qdcur = np.zeros((N, n))
        self.qvel_start = np.zeros((N, bm.nv))
        self.scratch = np.zeros((N, max(6, 4 * n + m, 2 * n + m + 2 * kappa)))
        self.fault = np.zeros((N, 3), dtype=np.int64)
        self.errors: dict[int, str] = {}
        self.binv = (np.stack([p.binv for p in preps]) if self.kind == "holonomic"
                     else np.zeros((N, nact, nact)))
        self._records()
        if self.kind == "holonomic":
            self._build_holonomic()
        else:
            self._build_rolling()

    def _width(self, name: str) -> int:
        n, m, ng = self.n, self.m, self.groups_i.shape[1]
        npairs = self.m // 2
        return {"q": n, "qd": n, "qpos": self.batch_model.nq, "qvel": self.batch_model.nv, "tau": self.nact,
                "lambda": m, "theta_norm_sq": ng, "projection_active": ng, "tau_command": self.nact,
                "lambda_newton": m, "jqd": m, "violation": m, "phi": m, "lambda_c": m,
                "normal_force": npairs, "slip": 2 * npairs, "friction_ratio": npairs}[name]

    def _records(self) -> None:
        """Per kernel array: its block buffer (two blocks of rows, time-major, written by the
        kernel) and its final ``(N, rows, width)`` array (one run per row, filled block by
        block by :meth:`_flush`)."""
        self.rec: dict[str, np.ndarray] = {}
        self.final: dict[str, np.ndarray] = {}
        names = ["q", "qd", "qpos", "qvel", "tau", "lambda", "theta_norm_sq", "projection_active",
                 "tau_command", *_READINGS[self.kind]] + (["lambda_c"] if self.kind == "holonomic" else [])
        for name in names:
            rate = self.rate.get(name, 0)
            dtype = np.bool_ if name == "projection_active" else float
            w = self._width(name)
            self.rec[name] = np.empty((2 * (self.block // rate) if rate else 0, self.N, w), dtype=dtype)
            if rate:
                self.final[name] = np.empty((self.N, -(-self.steps // rate), w), dtype=dtype)

    def _flush(self, k0: int, stop: int) -> None:
        """Copy the rows of steps ``[k0, stop)`` (one block, ``k0`` a multiple of its length)
        from the block buffers into the final arrays."""
        half = (k0 // self.block) % 2
        for name, final in self.final.items():
            rate = self.rate[name]
            rows = -(-(stop - k0) // rate)
            if rows <= 0:
                continue
            first = half * (self.block // rate)
            r0 = k0 // rate
            final[:, r0:r0 + rows] = self.rec[name][first:first + rows].transpose(1, 0, 2)

    def _build_holonomic(self) -> None:
        preps, b, N = self.preps, self.batch, self.N
        p0, bm = preps[0], self.batch_model
        h = p0.run.plant.holonomic
        cfg = self.cfg
        cfg[BK.C_LSQ] = h.units == "length_squared"
        cfg[BK.C_MEASURED] = h.geometry == "measured"
        cfg[BK.C_B_IDENTITY] = bool(self.plant0.B_is_identity)
        cfg[BK.C_EQ] = p0.extra["eq"]
        self.measured = bool(cfg[BK.C_MEASURED])
        if self.measured:
            recip = _solve_is_reciprocal()
            if recip < 0:
                raise ValueError("simulate_batch: numpy.linalg.solve of a 1 x 1 system neither divides "
                                 "nor multiplies by the reciprocal: measured geometry cannot be reproduced")
            cfg[BK.C_RECIPROCAL] = recip
        tendon = p0.extra["tendon"]
        self.ten = (tendon, int(bm.ten_J_rowadr[tendon]), int(bm.ten_J_rownnz[tendon]),
                    np.ascontiguousarray(bm.ten_J_colind, dtype=np.int64))
        self.dep = int(np.setdiff1d(np.arange(self.n), self.free)[0])
        self.qfrc_c = b.bind("qfrc_constraint")
        self.ten_J = b.bind("ten_J")
        self.ten_len = b.bind("ten_length")
        self.nefc = b.bind("nefc")
        self.J_start = np.ascontiguousarray(np.stack([p.ten_J0 for p in preps]))
        self.len_start = np.ascontiguousarray(np.stack([p.ten_len0 for p in preps]))
        self.nefc_start = np.array([p.nefc0 for p in preps], dtype=np.int64)
        self.lam_last = np.full((N, self.m), np.nan)
        self.literal = np.array([bool(p.ctrl["literal"]) for p in preps])
        self.E = self._stack("E")
        self.force_last = self._stack("force_last")
        self.lam_c = self._stack("lam_c")
        self.J = np.ascontiguousarray(np.stack([p.J0 for p in preps]))
        self.L = np.ascontiguousarray(np.stack([p.L0 if p.ctrl["L"] is None else p.ctrl["L"] for p in preps]))
        self.lam_d = np.ascontiguousarray(np.stack([p.lam_d for p in preps]))
        self.hconst = np.array([p.hconst for p in preps])
        keys: dict[Any, int] = {}
        rows, eqs = [], []
        for i, p in enumerate(preps):
            self.idx[i, BK.I_TGT] = -1
            if p.target_key is not None:
                if p.target_key not in keys:
                    keys[p.target_key] = len(rows)
                    r, e = self.models.surfaces[p.target_key]
                    rows.append(r)
                    eqs.append(e)
                self.idx[i, BK.I_TGT] = keys[p.target_key]
        self.tgt_rows = np.ascontiguousarray(np.stack(rows)) if rows else np.zeros((1, 1))
        self.eq_tab = np.ascontiguousarray(np.stack(eqs)) if eqs else np.zeros((1, 1))
        self.moving = np.flatnonzero(self.idx[:, BK.I_TGT] >= 0)

    def _build_rolling(self) -> None:
        preps, b, bm = self.preps, self.batch, self.batch_model
        plant0 = self.plant0
        self.cfg[BK.C_B_IDENTITY] = 1  # the nonholonomic plant writes tau to ctrl as is
        npairs = len(plant0.pairs)
        self.cfg[BK.C_NPAIRS] = npairs
        self.sens_adr = np.array([bm.sensor_adr[bm.sensor(f"{_SENSOR_PREFIX}{k}").id] for k in range(npairs)],
                                 dtype=np.int64)
        roots, chains = [], []
        for ga, _ in plant0.pairs:
            body = int(bm.geom_bodyid[ga])
            roots.append(int(bm.body_rootid[body]))
            while body and not bm.body_dofnum[body]:
                body = int(bm.body_parentid[body])
            dofs = set()
            if body:
                j = int(bm.body_dofadr[body] + bm.body_dofnum[body] - 1)
                while j >= 0:
                    dofs.add(j)
                    j = int(bm.dof_parentid[j])
            chains.append([1 if int(v) in dofs else 0 for v in plant0.vadr])
        self.root = np.array(roots, dtype=np.int64)
        self.chain = np.array(chains, dtype=np.int64)
        self.sensordata = b.bind("sensordata")
        self.cdof = b.bind("cdof")
        self.subcom = b.bind("subtree_com")
        self.mu = np.ascontiguousarray(np.stack([p.mu for p in preps]))
        self.RtB_inv = self._stack("RtB_inv")
        self.moving = np.zeros(0, dtype=np.int64)
        self.measured = False

    # --- the loop -----------------------------------------------------------------------------

    def _kernel(self, k: int, sims: np.ndarray) -> int:
        r = self.rec
        if self.kind == "holonomic":
            ten_id, rowadr, nnz, colind = self.ten
            return BK.holonomic_batch(
                k, sims, self.cfg, self.idx, self.qadr, self.vadr, self.act, self.free, self.dep,
                self.warn_ids, ten_id, rowadr, nnz, colind, PARTITION_COND_MAX,
                self.state, self.batch.warning, self.warn0, self.nefc, self.qfrc_c, self.ten_J, self.ten_len,
                self.J_start, self.len_start, self.nefc_start, self.eq_data,
                self.qcur, self.qdcur, self.qvel_start, self.lam_last, self.scratch, self.fault,
                self.law, self.literal, self.E, self.spec, self.inputs, self.coef, self.groups_i,
                self.groups_f,
                self.theta, self.active, self.force_last, self.lam_c, self.work, self.binv, self.J, self.L,
                self.q_ref, self.qd_ref, self.qdd_ref, self.dist, self.lam_d, self.hconst, self.tgt_rows,
                self.eq_tab, self.nstd, self.noise, self.delay_buf, self.limits,
                self.dec, r["q"], r["qd"], r["qpos"], r["qvel"], r["tau"], r["lambda"], r["theta_norm_sq"],
                r["projection_active"], r["tau_command"], r["lambda_newton"], r["jqd"], r["violation"],
                r["phi"], r["lambda_c"])
        return BK.rolling_batch(
            k, sims, self.cfg, self.idx, self.qadr, self.vadr, self.act, self.free, self.warn_ids,
            self.sens_adr, self.root, self.chain,
            self.state, self.batch.warning, self.warn0, self.sensordata, self.cdof, self.subcom, self.mu,
            self.qcur, self.qdcur, self.qvel_start, self.scratch, self.fault,
            self.law, self.RtB_inv, self.spec, self.inputs, self.coef, self.groups_i, self.groups_f,
            self.theta, self.active, self.work, self.binv,
            self.q_ref, self.qd_ref, self.qdd_ref, self.dist, self.nstd, self.noise, self.delay_buf,
            self.limits,
            self.dec, r["q"], r["qd"], r["qpos"], r["qvel"], r["tau"], r["lambda"], r["theta_norm_sq"],
            r["projection_active"], r["tau_command"], r["normal_force"], r["slip"], r["friction_ratio"])

    def _refill_noise(self, k: int) -> None:
        block = self.noise.shape[1]
        for i in self.noisy:
            if self.fault[i, 0] == BK.RUNNING:
                self.noise[i] = self.rngs[i].standard_normal((block, self.noise.shape[2]))

    def _step(self, k: int, ids) -> bool:
        b = self.batch
        # Measured geometry needs J(q) of the new state: the position stage after the step.
        stage = mujoco.mjtStage.mjSTAGE_VEL if self.measured else mujoco.mjtStage.mjSTAGE_NONE
        split = self.moving.size and self.substeps > 1
        failed = False
        for j in range(self.substeps if split else 1):
            if j > 0:
                run = self.moving[self.fault[self.moving, 0] == BK.RUNNING]
                self.eq_data[run, self.cfg[BK.C_EQ], 0] = self.eq_tab[self.idx[run, BK.I_TGT],
                                                                       k * self.substeps + j]
            try:
                b.step(ids, nstep=1 if split else self.substeps, stage=stage)
            except mjbatch.SimulationError as err:
                for i in err.ids:
                    i = int(i)
                    if self.fault[i, 0] == BK.RUNNING:
                        self.fault[i] = (BK.MUJOCO_ERROR, k, 0)  # its lambda row is set NaN at the end
                        self.errors[i] = b.error(i) or str(err)
                failed = True
                ids = self._running()
                if ids is not None and ids.size == 0:
                    break
        return failed

    def _running(self):
        run = np.flatnonzero(self.fault[:, 0] == BK.RUNNING)
        return None if run.size == self.N else run.astype(np.int32)

    def run(self) -> None:
        """The loop: per control period one kernel call and one ``Batch.step``."""
        sims = np.arange(self.N, dtype=np.int64)
        ids = None
        noise_block = self.noise.shape[1]
        k = 0
        for k in range(self.steps + 1):
            if self.noisy and k < self.steps and k % noise_block == 0:
                self._refill_noise(k)
            if self._kernel(k, sims):
                sims = sims[self.fault[sims, 0] == BK.RUNNING]
                ids = self._running()
            if k and k % self.block == 0:  # the block of steps before k is complete
                self._flush(k - self.block, k)
            if k == self.steps or sims.size == 0:
                break
            if self._step(k, ids):  # MuJoCo raised in some simulations
                sims = sims[self.fault[sims, 0] == BK.RUNNING]
                ids = self._running()
        k0 = (k // self.block) * self.block
        self._flush(k0, min(self.steps, k + 1))

    # --- results ------------------------------------------------------------------------------

    def _rows_and_fault(self, i: int):
        code, r, arg = (int(x) for x in self.fault[i])
        p = self.preps[i]
        dt = self.dt
        if code == BK.RUNNING:
            return self.steps, None
        after = (r + 1) * dt - dt  # the plant's self.time - control_dt
        if code == BK.BAD_TORQUE:
            return r, {"t": r * dt, "cause": "bad_torque",
                       "detail": f"controller {p.run.case} returned a non-finite torque"}
        if code == BK.WARNING:
            w = BAD_WARNINGS[arg]
            detail = (f"MuJoCo rejected the state or controls ({mujoco.mjtWarning(w).name}: it would reset "
                      "or zero them)")
            return r + 1, {"t": after, "cause": "mujoco_warning", "detail": detail}
        if code == BK.NONFINITE:
            return r + 1, {"t": after, "cause": "nonfinite_state", "detail": "qpos or qvel is not finite"}
        if code == BK.SINGULAR:
            try:
                holonomic_L(self.J[i].copy(), self.free, cond_max=PARTITION_COND_MAX)
                detail = "J2 is singular (batched engine's check)"
            except GeometryError as err:
                detail = str(err)
            return r + 1, {"t": (r + 1) * dt, "cause": "singular_partition", "detail": detail}
        if code == BK.LOST_CONTACT:
            a, b = p.run.plant.rolling.contacts[arg]
            return r + 1, {"t": after, "cause": "lost_contact",
                           "detail": f"geoms {a!r} and {b!r} are not in contact"}
        if code == BK.MUJOCO_ERROR:
            return r + 1, {"t": after, "cause": "mujoco_error", "detail": self.errors.get(i, "")}
        # CONSTRAINTS: simulate_batch runs this one again on the single-run engine.
        p.alone = (f"MuJoCo made {arg} constraint rows at t = {after:g} s, not only the equality's, "
                   "and the batch reads lambda from qfrc_constraint, which then mixes them")
        return r + 1, {"t": after, "cause": "unreadable_lambda", "detail": p.alone}

    def results(self):
        recs, rows_out = [], []
        for i, p in enumerate(self.preps):
            rows, fault = self._rows_and_fault(i)
            meta = p.meta
            meta["steps"] = rows
            meta["duration"] = rows * self.dt
            meta["status"] = "complete" if fault is None else "failed"
            meta["fault"] = fault
            full = self._arrays(i, p, rows, fault)
            rec = Recording(full, meta)
            health.apply(rec)
            if self.metrics:
                rows_out.append(_metrics(rec))
            recs.append(self._select(rec, rows))
        return recs, rows_out

    def _arrays(self, i: int, p: _Prep, rows: int, fault) -> dict[str, np.ndarray]:
        if rows == 0:
            return {}
        dt = self.dt
        early = fault is not None and rows == 1 and fault["cause"] in (
            "mujoco_warning", "nonfinite_state", "mujoco_error", "unreadable_lambda")
        ri, di = self.idx[i, BK.I_REF], self.idx[i, BK.I_DIST]
        out: dict[str, np.ndarray] = {}
        if fault is not None and fault["cause"] == "mujoco_error":  # nothing measured for that step
            r = rows - 1
            for name in ("lambda", *_READINGS[self.kind]):
                rate = self.rate.get(name, 0)
                if rate and r % rate == 0:
                    self.final[name][i, r // rate] = np.nan
        for name in self.all_names:
            if name in self.rec:
                if early and name in _READINGS[self.kind]:
                    continue  # the plant had measured nothing yet: no readings
                if name == "tau_command" and "tau_command" not in p.diag_names:
                    continue
                rate = self.rate.get(name, 0)
                if not rate:
                    continue
                out[name] = self.final[name][i, :-(-rows // rate)]
            elif name == "t":
                out[name] = np.arange(rows) * dt
            elif name == "q_ref":
                out[name] = self.q_ref[ri, :rows].copy()
            elif name == "qd_ref":
                out[name] = self.qd_ref[ri, :rows].copy()
            elif name == "d":
                out[name] = self.dist[di, :rows].copy()
            elif name == "lambda_d":
                out[name] = np.tile(self.lam_d[i], (rows, 1))
        return out

    def _select(self, rec: Recording, rows: int) -> Recording:
        """The recording as returned: the recorded arrays at the recorded rate."""
        return _selected(rec, self.wanted, self.decimate, self.rate)


def _selected(rec: Recording, wanted, decimate: int, rate: dict[str, int]) -> Recording:
    """``rec`` with only the ``wanted`` arrays (None: all), every ``decimate``-th row of each;
    an array already recorded at ``rate[name]`` (default 1) keeps every ``decimate /
    rate``-th of its rows. The metadata says what was kept (``recorded``, ``decimate``)."""
    keep = {}
    for name, arr in rec.arrays.items():
        if wanted is not None and name not in wanted:
            continue
        r = rate.get(name, 1)
        keep[name] = arr if r == decimate else np.ascontiguousarray(arr[::decimate // r])
    if keep.keys() == rec.arrays.keys() and decimate == 1:
        return rec
    meta = rec.metadata
    meta["arrays"] = {k: v for k, v in meta["arrays"].items() if k in keep}
    meta["recorded"] = list(keep)
    meta["decimate"] = decimate
    return Recording(keep, meta)


def _metrics(rec: Recording) -> dict:
    from ..report.metrics import run_metrics

    if "t" not in rec or not len(rec["t"]):
        m = rec.metadata
        return {"example": m.get("example"), "case": m.get("case"), "law": m.get("law", ""),
                "rules": int(m.get("rule_count", 0)),
                "status": f"failed ({m['fault']['cause']} at {m['fault']['t']:.3f} s)"}
    return run_metrics(rec)


def simulate_batch(runs: Sequence[RunSpec], *, duration: float | None = None, nthread: int = 0,
                   record: Sequence[str] | None = None, decimate: int = 1, metrics: bool = False):
    """Simulate ``runs`` together on ``mujoco.batch`` (module docstring).

    Parameters
    ----------
    runs:
        Runs of the same plant MJCF and law structure (else :class:`ValueError` naming the
        first difference: split them into batches or simulate them alone).
    duration:
        Simulated seconds (default: the tasks', which must then give the same step count).
    nthread:
        Threads: the runs are split into ``min(nthread, N)`` lanes of consecutive runs, each a
        one-thread ``Batch`` and its loop in a thread of its own (0: one per CPU this process
        may use). Results do not depend on it.
    record:
        Names of the arrays to keep (default: all, as :func:`afc_mj.run.runs.simulate`);
        ``[]`` keeps none (metadata and, with ``metrics``, the metrics only).
    decimate:
        Keep every ``decimate``-th row (rows ``0, k, 2k, ...``) of the kept arrays.
        Metrics recomputed from decimated arrays differ from full-rate ones: ask for
        ``metrics=True`` instead.
    metrics:
        Also return the :func:`afc_mj.report.metrics.run_metrics` row of every run, from
        its full-rate arrays (before ``record`` and ``decimate`` apply).

    Returns
    -------
    The recordings, in the order of ``runs`` (a failed run's up to its fault, status
    ``failed``: what :func:`simulate` raises as ``RunFailed.recording``); with ``metrics``, the
    tuple ``(recordings, metric_rows)``.
    """
    runs = list(runs)
    if not runs:
        return ([], []) if metrics else []
    decimate = int(decimate)
    if decimate < 1:
        raise ValueError(f"simulate_batch: decimate must be a positive integer, got {decimate}")
    models = _Models()
    preps = [_prepare(i, r, duration, models) for i, r in enumerate(runs)]
    batched = [p for p in preps if p.alone is None]
    names = _Names(batched or preps, record, decimate, metrics)
    out: dict[int, tuple[Recording, dict | None]] = {}
    if batched:
        _check_compatible(batched)
        engines = _lanes(batched, models, names, decimate, metrics, _threads(nthread))
        _run_lanes(engines)
        for e in engines:
            r, m = e.results()
            for p, rec, row in zip(e.preps, r, m if metrics else [None] * len(r), strict=True):
                out[p.index] = (rec, row)
                if p.alone is not None:  # MuJoCo made rows beside the plant's mid-run
                    out.pop(p.index)
    for p in preps:
        if p.index not in out:
            out[p.index] = _single(p, duration, None if record is None else names.wanted, decimate,
                                   metrics)
    recs = [out[i][0] for i in range(len(preps))]
    rows = [out[i][1] for i in range(len(preps))]
    return (recs, rows) if metrics else recs


def _single(p: _Prep, duration, wanted: set[str] | None, decimate: int, metrics: bool):
    """Run ``p`` on the single-run engine (:func:`afc_mj.run.runs.simulate`: the run's own
    recording, a fault's up to it) with the batch's ``record``/``decimate``/``metrics``; its
    metadata says which loop ran and why (``loop_reason``)."""
    from .runs import simulate

    try:
        rec = simulate(p.run, duration=duration)
    except loop.RunFailed as err:
        rec = err.recording
    rec.metadata["loop_reason"] = f"not batched: {p.alone}"
    row = _metrics(rec) if metrics else None
    return _selected(rec, wanted, decimate, {}), row


def _lanes(preps, models, names, decimate, metrics, nthread) -> list[_Engine]:
    """``min(nthread, N)`` engines over contiguous, balanced chunks of the runs, built."""
    # The engines read the facts all runs share (sizes, addresses, pairs) from the first's plant.
    models.plant0 = models.plant(preps[0].run.plant)
    lanes = max(1, min(nthread, len(preps)))
    bounds = np.linspace(0, len(preps), lanes + 1).round().astype(int)
    engines = [_Engine(preps[a:b], models, names, decimate, metrics)
               for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    for e in engines:
        e._build()
    return engines


def _run_lanes(engines: list[_Engine]) -> None:
    if len(engines) == 1:
        engines[0].run()
        return
    with ThreadPoolExecutor(max_workers=len(engines), thread_name_prefix="afc-batch") as pool:
        for fut in [pool.submit(e.run) for e in engines]:
            fut.result()


# --- benchmark --------------------------------------------------------------------------------


def benchmark_batch(nsim: int, duration: float, nthread: int, *, repeats: int = 3) -> dict[str, float]:
    """µs per sim-step of open-loop ``Batch.rollout`` (zero controls) and of the closed loop of
    :func:`simulate_batch` (Example 1 Case 2, adaptive fuzzy, ``record=[]``: only the
    full-rate arrays the health flags read) on ``nsim`` sims for ``duration`` s with
    ``nthread`` threads, measured alternately ``repeats`` times in this call (best of each),
    and their ratio. Wall-clock (``*_us``, ``ratio``) and this process's CPU time summed over
    its threads (``*_cpu_us``, ``cpu_ratio``: the work, less sensitive to other processes
    sharing the cores). The closed loop's setup (the runs' plants and controllers, the
    batches) is timed apart (``setup_s``); the JIT cache is loaded before."""
    from .commands import case_run

    run = case_run("case2")
    runs = [run] * nsim
    steps = int(round(duration / run.plant.control_dt))
    simulate_batch(runs[:1], duration=min(duration, 0.01), nthread=nthread, record=[])  # JIT, caches
    models = _Models()
    prep = _prepare(0, run, duration, models)
    nthread = _threads(nthread)
    wall: dict[str, list[float]] = {"open": [], "closed": [], "setup": []}
    cpu: dict[str, list[float]] = {"open": [], "closed": []}
    for _ in range(repeats):
        b = mjbatch.Batch(models.model(run.plant), nsim, nthread)
        b.state[:] = prep.state
        ctrl = np.zeros((nsim, steps, b.model.nu))
        t0, c0 = time.perf_counter(), time.process_time()
        b.rollout(steps, control=ctrl, record=())
        wall["open"].append(time.perf_counter() - t0)
        cpu["open"].append(time.process_time() - c0)
        del b, ctrl
        t0 = time.perf_counter()
        ms = _Models()
        preps = [_prepare(i, r, duration, ms) for i, r in enumerate(runs)]
        engines = _lanes(preps, ms, _Names(preps, [], 1, False), 1, False, nthread)
        t1, c1 = time.perf_counter(), time.process_time()
        _run_lanes(engines)
        wall["closed"].append(time.perf_counter() - t1)
        cpu["closed"].append(time.process_time() - c1)
        wall["setup"].append(t1 - t0)
        del engines, preps, ms
    per = 1e6 / (nsim * steps)
    ol, cl = min(wall["open"]) * per, min(wall["closed"]) * per
    olc, clc = min(cpu["open"]) * per, min(cpu["closed"]) * per
    return {"nsim": nsim, "steps": steps, "nthread": nthread, "rollout_us": ol, "closed_loop_us": cl,
            "ratio": cl / ol, "rollout_cpu_us": olc, "closed_loop_cpu_us": clc, "cpu_ratio": clc / olc,
            "setup_s": min(wall["setup"])}


def benchmark_monte_carlo(nruns: int = 512, duration: float = 20.0, nthread: int = 2, *,
                          seed: int = 0, spread: float = 0.3) -> dict[str, Any]:
    """Wall time of an Example 1 Monte Carlo: Case 2 (adaptive fuzzy) with each link's mass and
    inertia scaled by one factor drawn uniformly in ``1 +- spread`` (``default_rng(seed)``),
    ``nruns`` runs of ``duration`` s in one :func:`simulate_batch` call with ``metrics=True``
    and ``record=[]`` (what a study needs). Returns the seconds, the statuses and the rows."""
    import dataclasses

    from .commands import case_run

    base = case_run("case2")
    rng = np.random.default_rng(seed)
    runs = []
    for i in range(nruns):
        f1, f2 = rng.uniform(1 - spread, 1 + spread, 2)
        scale = (("link1.mass", f1), ("link1.inertia", f1), ("link2.mass", f2), ("link2.inertia", f2))
        plant = dataclasses.replace(base.plant, scale=tuple((k, float(f)) for k, f in scale))
        runs.append(dataclasses.replace(base, case=f"mc{i}", plant=plant))
    t0 = time.perf_counter()
    recs, rows = simulate_batch(runs, duration=duration, nthread=nthread, record=[], metrics=True)
    seconds = time.perf_counter() - t0
    status: dict[str, int] = {}
    for r in recs:
        status[r.metadata["status"]] = status.get(r.metadata["status"], 0) + 1
    return {"nruns": nruns, "duration": duration, "nthread": nthread, "seconds": seconds,
            "per_run_s": seconds / nruns, "status": status, "rows": rows}
