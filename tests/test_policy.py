"""Learned policies as controllers (afc_mj.envs.policy): a policy run by the run loop gives the
-v1 environment's rollout step for step, the factory of a folder loads Stable-Baselines3
models and refuses bad configs in one line, and a plant without a policy is n/a."""

import json
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from afc_mj.envs import LearningEnv  # noqa: E402
from afc_mj.envs.learning import Features  # noqa: E402
from afc_mj.envs.policy import PolicyController, load_config, sb3_factory  # noqa: E402
from afc_mj.physics.build import build_plant  # noqa: E402
from afc_mj.run import loop  # noqa: E402
from afc_mj.run.commands import plant_specs  # noqa: E402
from afc_mj.tasks import Task  # noqa: E402

FRAME_SKIP = 10


def _linear(n_obs, n_act, seed=0):
    W = np.random.default_rng(seed).normal(0, 0.3, (n_act, n_obs))
    return lambda x: np.tanh(W @ np.asarray(x, dtype=np.float64))


@pytest.mark.parametrize("name", ["arm_circle", "wheel"])
def test_policy_in_the_run_loop_equals_the_environment(name):
    plant_spec, task, _ = plant_specs(name)
    task = replace(task, duration=0.5)
    env = LearningEnv(plant_spec, task, frame_skip=FRAME_SKIP, reset_noise_scale=0.0,
                      duration=0.5)
    vec, _ = env.reset(seed=0)
    policy = _linear(vec.shape[0], env.action_space.shape[0])
    actions, qs = [], [env.last_observation.q]
    while True:
        a = policy(vec)
        vec, _, term, trunc, _ = env.step(a.astype(np.float32))
        actions.append(np.clip(a.astype(np.float32).astype(np.float64), -1, 1))
        qs.append(env.last_observation.q)
        if term or trunc:
            break
    plant = build_plant(plant_spec)
    # the controller's policy sees the same float32 vector; the env casts the action to
    # float32 (its box's dtype) before scaling, so the controller's policy does too
    ctrl = PolicyController(Features(plant.info, task),
                            lambda x: policy(x).astype(np.float32), env.action_scale, FRAME_SKIP)
    rec = loop.run(plant, ctrl, Task(task))
    tau = rec["tau"]
    assert tau.shape[0] == FRAME_SKIP * len(actions)
    np.testing.assert_array_equal(tau[::FRAME_SKIP], np.array(actions) * env.action_scale)
    # held between decisions
    np.testing.assert_array_equal(tau[1::FRAME_SKIP], tau[::FRAME_SKIP])
    np.testing.assert_array_equal(rec["q"][::FRAME_SKIP], np.array(qs[:-1]))


def test_hold_and_action_checks():
    plant_spec, task, _ = plant_specs("arm_circle")
    plant = build_plant(plant_spec)
    with pytest.raises(ValueError, match="hold"):
        PolicyController(Features(plant.info, task), lambda x: np.zeros(2), np.ones(2), 0)
    big = PolicyController(Features(plant.info, task), lambda x: np.array([5.0, -0.5]),
                           np.array([64.0, 32.0]), 1)
    np.testing.assert_array_equal(big.control(plant.reset(Task(task))), [64.0, -16.0])  # clipped
    ctrl = PolicyController(Features(plant.info, task), lambda x: np.zeros(3), np.ones(2), 1)
    with pytest.raises(ValueError, match="expected 2 actions, got 3"):
        ctrl.control(plant.reset(Task(task)))


def test_bad_configs_are_one_line(tmp_path):
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"config.json: cannot read"):
        load_config(tmp_path)
    for cfg, field in (({"algorithm": "DQN", "frame_skip": 1, "action_scale": [1.0]}, "algorithm"),
                       ({"algorithm": "SAC", "frame_skip": 0, "action_scale": [1.0]}, "frame_skip"),
                       ({"algorithm": "SAC", "frame_skip": 1, "action_scale": [-1]}, "action_scale")):
        (tmp_path / "config.json").write_text(json.dumps(cfg))
        with pytest.raises(ValueError, match=f"config.json: {field}:") as err:
            load_config(tmp_path)
        assert "\n" not in str(err.value)


def test_sb3_policy_through_the_factory(tmp_path):
    """A (briefly trained) SB3 model saved in the layout of experiments/train_rl.py: the
    factory's controller takes the model's deterministic actions; a plant without a policy
    raises NotImplementedError (an n/a cell)."""
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    import afc_mj.envs  # noqa: F401

    env = gym.make("afc_mj/ArmCircle-v1")
    model = sb3.PPO("MlpPolicy", env, seed=0, n_steps=64, batch_size=32, n_epochs=1,
                    device="cpu")
    model.learn(64)
    folder = tmp_path / "arm_circle"
    folder.mkdir()
    model.save(folder / "policy.zip")
    u = env.unwrapped
    (folder / "config.json").write_text(json.dumps({
        "algorithm": "PPO", "frame_skip": u.frame_skip,
        "action_scale": [float(x) for x in u.action_scale]}))
    factory = sb3_factory(tmp_path)
    plant_spec, task, ctrls = plant_specs("arm_circle")
    plant = build_plant(plant_spec)
    ctrl = factory(plant, task, ctrls[0])
    obs = plant.reset(Task(task))
    tau = ctrl.control(obs)
    a, _ = model.predict(Features(plant.info, task)(obs), deterministic=True)
    np.testing.assert_array_equal(tau, np.clip(a, -1, 1) * u.action_scale)
    wheel_spec, wheel_task, wctrl = plant_specs("wheel")
    with pytest.raises(NotImplementedError, match="no learned policy for plant 'wheel'"):
        factory(build_plant(wheel_spec), wheel_task, wctrl[0])
