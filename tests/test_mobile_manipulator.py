"""The mobile manipulator (models/mobile_manipulator): a rolling base and a holonomic arm at once.

Physics against independent computation (the arm's two-link formulas, finite differences, the
diff-drive's analytic R, statics), the plant's readings against MuJoCo's own rows, the combined
law against Theorem 3.1's force claim, the timestep convergence the README states, and the
engines: the compiled engine and the batched one hand the plant to the reference loop and say
why. README.md next to the model derives what is checked here.
"""

from __future__ import annotations

import copy
import dataclasses
import shutil

import mujoco
import numpy as np
import pytest

from afc_mj import cli
from afc_mj.control.build import available_laws, build_controller
from afc_mj.physics.build import build_plant
from afc_mj.physics.mjcf import bundled_plants
from afc_mj.report.metrics import run_metrics
from afc_mj.run.batched import simulate_batch
from afc_mj.run.commands import plant_specs
from afc_mj.run.runs import RunSpec, simulate
from afc_mj.specs.errors import SpecError
from afc_mj.specs.toml import load_file
from afc_mj.tasks import Task

G = 9.81
L1 = L2 = 0.3  # m, the links (mobile_manipulator.xml)
M1, M2 = 0.4, 0.3  # kg
I1, I2 = 0.003, 0.00225  # kg m^2 about the pitch axis, at the link's centre
R_WHEEL, B_HALF = 0.1, 0.2  # m


@pytest.fixture(scope="module")
def specs():
    return plant_specs("mobile_manipulator")


@pytest.fixture()
def plant(specs):
    p = build_plant(specs[0])
    p.reset(Task(specs[1]))
    return p


def _set(plant, *, psi=0.0, q_s=0.0, x=0.0, y=0.0):
    """A state on both constraints: the base at (x, y, psi), q_e solved onto the floor."""
    d = plant.data
    for name, v in (("x", x), ("y", y), ("psi", psi), ("q_s", q_s)):
        d.qpos[plant.model.joint(name).qposadr[0]] = v
    plant.project("test", "state")
    mujoco.mj_forward(plant.model, d)


def _q(plant, name):
    return float(plant.data.qpos[plant.model.joint(name).qposadr[0]])


def _gravity_by_hand(q_s, q_e):
    """dV/dq_s, dV/dq_e of the arm's two point-mass-and-inertia links (positive q turns down)."""
    c1, c12 = np.cos(q_s), np.cos(q_s + q_e)
    return (-G * (M1 * L1 / 2 * c1 + M2 * (L1 * c1 + L2 / 2 * c12)), -G * M2 * L2 / 2 * c12)


def test_bundled_and_every_law_but_the_regressor_ones(specs):
    assert "mobile_manipulator" in bundled_plants()
    plant, task, ctrls = specs
    assert plant.kind == "mobile" and plant.holonomic.surface.shape == "plane"
    assert available_laws(plant) == ["fuzzy", "pd", "sliding_mode", "rbf"]
    built = build_plant(plant)
    built.reset(Task(task))
    for law in ("regressor", "computed_torque"):
        with pytest.raises(SpecError) as err:
            build_controller(built, task, dataclasses.replace(ctrls[0], law=law))
        msg = str(err.value)
        assert "\n" not in msg and "plant.regressor" in msg and "'mobile_manipulator'" in msg


def test_zeta_and_free_coordinates(plant):
    """zeta = the actuated coordinates; zeta1 the spec's free ones; q_e the dependent one."""
    joints = list(plant.spec.joints)
    assert [joints[i] for i in plant.zeta] == ["theta_l", "theta_r", "q_s", "q_e"]
    assert [joints[i] for i in plant.free1] == ["theta_l", "theta_r", "q_s"]
    assert [joints[i] for i in plant.dependent] == ["q_e"]
    assert plant.info.n_lambda == 1 and plant.info.kappa == 3 and plant.info.kind == "mobile"
    assert np.array_equal(plant.info.B[plant.zeta], np.eye(4))  # R^T B = I


