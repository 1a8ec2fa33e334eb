"""Holonomic plants (Sec. II-B, Case 1): named MJCF equality constraints carry lambda.

``J`` comes from the equalities' rows of ``efc_J`` (scaled to the spec's units), ``L`` from
the free/dependent partition (:func:`afc_mj.physics.geometry.holonomic_L`, (8)), lambda
from ``efc_force``. A task's moving surface ``dphi(t)`` (37) moves the first equality's
target before every MuJoCo step; the task's initial free coordinates are completed on the
(moving) surface at reset.
"""

from __future__ import annotations

import warnings

import mujoco
import numpy as np

from ..protocols import DiagnosticField, Fault
from ..specs.errors import SpecError
from ..specs.plant import PlantSpec
from ..tasks import Task
from .geometry import GeometryError, efc_jacobian, holonomic_L, project_rows
from .mjplant import MjPlant, PlantWarning, element_id

_EQ_ROWS = {
    int(mujoco.mjtEq.mjEQ_CONNECT): 3,
    int(mujoco.mjtEq.mjEQ_WELD): 6,
    int(mujoco.mjtEq.mjEQ_JOINT): 1,
    int(mujoco.mjtEq.mjEQ_TENDON): 1,
}
_ONE_OBJECT = (int(mujoco.mjtEq.mjEQ_TENDON), int(mujoco.mjtEq.mjEQ_JOINT))
MANIFOLD_TOL = 1e-6  # max |residual| of the initial state (m or rad), and of J qd (m/s)
# The free/dependent partition is near singular when the smallest singular value of J2 falls
# below max |J| / PARTITION_COND_MAX: the run stops (fault singular_partition). Healthy runs
# of the bundled three-link arm stay above 0.65 max |J|; its PD run with Case 2's gains, which
# flips branch through J2 = 0, dips to 3e-6 and spends 0.3 s below 0.05.
PARTITION_COND_MAX = 20.0
# MuJoCo sizes a row's regularizer from its inverse weight at qpos0 (efc_diagA) unless the
# diagexact flag asks for the exact one. Below DEGENERATE_WEIGHT times the exact weight
# J M^-1 J^T at the keyframe, the regularizer sits at MuJoCo's floor and the Newton and CG
# solvers may stop at their warm start: the reported lambda is then wrong (Example 1's arm,
# straight at qpos0, reported +-2.3 % at rest), although the motion is right.
DEGENERATE_WEIGHT = 1e-6


def constraint_warnings(model: mujoco.MjModel, data: mujoco.MjData, rows: np.ndarray,
                        control_dt: float) -> list[str]:
    """What makes equality rows ``rows`` report a wrong force or drift (``data`` after
    ``mj_forward`` at the keyframe): an inverse weight at ``qpos0`` far below the exact one
    (:data:`DEGENERATE_WEIGHT`), or an equality softer than rigid at the control period
    (time constant ``solref[0]`` above ``control_dt`` s, or impedance ``solimp[1]`` below
    0.99). One sentence per problem, each with its fix."""
    out = []
    exact_diag = model.opt.solver == mujoco.mjtSolver.mjSOL_PGS or (
        model.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_DIAGEXACT))
    if not exact_diag and len(rows):
        J = efc_jacobian(model, data, rows)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        weight = np.einsum("ij,ji->i", J, np.linalg.solve(M, J.T))  # diag(J M^-1 J^T)
        approx = data.efc_diagA[rows]
        for k in np.flatnonzero(approx < DEGENERATE_WEIGHT * weight):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY,
                                     int(data.efc_id[rows[k]]))
            out.append(f"equality {name!r}: MuJoCo's inverse weight of its row at qpos0 is "
                       f"{approx[k]:.3g}, against {weight[k]:.3g} at the keyframe (the Jacobian "
                       "vanishes at qpos0), so the reported lambda can be off by percents; use "
                       "<option solver=\"PGS\"> or <flag diagexact=\"enable\"/>, or a qpos0 "
                       "(joint ref) away from that pose")
    for e in sorted(set(int(i) for i in data.efc_id[rows])):
        timeconst, dmax = float(model.eq_solref[e, 0]), float(model.eq_solimp[e, 1])
        if timeconst > control_dt or dmax < 0.99:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, e)
            out.append(f"equality {name!r} is soft at the control period (solref[0] = "
                       f"{timeconst:g} s against control_dt = {control_dt:g} s, solimp[1] = "
                       f"{dmax:g}): the constraint will drift; set solref[0] <= the timestep "
                       "(integrator=\"discrete\", refsafe disabled) and solimp[1] >= 0.99")
    return out


