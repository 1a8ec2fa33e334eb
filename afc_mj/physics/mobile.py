"""Mobile plants (``kind = "mobile"``): both constraint kinds of Sec. II-B at once, a base that
rolls by friction (nonholonomic, as :class:`afc_mj.physics.rolling.NonholonomicPlant`) carrying
an arm whose end effector is held on a surface (holonomic, as
:class:`afc_mj.physics.holonomic.HolonomicPlant`).

Coordinates. ``q`` (n) holds the base's pose, the wheels and the arm. The actuated coordinates
``zeta`` (one motor each: the wheels and the arm's joints) are the ones the rolling leaves
free: ``qd = R(q) zetad`` with ``R[zeta] = I`` (11), ``R`` from the wheels' contact-point
Jacobians exactly as the rolling plant builds it (this plant *is* that rolling plant with
``zeta`` as its free coordinates, :meth:`R`). The holonomic rows ``J_h qd = 0`` (m rows, from
the equalities' ``efc_J``) then read ``J_zeta zetad = 0`` with ``J_zeta = J_h R`` (m x kappa_r):
a holonomic constraint on ``zeta``. The spec's ``free`` are ``zeta1``, the free part of that
partition; the other ``m`` entries of ``zeta`` follow, ``zetad = L_zeta zetad1`` with
``L_zeta = [I; -J_zeta2^-1 J_zeta1]`` (8). ``models/mobile_manipulator/README.md`` derives the
reduced dynamics and the law built on them (:class:`afc_mj.control.laws.MobileController`).

What the plant hands out. ``multiplier`` is the holonomic rows' ``efc_force`` (N, ``m``
entries): the force the law regulates (``task.lambda_d`` has one value per row). Observations
carry ``J = J_h`` (m x n, on ``q``), ``L = R L_zeta`` (n x kappa: ``qd = L zetad1`` on both
constraints, ``J_h L = 0``) and ``R`` (n x kappa_r), of the current state. Readings: the rolling
plant's (``normal_force``, ``slip``, ``friction_ratio``) with the wheels' friction forces as
``contact_force`` (N, world x and y per pair), and the holonomic plant's (``lambda_newton``,
``violation``, ``phi``, ``jqd``; MuJoCo's units). Faults: the rolling plant's ``lost_contact``,
and ``singular_partition`` when ``J_zeta2`` becomes near singular.

What it does not do (refused by the spec check): ``units = "length_squared"``, ``targets``,
``geometry = "nominal"``, and a moving surface (``[task.surface]``).
"""

from __future__ import annotations

import dataclasses
import warnings

import mujoco
import numpy as np

from ..protocols import DiagnosticField, Fault
from ..specs.errors import SpecError
from ..specs.plant import PlantSpec
from ..tasks import Task
from .geometry import GeometryError, efc_jacobian, holonomic_L, project_rows
from .holonomic import PARTITION_COND_MAX, constraint_warnings, off_manifold
from .mjcf import compile_plant, plant_edits
from .mjplant import PlantWarning, element_id
from .rolling import NonholonomicPlant

NEWTON_TOL = 1e-10  # m: the projection's residual (a plane's far-sphere row is 1e4 m long,
# so its length carries 2e-12 m of precision; 1e-10 m is well below holonomic.MANIFOLD_TOL)
_SUPPORTED = (int(mujoco.mjtEq.mjEQ_CONNECT), int(mujoco.mjtEq.mjEQ_WELD),
              int(mujoco.mjtEq.mjEQ_JOINT), int(mujoco.mjtEq.mjEQ_TENDON))


def actuated_coordinates(spec: PlantSpec, model: mujoco.MjModel) -> tuple[str, ...]:
    """``zeta``: the joints of ``spec.joints`` the actuators drive (one each), in joint order.
    One-line :class:`SpecError` when an actuator drives no joint of ``q``, or two drive one."""
    driven = []
    for a in spec.actuators:
        i = element_id(spec, model, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "plant.actuators", "actuator")
        j = int(model.actuator_trnid[i, 0])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if int(model.actuator_trntype[i]) != int(mujoco.mjtTrn.mjTRN_JOINT) or name not in spec.joints:
            raise SpecError(f"{spec.source}: plant.actuators: actuator {a!r} of a mobile plant must "
                            "drive one joint of plant.joints (R^T B square and invertible)")
        driven.append(name)
    if len(set(driven)) != len(driven):
        raise SpecError(f"{spec.source}: plant.actuators: two actuators drive one joint "
                        f"({driven}); a mobile plant needs one motor per actuated coordinate")
    missing = [f for f in spec.free if f not in driven]
    if missing:
        raise SpecError(f"{spec.source}: plant.free: {missing} are not actuated; the free "
                        "coordinates of a mobile plant are actuated ones (zeta1)")
    return tuple(j for j in spec.joints if j in driven)


def equality_rows(data: mujoco.MjData, eq_ids: list[int]) -> np.ndarray:
    """The ``efc_*`` rows of equalities ``eq_ids``, in their order."""
    eq = data.efc_type == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
    return np.concatenate([np.flatnonzero(eq & (data.efc_id == e)) for e in eq_ids]).astype(int)


