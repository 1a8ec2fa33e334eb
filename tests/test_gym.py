"""The Gymnasium environment: the checker on every bundled plant, a built-in law through the
environment equal to ``afc-mj run``, the documented observation, reward and episode ends."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from afc_mj.physics.build import build_plant
from afc_mj.run import loop
from afc_mj.tasks import Task

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from afc_mj import paper  # noqa: E402
from afc_mj.control.build import build_controller  # noqa: E402
from afc_mj.envs import ENV_IDS, ConstrainedEnv  # noqa: E402
from afc_mj.run.commands import bundled_plant, plant_specs, simulate_case  # noqa: E402

STEPS = 500  # 0.5 s of the 1 kHz loop


def _quiet(fn, *args, **kwargs):
    # The checker recommends a normalized action box and bounded observations; both are
    # deliberate here (torques in N m, states without natural bounds): module docstring.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


@pytest.mark.parametrize("env_id", list(ENV_IDS), ids=list(ENV_IDS.values()))
def test_check_env_passes_on_every_bundled_plant(env_id):
    env = gymnasium.make(env_id)
    _quiet(check_env, env.unwrapped, skip_render_check=True)
    env.close()


def test_case2_through_the_environment_equals_the_run_loop():
    """The paper's Case 2 law, fed env.unwrapped.last_observation, gives the recording of
    the run loop bit for bit (q and tau over 500 steps), and that of `afc-mj run` (the fused
    loop, whose lambda from qfrc_constraint differs from efc_force by an ulp or two) to
    1e-9 relative. The disturbance period is cut to 0.1 s so that its switches (and their
    timing) happen within the 500 steps."""
    case = paper.case("case2")
    task = replace(case.task, disturbance=replace(case.task.disturbance, period=0.1))
    fused = simulate_case("case2", duration=STEPS * 1e-3, task=task)
    plant = build_plant(bundled_plant(case.plant))
    rec = loop.run(plant, build_controller(plant, task, case.controller), Task(task),
                   duration=STEPS * 1e-3)
    np.testing.assert_allclose(fused["tau"], rec["tau"], rtol=1e-9, atol=1e-9)
    env = ConstrainedEnv(bundled_plant(case.plant), task)
    controller = build_controller(env.plant, task, case.controller)
    vec, _ = env.reset(seed=0)
    controller.reset()
    qs, taus = [], []
    for _ in range(STEPS):
        obs = env.last_observation
        tau = np.asarray(controller.control(obs), dtype=float)
        qs.append(obs.q)
        taus.append(tau)
        vec, reward, terminated, truncated, info = env.step(tau)
        assert not terminated and not truncated
    np.testing.assert_array_equal(np.array(qs), rec["q"])
    np.testing.assert_array_equal(np.array(taus), rec["tau"])
    # the vector observation carries the same state (layout of the module docstring)
    lay = env.layout
    np.testing.assert_array_equal(vec[lay["q"]], env.last_observation.q)
    np.testing.assert_array_equal(vec[lay["lam"]], rec["lambda"][-1])


def test_observation_layout_and_nan_free_start():
    plant, task, _ = plant_specs("wheel")
    env = ConstrainedEnv(plant, task)
    vec, info = env.reset()
    lay = env.layout
    assert [k for k in lay] == ["q", "qd", "lam", "q_ref", "qd_ref", "t"]
    assert vec.shape == env.observation_space.shape == (4 + 4 + 2 + 2 + 2 + 1,)
    assert np.all(np.isfinite(vec))
    np.testing.assert_array_equal(vec[lay["lam"]], [0.0, 0.0])  # NaN at t = 0 becomes 0
    assert np.all(np.isnan(info["lambda"]))  # the plant's own value stays in info
    np.testing.assert_array_equal(vec[lay["q_ref"]], [0.0, 1.0])  # theta_d = sin 0, phi_d = cos 0
    assert vec[lay["t"]][0] == 0.0


def test_reward_is_the_documented_formula():
    plant, task, _ = plant_specs("arm_circle")
    env = ConstrainedEnv(plant, task, force_weight=0.5)
    env.reset()
    vec, reward, *_ = env.step(np.array([20.0, 20.0]))
    obs = env.last_observation
    e = obs.q[0] - obs.q_ref[0]
    f = obs.lam[0] - obs.lambda_d[0]
    assert reward == pytest.approx(-(e * e + 0.5 * f * f), rel=1e-12)
    assert f != 0.0  # the force term is exercised


def test_frame_skip_truncation_and_clipping():
    plant, task, _ = plant_specs("arm_circle")
    env = ConstrainedEnv(plant, task, frame_skip=10, duration=0.05)
    env.reset()
    ends = [env.step(np.zeros(2))[3] for _ in range(5)]
    assert ends == [False] * 4 + [True]  # 5 steps of 10 ms = 0.05 s
    assert env.last_observation.t == pytest.approx(0.05)
    big = ConstrainedEnv(plant, task)
    big.reset()
    small = ConstrainedEnv(plant, task)
    small.reset()
    a = big.step(np.array([1e6, -1e6]))[0]
    b = small.step(np.array([200.0, -200.0]))[0]
    np.testing.assert_array_equal(a, b)  # clipped to the box


def test_a_plant_fault_terminates_with_the_fault_in_info():
    plant, task, _ = plant_specs("wheel")
    env = ConstrainedEnv(plant, task, frame_skip=50)
    env.reset()
    for _ in range(200):  # full torque about the vertical spins the wheel until it faults
        *_, terminated, truncated, info = env.step(np.array([200.0, 200.0]))
        if terminated:
            break
    assert terminated and not truncated
    assert info["fault"]["cause"] in {"lost_contact", "mujoco_warning", "nonfinite_state"}


def test_same_actions_give_bit_identical_rollouts():
    plant, task, _ = plant_specs("diff_drive")
    actions = np.random.default_rng(3).uniform(-0.05, 0.05, size=(100, 2))

    def rollout(seed):
        env = ConstrainedEnv(plant, task)
        out = [env.reset(seed=seed)[0]]
        out += [env.step(a)[0] for a in actions]
        return np.array(out)

    np.testing.assert_array_equal(rollout(1), rollout(2))


def test_rgb_array_render():
    pytest.importorskip("afc_mj.render")
    from afc_mj.render import RenderError, gl_backend

    try:
        gl_backend()
    except RenderError as err:
        pytest.skip(f"no headless OpenGL: {err}")
    for name in ("arm_circle", "wheel"):
        plant, task, _ = plant_specs(name)
        env = ConstrainedEnv(plant, task, render_mode="rgb_array", width=160, height=120,
                             frame_skip=20)
        _quiet(check_env, env)
        env.reset()
        env.step(np.zeros(2))
        frame = env.render()
        assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8 and frame.std() > 5
        env.close()