def off_manifold(data: mujoco.MjData, rows: np.ndarray) -> str | None:
    """Why the state in ``data`` (after ``mj_forward``) is not on the constraint manifold (5)
    of the equality rows ``rows``, or None: ``|efc_pos|`` or ``|efc_vel|`` above
    :data:`MANIFOLD_TOL`."""
    res = np.abs(data.efc_pos[rows]).max()
    vel = np.abs(data.efc_vel[rows]).max()
    if res > MANIFOLD_TOL:
        return (f"the initial state is off the constraint: |residual| = {res:.3g} > "
                f"{MANIFOLD_TOL:g} (fix the keyframe, or set plant.constraint.project_initial = "
                "true to solve the dependent coordinates)")
    if vel > MANIFOLD_TOL:
        return f"the initial velocity violates the constraint: |J qd| = {vel:.3g} > {MANIFOLD_TOL:g}"
    return None


class HolonomicReadings:
    """What every plant with a holonomic constraint hands out from its cache: the readings,
    ``J``, ``L`` and the observation's geometry (measured, or frozen at reset when nominal).
    Subclasses fill ``_cache``, ``_J``, ``_L``, ``_J0``, ``_L0``."""

    def readings(self) -> dict[str, np.ndarray]:
        """Force in N (``lambda_newton``), ``violation`` (m or rad), ``phi`` and ``jqd``
        (spec's units), for the state at the start of the last step."""
        return {k: v for k, v in self._cache.items() if k != "lambda"}

    def jacobian(self) -> np.ndarray:
        """``J(q)`` (n_rows x n) in the spec's units at the last geometry refresh: every step
        with ``geometry = "measured"``, else the reset (the observations' nominal J)."""
        return self._J

    def L(self) -> np.ndarray:
        """``L(q1)`` (n x kappa) of (8), refreshed as :meth:`jacobian`."""
        return self._L

    def geometry(self) -> dict[str, np.ndarray]:
        if self.spec.holonomic.geometry == "measured":
            return {"J": self._J, "L": self._L}
        return {"J": self._J0, "L": self._L0}


