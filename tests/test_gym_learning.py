"""The -v1 environments made for learning (afc_mj.envs.learning): the checker, the normalized
action box and its exact scaling, the bounded reward and its documented parts, termination at
divergence and at a plant fault, seeded random starts and the reset options, a built-in law
through the environment equal to the run loop, the registered episode length, and the lambda
arrows of render()."""

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from afc_mj import paper  # noqa: E402
from afc_mj.control.build import build_controller  # noqa: E402
from afc_mj.envs import LEARNING_IDS, LEARNING_STEPS, LearningEnv  # noqa: E402
from afc_mj.envs.learning import ACTION_SCALES, EFFORT_WEIGHT, FORCE_WEIGHT  # noqa: E402
from afc_mj.physics.build import build_plant  # noqa: E402
from afc_mj.run import loop  # noqa: E402
from afc_mj.run.commands import bundled_plant, plant_specs  # noqa: E402
from afc_mj.tasks import Task  # noqa: E402


def _env(name, **kw):
    plant, task, _ = plant_specs(name)
    return LearningEnv(plant, task, **kw)


@pytest.mark.parametrize("env_id", list(LEARNING_IDS), ids=list(LEARNING_IDS.values()))
def test_check_env_passes_and_the_registered_length_is_the_episode(env_id):
    env = gymnasium.make(env_id)
    with warnings.catch_warnings():
        # float32, [-1, 1]: none of the checker's warnings apply but the one on the unbounded
        # parts (velocities; Gymnasium's own MuJoCo environments leave them unbounded too)
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*infinity")
        check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == LEARNING_STEPS == env.unwrapped.max_steps
    assert env.unwrapped.observation_space.dtype == np.float32
    a = env.unwrapped.action_space
    assert a.dtype == np.float32 and np.all(a.low == -1) and np.all(a.high == 1)
    assert env.metadata["render_fps"] == pytest.approx(1 / (env.unwrapped.plant.info.control_dt
                                                            * env.unwrapped.frame_skip))
    env.close()


@pytest.mark.parametrize("name", list(ACTION_SCALES))
def test_action_is_scaled_exactly_and_clipped(name):
    env = _env(name, reset_noise_scale=0.0)
    scale = np.array(ACTION_SCALES[name])
    # powers of two, so that a * scale is exact (the module's promise)
    assert np.all(np.log2(scale) == np.round(np.log2(scale)))
    env.reset(seed=0)
    a = np.linspace(-0.9, 0.7, len(scale)).astype(np.float32) / 3
    _, _, _, _, info = env.step(a)
    np.testing.assert_array_equal(env.plant.data.ctrl[env.plant.actuator_ids],
                                  a.astype(np.float64) * scale)
    np.testing.assert_array_equal(info["action_scale"], scale)
    env.reset(seed=0)
    env.step(np.full(len(scale), 7.0))
    np.testing.assert_array_equal(env.plant.data.ctrl[env.plant.actuator_ids], scale)
    with pytest.raises(ValueError, match=r"expected shape \(%d,\)" % len(scale)):
        env.step(np.zeros(len(scale) + 1))


def test_reward_is_bounded_and_the_documented_formula():
    env = _env("arm_circle", effort_weight=0.1, force_weight=0.5)
    rng = np.random.default_rng(0)
    rewards = []
    for ep in range(3):
        env.reset(seed=ep)
        for _ in range(200):
            a = rng.uniform(-1, 1, 2).astype(np.float32)
            _, r, term, trunc, info = env.step(a)
            obs = env.last_observation
            e = math.remainder(obs.q[0] - obs.q_ref[0], 2 * math.pi)
            f = obs.lam[0] - obs.lambda_d[0]
            s_f = max(1.0, 0.1 * abs(obs.lambda_d[0]))
            want = (math.exp(-(e / 0.5) ** 2) + 0.5 * math.exp(-(f / s_f) ** 2)
                    - 0.1 * float(np.mean(a.astype(np.float64) ** 2)))
            assert r == pytest.approx(want, rel=1e-12, abs=1e-15)
            assert info["cost_tracking"] == pytest.approx(e * e, rel=1e-12)
            assert info["reward_tracking"] + info["reward_force"] + info["reward_effort"] == r
            assert info["constraint_violation"] >= 0
            rewards.append(r)
            if term or trunc:
                break
    rewards = np.array(rewards)
    assert rewards.min() >= -0.1 and rewards.max() <= 1.5
    assert rewards.max() - rewards.min() > 0.1  # the terms are exercised


