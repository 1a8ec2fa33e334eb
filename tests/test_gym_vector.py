"""The vector environment (afc_mj/envs/vector.py) against single -v1 environments.

The oracle is Gymnasium's SyncVectorEnv of the single environments (``gymnasium.make_vec(...,
vectorization_mode="sync")``: LearningEnv in Gymnasium's wrappers, NEXT_STEP autoreset). MuJoCo's
state is bit-identical in the batch, so observations, terminations and truncations are compared
exactly; lambda is read from qfrc_constraint instead of efc_force (the batch binds no efc_*), which
is efc_force or 1 ulp from it (afc_mj/run/batched.py), so lambda is compared to 1 ulp, the
observation's float32 lambda - lambda_d to 1 float32 ulp, and the float64 rewards and force costs
that follow from it to 1e-14 (a 1-ulp lambda of ~10 moves them by ~1e-15; the cost
c = |lambda - lambda_d|^2 by 2 sqrt(c) ulp(lambda)).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import afc_mj.envs  # noqa: F401 (registers the ids)
from afc_mj.envs.vector import VectorLearningEnv, vector_env

ARM = "afc_mj/ArmCircle-v1"
REWARD_TOL = 1e-14  # a 1-ulp lambda (1.8e-15 at lambda ~ 10) moves the force reward by ~1e-15


def _make(n, **kw):
    return gym.make_vec(ARM, num_envs=n, vectorization_mode="vector_entry_point", **kw)


def _sync(n, **kw):
    return gym.make_vec(ARM, num_envs=n, vectorization_mode="sync", **kw)


def _actions(steps, n, seed=0):
    """Random actions (at ``divergence = 0.3`` rad they diverge within ~25 steps); lane 1 holds
    full torque, (1, -1), which the constraint turns into a steady motion (it truncates)."""
    a = np.random.default_rng(seed).uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    a[:, 1] = (1.0, -1.0)
    return a


def _assert_lanes_equal(vec, ref, steps, actions, force_col, *, reset_steps=None):
    for k in range(steps):
        o, r, te, tr, info = vec.step(actions[k])
        o1, r1, te1, tr1, info1 = ref.step(actions[k])
        np.testing.assert_array_equal(te, te1, err_msg=f"terminated, step {k}")
        np.testing.assert_array_equal(tr, tr1, err_msg=f"truncated, step {k}")
        keep = np.ones(o.shape[1], dtype=bool)
        keep[force_col] = False
        np.testing.assert_array_equal(o[:, keep], o1[:, keep], err_msg=f"observation, step {k}")
        f, f1 = o[:, force_col], o1[:, force_col]
        assert np.all(np.abs(f - f1) <= np.spacing(np.abs(f1))), (k, f, f1)
        np.testing.assert_allclose(r, r1, rtol=0, atol=REWARD_TOL, err_msg=f"reward, step {k}")
        lam, lam1 = info["lambda"], info1["lambda"]
        both_nan = np.isnan(lam) & np.isnan(lam1)
        assert np.all(both_nan | (np.abs(lam - lam1) <= np.spacing(np.abs(lam1)))), (k, lam, lam1)
        for key in ("t", "cost_tracking", "reward_tracking", "cost_effort", "reward_effort",
                    "diverged", "action_scale"):
            np.testing.assert_array_equal(info[key], info1[key], err_msg=f"{key}, step {k}")
        # c = |lambda - lambda_d|^2 moves by 2 sqrt(c) ulp(lambda) for a 1-ulp lambda, plus rounding
        c, c1 = info["cost_force"], info1["cost_force"]
        bound = 4 * np.sqrt(c1) * np.spacing(np.abs(np.nan_to_num(lam1[:, 0]))) + 4 * np.spacing(c1)
        assert np.all(np.abs(c - c1) <= bound), (k, c, c1)
        np.testing.assert_allclose(info["reward_force"], info1["reward_force"], rtol=0,
                                   atol=REWARD_TOL)
        stepped = ~(info["t"] == 0)  # a lane reset this step: the single env's reset info
        # repeats the last episode's violation (its plant's readings are not cleared on reset)
        np.testing.assert_allclose(info["constraint_violation"][stepped],
                                   info1["constraint_violation"][stepped], rtol=0, atol=1e-15)
        if reset_steps is not None:
            reset_steps.update(np.flatnonzero(~stepped).tolist())
    return te, tr


def test_make_vec_gives_the_batched_env_with_gymnasium_spaces():
    env = _make(3)
    single = gym.make(ARM)
    u = env.unwrapped
    assert isinstance(u, VectorLearningEnv) and u.engine == "batch" and u.num_envs == 3
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert u.single_observation_space == single.observation_space
    assert u.single_action_space == single.action_space
    assert env.observation_space.shape == (3, single.observation_space.shape[0])
    assert env.action_space.shape == (3, 2)
    for space in (env.observation_space, env.action_space, u.single_observation_space,
                  u.single_action_space):
        assert space.dtype == np.float32
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info["_t"].all() and info["t"].shape == (3,)
    o, r, te, tr, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(o) and r.dtype == np.float64
    assert te.dtype == tr.dtype == np.bool_
    for key in ("reward_tracking", "reward_force", "reward_effort", "constraint_violation",
                "diverged", "fault", "lambda"):
        assert info[key].shape[0] == 3 and info[f"_{key}"].all()
    assert u.nthread == 2
    assert u.dropped_geoms == 75  # the arm's drawn circle, backdrop and link capsules
    env.close()


@pytest.mark.parametrize("kwargs", [{"duration": 0.4}, {"duration": 1.0, "max_episode_steps": 23}],
                         ids=["env-truncation", "time-limit"])
def test_lanes_equal_single_envs_through_autoreset(kwargs):
    """Three lanes against SyncVectorEnv: truncation (the env's duration or the TimeLimit),
    divergence terminations (random actions, divergence = 0.3 rad), the autoresets after both."""
    n, steps = 3, 110
    vec, ref = _make(n, divergence=0.3, **kwargs), _sync(n, divergence=0.3, **kwargs)
    o, _ = vec.reset(seed=7)
    o1, _ = ref.reset(seed=7)
    np.testing.assert_array_equal(o, o1)
    force_col = vec.unwrapped.layout["force_err"].start
    ends = {"te": 0, "tr": 0}
    resets: set[int] = set()
    actions = _actions(steps, n)
    for k in range(steps):
        te, tr = _assert_lanes_equal(vec, ref, 1, actions[k:k + 1], force_col, reset_steps=resets)
        ends["te"] += int(te.sum())
        ends["tr"] += int(tr.sum())
    assert ends["te"] >= 3 and ends["tr"] >= 2, ends  # several episodes of each ending
    assert resets == {0, 1, 2}


class _Singles:
    """N single environments (gymnasium.make) with NEXT_STEP autoreset, one info per lane
    (SyncVectorEnv cannot merge a fault's dict with the other lanes' None)."""

    def __init__(self, n, env_id=ARM, **kw):
        self.envs = [gym.make(env_id, **kw) for _ in range(n)]
        self.auto = [False] * n

    def reset(self, seed):
        return np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(self.envs)])

    def step(self, actions):
        out = []
        for i, e in enumerate(self.envs):
            if self.auto[i]:
                o, info = e.reset()
                out.append((o, 0.0, False, False, info))
            else:
                out.append(e.step(actions[i]))
            self.auto[i] = out[-1][2] or out[-1][3]
        o, r, te, tr, infos = zip(*out, strict=True)
        return np.stack(o), np.array(r), np.array(te), np.array(tr), infos


def test_a_fault_terminates_as_the_single_env():
    """An infinite velocity in lane 2 (MuJoCo's BADQVEL warning, which resets the state):
    terminated with the single env's info["fault"], observation and reward; then lane 2
    autoresets and every lane goes on as the single envs."""
    vec, ref = _make(3, duration=0.5), _Singles(3, duration=0.5)
    np.testing.assert_array_equal(vec.reset(seed=1)[0], ref.reset(seed=1))
    a = _actions(20, 3, seed=2)
    batch, row = vec.unwrapped.batch_of(2)
    batch.bind("qvel")[row, 0] = np.inf
    ref.envs[2].unwrapped.plant.data.qvel[0] = np.inf
    for k in range(12):
        o, r, te, tr, info = vec.step(a[k])
        o1, r1, te1, tr1, infos = ref.step(a[k])
        np.testing.assert_array_equal(te, te1)
        np.testing.assert_array_equal(tr, tr1)
        np.testing.assert_array_equal(o, o1)
        np.testing.assert_allclose(r, r1, rtol=0, atol=REWARD_TOL)
        for i in range(3):
            assert info["fault"][i] == infos[i]["fault"], (k, i)
        if k == 0:
            np.testing.assert_array_equal(te, [False, False, True])
            fault = info["fault"][2]
            assert fault["cause"] == "mujoco_warning" and "BADQVEL" in fault["detail"]
            assert fault["t"] == 0.0 and np.isnan(info["constraint_violation"][2])
            assert np.isnan(info["lambda"][2]).all()
    assert not te.any()


def test_results_do_not_depend_on_threads_or_lane_count():
    a = _actions(40, 4, seed=3)
    runs = []
    for nthread in (1, 2):
        env = _make(4, nthread=nthread, duration=0.3)
        out = [env.reset(seed=11)[0]]
        for k in range(40):
            out.append(env.step(a[k])[0])
        runs.append(np.stack(out))
    np.testing.assert_array_equal(runs[0], runs[1])
    one = _make(1, duration=0.3)
    out = [one.reset(seed=13)[0]]
    for k in range(40):
        out.append(one.step(a[k, 2:3])[0])
    np.testing.assert_array_equal(np.stack(out)[:, 0], runs[0][:, 2])  # lane 2 had seed 11 + 2


def test_seeding_and_options():
    env, twin = _make(3), _make(3)
    o, _ = env.reset(seed=5)
    np.testing.assert_array_equal(o, twin.reset(seed=5)[0])
    assert not np.array_equal(o, env.reset(seed=6)[0])
    np.testing.assert_array_equal(env.reset(seed=[5, 6, 7])[0], o)
    a = _actions(5, 3)
    env.reset(seed=5)
    for k in range(5):
        np.testing.assert_array_equal(env.step(a[k])[0], twin.step(a[k])[0])
    still, _ = env.reset(seed=0, options={"reset_noise_scale": 0.0})
    assert np.all(still == still[0])  # every lane at the task's own start
    single = gym.make(ARM)
    np.testing.assert_array_equal(still[0], single.reset(options={"reset_noise_scale": 0.0})[0])
    part, info = env.reset(seed=5, options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(part[[0, 2]], still[[0, 2]])
    np.testing.assert_array_equal(part[1], o[1])
    np.testing.assert_array_equal(info["_t"], [False, True, False])
    doubled = _make(1).reset(seed=5, options={"disturbance_scale": 2.0})
    assert doubled[0].shape == (1, o.shape[1])
    with pytest.raises(ValueError, match="model_error"):
        env.reset(options={"model_error": 0.3})


def test_disturbance_scale_matches_the_single_env():
    vec, ref = _make(2, duration=0.2), _sync(2, duration=0.2)
    opts = {"disturbance_scale": 3.0}
    np.testing.assert_array_equal(vec.reset(seed=2, options=opts)[0],
                                  ref.reset(seed=2, options=opts)[0])
    # past the truncation at 20 steps: the autoresets take the nominal disturbance again
    _assert_lanes_equal(vec, ref, 30, _actions(30, 2, seed=4),
                        vec.unwrapped.layout["force_err"].start)


def test_an_env_the_batch_cannot_step_falls_back_to_sync():
    with pytest.warns(UserWarning, match=r"arm_circle: not batched \(render_mode is set"):
        env = _make(2, duration=0.05, render_mode="rgb_array")
    assert isinstance(env, SyncVectorEnv) and env.engine == "sync"
    assert "render_mode" in env.engine_reason
    env.reset(seed=0)
    for _ in range(6):  # 5 steps, truncation, then the autoreset
        o, r, te, tr, _ = env.step(env.action_space.sample())
    assert o.shape == (2, env.single_observation_space.shape[0]) and not tr.any()


def test_the_three_link_arm_faults_at_its_singular_partition_as_the_single_env():
    """Measured geometry: the partition test of J(q) after every control period (the batch
    stepped to mjSTAGE_VEL), its singular_partition faults mid-step with the single env's
    time and message, lambda of the step's own J (1 ulp, as the arm's)."""
    env_id = "afc_mj/ThreeLinkArm-v1"
    vec = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", duration=0.5)
    ref = _Singles(3, env_id, duration=0.5)
    assert vec.unwrapped.engine == "batch" and vec.unwrapped.measured
    np.testing.assert_array_equal(vec.reset(seed=3)[0], ref.reset(3))
    a = np.random.default_rng(0).uniform(-1, 1, (70, 3, 3)).astype(np.float32)
    faults = 0
    for k in range(70):
        o, r, te, tr, info = vec.step(a[k])
        o1, r1, te1, tr1, infos = ref.step(a[k])
        for x, y in ((o, o1), (te, te1), (tr, tr1)):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
        np.testing.assert_allclose(r, r1, rtol=0, atol=REWARD_TOL)
        lam1 = np.stack([x["lambda"] for x in infos])
        ok = np.isnan(lam1) | (np.abs(info["lambda"] - lam1) <= np.spacing(np.abs(lam1)))
        assert ok.all(), (k, info["lambda"], lam1)
        for i in range(3):
            assert info["fault"][i] == infos[i]["fault"], (k, i)
        faults += sum(f is not None and f["cause"] == "singular_partition" for f in info["fault"])
    assert faults >= 3


def test_bad_input_is_one_line_and_changes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for n in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="num_envs: expected a positive integer") as err:
            vector_env(n)
        assert "\n" not in str(err.value)
    env, twin = _make(2), _make(2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, 2), np.float32))
    env.reset(seed=3)
    twin.reset(seed=3)
    bad = [np.zeros((2,), np.float32), np.zeros((3, 2), np.float32), np.zeros((2, 2, 1)),
           np.array([[0, np.nan], [0, 0]], np.float32), np.array([[0, 0], [np.inf, 0]]),
           np.zeros((2, 2), complex), np.array([["a", "b"], ["c", "d"]]), 0.5]
    for a in bad:
        with pytest.raises(ValueError, match="actions: expected") as err:
            env.step(a)
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(options={"noise": 1})
    a = _actions(3, 2)
    for k in range(3):  # the refused calls left no trace
        o, r, *_ = env.step(a[k])
        o1, r1, *_ = twin.step(a[k])
        np.testing.assert_array_equal(o, o1)
        np.testing.assert_array_equal(r, r1)
    assert list(tmp_path.iterdir()) == []
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(a[0])


def test_the_lean_model_keeps_every_geom_that_weighs(tmp_path):
    """lean_model drops non-colliding geoms only when the dynamics' fields stay the same: a
    link whose mass comes from its (non-colliding) capsule keeps the plant's model."""
    import dataclasses
    from pathlib import Path

    from afc_mj.envs.vector import lean_model
    from afc_mj.physics.build import build_plant
    from afc_mj.run.commands import plant_specs

    spec = plant_specs("arm_circle")[0]
    plant = build_plant(spec)
    lean, dropped = lean_model(plant)
    assert dropped == 75 and lean.ngeom == 0
    np.testing.assert_array_equal(lean.body_mass, plant.model.body_mass)
    text = Path(spec.mjcf).read_text()
    inertial = '<inertial pos="1 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/>'
    assert text.count(inertial) == 1
    heavy = tmp_path / "arm_circle.xml"
    # link 1's mass from its geoms: a capsule that may collide, and a drawn sphere that weighs
    capsule = 'size="0.03" mass="0" contype="0" conaffinity="0"/>'
    heavy.write_text(text.replace(inertial, "").replace(capsule, (
        'size="0.03" mass="1" contype="1" conaffinity="1"/><geom type="sphere" size="0.1" '
        'pos="1 0 0" mass="2" contype="0" conaffinity="0"/>'), 1))
    plant = build_plant(dataclasses.replace(spec, mjcf=heavy))
    lean, dropped = lean_model(plant)
    assert dropped == 0 and lean.ngeom == plant.model.ngeom


@pytest.mark.parametrize("env_id", ["afc_mj/Wheel-v1", "afc_mj/DiffDrive-v1"])
def test_rolling_plants_are_batched_and_equal_single_envs(env_id):
    """The rolling plants read their contacts from sensors on the batch's model copy: the same
    observations, rewards, endings and lambda bit for bit; the slip (constraint_violation) to
    1e-18 m/s (the plant sums the diff-drive robot's 5 coordinates through numpy's BLAS, in
    another order)."""
    vec = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", duration=0.3)
    ref = gym.make_vec(env_id, num_envs=3, vectorization_mode="sync", duration=0.3)
    assert vec.unwrapped.engine == "batch"
    np.testing.assert_array_equal(vec.reset(seed=3)[0], ref.reset(seed=3)[0])
    a = np.random.default_rng(0).uniform(-1, 1, (45, 3, 2)).astype(np.float32)
    ends = 0
    for k in range(45):
        o, r, te, tr, info = vec.step(a[k])
        o1, r1, te1, tr1, info1 = ref.step(a[k])
        for x, y in ((o, o1), (r, r1), (te, te1), (tr, tr1)):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
        stepped = info["t"] != 0
        np.testing.assert_array_equal(info["lambda"][stepped], info1["lambda"][stepped])
        np.testing.assert_allclose(info["constraint_violation"][stepped],
                                   info1["constraint_violation"][stepped], rtol=0, atol=1e-18)
        ends += int(te.sum() + tr.sum())
    assert ends >= 3  # truncations at 30 steps, and the autoresets after them


def test_a_lost_contact_terminates_as_the_single_env():
    """The wheel thrown upwards (z velocity 50 m/s in lane 1) loses its contact: lost_contact,
    with the single env's time and detail, lambda and slip of the lost pair 0."""
    vec = gym.make_vec("afc_mj/Wheel-v1", num_envs=2, vectorization_mode="vector_entry_point")
    ref = [gym.make("afc_mj/Wheel-v1") for _ in range(2)]
    vec.reset(seed=4)
    for i, e in enumerate(ref):
        e.reset(seed=4 + i)
    dof = int(ref[1].unwrapped.plant.model.joint("z").dofadr[0])
    batch, row = vec.unwrapped.batch_of(1)
    batch.bind("qvel")[row, dof] = 50.0
    ref[1].unwrapped.plant.data.qvel[dof] = 50.0
    a = np.zeros((2, 2), np.float32)
    o, r, te, tr, info = vec.step(a)
    outs = [e.step(a[i]) for i, e in enumerate(ref)]
    np.testing.assert_array_equal(te, [False, True])
    np.testing.assert_array_equal(o, np.stack([x[0] for x in outs]))
    np.testing.assert_array_equal(r, [x[1] for x in outs])
    assert info["fault"][0] is None and info["fault"][1] == outs[1][4]["fault"]
    assert info["fault"][1]["cause"] == "lost_contact"
    np.testing.assert_array_equal(info["lambda"][1], outs[1][4]["lambda"])
    assert info["constraint_violation"][1] == outs[1][4]["constraint_violation"]


def test_the_sync_fallback_merges_a_fault_after_a_healthy_lane():
    """The fallback's info["fault"] is an object array of None or each lane's fault dict, as
    the batched env's: Gymnasium's own SyncVectorEnv raises AttributeError when a lane faults
    after a lane that did not (a dict after None)."""
    with pytest.warns(UserWarning, match="not batched"):
        env = _make(3, duration=0.5, render_mode="rgb_array")
    env.reset(seed=1)
    env.envs[1].unwrapped.plant.data.qvel[0] = np.inf
    o, r, te, tr, info = env.step(np.zeros((3, env.single_action_space.shape[0]), np.float32))
    np.testing.assert_array_equal(te, [False, True, False])
    assert info["fault"].dtype == object and info["_fault"].all()
    assert info["fault"][0] is None and info["fault"][2] is None
    assert info["fault"][1]["cause"] == "mujoco_warning" and "BADQVEL" in info["fault"][1]["detail"]
    assert info["constraint_violation"].shape == (3,)  # the other keys merge as Gymnasium's