def test_arm_inertia_and_gravity_against_the_two_link_formulas(plant):
    """The arm block of mj_fullM and qfrc_bias at rest against the classic two-link model in
    the chassis's vertical plane; gravity does nothing on the base and the wheels (level)."""
    for q_s in (0.0, 0.2, 0.4):
        _set(plant, psi=0.7, q_s=q_s)
        q_e = _q(plant, "q_e")
        M = np.zeros((plant.model.nv, plant.model.nv))
        mujoco.mj_fullM(plant.model, plant.data, M)
        Mq = M[np.ix_(plant.vadr, plant.vadr)]
        m22 = I2 + M2 * (L2 / 2) ** 2
        m12 = m22 + M2 * L1 * L2 / 2 * np.cos(q_e)
        m11 = I1 + M1 * (L1 / 2) ** 2 + I2 + M2 * (L1**2 + (L2 / 2) ** 2 + L1 * L2 * np.cos(q_e))
        np.testing.assert_allclose(Mq[5:, 5:], [[m11, m12], [m12, m22]], rtol=1e-12, atol=1e-15)
        assert Mq[0, 0] == pytest.approx(4 + 2 * 0.5 + M1 + M2 + 3e-9, rel=1e-12)  # m_tot
        plant.data.qvel[:] = 0
        mujoco.mj_forward(plant.model, plant.data)
        bias = plant.data.qfrc_bias[plant.vadr]
        np.testing.assert_allclose(bias[5:], _gravity_by_hand(q_s, q_e), rtol=1e-12)
        np.testing.assert_allclose(bias[:5], 0.0, atol=1e-12)


def test_J_h_is_the_tip_height_gradient(plant):
    """J_h (the plane row on q) against central differences of the row's tendon length (a
    1e4 m length: 2e-12 m of precision over a 2e-4 step, and h^2 of truncation), of the tip's
    height (to the far sphere's tilt, x / 1e4 m) and the hand formula."""
    _set(plant, psi=0.5, q_s=0.3, x=0.2, y=-0.1)
    m, d = plant.model, plant.data
    J = plant.current_geometry()["J"]
    tendon = m.tendon("afc_surface_0").id
    site = m.site("tip").id
    h = 1e-4
    fd_len, fd_z = np.zeros(plant.n), np.zeros(plant.n)
    for i, adr in enumerate(plant.qadr):
        vals = []
        for s in (1, -1):
            d.qpos[adr] += s * h
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_tendon(m, d)
            vals.append((float(d.ten_length[tendon]), float(d.site_xpos[site, 2])))
            d.qpos[adr] -= s * h
        fd_len[i] = (vals[0][0] - vals[1][0]) / (2 * h)
        fd_z[i] = (vals[0][1] - vals[1][1]) / (2 * h)
    np.testing.assert_allclose(J[0], fd_len, atol=1e-7)
    np.testing.assert_allclose(J[0], fd_z, atol=1e-4)  # the plane's far-sphere tilt
    q_s, q_e = _q(plant, "q_s"), _q(plant, "q_e")
    np.testing.assert_allclose(J[0, 5:], [-(L1 * np.cos(q_s) + L2 * np.cos(q_s + q_e)),
                                          -L2 * np.cos(q_s + q_e)], atol=1e-4)


def test_R_is_the_diff_drive_basis_and_the_contacts_do_not_move(plant):
    """R against diff_drive's analytic R (rows x, y, psi) with R[zeta] = I, and the wheels'
    contact-point velocities J_c R = 0, at several headings and arm poses."""
    for psi, q_s in ((0.0, 0.0), (1.1, 0.2), (-2.4, 0.4)):
        _set(plant, psi=psi, q_s=q_s)
        R = plant.R()
        c, s, a = np.cos(psi), np.sin(psi), R_WHEEL / (2 * B_HALF)
        expect = np.zeros((7, 4))
        expect[:3, :2] = [[R_WHEEL / 2 * c] * 2, [R_WHEEL / 2 * s] * 2, [-a, a]]
        expect[3:, :] = np.eye(4)
        np.testing.assert_allclose(R, expect, atol=1e-12)
        assert np.abs(plant.rolling_jacobian() @ R).max() < 1e-12


