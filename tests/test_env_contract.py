"""The Gymnasium environment's documented contract (afc_mj/envs/gym_env.py): the reward on the
free coordinates (not the first ones) with the force term's weight, the action box in order
(the MJCF's asymmetric ``ctrlrange`` when every actuator has one, else +-``torque_bound``),
clipping, ``frame_skip`` in the step and in ``render_fps``, the episode's length, the layout
of the observation, and the registered ids. Episodes of a few milliseconds."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from afc_mj.envs import ENV_IDS, ConstrainedEnv  # noqa: E402
from afc_mj.run.commands import plant_specs  # noqa: E402

DT = 1e-3  # control_dt of every bundled plant (s)


def _env(name="arm_circle", **kw):
    plant, task, _ = plant_specs(name)
    return ConstrainedEnv(plant, task, **kw), plant


def _with_ranges(tmp_path, ranges):
    """arm_circle with its MJCF's actuators given ``ctrlrange`` (None: left unlimited)."""
    plant, task, _ = plant_specs("arm_circle")
    xml = Path(plant.mjcf).read_text()
    for name, rng in zip(("tau1", "tau2"), ranges, strict=True):
        old = f'<motor name="{name}" joint="q{name[-1]}"/>'
        assert old in xml
        if rng is not None:
            xml = xml.replace(old, f'<motor name="{name}" joint="q{name[-1]}" ctrllimited="true" '
                                   f'ctrlrange="{rng[0]} {rng[1]}"/>')
    path = tmp_path / "arm.xml"
    path.write_text(xml)
    return ConstrainedEnv(replace(plant, mjcf=path), task, torque_bound=50.0)


@pytest.mark.parametrize("name", ["wheel", "arm_circle"])
def test_reward_is_minus_the_squared_error_on_the_free_coordinates(name):
    env, plant = _env(name)
    env.reset()
    free = list(plant.free_index)  # wheel: theta, phi are q[2], q[3]
    action = np.linspace(1.0, 3.0, env.action_space.shape[0])
    for _ in range(3):
        vec, r, *_ , info = env.step(action)
        obs = env.last_observation
        err = obs.q[free] - obs.q_ref
        want = err @ err
        if obs.lambda_d is not None:  # arm_circle: lambda_d = 10, w_f = 1e-2
            f = info["lambda"] - obs.lambda_d
            want += 1e-2 * (f @ f)
            assert 1e-2 * (f @ f) > 1e-6 * want  # the force term counts here
        assert r == pytest.approx(-want, rel=1e-12) and r < 0


def test_the_action_box_is_the_asymmetric_ctrlrange_in_order(tmp_path):
    env = _with_ranges(tmp_path, [(-3, 5), (-7, 2)])
    assert list(env.action_space.low) == [-3.0, -7.0] and list(env.action_space.high) == [5.0, 2.0]
    one = _with_ranges(tmp_path, [(-3, 5), None])  # one actuator without: torque_bound for all
    assert list(one.action_space.low) == [-50.0, -50.0] and list(one.action_space.high) == [50.0, 50.0]
    env, _ = _env(torque_bound=80.0)  # the bundled MJCF has no ctrlrange
    assert list(env.action_space.low) == [-80.0, -80.0] and list(env.action_space.high) == [80.0, 80.0]


def test_actions_outside_the_box_are_clipped_to_it():
    a, _ = _env(torque_bound=5.0)
    b, _ = _env(torque_bound=5.0)
    a.reset()
    b.reset()
    for _ in range(3):
        va = a.step(np.array([1e6, -1e6]))[0]
        vb = b.step(np.array([5.0, -5.0]))[0]
        assert np.array_equal(va, vb)


def test_frame_skip_steps_and_render_fps_and_the_episode_length():
    env, _ = _env(frame_skip=3, duration=0.009)  # 0.009 / 0.003 is 2.9999999999999996 in floats
    assert env.metadata["render_fps"] == pytest.approx(1 / (3 * DT), rel=1e-12)
    for episode in range(2):  # reset starts the count again
        vec, info = env.reset()
        assert info["t"] == 0.0
        ends = []
        for k in range(1, 4):
            vec, r, terminated, truncated, info = env.step(np.zeros(2))
            assert info["t"] == pytest.approx(3 * k * DT, abs=1e-12) and vec[-1] == info["t"]
            ends.append((terminated, truncated))
        assert ends == [(False, False), (False, False), (False, True)], episode
    env1, _ = _env(frame_skip=1)
    assert env1.metadata["render_fps"] == pytest.approx(1 / DT, rel=1e-12)


def test_observation_layout_matches_the_observation():
    env, plant = _env()
    vec, info = env.reset()
    obs = env.last_observation
    lay = env.layout
    assert np.array_equal(vec[lay["q"]], obs.q) and np.array_equal(vec[lay["qd"]], obs.qd)
    assert np.array_equal(vec[lay["q_ref"]], obs.q_ref) and np.array_equal(vec[lay["qd_ref"]], obs.qd_ref)
    assert not np.array_equal(obs.q_ref, obs.qd_ref)  # the check above tells them apart
    assert vec[lay["t"]][0] == 0.0 and np.all(vec[lay["lam"]] == 0.0)  # lambda is NaN at t = 0
    assert np.isnan(info["lambda"]).all()  # info gives the plant's own reading
    vec, *_ = env.step(np.zeros(2))
    assert np.array_equal(vec[lay["lam"]], env.last_observation.lam)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_each_registered_id_is_its_plant(env_id):
    env = gym.make(env_id)
    try:
        assert env.unwrapped.plant_spec.name == ENV_IDS[env_id]
    finally:
        env.close()
    assert ENV_IDS["afc_mj/Wheel-v0"] == "wheel" and ENV_IDS["afc_mj/ArmCircle-v0"] == "arm_circle"