def test_default_weights_bound_the_reward():
    env = _env("wheel")
    env.reset(seed=1)
    for _ in range(100):
        _, r, term, trunc, _ = env.step(env.action_space.sample())
        assert -EFFORT_WEIGHT <= r <= 1.0  # no lambda_d on the wheel: no force term
        if term or trunc:
            break
    assert FORCE_WEIGHT > 0


def test_divergence_terminates():
    env = _env("arm_circle", reset_noise_scale=0.0, divergence=1.0)
    env.reset(seed=0)
    for _ in range(1000):  # full torque on both joints drives q1 away from its reference
        _, _, term, trunc, info = env.step(np.ones(2, dtype=np.float32))
        if term:
            break
    assert term and not trunc and info["diverged"] and info["fault"] is None
    obs = env.last_observation
    assert abs(obs.q[0] - obs.q_ref[0]) > 1.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_a_plant_fault_terminates():
    env = _env("three_link_arm", reset_noise_scale=0.0)
    env.reset(seed=0)
    for _ in range(1000):  # without torque the arm folds to where its partition is singular
        _, _, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
        if term or trunc:
            break
    assert term and info["fault"]["cause"] == "singular_partition" and not info["diverged"]


def test_seeded_random_starts_and_options():
    env = _env("arm_circle")
    a0, i0 = env.reset(seed=5)
    q0 = env.last_observation.q.copy()
    acts = np.random.default_rng(0).uniform(-1, 1, (50, 2)).astype(np.float32)
    run0 = [env.step(a)[0] for a in acts]
    b0, _ = env.reset(seed=5)
    run1 = [env.step(a)[0] for a in acts]
    np.testing.assert_array_equal(a0, b0)
    np.testing.assert_array_equal(np.array(run0), np.array(run1))
    env.reset(seed=6)
    assert not np.array_equal(env.last_observation.q, q0)
    # the draw: within +-0.1 rad of the task's start (q1 = 0), on the circle (lambda rows hold)
    assert abs(env.last_observation.q[0]) <= 0.1 and env.last_observation.q[0] != 0
    env.reset(seed=6, options={"reset_noise_scale": 0.0})
    assert env.last_observation.q[0] == 0.0 and env.last_observation.qd[0] == 0.0
    _, info = env.reset(seed=7, options={"model_error": 0.3})
    assert set(info["model_scale"]) == {"link1", "link2"}
    assert all(0.7 <= f <= 1.3 for f in info["model_scale"].values())
    nominal = build_plant(bundled_plant("arm_circle"))
    for body, f in info["model_scale"].items():
        assert env.plant.model.body(body).mass[0] == pytest.approx(
            f * nominal.model.body(body).mass[0], rel=1e-12)
    env.reset(seed=7)  # no option: the nominal plant again
    assert env.unwrapped.plant.model.body("link1").mass[0] == nominal.model.body("link1").mass[0]
    env.reset(seed=7, options={"disturbance_scale": 3.0})
    d = env.task_spec.disturbance
    base = plant_specs("arm_circle")[1].disturbance
    assert d.high == tuple(3.0 * x for x in base.high)
    with pytest.raises(ValueError, match="options: unknown key"):
        env.reset(options={"noise": 1})
    with pytest.raises(ValueError, match="options.model_error"):
        env.reset(options={"model_error": 1.5})