def test_L_lies_in_both_null_spaces(plant, specs):
    """J_zeta L_zeta = 0 (J_zeta = J_h R); J_h L = 0 and J_c L = 0 for L = R L_zeta; along
    a PD run's states too."""
    _set(plant, psi=0.3, q_s=0.25, x=0.4)
    g = plant.current_geometry()
    assert np.abs(g["J_zeta"] @ g["L_zeta"]).max() < 1e-15
    assert np.abs(g["J"] @ g["L"]).max() < 1e-15
    assert np.abs(plant.rolling_jacobian() @ g["L"]).max() < 1e-12
    np.testing.assert_array_equal(g["L_zeta"][plant.free_in_zeta], np.eye(3))
    plant.reset(Task(specs[1]))
    ctrl = build_controller(plant, specs[1], dataclasses.replace(specs[2][0], law="pd"),
                            engine="reference")
    ctrl.reset()
    obs = plant.reset(Task(specs[1]))
    for _ in range(300):
        obs = plant.step(ctrl.control(obs), np.zeros(7))
        assert np.abs(obs.J @ obs.L).max() < 1e-15
        assert np.abs(obs.L[plant.zeta] - plant.zeta_geometry()[1]).max() == 0


def _statics_run(plant, task, steps=300):
    """Hold the arm with the statics torques of tau_e = 0 (no wheel torque): returns lambda of
    every step and the torques."""
    q_s, q_e = _q(plant, "q_s"), _q(plant, "q_e")
    g_s, g_e = _gravity_by_hand(q_s, q_e)
    j_s, j_e = -(L1 * np.cos(q_s) + L2 * np.cos(q_s + q_e)), -L2 * np.cos(q_s + q_e)
    lam = g_e / j_e  # G = B tau + J_h^T lambda at rest, elbow row
    tau = np.array([0.0, 0.0, g_s - j_s * lam, 0.0])
    out = np.array([plant.step(tau, np.zeros(7)).lam[0] for _ in range(steps)])
    return out, lam


@pytest.mark.parametrize("q_s", [0.0, 0.3])
def test_lambda_at_rest_is_the_statics_force(plant, specs, q_s):
    """At rest with no elbow torque the floor carries half the forearm's weight, g m2 / 2 =
    1.4715 N at any pose (lambda > 0: the tip presses down); the base stays put but for the
    creep of the plane row's tilt (tip 0.04 m from the plane's centre at q_s = 0.3: 4e-6 rad,
    6e-6 N along x: 5e-8 m in 0.3 s)."""
    task = dataclasses.replace(specs[1], initial=dataclasses.replace(specs[1].initial,
                                                                     q=(0.0, 0.0, q_s)))
    plant.reset(Task(task))
    lam, expected = _statics_run(plant, task)
    assert expected == pytest.approx(G * M2 / 2)
    np.testing.assert_allclose(lam[100:], expected, rtol=2e-4)
    assert abs(_q(plant, "q_s") - q_s) < 1e-6 and abs(_q(plant, "x")) < 1e-7