class HolonomicPlant(HolonomicReadings, MjPlant):
    """A plant whose named equality constraints carry lambda.

    ``multiplier`` (shape ``(n_rows,)``, the spec's units) is the equality force over the
    last control period. Observations carry ``J`` ``(n_rows, n)`` and ``L`` ``(n, kappa)``:
    of the current state (``geometry = "measured"``) or of the initial state
    (``"nominal"``). ``tau`` is the generalized force on ``q``; the plant applies ``B^-1``.
    """

    def __init__(self, spec: PlantSpec, model: mujoco.MjModel | None = None):
        h = spec.holonomic
        # The equalities that carry lambda: the MJCF's, named in the spec, or those the plant
        # adds to its own copy of the MJCF for a surface (afc_mj.physics.surface).
        super().__init__(spec, model)
        self.equalities, targets = h.equalities, h.targets
        if h.surface is not None:  # the rows compile_plant added (afc_mj.physics.surface)
            added = self.edits["surface"]
            self.equalities = tuple(r["site"] for r in added)
            targets = tuple(r["target"] for r in added)
        m = self.model
        self.lambda_unit = "N (efc_force)" if h.units == "mujoco" else "paper units (phi = l^2 - r^2)"
        self.eq_ids = [element_id(spec, m, mujoco.mjtObj.mjOBJ_EQUALITY, e, "plant.constraint.equalities",
                           "equality") for e in self.equalities]
        for name, e in zip(self.equalities, self.eq_ids, strict=True):
            etype = int(m.eq_type[e])
            if etype not in _EQ_ROWS:
                raise self._fail("plant.constraint.equalities", f"equality {name!r} has an "
                                 "unsupported type (connect, weld, joint or tendon)")
            if not m.eq_active0[e]:
                raise self._fail("plant.constraint.equalities", f"equality {name!r} is inactive")
            if h.units == "length_squared" and (etype not in _ONE_OBJECT or m.eq_obj2id[e] >= 0):
                raise self._fail("plant.constraint.units", f"'length_squared' needs one-object "
                                 f"tendon or joint equalities; {name!r} is not one")
        self.n_rows = sum(_EQ_ROWS[int(m.eq_type[e])] for e in self.eq_ids)
        if self.n_rows + len(self.free) != self.n:
            raise self._fail("plant.free", f"{self.n} coordinates with {self.n_rows} constraint "
                             f"rows leave {self.n - self.n_rows} free, but {len(self.free)} are named")
        if np.linalg.matrix_rank(self.B) < self.n:
            raise self._fail("plant.actuators", "the actuators do not span every coordinate "
                             "(Theorem 3.1 needs B invertible)")
        self.B_inv = np.linalg.inv(self.B)
        self.B_is_identity = bool(np.array_equal(self.B, np.eye(self.n)))
        self._value_adr = [self._value_source(e) for e in self.eq_ids]
        if targets is not None:  # the spec's targets replace the MJCF's polycoef[0]
            for k, e in enumerate(self.eq_ids):
                if self._value_adr[k] is None or m.eq_obj2id[e] >= 0:
                    raise self._fail("plant.constraint.targets", "targets need one-object tendon "
                                     "or joint equalities")
                m.eq_data[e, 0] = targets[k] - self._value_adr[k][2]
        self._target0 = [None if v is None else v[2] + float(m.eq_data[e, 0])
                         for v, e in zip(self._value_adr, self.eq_ids, strict=True)]
        self._rows = np.zeros(0, dtype=int)
        self._cache: dict[str, np.ndarray] = {}
        self._measured = False
        self._J = self._L = None
        u = "m^2" if h.units == "length_squared" else "m or rad"
        self.reading_schema = {
            "lambda_newton": DiagnosticField("N (efc_force)", self.equalities),
            "violation": DiagnosticField("m or rad (value - target)", self.equalities),
            "phi": DiagnosticField(u, self.equalities),
            "jqd": DiagnosticField(f"{u}/s", self.equalities),
        }
        self.info = self._info(self.n_rows, tuple(f"{e}[{i}]" if _EQ_ROWS[int(m.eq_type[k])] > 1
                                                  else e for e, k in zip(self.equalities, self.eq_ids,
                                                                         strict=True)
                                                  for i in range(_EQ_ROWS[int(m.eq_type[k])])))

    def _fail(self, field: str, problem: str) -> SpecError:
        return SpecError(f"{self.spec.source}: {field}: {problem}")

    # --- constraint values (one-object tendon/joint equalities) ------------------------------

    def _value_source(self, e: int):
        t = int(self.model.eq_type[e])
        obj = int(self.model.eq_obj1id[e])
        if t == int(mujoco.mjtEq.mjEQ_TENDON):
            return ("tendon", obj, float(self.model.tendon_length0[obj]))
        if t == int(mujoco.mjtEq.mjEQ_JOINT):
            adr = int(self.model.jnt_qposadr[obj])
            return ("joint", adr, float(self.model.qpos0[adr]))
        return None

    def value_at_qpos0(self, k: int = 0) -> float:
        """The value of one-object equality ``k`` at ``qpos0`` (``tendon_length0``, or the
        joint's ``qpos0``): MuJoCo's equality holds ``value - value_at_qpos0 = polycoef[0]``."""
        return self._value_adr[k][2]

    def base_target(self, k: int = 0) -> float:
        """The target value of one-object equality ``k`` before a task's surface moves it
        (the MJCF's, or ``plant.constraint.targets``)."""
        return self._target0[k]

    def _value(self, k: int) -> float:
        kind, obj, _ = self._value_adr[k]
        return float(self.data.ten_length[obj] if kind == "tendon" else self.data.qpos[obj])

    def _moving(self) -> bool:
        return self.task is not None and self.task.surface_moves

    def target(self, t: float, k: int = 0) -> float:
        """Target value of one-row equality ``k`` at ``t`` (moved by the task's ``dphi(t)``)."""
        base = self._target0[k]
        dphi = self.task.surface(t)[0] if (k == 0 and self._moving()) else 0.0
        if self.spec.holonomic.units == "length_squared":
            return float(np.sqrt(base**2 + dphi))
        return base + dphi

    def _target_rate(self, t: float) -> np.ndarray:
        """``d target / dt`` per row (MuJoCo's units): the surface's rate on the first row."""
        rate = np.zeros(self.n_rows)
        if self._moving():
            dphi_dot = self.task.surface(t)[1]
            rate[0] = (dphi_dot / (2 * self.target(t)) if self.spec.holonomic.units ==
                       "length_squared" else dphi_dot)
        return rate

    @property
    def _hook_substeps(self) -> bool:
        return self._moving()

    def before_substep(self, t_next: float) -> None:
        if self._moving():
            self.model.eq_data[self.eq_ids[0], 0] = self.target(t_next) - self._value_adr[0][2]

    # --- initial state --------------------------------------------------------------------------

    def _initial_state(self, task: Task) -> None:
        lam_d = task.spec.lambda_d
        if lam_d is None or len(lam_d) != self.n_rows:
            raise SpecError(f"{task.spec.source}: task.lambda_d: plant {self.spec.name!r} has "
                            f"{self.n_rows} constraint row(s): give one desired multiplier per "
                            f"row, got {None if lam_d is None else len(lam_d)}")
        if task.surface_moves:
            if self.n_rows != 1 or self._value_adr[0] is None or self.model.eq_obj2id[self.eq_ids[0]] >= 0:
                raise SpecError(f"{task.spec.source}: task.surface: only a one-row tendon or "
                                f"joint equality can be perturbed; plant {self.spec.name!r} has "
                                f"{self.n_rows} rows")
            self.model.eq_data[self.eq_ids[0], 0] = self.target(0.0) - self._value_adr[0][2]
        elif self._value_adr[0] is not None:
            self.model.eq_data[self.eq_ids[0], 0] = self._target0[0] - self._value_adr[0][2]
        super()._initial_state(task)
        init = task.spec.initial
        if self.spec.holonomic.project_initial or init.q is not None:
            self._project(task.spec.source if init.q is not None else self.spec.source,
                          "task.initial.q" if init.q is not None else "plant.keyframe")
        if init.qd is not None or init.q is not None or task.surface_moves:
            self._complete_velocity()

    def _project(self, source: str, field: str, iterations: int = 50) -> None:
        """Solve ``phi(q) = 0`` for the dependent coordinates (Newton), free ones fixed."""

        def rows() -> np.ndarray:
            self._find_rows()
            return self._rows

        project_rows(self.model, self.data, rows, self.vadr, self.qadr,
                     np.setdiff1d(np.arange(self.n), self.free), tol=1e-13, source=source,
                     field=field, iterations=iterations)

    def _complete_velocity(self) -> None:
        """Dependent velocities with ``efc_J qd = d target/dt`` at ``t = 0`` (manifold (5))."""
        m, d = self.model, self.data
        mujoco.mj_fwdPosition(m, d)
        self._find_rows()
        J = efc_jacobian(m, d, self._rows)[:, self.vadr]
        dep = np.setdiff1d(np.arange(self.n), self.free)
        qd = d.qvel[self.vadr]
        rhs = self._target_rate(0.0) - J[:, self.free] @ qd[self.free]
        d.qvel[self.vadr[dep]] = np.linalg.solve(J[:, dep], rhs)

    def check_keyframe(self) -> None:
        """Raise :class:`SpecError` unless the keyframe lies on the constraint manifold (5)."""
        self._reset_data()
        if self.spec.holonomic.project_initial:
            self._project(self.spec.source, "plant.keyframe")
        mujoco.mj_forward(self.model, self.data)
        self._find_rows()
        problem = off_manifold(self.data, self._rows)
        if problem is not None:
            raise self._fail("plant.keyframe", problem)
        fault = self._refresh_geometry(0.0)
        if fault is not None:
            raise self._fail("plant.free", f"{fault.detail} at the keyframe")
        # _refresh_geometry's mj_fwdPosition left efc_J, efc_diagA and M of the keyframe.
        for problem in constraint_warnings(self.model, self.data, self._rows, self.control_dt):
            warnings.warn(PlantWarning(f"{self.spec.source}: plant.constraint.equalities: "
                                       f"{problem}"), stacklevel=2)

    def _after_reset(self) -> None:
        self._find_rows()
        # Equality rows come first in efc_* and keep their place while the equalities stay
        # active (the plant never toggles them), so they are found once per reset.
        self._row_slice = (slice(int(self._rows[0]), int(self._rows[-1]) + 1)
                           if np.array_equal(self._rows, np.arange(self._rows[0],
                                                                   self._rows[-1] + 1)) else None)
        self._measured = False
        self._cache = {}  # nothing measured yet: no reading of the last episode survives a reset
        self._fault = self._refresh_geometry(0.0)
        if self._fault is not None:
            raise SpecError(f"{self.spec.source}: plant.free: {self._fault.detail} at the initial "
                            "state")
        self._J0, self._L0 = self._J.copy(), self._L.copy()

    # --- constraint rows and geometry ---------------------------------------------------------

    def _find_rows(self) -> None:
        d = self.data
        rows = []
        for name, e in zip(self.equalities, self.eq_ids, strict=True):
            r = np.flatnonzero((d.efc_type == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY))
                               & (d.efc_id == e))
            if r.size != _EQ_ROWS[int(self.model.eq_type[e])]:
                raise self._fail("plant.constraint.equalities", f"equality {name!r} produced "
                                 f"{r.size} constraint rows, expected "
                                 f"{_EQ_ROWS[int(self.model.eq_type[e])]} (MuJoCo drops a row "
                                 "whose Jacobian is zero: is the state singular, e.g. a "
                                 "straight arm?)")
            rows.extend(r.tolist())
        self._rows = np.asarray(rows, dtype=int)
        self._row_eq = self.data.efc_id[self._rows].copy()

    def efc_rows(self) -> np.ndarray:
        """The rows of MuJoCo's ``efc_*`` arrays that carry this plant's constraint (found at
        the last reset, a copy): lambda is ``efc_force`` of these rows over the scale of
        :meth:`_scale`, whatever other rows (joint limits, contacts, other equalities) are
        active beside them. Equality rows come first in ``efc_*``, in the order of the
        equalities, so these rows keep their place while the equalities stay active (the plant
        never toggles one; ``mjData.ne`` counts the equality rows)."""
        return self._rows.copy()

    def sole_rows(self) -> bool:
        """Whether this plant's constraint rows are the only rows MuJoCo can ever make for
        its model: no other active equality, no joint or tendon limit, no friction loss, and
        no contact (the contact flag disabled, or no geom that can collide). Then MuJoCo's
        ``qfrc_constraint`` is ``J^T lambda`` of these rows alone, which the compiled engines
        use; otherwise they read ``efc_force`` of :meth:`efc_rows`, as this plant does."""
        m = self.model
        others = [e for e in range(m.neq) if m.eq_active0[e] and e not in self.eq_ids]
        contacts = not (m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)) and (
            m.npair > 0 or bool(np.any(m.geom_contype) and np.any(m.geom_conaffinity)))
        return not (others or contacts or np.any(m.jnt_limited) or np.any(m.tendon_limited)
                    or np.any(m.dof_frictionloss) or np.any(m.tendon_frictionloss)
                    or m.nflex > 0
                    or (m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_EQUALITY)))

    def _scale(self) -> np.ndarray:
        """Per-row factor ``s``: ``J = s efc_J``, ``lambda = efc_force / s``."""
        if self.spec.holonomic.units == "mujoco":
            return np.ones(self.n_rows)
        return np.array([2.0 * self._value(k) for k in range(len(self.eq_ids))])

    def _refresh_geometry(self, t: float) -> Fault | None:
        """``J`` and ``L`` at the current state (position stage only)."""
        mujoco.mj_fwdPosition(self.model, self.data)
        self._find_rows()
        Jmj = efc_jacobian(self.model, self.data, self._rows)[:, self.vadr]
        self._J = self._scale()[:, None] * Jmj
        try:
            self._L = holonomic_L(self._J, self.free, cond_max=PARTITION_COND_MAX)
        except GeometryError as err:
            return Fault(t, "singular_partition", str(err))
        return None

    # --- stepping ------------------------------------------------------------------------------

    def _apply(self, tau: np.ndarray, d: np.ndarray) -> None:
        super()._apply(tau if self.B_is_identity else self.B_inv @ tau, d)

    def _measure(self) -> None:
        dd = self.data
        rows = self._rows if self._row_slice is None else self._row_slice
        s = self._scale()
        force = dd.efc_force[rows].copy()  # efc_* are views of MuJoCo's arena
        t = self.time - self.control_dt
        self._cache = {"lambda_newton": force, "lambda": force / s,
                       "jqd": s * dd.efc_vel[rows]}
        h = self.spec.holonomic
        if self._moving() or h.units == "length_squared":
            vals = np.array([self._value(k) for k in range(len(self.eq_ids))])
            targets = np.array([self.target(t, k) for k in range(len(self.eq_ids))])
            self._cache["violation"] = vals - targets
            self._cache["phi"] = vals**2 - targets**2 if h.units == "length_squared" else vals - targets
        else:
            self._cache["violation"] = dd.efc_pos[rows].copy()
            self._cache["phi"] = self._cache["violation"]
        self._measured = True
        if h.geometry == "measured":
            self._fault = self._refresh_geometry(self.time)

    @property
    def multiplier(self) -> np.ndarray:
        """lambda over the last period (spec's units); NaN before the first step."""
        return self._cache["lambda"] if self._measured else np.full(self.n_rows, np.nan)