def test_observation_has_no_raw_time_and_wraps_angles():
    env = _env("wheel", reset_noise_scale=0.0)
    vec, _ = env.reset(seed=0)
    lay = env.layout
    assert list(lay) == ["err", "derr", "cos", "sin", "qd", "force_err", "phase"]
    assert lay["force_err"].stop == lay["force_err"].start  # the wheel has no lambda_d
    # the wheel's theta and phi are hinges; x, y slides are left out
    assert lay["cos"].stop - lay["cos"].start == 2
    np.testing.assert_allclose(vec[lay["err"]], [0.0, -1.0], atol=1e-7)  # phi_d(0) = 1 rad
    # phases 0 and pi/2 (theta_d = sin t, phi_d = cos t), then the disturbance's 0
    np.testing.assert_allclose(vec[lay["phase"]], [1, 0, 0, 1, 1, 0], atol=1e-7)
    # two full turns off the reference read as the same error
    env.plant.data.qpos[env.plant.qadr[env.plant.free[0]]] += 4 * math.pi
    assert env.features.wrapped_error(env.plant.observe())[0] == pytest.approx(0.0, abs=1e-12)


def test_case2_through_the_learning_env_equals_the_run_loop():
    """Case 2's law fed through the normalized action (tau / scale, exact for a power-of-two
    scale) with the task's own start gives the run loop's recording bit for bit."""
    steps = 300
    case = paper.case("case2")
    task = replace(case.task, disturbance=replace(case.task.disturbance, period=0.1))
    plant = build_plant(bundled_plant(case.plant))
    rec = loop.run(plant, build_controller(plant, task, case.controller), Task(task),
                   duration=steps * 1e-3)
    env = LearningEnv(bundled_plant(case.plant), task, frame_skip=1, reset_noise_scale=0.0,
                      duration=steps * 1e-3)
    controller = build_controller(env.plant, task, case.controller)
    env.reset(seed=0)
    controller.reset()
    qs = []
    for _ in range(steps):
        obs = env.last_observation
        tau = np.asarray(controller.control(obs), dtype=float)
        assert np.all(np.abs(tau) <= env.action_scale)
        qs.append(obs.q)
        env.step(tau / env.action_scale)
    np.testing.assert_array_equal(np.array(qs), rec["q"])


def test_render_draws_the_lambda_arrows(monkeypatch):
    """render() hands the painter the constraint force in N with a label per arrow (the
    painter's drawing of labelled arrows is tests/test_render.py's)."""
    from afc_mj import render
    from afc_mj.render import RenderError, gl_backend

    try:
        gl_backend()
    except RenderError as err:
        pytest.skip(f"no headless OpenGL: {err}")
    calls = []
    original = render.Painter.render

    def spy(self, qpos, **kw):
        calls.append(kw)
        return original(self, qpos, **kw)

    monkeypatch.setattr(render.Painter, "render", spy)
    for name in ("arm_circle", "wheel"):
        env = _env(name, render_mode="rgb_array", width=160, height=120, reset_noise_scale=0.0)
        env.reset(seed=0)
        env.step(np.zeros(2, dtype=np.float32))
        frame = env.render()
        assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
        kw = calls[-1]
        forces = np.asarray(kw["forces"])
        if name == "arm_circle":
            want = env.plant.readings()["lambda_newton"]
            np.testing.assert_array_equal(forces, want)
            assert kw["labels"] == [f"{want[0]:.1f} N"]
        else:  # the wheel's contact force, tangential pair, one label per contact
            np.testing.assert_array_equal(forces, env.last_observation.lam)
            assert kw["labels"] == [f"{np.hypot(*forces[:2]):.2f} N"]
        assert np.any(forces != 0)
        assert "lambda = [" in kw["text"]
        env.close()


def test_record_video_writes_an_mp4(tmp_path):
    """The [gym] extra brings moviepy, so Gymnasium's RecordVideo works on a -v1 environment."""
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    from afc_mj.render import RenderError, gl_backend

    try:
        gl_backend()
    except RenderError as err:
        pytest.skip(f"no headless OpenGL: {err}")
    env = RecordVideo(gymnasium.make("afc_mj/ArmCircle-v1", render_mode="rgb_array", width=160,
                                     height=120), str(tmp_path), episode_trigger=lambda k: True)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(2, dtype=np.float32))
    env.close()
    (video,) = tmp_path.glob("*.mp4")
    assert video.read_bytes()[4:8] == b"ftyp"  # an MP4 container