def test_recorded_lambda_is_efc_force_of_the_plants_own_row(plant, specs):
    """The plant's lambda is efc_force of the equality row afc_surface_0, found here by type and
    id on a copy of MuJoCo's data stepped alongside (bit for bit)."""
    m = plant.model
    eq = m.equality("afc_surface_0").id
    tau = np.array([0.01, -0.02, 1.5, 0.3])
    for _ in range(20):
        twin = copy.copy(plant.data)
        obs = plant.step(tau, np.zeros(7))
        twin.ctrl[plant.actuator_ids] = tau
        twin.qfrc_applied[:] = 0
        mujoco.mj_step(m, twin, plant.substeps)
        rows = np.flatnonzero((twin.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
                              & (twin.efc_id == eq))
        assert rows.size == 1 and twin.efc_force[rows[0]] == obs.lam[0]
        assert plant.readings()["lambda_newton"][0] == obs.lam[0]


@pytest.fixture(scope="module")
def pd_run(specs):
    plant, task, ctrls = specs
    return simulate(RunSpec(plant, task, dataclasses.replace(ctrls[0], law="pd"), "mm", "pd"),
                    duration=6.0)


def test_pd_run_rolls_within_friction_and_holds_the_tip(pd_run):
    """The wheels roll (slip below 1e-4 m/s, |lambda| / (mu N) below 0.1, both wheels loaded),
    the tip stays on the floor and the run raises no health flag."""
    rec = pd_run
    assert rec.metadata["status"] == "complete" and rec.metadata["flags"] == []
    assert np.abs(rec["slip"]).max() < 1e-4
    assert np.nanmax(rec["friction_ratio"]) < 0.1
    assert rec["normal_force"].min() > 10.0
    assert np.abs(rec["violation"]).max() < 1e-8
    assert np.abs(rec["q"][:, 5] - rec["q_ref"][:, 2]).max() < 0.06  # PD's sag under gravity
    assert np.hypot(rec["q"][:, 0], rec["q"][:, 1]).max() < 0.7  # the plane's exact region


def test_force_error_is_inversely_proportional_to_one_plus_k_lambda(specs):
    """Theorem 3.1, item 3, on the combined law: (1 + k_lambda)(lambda - lambda_d) is the same
    for k_lambda = 0, 10, 40 (PD, the last second of 3 s)."""
    plant, task, ctrls = specs
    scaled = []
    for k in (0.0, 10.0, 40.0):
        c = dataclasses.replace(ctrls[0], law="pd", gains=dataclasses.replace(ctrls[0].gains,
                                                                              k_lambda=k))
        rec = simulate(RunSpec(plant, task, c, "mm", "pd"), duration=3.0)
        scaled.append((1 + k) * float(np.mean(rec["lambda"][-1000:, 0] - task.lambda_d[0])))
    assert scaled[0] > 1.0  # the error the force feedback divides (N)
    np.testing.assert_allclose(scaled, scaled[0], rtol=1e-3)


def test_pd_metrics_converge_in_the_timestep(tmp_path, specs, pd_run):
    """Halving the MJCF's 0.1 ms timestep moves none of the PD run's tracking, force, slip and
    friction metrics by more than 1 % (README.md, "Timestep")."""
    src = bundled_plants()["mobile_manipulator"].parent
    xml = (src / "mobile_manipulator.xml").read_text()
    assert 'timestep="0.0001"' in xml
    (tmp_path / "mobile_manipulator.xml").write_text(xml.replace('timestep="0.0001"',
                                                                 'timestep="0.00005"'))
    shutil.copy(src / "mobile_manipulator.toml", tmp_path)
    f = load_file(tmp_path / "mobile_manipulator.toml")
    fine = simulate(RunSpec(f.plant, f.task, dataclasses.replace(f.controller, law="pd"), "mm",
                            "pd"), duration=6.0)
    assert fine.metadata["physics_timestep"] == 5e-5
    a, b = run_metrics(pd_run), run_metrics(fine)
    keys = [k for k in a if k.startswith(("rms_err", "rms_force", "rms_slip", "max_friction"))]
    assert len(keys) == 9
    for k in keys:
        assert a[k] == pytest.approx(b[k], rel=1e-2), k


def test_compiled_engine_runs_on_the_reference_loop_and_says_why(specs):
    """engine="compiled" compiles the law on zeta (numba) but the fused loop has no kernel for
    this plant: the run is the reference loop's, its metadata says so, and it matches the
    reference controller's run to the summation order."""
    plant, task, ctrls = specs
    c = dataclasses.replace(ctrls[0], law="fuzzy")
    fast = simulate(RunSpec(plant, task, c, "mm", "fuzzy"), duration=0.5, engine="compiled")
    ref = simulate(RunSpec(plant, task, c, "mm", "fuzzy"), duration=0.5, engine="reference")
    assert fast.metadata["engine"] == "compiled" and fast.metadata["loop"] == "reference"
    assert "MobileController on MobilePlant" in fast.metadata["loop_reason"]
    np.testing.assert_allclose(fast["tau"], ref["tau"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast["lambda"], ref["lambda"], rtol=1e-9)


def test_batched_engine_hands_the_runs_to_the_single_run_engine(specs):
    plant, task, ctrls = specs
    runs = [RunSpec(plant, task, dataclasses.replace(ctrls[0], law=law), "mm", law)
            for law in ("pd", "fuzzy")]
    recs = simulate_batch(runs, duration=0.2)
    for r, run in zip(recs, runs, strict=True):
        assert r.metadata["loop_reason"].startswith("not batched: a mobile plant's lambda")
        assert r.metadata["loop"] == "reference" and r.metadata["status"] == "complete"
        alone = simulate(run, duration=0.2)
        np.testing.assert_array_equal(r["q"], alone["q"])


def test_cli_runs_every_law_and_refuses_the_regressor_in_one_line(tmp_path, capsys):
    assert cli.main(["run", "--plant", "mobile_manipulator", "--controller", "all", "--duration",
                     "0.05", "--no-plots", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in (tmp_path / "mobile_manipulator").glob("*.npz")) == [
        "fuzzy.npz", "pd.npz", "rbf.npz", "sliding_mode.npz"]
    # no silent slow path: every run's progress line says it took the reference loop, and why
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("[mobile_manipulator ")]
    assert len(lines) == 4 and all("(on the reference loop: the fused loop runs" in x
                                   for x in lines), lines
    assert cli.main(["run", "--plant", "mobile_manipulator", "--controller", "computed_torque",
                     "--duration", "0.05", "--no-plots", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "supplies no regressor" in err


@pytest.mark.parametrize("edit, field, message", [
    (("[plant.contacts]\npairs", "[plant.notcontacts]\npairs"), "plant",
     "unknown field"),
    (("\n[plant.contacts]\npairs = [[\"wheel_l\", \"floor\"], [\"wheel_r\", \"floor\"]]", ""),
     "plant.contacts", "a mobile plant has both [plant.contacts] and [plant.constraint]"),
    (('geometry = "measured"', 'geometry = "nominal"'), "plant.constraint.geometry",
     "a mobile plant measures its geometry"),
    (('free = ["theta_l", "theta_r", "q_s"]', 'free = ["theta_l", "theta_r"]'), "plant.free",
     "4 actuated coordinates with 1 holonomic rows leave 3 free, but 2 are named"),
    (('free = ["theta_l", "theta_r", "q_s"]', 'free = ["x", "theta_r", "q_s"]'), "plant.free",
     "['x'] are not actuated"),
])
def test_spec_mistakes_are_one_line_errors(tmp_path, edit, field, message):
    src = bundled_plants()["mobile_manipulator"]
    text = src.read_text()
    assert edit[0] in text
    (tmp_path / "mobile_manipulator.xml").write_text((src.parent / "mobile_manipulator.xml")
                                                     .read_text())
    path = tmp_path / "mobile_manipulator.toml"
    path.write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(SpecError) as err:
        build_plant(load_file(path).plant)
    msg = str(err.value)
    assert "\n" not in msg and f": {field}" in msg and message in msg


def test_initial_velocity_is_completed_on_both_constraints(plant, specs):
    """Given [task.initial] q and qd of zeta1, the plant solves q_e onto the floor and sets
    qd = R L_zeta zeta1d: the wheels do not slip, the tip does not leave the floor, and the
    base moves as diff_drive's R says."""
    task = dataclasses.replace(specs[1], initial=dataclasses.replace(
        specs[1].initial, q=(0.0, 0.0, 0.2), qd=(1.0, 3.0, 0.5)))
    obs = plant.reset(Task(task))
    np.testing.assert_array_equal(obs.qd[plant.free1], [1.0, 3.0, 0.5])
    assert np.abs(plant.rolling_jacobian() @ obs.qd).max() < 1e-12
    assert np.abs(obs.J @ obs.qd).max() < 1e-12
    assert obs.qd[0] == pytest.approx(R_WHEEL / 2 * 4.0) and obs.qd[2] == pytest.approx(0.5)
    assert abs(plant.data.efc_pos[plant.efc_rows()]).max() < 1e-9


def test_the_law_is_theorem_3_1_on_zeta(plant, specs):
    """The first step of the fuzzy law by hand, from the observation alone: J_zeta = J R,
    L_zeta = L[zeta], xbar2 on zeta1 (16), u = Y theta - k0 E xbar2 - J_zeta^T lambda_d (no
    lambda measured yet, theta = 0), tau = (R^T B)^-1 u = u, and the update (22) one Euler
    step from 0: theta = -dt gamma Y^T L_zeta xbar2 (inside the bounds, nothing projects)."""
    _, task, ctrls = specs
    task = dataclasses.replace(task, initial=dataclasses.replace(task.initial, q=(0.1, -0.2, 0.15),
                                                                 qd=(0.5, 0.0, -0.3)))
    obs = plant.reset(Task(task))
    c = ctrls[0]
    ctrl = build_controller(plant, task, c, engine="reference")
    ctrl.reset()
    tau = ctrl.control(obs)
    z = plant.zeta
    Jz, Lz = obs.J @ obs.R, obs.L[z]
    p, k0, dt, gamma = c.gains.p, c.gains.k0, plant.info.control_dt, c.adaptation.gamma
    x1 = obs.q[plant.free1] - obs.q_ref
    x2 = obs.qd[plant.free1] - obs.qd_ref + p * x1
    E = np.zeros((4, 3))
    E[[0, 1, 2], [0, 1, 2]] = 1.0
    Y = ctrl.inner.approximator.regressor(obs.q[plant.free1], obs.qd[plant.free1],
                                          obs.qdd_ref - p * (obs.qd[plant.free1] - obs.qd_ref),
                                          obs.qd_ref - p * x1)
    assert Y.shape[0] == 4 and np.abs(x2).max() > 0.1
    np.testing.assert_allclose(tau, -k0 * E @ x2 - Jz.T @ np.asarray(task.lambda_d), rtol=1e-12)
    np.testing.assert_allclose(ctrl.inner.theta, -dt * gamma * Y.T @ (Lz @ x2), rtol=1e-12,
                               atol=1e-18)
    assert np.abs(Lz[3] - (-Jz[0, :3] / Jz[0, 3])).max() < 1e-12  # q_e = sigma(zeta1)


def test_fuzzy_learns_the_arm_pd_leaves(specs):
    """Over 6 s the fuzzy law's shoulder error in the last 2 s is a tenth of PD's (PD sags
    under the arm's gravity; the G block learns it)."""
    plant, task, ctrls = specs
    rms = {}
    for law in ("pd", "fuzzy"):
        rec = simulate(RunSpec(plant, task, dataclasses.replace(ctrls[0], law=law), "mm", law),
                       duration=6.0)
        rms[law] = float(np.sqrt(np.mean((rec["q"][-2000:, 5] - rec["q_ref"][-2000:, 2]) ** 2)))
    assert rms["pd"] > 0.04 and rms["fuzzy"] < rms["pd"] / 10
