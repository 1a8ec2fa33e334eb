"""The compiled period kernels of :class:`afc_mj.envs.vector.VectorLearningEnv`: one control
period of every running lane of a batch, the plant's fault checks and readings (the readers of
:mod:`afc_mj.physics.readers`, the checks of :mod:`afc_mj.run.batch_kernels`) and the next
period's disturbance. Cached on disk with the project's keyed cache (:func:`afc_mj.jit.kernel`),
so a process loads them instead of compiling them at its first step."""

from __future__ import annotations

import math

import numpy as np

from ..jit import kernel
from ..physics.readers import contact_reading, tendon_force
from ..run.batch_kernels import LOST_CONTACT, RUNNING, SINGULAR, healthy


@kernel(nogil=True)
def holonomic_period(measure, apply, run, ksteps, fault, state, warn, warn0, warn_ids, qpos0, nq, qvel0,
            nv, nefc, qfrc_c, ten_J, ten_len, tendon, rowadr, nnz, colind, lsq, target, len0,
            eqd0, lam, viol, qfrc0, vadr, dist, dist_idx, measured, J_start, len_start,
            nefc_start, dep, cond_max):
    """One control period of the running lanes (``run[i]``) of a holonomic plant.

    With ``measure``, the step just taken (``ksteps + 1``): the plant's fault checks
    (:func:`healthy`); with ``measured`` geometry, the partition test of ``J(q)`` at the new
    state (the batch stepped to ``mjSTAGE_VEL``: ``ten_J`` is the new state's, the step's own is
    ``J_start``; fault ``SINGULAR`` when ``|J_2| <= max |J| / cond_max``, as
    :func:`afc_mj.physics.geometry.holonomic_L` for one row); then, at the env step's last
    period (not ``apply``: the only readings the observation and ``info`` show) or a singular
    partition, lambda and the violation of the plant's one tendon row. With ``apply``, the next
    period's disturbance into ``qfrc_applied``. A lane that faults stops (``run[i] = False``,
    ``fault[i] = (code, arg)``; NaN readings for the checks of :func:`healthy`). Returns the
    number of lanes that faulted."""
    nfail = 0
    for i in range(run.shape[0]):
        if not run[i]:
            continue
        if measure:
            ksteps[i] += 1
            code, arg = healthy(state[i], qpos0, nq, qvel0, nv, warn[i], warn_ids, warn0[i])
            if code != RUNNING:
                fault[i, 0] = code
                fault[i, 1] = arg
                run[i] = False
                lam[i, 0] = np.nan
                viol[i, 0] = np.nan
                nfail += 1
                continue
            singular = False
            if measured:
                s = 2.0 * ten_len[i, tendon] if lsq else 1.0
                big = 0.0
                j2 = 0.0
                for c in range(vadr.shape[0]):
                    x = 0.0
                    for p in range(rowadr, rowadr + nnz):
                        if colind[p] == vadr[c]:
                            x = s * ten_J[i, p]
                    a = abs(x)
                    if a != a:
                        big = a
                    elif big == big and a > big:
                        big = a
                    if c == dep:
                        j2 = x
                sigma = abs(j2)
                singular = not math.isfinite(sigma) or sigma <= big / cond_max
            if not apply or singular:
                tj = J_start[i] if measured else ten_J[i]
                tl = len_start[i] if measured else ten_len[i]
                if (nefc_start[i] if measured else nefc[i]) != 1:
                    fault[i, 2] += 1  # rows beside the plant's: qfrc_constraint mixes them
                    lam[i, 0] = np.nan
                    viol[i, 0] = np.nan
                else:
                    value = tl[tendon]
                    f = tendon_force(tj, rowadr, nnz, colind, qfrc_c[i], True)
                    lam[i, 0] = f / (2.0 * value if lsq else 1.0)
                    viol[i, 0] = value - target if lsq else (value - len0) - eqd0
            if measured:
                for p in range(J_start.shape[1]):
                    J_start[i, p] = ten_J[i, p]
                for p in range(len_start.shape[1]):
                    len_start[i, p] = ten_len[i, p]
                nefc_start[i] = nefc[i]
            if singular:
                fault[i, 0] = SINGULAR
                run[i] = False
                nfail += 1
                continue
        if apply:
            k = ksteps[i]
            for c in range(vadr.shape[0]):
                state[i, qfrc0 + vadr[c]] = dist[dist_idx[i], k, c]
    return nfail


@kernel(nogil=True)
def rolling_period(measure, apply, run, ksteps, fault, state, warn, warn0, warn_ids, qpos0, nq,
                    qvel0, nv, sensordata, sens_adr, cdof, subcom, root, chain, qd_start, lam,
                    slip, qfrc0, vadr, dist, dist_idx):
    """:func:`holonomic_period` of a rolling plant: the fault checks, then every pair's contact from its
    sensor (:func:`contact_reading`: lambda, and the slip with the start-of-step velocities
    ``qd_start``; a pair that stops touching faults, ``lost_contact`` with the last such pair,
    as the plant); with ``apply``, the start-of-step velocities and the next period's
    disturbance."""
    nfail = 0
    out = np.empty(6)
    npairs = sens_adr.shape[0]
    for i in range(run.shape[0]):
        if not run[i]:
            continue
        if measure:
            ksteps[i] += 1
            code, arg = healthy(state[i], qpos0, nq, qvel0, nv, warn[i], warn_ids, warn0[i])
            if code != RUNNING:
                fault[i, 0] = code
                fault[i, 1] = arg
                run[i] = False
                for j in range(lam.shape[1]):
                    lam[i, j] = np.nan
                    slip[i, j] = np.nan
                nfail += 1
                continue
            lost = -1
            for j in range(npairs):
                if not contact_reading(sensordata[i], sens_adr[j], 1.0, cdof[i], subcom[i],
                                       root[j], chain[j], vadr, qd_start[i], out):
                    lost = j
                lam[i, 2 * j] = out[0]
                lam[i, 2 * j + 1] = out[1]
                slip[i, 2 * j] = out[3]
                slip[i, 2 * j + 1] = out[4]
            if lost >= 0:
                fault[i, 0] = LOST_CONTACT
                fault[i, 1] = lost
                run[i] = False
                nfail += 1
                continue
        if apply:
            k = ksteps[i]
            for c in range(vadr.shape[0]):
                qd_start[i, c] = state[i, qvel0 + vadr[c]]
                state[i, qfrc0 + vadr[c]] = dist[dist_idx[i], k, c]
    return nfail
