"""The plants' compiled readings (:mod:`afc_mj.physics.readers`) against their Python
readings, on the very same MuJoCo states, on every bundled holonomic plant with one tendon
equality and every bundled rolling plant.

* Holonomic: ``tendon_force`` of ``qfrc_constraint`` against the plant's ``efc_force``:
  the quotient within 2 ulps (it rounds ``qfrc_j = fl(J_j f)`` back through two more
  operations), the ``exact`` search within 1 ulp and equal in most steps; ``tendon_rate``
  and the recomputed ``efc_pos`` equal to the plant's ``jqd`` and ``violation`` bit for bit.
* Rolling: ``contact_reading`` of the contact sensors against the plant's
  ``mj_contactForce``/``mj_jac`` readings: lambda, normal force and friction ratio bit for
  bit; the slip within ``SLIP_ATOL`` (the plant sums the Jacobian times ``qd`` with numpy's
  BLAS call, the kernel in column order: a few ulps of terms below 1 m/s).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_fast_loop import _specs  # a paper case or 'plant/law' as specs

from afc_mj.control.build import build_controller
from afc_mj.physics.build import build_plant
from afc_mj.physics.readers import contact_reading, tendon_force, tendon_rate
from afc_mj.run import fast
from afc_mj.tasks import Task

SLIP_ATOL = 1e-15  # m/s (module docstring)
STEPS = 400


@pytest.mark.parametrize("name", ["case2", "case2_perturbed", "case4", "three_link_arm/fuzzy"])
def test_tendon_readings_equal_the_plants(name):
    """Nominal geometry, so that the plant leaves ``ten_J`` of the step's start in MjData;
    ``case4`` is in paper units (lambda = efc_force / 2 l)."""
    pspec, tspec, cspec = _specs(name)
    pspec = dataclasses.replace(pspec, constraint=dataclasses.replace(pspec.constraint, geometry="nominal"))
    plant = build_plant(pspec)
    ctrl, task = build_controller(plant, tspec, cspec), Task(tspec)
    m, d = plant.model, plant.data
    assert plant.sole_rows()
    ten = int(m.eq_obj1id[plant.eq_ids[0]])
    adr, nnz = int(m.ten_J_rowadr[ten]), int(m.ten_J_rownnz[ten])
    colind = np.asarray(m.ten_J_colind, dtype=np.int64)
    lsq = plant.spec.holonomic.units == "length_squared"
    obs = plant.reset(task)
    ctrl.reset()
    ulps, exact_ulps, exact = [], [], 0
    for _ in range(STEPS):
        tau = ctrl.control(obs)
        qvel0 = d.qvel.copy()
        obs = plant.step(tau, task.disturbance(obs.t))
        r = plant.readings()
        assert d.nefc == 1
        efc = r["lambda_newton"][0]
        f = tendon_force(d.ten_J, adr, nnz, colind, d.qfrc_constraint, False)
        g = tendon_force(d.ten_J, adr, nnz, colind, d.qfrc_constraint, True)
        ulps.append(abs(f - efc) / np.spacing(abs(efc)))
        exact_ulps.append(abs(g - efc) / np.spacing(abs(efc)))
        exact += g == efc
        s = 2 * d.ten_length[ten] if lsq else 1.0
        assert obs.lam[0] == efc / s
        assert s * tendon_rate(d.ten_J, adr, nnz, colind, qvel0) == r["jqd"][0]
        if not lsq and not task.surface_moves:
            e = plant.eq_ids[0]
            assert (d.ten_length[ten] - m.tendon_length0[ten]) - m.eq_data[e, 0] == r["violation"][0]
    assert max(ulps) <= 2
    assert max(exact_ulps) <= 1 and exact >= STEPS // 2


@pytest.mark.parametrize("name", ["case7_fuzzy", "diff_drive/fuzzy"])
def test_contact_readings_equal_the_plants(name):
    """On a plant built on the sensor model itself (the engines' copy of the MJCF with one
    contact sensor per pair)."""
    pspec, tspec, cspec = _specs(name)
    m2 = fast.sensor_model(build_plant(pspec))
    assert m2 is not None
    plant = build_plant(pspec, model=m2)
    ctrl, task = build_controller(plant, tspec, cspec), Task(tspec)
    d = plant.data
    obs = plant.reset(task)
    ctrl.reset()
    adr, mu, root, chain = fast.pair_constants(plant, m2, d)
    vadr = np.asarray(plant.vadr, dtype=np.int64)
    out = np.zeros(6)
    worst_slip = 0.0
    for _ in range(STEPS):
        qd0 = obs.qd.copy()
        obs = plant.step(ctrl.control(obs), task.disturbance(obs.t))
        r = plant.readings()
        for j in range(len(plant.pairs)):
            assert contact_reading(d.sensordata, adr[j], mu[j], d.cdof, d.subtree_com, root[j], chain[j],
                                   vadr, qd0, out)
            assert out[0] == obs.lam[2 * j] and out[1] == obs.lam[2 * j + 1]
            assert out[2] == r["normal_force"][j]
            worst_slip = max(worst_slip, np.abs(out[3:5] - r["slip"][2 * j:2 * j + 2]).max())
            assert out[5] == r["friction_ratio"][j]
    assert worst_slip <= SLIP_ATOL


@pytest.mark.parametrize("name", ["arm_circle", "wheel", "three_link_arm", "diff_drive",
                                  "arm_ring", "panda_wipe", "mobile_manipulator"])
def test_a_reset_plant_reads_as_a_fresh_one(name):
    """After steps and a reset, a plant's readings and lambda are those of a fresh plant after
    its reset: nothing of the last episode survives (a Gymnasium reset's info reads them)."""
    from afc_mj.run.commands import plant_specs

    spec, task, _ = plant_specs(name)
    fresh, used = build_plant(spec), build_plant(spec)
    fresh.reset(Task(task))
    used.reset(Task(task))
    for _ in range(20):
        used.step(np.full(len(spec.actuators), 0.01), np.zeros(used.n))
    assert used.readings()  # it measured something
    used.reset(Task(task))
    a, b = fresh.readings(), used.readings()
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_array_equal(fresh.multiplier, used.multiplier)
