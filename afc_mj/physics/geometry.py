"""Constraint geometry from MuJoCo: J, L (holonomic) and R (nonholonomic) as arrays.

Holonomic plants (Sec. II-C1): the constraint Jacobian ``J(q)`` is read from the equality
rows of ``efc_J``; for the partition ``q = [q1; q2]`` into free and dependent coordinates,
``sigma`` of ``q2 = sigma(q1)`` has ``dsigma/dq1 = -J2^{-1} J1`` (implicit function theorem),
so ``L(q1) = [I; -J2^{-1} J1]`` (8) (rows in the plant's coordinate order).

Nonholonomic plants (Sec. II-C2): the rolling constraints ``J(q) qd = 0`` are the tangential
velocities of the contact points (rows of the contact-point Jacobian); for Caplygin systems
with free velocities ``zd`` the null-space basis with ``R[free] = I`` is
``R = [I; -J_dep^+ J_free]``, the unique basis with ``qd = R zd`` (11).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from ..specs.errors import SpecError


class GeometryError(ValueError):
    """The chosen free/dependent partition does not parametrize the constraint manifold."""


def efc_jacobian(model: mujoco.MjModel, data: mujoco.MjData, rows: np.ndarray) -> np.ndarray:
    """Dense rows of the constraint Jacobian ``efc_J``, shape ``(len(rows), nv)``."""
    nv = model.nv
    if not mujoco.mj_isSparse(model):
        return data.efc_J.reshape(-1, nv)[rows]
    out = np.zeros((len(rows), nv))
    for k, r in enumerate(rows):
        adr, nnz = data.efc_J_rowadr[r], data.efc_J_rownnz[r]
        out[k, data.efc_J_colind[adr:adr + nnz]] = data.efc_J[adr:adr + nnz]
    return out


def project_rows(model: mujoco.MjModel, data: mujoco.MjData, rows: Callable[[], np.ndarray],
                 vadr: np.ndarray, qadr: np.ndarray, dep: np.ndarray, *, tol: float,
                 source: str, field: str, iterations: int = 50) -> None:
    """Newton on equality rows for the coordinates ``dep`` (indices in ``q``), every other
    coordinate fixed: after each ``mj_fwdPosition``, ``rows()`` gives the rows of ``efc_*``,
    and ``q_dep -= J_dep^-1 efc_pos`` until ``max |efc_pos| < tol`` (the rows' units).
    ``vadr``/``qadr``: ``q``'s addresses in ``qvel``/``qpos``. Raises :class:`SpecError`
    naming ``source`` and ``field`` when ``J_dep`` is singular or ``iterations`` do not get
    there."""
    r = np.zeros(0)
    for _ in range(iterations):
        mujoco.mj_fwdPosition(model, data)
        found = rows()
        r = data.efc_pos[found]
        if np.abs(r).max() < tol:
            return
        J = efc_jacobian(model, data, found)[:, vadr]
        try:
            step = np.linalg.solve(J[:, dep], r)
        except np.linalg.LinAlgError:
            raise SpecError(f"{source}: {field}: cannot put the initial state on the "
                            "constraint: J2 is singular there") from None
        data.qpos[qadr[dep]] -= step
    raise SpecError(f"{source}: {field}: cannot put the initial state on the constraint "
                    f"(|residual| = {np.abs(r).max():.3g} after {iterations} Newton steps): is "
                    "the constraint reachable from these free coordinates?")


def _split(n: int, free: Sequence[int]) -> np.ndarray:
    free = list(free)
    return np.array([i for i in range(n) if i not in free], dtype=int)


def holonomic_L(J: np.ndarray, free: Sequence[int], *, cond_max: float = 1e6) -> np.ndarray:
    """``L = [I; -J2^{-1} J1]`` of (8) for ``J`` of shape ``(m, n)``; shape ``(n, n - m)``.

    Raises :class:`GeometryError` if ``J2`` (the columns of the dependent coordinates) is
    not square or is singular: its smallest singular value at most ``max |J| / cond_max``.
    """
    m, n = J.shape
    free = np.asarray(free, dtype=int)
    dep = _split(n, free)
    if len(dep) != m:
        raise GeometryError(
            f"{n} coordinates with {m} constraint(s) leave {n - m} free, but {len(free)} "
            "free coordinate(s) were named"
        )
    J2, J1 = J[:, dep], J[:, free]
    # Singular relative to the whole Jacobian (a 1 x 1 J2 has condition number 1 unless 0).
    sigma = np.linalg.svd(J2, compute_uv=False)
    if not np.all(np.isfinite(sigma)) or sigma.min() <= np.abs(J).max() / cond_max:
        raise GeometryError(
            "J2 (constraint Jacobian columns of the dependent coordinates) is singular: "
            "the free coordinates do not determine the others on the constraint "
            f"(smallest singular value {sigma.min():.3g} <= max |J| / {cond_max:g})"
        )
    L = np.zeros((n, len(free)))
    L[free] = np.eye(len(free))
    L[dep] = -np.linalg.solve(J2, J1)
    return L


def rolling_R(Jc: np.ndarray, free: Sequence[int], *, tol: float = 1e-9) -> np.ndarray:
    """Null-space basis ``R`` of the rolling constraints ``Jc qd = 0`` with ``R[free] = I``.

    ``Jc`` has shape ``(k, n)`` (k may exceed the number m of independent constraints, as for
    two wheels on one axle); ``R`` has shape ``(n, len(free))``. Raises
    :class:`GeometryError` if the free velocities do not determine the dependent ones or if
    the constraints also restrict the free velocities.
    """
    n = Jc.shape[1]
    free = np.asarray(free, dtype=int)
    dep = _split(n, free)
    Jd, Jf = Jc[:, dep], Jc[:, free]
    if np.linalg.matrix_rank(Jd, tol=tol * max(1.0, np.abs(Jd).max())) < len(dep):
        raise GeometryError(
            "the rolling constraints do not determine the dependent velocities from the free "
            "ones (rank of J_dep < number of dependent coordinates)"
        )
    Rd, *_ = np.linalg.lstsq(Jd, -Jf, rcond=None)
    R = np.zeros((n, len(free)))
    R[free] = np.eye(len(free))
    R[dep] = Rd
    residual = np.abs(Jc @ R).max() if Jc.size else 0.0
    if residual > 1e-6 * max(1.0, np.abs(Jc).max()):
        raise GeometryError(
            f"the rolling constraints restrict the free velocities too (|J R| = {residual:.2e}): "
            "choose free coordinates whose velocities are unconstrained (Caplygin form)"
        )
    return R