class MobilePlant(NonholonomicPlant):
    """A rolling base with a holonomic constraint on its actuated coordinates (module docstring).

    ``zeta`` (indices in ``q``) are the actuated coordinates, ``free1`` (``zeta1``) the
    spec's free ones; the rolling plant it extends sees ``zeta`` as its free coordinates (its
    ``R``, contacts, slip and lost-contact fault are used as they are). ``tau`` is the
    actuator command, ``R^T B tau`` the generalized force on ``zeta`` (``R^T B = B[zeta]``).
    """

    lambda_unit = "N (efc_force)"

    def __init__(self, spec: PlantSpec, model: mujoco.MjModel | None = None):
        if model is None:
            try:
                model, edits = compile_plant(spec)
            except SpecError:
                raise
            except (FileNotFoundError, ValueError) as err:
                raise SpecError(f"{spec.source}: plant.mjcf: {err}") from None
        else:
            edits = plant_edits(spec)
        zeta = actuated_coordinates(spec, model)
        # The rolling plant with every actuated coordinate free: Corollary 4.1's plant of zeta.
        base = dataclasses.replace(spec, kind="nonholonomic", free=zeta, constraint=spec.rolling)
        super().__init__(base, model)
        self.spec, self.edits = spec, edits
        self.zeta = self.free.copy()
        self.free1 = np.asarray(spec.free_index, dtype=int)
        self.free_in_zeta = np.array([list(zeta).index(f) for f in spec.free], dtype=int)
        self.dependent = np.array([self.zeta[k] for k in range(len(zeta))
                                   if k not in set(self.free_in_zeta.tolist())], dtype=int)
        self._holonomic_rows(spec)
        self._geom: dict[str, np.ndarray] = {}
        self.reading_schema = {
            **self.reading_schema,
            "contact_force": DiagnosticField("N (world x, y)", tuple(
                f"{a}/{b} {ax}" for a, b in spec.rolling.contacts for ax in ("x", "y"))),
            "lambda_newton": DiagnosticField("N (efc_force)", self.equalities),
            "violation": DiagnosticField("m or rad (value - target)", self.equalities),
            "phi": DiagnosticField("m or rad", self.equalities),
            "jqd": DiagnosticField("m/s or rad/s", self.equalities),
        }
        self.info = self._info(self.n_h, self.equalities)

    def _holonomic_rows(self, spec: PlantSpec) -> None:
        m, h = self.model, spec.holonomic
        if h.surface is not None:  # the rows compile_plant added (afc_mj.physics.surface)
            added = self.edits["surface"]
            self.equalities = tuple(r["site"] for r in added)
            targets = [r["target"] for r in added]
        else:
            self.equalities, targets = h.equalities, None
        self.eq_ids = [element_id(spec, m, mujoco.mjtObj.mjOBJ_EQUALITY, e,
                                  "plant.constraint.equalities", "equality") for e in self.equalities]
        for name, e in zip(self.equalities, self.eq_ids, strict=True):
            if int(m.eq_type[e]) not in _SUPPORTED:
                raise self._fail("plant.constraint.equalities", f"equality {name!r} has an "
                                 "unsupported type (connect, weld, joint or tendon)")
            if not m.eq_active0[e]:
                raise self._fail("plant.constraint.equalities", f"equality {name!r} is inactive")
        if targets is not None:  # a surface's tendon lengths (MuJoCo holds length - length0)
            for k, e in enumerate(self.eq_ids):
                m.eq_data[e, 0] = targets[k] - float(m.tendon_length0[int(m.eq_obj1id[e])])
        self._reset_data()
        mujoco.mj_forward(m, self.data)
        self._rows = equality_rows(self.data, self.eq_ids)
        self.n_h = len(self._rows)
        if self.n_h + len(self.free1) != len(self.zeta):
            raise self._fail("plant.free", f"{len(self.zeta)} actuated coordinates with "
                             f"{self.n_h} holonomic rows leave {len(self.zeta) - self.n_h} free, "
                             f"but {len(self.free1)} are named")

    # --- geometry ----------------------------------------------------------------------------

    def efc_rows(self) -> np.ndarray:
        """The ``efc_*`` rows of the holonomic constraint at the last geometry refresh (a copy):
        lambda is their ``efc_force``. Equality rows come first, so they keep their place."""
        return self._rows.copy()

    def current_geometry(self) -> dict[str, np.ndarray]:
        """``R``, ``J_h``, ``J_zeta = J_h R``, ``L_zeta`` and ``L = R L_zeta`` at the current
        position (:class:`GeometryError` when ``J_zeta2`` is near singular)."""
        R = self.R()  # runs the position stage: efc_J of this state
        self._rows = equality_rows(self.data, self.eq_ids)
        Jh = efc_jacobian(self.model, self.data, self._rows)[:, self.vadr]
        Jz = Jh @ R
        Lz = holonomic_L(Jz, self.free_in_zeta, cond_max=PARTITION_COND_MAX)
        return {"R": R, "J": Jh, "J_zeta": Jz, "L_zeta": Lz, "L": R @ Lz}

    def _refresh_geometry(self, t: float) -> Fault | None:
        try:
            self._geom = self.current_geometry()
        except GeometryError as err:
            return Fault(t, "singular_partition", str(err))
        return None

    def geometry(self) -> dict[str, np.ndarray]:
        g = self._geom
        return {"J": g["J"], "L": g["L"], "R": g["R"]}

    def zeta_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """``(J_zeta, L_zeta)`` of the last refresh: the holonomic constraint on ``zeta``."""
        return self._geom["J_zeta"], self._geom["L_zeta"]

    # --- initial state ---------------------------------------------------------------------

    def project(self, source: str, field: str, iterations: int = 50) -> None:
        """Solve the holonomic rows for the dependent actuated coordinates (Newton), every
        other coordinate fixed."""
        project_rows(self.model, self.data, lambda: equality_rows(self.data, self.eq_ids),
                     self.vadr, self.qadr, self.dependent, tol=NEWTON_TOL, source=source,
                     field=field, iterations=iterations)

    def _complete_velocity(self, source: str) -> None:
        """``qd = R L_zeta zetad1``: the free velocities kept, the others on both constraints."""
        d = self.data
        zd1 = d.qvel[self.vadr[self.free1]].copy()
        try:
            g = self.current_geometry()
        except GeometryError as err:
            raise SpecError(f"{source}: plant.free: {err} at the initial state") from None
        d.qvel[self.vadr] = g["L"] @ zd1

    def _initial_state(self, task: Task) -> None:
        spec = task.spec
        if spec.lambda_d is None or len(spec.lambda_d) != self.n_h:
            raise SpecError(f"{spec.source}: task.lambda_d: plant {self.spec.name!r} has "
                            f"{self.n_h} holonomic row(s): give one desired multiplier per row, "
                            f"got {None if spec.lambda_d is None else len(spec.lambda_d)}")
        if spec.surface.moving:
            raise SpecError(f"{spec.source}: task.surface: plant {self.spec.name!r} is mobile: "
                            "its surface cannot be moved")
        init = spec.initial
        if init.q is not None:
            self.data.qpos[self.qadr[self.free1]] = init.q
        if init.qd is not None:
            self.data.qvel[self.vadr[self.free1]] = init.qd
        if self.spec.holonomic.project_initial or init.q is not None:
            self.project(spec.source if init.q is not None else self.spec.source,
                          "task.initial.q" if init.q is not None else "plant.keyframe")
        if init.q is not None or init.qd is not None:
            self._complete_velocity(spec.source)

    def check_keyframe(self) -> None:
        """The rolling plant's checks (every pair touches, nothing slips), then the holonomic
        rows': the keyframe (projected when asked) on the constraint, at rest on it, with a
        partition that is not singular; :class:`PlantWarning` as the holonomic plant."""
        super().check_keyframe()
        self._reset_data()
        if self.spec.holonomic.project_initial:
            self.project(self.spec.source, "plant.keyframe")
        mujoco.mj_forward(self.model, self.data)
        problem = off_manifold(self.data, equality_rows(self.data, self.eq_ids))
        if problem is not None:
            raise self._fail("plant.keyframe", problem)
        fault = self._refresh_geometry(0.0)
        if fault is not None:
            raise self._fail("plant.free", f"{fault.detail} at the keyframe")
        mujoco.mj_forward(self.model, self.data)
        for problem in constraint_warnings(self.model, self.data, self._rows, self.control_dt):
            warnings.warn(PlantWarning(f"{self.spec.source}: plant.constraint.equalities: "
                                       f"{problem}"), stacklevel=2)

    def _after_reset(self) -> None:
        super()._after_reset()
        self._fault = self._refresh_geometry(0.0)
        if self._fault is not None:
            raise SpecError(f"{self.spec.source}: plant.free: {self._fault.detail} at the initial "
                            "state")
        mujoco.mj_forward(self.model, self.data)  # the geometry's position stage, completed

    # --- stepping ----------------------------------------------------------------------------

    def _measure(self) -> None:
        d, rows = self.data, self._rows
        force = d.efc_force[rows].copy()  # the state at the start of the step, before the
        viol = d.efc_pos[rows].copy()     # position stage below replaces efc_*
        jqd = d.efc_vel[rows].copy()
        super()._measure()  # the rolling readings; a lost contact sets the fault
        cache = self._cache
        cache["contact_force"] = cache.pop("lambda")
        cache.update({"lambda": force, "lambda_newton": force, "violation": viol, "phi": viol,
                      "jqd": jqd})
        if self._fault is None:
            self._fault = self._refresh_geometry(self.time)

    @property
    def multiplier(self) -> np.ndarray:
        """The holonomic rows' force over the last period (N); NaN before the first step."""
        return self._cache["lambda"] if self._measured else np.full(self.n_h, np.nan)


__all__ = ["MobilePlant", "actuated_coordinates", "equality_rows"]
