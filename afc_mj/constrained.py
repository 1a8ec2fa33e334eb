"""Generic constrained plants built from a :class:`afc_mj.description.PlantDescription`.

* :class:`HolonomicPlant`: equality constraints of the MJCF carry lambda. ``J`` comes from
  their rows of ``efc_J`` (scaled to the description's units), ``L`` from the free/dependent
  partition (:func:`afc_mj.geometry.holonomic_L`), lambda from ``efc_force``.
* :class:`NonholonomicPlant`: friction contacts carry lambda (tangential force on the first
  geom of each pair, world x and y). ``R`` is the null-space basis of the contact-point
  velocity constraints (:func:`afc_mj.geometry.rolling_R`).

:func:`build_plant` runs the load-time checks of ``docs/plants.md`` and raises
:class:`afc_mj.description.PlantError` naming the element and the problem.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from .description import PlantDescription, PlantError
from .geometry import GeometryError, efc_jacobian, holonomic_L, rolling_R
from .plant import MjPlant, load_model

_EQ_ROWS = {
    int(mujoco.mjtEq.mjEQ_CONNECT): 3,
    int(mujoco.mjtEq.mjEQ_WELD): 6,
    int(mujoco.mjtEq.mjEQ_JOINT): 1,
    int(mujoco.mjtEq.mjEQ_TENDON): 1,
}
MANIFOLD_TOL = 1e-6  # max |residual| of the initial state (m or rad), and of J qd (m/s)


def _load(desc: PlantDescription) -> mujoco.MjModel:
    try:
        return load_model(desc.mjcf)
    except (FileNotFoundError, ValueError) as err:
        raise PlantError(f"{desc.source}: plant.mjcf: {err}") from None


def _id(desc, model, obj, name: str, element: str, kind: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise PlantError(f"{desc.source}: {element}: {desc.mjcf.name} has no {kind} named {name!r}")
    return i


def _input_matrix(plant: MjPlant) -> np.ndarray:
    """``B`` (n x r): generalized force on ``q`` per unit ``ctrl`` of each actuator."""
    m, d = plant.model, plant.data
    B = np.zeros((plant.n, len(plant.actuator_ids)))
    mujoco.mj_fwdPosition(m, d)  # actuator moment arms
    mujoco.mj_fwdVelocity(m, d)
    saved = d.ctrl.copy()
    for k, a in enumerate(plant.actuator_ids):
        d.ctrl[:] = 0.0
        d.ctrl[a] = 1.0
        mujoco.mj_fwdActuation(m, d)
        B[:, k] = d.qfrc_actuator[plant.vadr]
    d.ctrl[:] = saved
    mujoco.mj_fwdActuation(m, d)
    return B


class _DescribedPlant(MjPlant):
    def __init__(self, desc: PlantDescription, model: mujoco.MjModel | None):
        model = _load(desc) if model is None else model
        self.desc = desc
        for j in desc.joints:
            jid = _id(desc, model, mujoco.mjtObj.mjOBJ_JOINT, j, "plant.joints", "joint")
            if int(model.jnt_type[jid]) not in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                                int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise PlantError(f"{desc.source}: plant.joints: joint {j!r} must be a hinge or "
                                 "slide joint (one coordinate)")
        for a in desc.actuators:
            _id(desc, model, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "plant.actuators", "actuator")
        if desc.keyframe is not None:
            _id(desc, model, mujoco.mjtObj.mjOBJ_KEY, desc.keyframe, "plant.keyframe", "keyframe")
        try:
            super().__init__(model, joints=desc.joints, actuators=desc.actuators,
                             control_dt=desc.control_dt, keyframe=desc.keyframe)
        except ValueError as err:
            raise PlantError(f"{desc.source}: plant.control_dt: {err}") from None
        self.free = np.asarray(desc.free_index, dtype=int)
        self.B = _input_matrix(self)
        self._measured = False

    def _fail(self, element: str, problem: str) -> PlantError:
        return PlantError(f"{self.desc.source}: {element}: {problem}")


class HolonomicPlant(_DescribedPlant):
    """A plant whose named equality constraints carry lambda (Sec. II-B, Case 1).

    ``multiplier`` (shape ``(m,)``, the description's units) is the equality force over the
    last period; :meth:`jacobian` and :meth:`L` the geometry at the current state.
    """

    def __init__(self, desc: PlantDescription, model: mujoco.MjModel | None = None,
                 *, surface_perturbation: Callable[[float], float] | None = None):
        """``surface_perturbation``: ``dphi(t)`` (37) in the description's units; default
        ``a sin(omega t)`` from ``constraint.perturbation`` (none if ``a = 0``)."""
        super().__init__(desc, model)
        h = desc.holonomic
        m = self.model
        self.eq_ids = [_id(desc, m, mujoco.mjtObj.mjOBJ_EQUALITY, e, "constraint.equalities",
                           "equality") for e in h.equalities]
        for name, e in zip(h.equalities, self.eq_ids, strict=True):
            etype = int(m.eq_type[e])
            if etype not in _EQ_ROWS:
                raise self._fail("constraint.equalities", f"equality {name!r} has an unsupported "
                                 "type (connect, weld, joint or tendon)")
            if not m.eq_active0[e]:
                raise self._fail("constraint.equalities", f"equality {name!r} is inactive")
            if h.units == "length_squared" and etype not in (int(mujoco.mjtEq.mjEQ_TENDON),
                                                             int(mujoco.mjtEq.mjEQ_JOINT)):
                raise self._fail("constraint.units", f"'length_squared' needs tendon or joint "
                                 f"equalities; {name!r} is not")
            if etype in (int(mujoco.mjtEq.mjEQ_TENDON), int(mujoco.mjtEq.mjEQ_JOINT)) and \
                    m.eq_obj2id[e] >= 0 and h.units == "length_squared":
                raise self._fail("constraint.units", f"'length_squared' needs a one-object "
                                 f"equality; {name!r} couples two")
        self.m = sum(_EQ_ROWS[int(m.eq_type[e])] for e in self.eq_ids)
        if len(h.lambda_d) != self.m:
            raise self._fail("constraint.lambda_d", f"the equalities have {self.m} constraint "
                             f"rows, lambda_d has {len(h.lambda_d)} values")
        if self.m + len(self.free) != self.n:
            raise self._fail("plant.free", f"{self.n} coordinates with {self.m} constraint rows "
                             f"leave {self.n - self.m} free, but {len(self.free)} are named")
        if np.linalg.matrix_rank(self.B) < self.n:
            raise self._fail("plant.actuators", "the actuators do not span every coordinate "
                             "(Theorem 3.1 needs B invertible)")
        self.B_inv = np.linalg.inv(self.B)
        a, w = h.perturbation
        if surface_perturbation is None and a != 0.0:
            def surface_perturbation(t: float) -> float:
                return a * np.sin(w * t)
        self.surface_perturbation = surface_perturbation
        if surface_perturbation is not None and self.m != 1:
            raise self._fail("constraint.perturbation", "only one-row constraints can be perturbed")
        self._value_adr = [self._value_source(e) for e in self.eq_ids]
        self._target0 = None
        self._rows = np.zeros(0, dtype=int)
        self._cache: dict[str, np.ndarray] = {}
        self.nominal_J = self.nominal_L = None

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

    def _value(self, k: int) -> float:
        kind, obj, _ = self._value_adr[k]
        return float(self.data.ten_length[obj] if kind == "tendon" else self.data.qpos[obj])

    def target(self, t: float, k: int = 0) -> float:
        """Target value of one-row equality ``k`` at time ``t`` (moved by ``dphi(t)``)."""
        base = self._target0[k]
        dphi = 0.0 if self.surface_perturbation is None else self.surface_perturbation(t)
        if self.desc.holonomic.units == "length_squared":
            return float(np.sqrt(base**2 + dphi))
        return base + dphi

    def before_step(self, t_next: float) -> None:
        if self.surface_perturbation is not None:
            e = self.eq_ids[0]
            self.model.eq_data[e, 0] = self.target(t_next) - self._value_adr[0][2]

    # --- state ------------------------------------------------------------------------------

    def reset(self, *, q=None, qd=None) -> None:
        m = self.model
        if self._target0 is None:  # the targets: the description's, else the MJCF's
            targets = self.desc.holonomic.targets
            for k, (v, e) in enumerate(zip(self._value_adr, self.eq_ids, strict=True)):
                if targets is not None:
                    m.eq_data[e, 0] = targets[k] - v[2]
            self._target0 = [None if v is None else v[2] + float(m.eq_data[e, 0])
                             for v, e in zip(self._value_adr, self.eq_ids, strict=True)]
        if self.surface_perturbation is not None:
            m.eq_data[self.eq_ids[0], 0] = self.target(0.0) - self._value_adr[0][2]
        super().reset(q=q, qd=qd)
        if self.desc.holonomic.project_initial and q is None:
            self._project()
        self._find_rows()
        self._measured = False
        self._refresh_geometry()
        if self.nominal_J is None:
            self.nominal_J, self.nominal_L = self._J.copy(), self._L.copy()

    def _project(self, iterations: int = 50) -> None:
        """Solve ``phi(q) = 0`` for the dependent coordinates (Newton), free ones fixed.

        Lets a description keep only the free coordinates of its keyframe meaningful; the
        dependent ones are found on the constraint (then at rest: ``qd`` is set to ``L qd1``).
        """
        m, d = self.model, self.data
        dep = np.setdiff1d(np.arange(self.n), self.free)
        for _ in range(iterations):
            mujoco.mj_fwdPosition(m, d)
            self._find_rows()
            r = d.efc_pos[self._rows]
            if np.abs(r).max() < 1e-13:
                break
            J = efc_jacobian(m, d, self._rows)[:, self.vadr]
            try:
                step = np.linalg.solve(J[:, dep], r)
            except np.linalg.LinAlgError:
                raise self._fail("plant.keyframe", "cannot project the initial state onto the "
                                 "constraint: J2 is singular there") from None
            d.qpos[self.qadr[dep]] -= step
        else:
            raise self._fail("plant.keyframe", "cannot project the initial state onto the "
                             f"constraint (|residual| = {np.abs(r).max():.3g} after {iterations} "
                             "Newton steps): is the constraint reachable from these free "
                             "coordinates?")
        J = efc_jacobian(m, d, self._rows)[:, self.vadr]
        d.qvel[self.vadr] = holonomic_L(J, self.free) @ d.qvel[self.vadr][self.free]
        mujoco.mj_forward(m, d)

    def _find_rows(self) -> None:
        d = self.data
        rows = []
        for name, e in zip(self.desc.holonomic.equalities, self.eq_ids, strict=True):
            r = np.flatnonzero((d.efc_type == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY))
                               & (d.efc_id == e))
            if r.size != _EQ_ROWS[int(self.model.eq_type[e])]:
                raise self._fail("constraint.equalities", f"equality {name!r} produced {r.size} "
                                 "constraint rows")
            rows.extend(r.tolist())
        self._rows = np.asarray(rows, dtype=int)
        self._row_eq = self.data.efc_id[self._rows].copy()

    def _scale(self) -> np.ndarray:
        """Per-row factor ``s``: ``J = s efc_J``, ``lambda = efc_force / s``."""
        if self.desc.holonomic.units == "mujoco":
            return np.ones(self.m)
        return np.array([2.0 * self._value(k) for k in range(len(self.eq_ids))])

    def _refresh_geometry(self) -> None:
        """``J`` and ``L`` at the current state (position stage only)."""
        mujoco.mj_fwdPosition(self.model, self.data)
        self._find_rows()
        Jmj = efc_jacobian(self.model, self.data, self._rows)[:, self.vadr]
        self._J = self._scale()[:, None] * Jmj
        try:
            self._L = holonomic_L(self._J, self.free)
        except GeometryError as err:
            raise self._fail("plant.free", f"{err} at t = {self.time:.4f} s") from None

    def _rows_valid(self) -> bool:
        d = self.data
        rows = self._rows
        return (rows.size > 0 and rows[-1] < d.nefc
                and bool(np.all(d.efc_type[rows] == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)))
                and bool(np.all(d.efc_id[rows] == self._row_eq)))

    def step(self, tau: np.ndarray, d: np.ndarray) -> None:
        super().step(self.B_inv @ tau, d)
        dd = self.data
        if not self._rows_valid():  # rows of the state at the start of the last MuJoCo step
            self._find_rows()
        s = self._scale()
        force = dd.efc_force[self._rows].copy()
        t = self.time - self.control_dt
        self._cache = {"lambda_newton": force, "lambda": force / s,
                       "jqd": s * dd.efc_vel[self._rows]}
        if self.surface_perturbation is not None or self.desc.holonomic.units == "length_squared":
            vals = np.array([self._value(k) for k in range(len(self.eq_ids))])
            targets = np.array([self.target(t, k) for k in range(len(self.eq_ids))])
            self._cache["violation"] = vals - targets
            self._cache["phi"] = (vals**2 - targets**2 if self.desc.holonomic.units ==
                                  "length_squared" else vals - targets)
        else:
            self._cache["violation"] = dd.efc_pos[self._rows].copy()
            self._cache["phi"] = self._cache["violation"]
        self._measured = True
        if self.desc.holonomic.geometry == "measured":
            self._refresh_geometry()

    @property
    def multiplier(self) -> np.ndarray:
        """lambda over the last period (description's units); NaN before the first step."""
        return self._cache["lambda"] if self._measured else np.full(self.m, np.nan)

    def readings(self, t: float) -> dict[str, np.ndarray]:
        """Force in MuJoCo units, violation (m or rad), phi and J qd (description's units)."""
        return {k: v for k, v in self._cache.items() if k != "lambda"}

    def jacobian(self) -> np.ndarray:
        """``J(q)`` (m x n) in the description's units at the current state."""
        return self._J

    def L(self) -> np.ndarray:
        """``L(q1)`` (n x kappa) of (8) at the current state."""
        return self._L

    def geometry(self) -> dict[str, np.ndarray]:
        if self.desc.holonomic.geometry == "measured":
            return {"J": self._J, "L": self._L}
        return {}

    def check_initial_state(self) -> None:
        """Raise :class:`PlantError` unless the initial state is on the manifold (5)."""
        self.reset()
        res = np.abs(self.data.efc_pos[self._rows]).max()
        vel = np.abs(self.data.efc_vel[self._rows]).max()
        if res > MANIFOLD_TOL:
            raise self._fail("plant.keyframe", f"the initial state is off the constraint: "
                             f"|residual| = {res:.3g} > {MANIFOLD_TOL:g} (fix the keyframe, or set "
                             "constraint.project_initial = true to solve the dependent "
                             "coordinates)")
        if self.surface_perturbation is None and vel > MANIFOLD_TOL:
            raise self._fail("plant.keyframe", f"the initial velocity violates the constraint: "
                             f"|J qd| = {vel:.3g} > {MANIFOLD_TOL:g}")


class NonholonomicPlant(_DescribedPlant):
    """A plant whose named contacts roll without slipping (Sec. II-B, Case 2).

    ``multiplier`` is ``[f_x, f_y]`` per contact pair (N, world frame, on the first geom).
    """

    def __init__(self, desc: PlantDescription, model: mujoco.MjModel | None = None):
        super().__init__(desc, model)
        m = self.model
        self.pairs = []
        for a, b in desc.nonholonomic.contacts:
            ga = _id(desc, m, mujoco.mjtObj.mjOBJ_GEOM, a, "contacts.pairs", "geom")
            gb = _id(desc, m, mujoco.mjtObj.mjOBJ_GEOM, b, "contacts.pairs", "geom")
            self.pairs.append((ga, gb))
        self.m = 2 * len(self.pairs)
        actuated = np.flatnonzero(np.abs(self.B).sum(axis=1) > 0)
        if not set(actuated) <= set(self.free.tolist()):
            names = [desc.joints[i] for i in actuated if i not in self.free]
            raise self._fail("plant.actuators", f"actuators act on {names}, which are not free "
                             "coordinates (Corollary 4.1 needs R^T B constant and invertible)")
        self.RtB = self.B[self.free]
        if np.linalg.matrix_rank(self.RtB) < len(self.free):
            raise self._fail("plant.actuators", "R^T B is singular: the actuators do not drive "
                             "every free coordinate independently (AN2)")
        self.RtB_inv = np.linalg.inv(self.RtB)
        self._wrench = np.zeros(6)
        self._jacp = np.zeros((3, m.nv))
        self._cache: dict[str, np.ndarray] = {}

    def _contacts(self) -> list[int | None]:
        d = self.data
        found: list[int | None] = [None] * len(self.pairs)
        for i in range(d.ncon):
            g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
            for k, (a, b) in enumerate(self.pairs):
                if {g1, g2} == {a, b} and found[k] is None:
                    found[k] = i
        return found

    def _forces(self, contacts: list[int | None]):
        d = self.data
        lam = np.zeros(self.m)
        normal = np.zeros(len(self.pairs))
        mu = np.full(len(self.pairs), np.nan)
        for k, i in enumerate(contacts):
            if i is None:
                continue
            mujoco.mj_contactForce(self.model, d, i, self._wrench)
            f = d.contact.frame[i].reshape(3, 3).T @ self._wrench[:3]  # force of geom1 on geom2
            if int(d.contact.geom1[i]) == self.pairs[k][0]:
                f = -f
            lam[2 * k:2 * k + 2] = f[:2]
            normal[k] = self._wrench[0]
            mu[k] = d.contact.friction[i][0]
        return lam, normal, mu

    def _wheel_point(self, k: int, i: int) -> np.ndarray:
        """The contact point on the wheel's surface (``contact.pos`` is the midpoint of the
        penetration; the frame normal points from geom1 to geom2)."""
        d = self.data
        half = 0.5 * float(d.contact.dist[i]) * d.contact.frame[i][:3]
        return d.contact.pos[i] + (half if int(d.contact.geom2[i]) == self.pairs[k][0] else -half)

    def rolling_jacobian(self) -> np.ndarray:
        """Tangential contact-point velocity Jacobian (2 rows per pair) on ``q``, current state."""
        m, d = self.model, self.data
        rows = []
        for k, i in enumerate(self._contacts()):
            if i is None:
                a, b = self.desc.nonholonomic.contacts[k]
                raise self._fail("contacts.pairs", f"geoms {a!r} and {b!r} are not in contact "
                                 f"at t = {self.time:.4f} s")
            body = int(m.geom_bodyid[self.pairs[k][0]])
            mujoco.mj_jac(m, d, self._jacp, None, self._wheel_point(k, i), body)
            frame = d.contact.frame[i].reshape(3, 3)
            rows.append(frame[1:3] @ self._jacp[:, self.vadr])
        return np.vstack(rows)

    def R(self) -> np.ndarray:
        """``R(q)`` (n x kappa) with ``R[free] = I``: ``qd = R zd`` on the rolling manifold."""
        mujoco.mj_fwdPosition(self.model, self.data)
        try:
            return rolling_R(self.rolling_jacobian(), self.free)
        except GeometryError as err:
            raise self._fail("plant.free", str(err)) from None

    def reset(self, *, q=None, qd=None) -> None:
        super().reset(q=q, qd=qd)
        self._measured = False

    def step(self, tau: np.ndarray, d: np.ndarray) -> None:
        qd = self.qd.copy()  # velocity at the start of the step, where the contacts are
        super().step(tau, d)
        contacts = self._contacts()
        lam, normal, mu = self._forces(contacts)
        slip = []
        for k, i in enumerate(contacts):
            slip.append(np.zeros(2) if i is None else self._slip_of(k, i, qd))
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.hypot(lam[0::2], lam[1::2]) / (mu * normal)
        self._cache = {"lambda": lam, "normal_force": normal, "slip": np.concatenate(slip),
                       "friction_ratio": np.where(normal > 0, ratio, np.inf)}
        self._measured = True

    def _slip_of(self, k: int, i: int, qd: np.ndarray) -> np.ndarray:
        # data holds the start-of-step kinematics after mj_step, the state qd belongs to.
        m, d = self.model, self.data
        body = int(m.geom_bodyid[self.pairs[k][0]])
        mujoco.mj_jac(m, d, self._jacp, None, self._wheel_point(k, i), body)
        return (self._jacp[:, self.vadr] @ qd)[:2]

    @property
    def multiplier(self) -> np.ndarray:
        return self._cache["lambda"] if self._measured else np.full(self.m, np.nan)

    def readings(self, t: float) -> dict[str, np.ndarray]:
        return {k: v for k, v in self._cache.items() if k != "lambda"}

    def check_initial_state(self) -> None:
        """Raise :class:`PlantError` unless every pair touches and nothing slips initially."""
        self.reset()
        Jc = self.rolling_jacobian()
        self.R()
        slip = np.abs(Jc @ self.qd).max() if Jc.size else 0.0
        if slip > MANIFOLD_TOL:
            raise self._fail("plant.keyframe", f"the initial velocity slips at a contact: "
                             f"|J qd| = {slip:.3g} > {MANIFOLD_TOL:g}")


def build_plant(desc: PlantDescription, *, check: bool = True, **kwargs):
    """The plant of a description, after the load-time checks (``docs/plants.md``)."""
    cls = HolonomicPlant if desc.kind == "holonomic" else NonholonomicPlant
    plant = cls(desc, **kwargs)
    if check:
        plant.check_initial_state()
    return plant
