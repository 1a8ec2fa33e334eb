"""The realism wrapper (afc_mj/realism.py) against hand computations with a scripted controller
and a stand-in plant: a delay of exactly one step, saturation to asymmetric ``ctrlrange``
bounds (``torque_limit = "mjcf"``) and to symmetric limits, the controller's own command kept
apart, and the documented noise draw (``default_rng(seed)``; q, qd, lam in that order every
step, again from the start after a reset). No simulation."""

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from afc_mj.protocols import Observation
from afc_mj.realism import Realism, needed, torque_bounds
from afc_mj.run.commands import plant_specs
from afc_mj.specs import SpecError
from afc_mj.specs.task import NoiseSpec, TaskSpec


@pytest.fixture(scope="module")
def task() -> TaskSpec:
    return plant_specs("arm_circle")[1]


def _plant(ranges=((-1.0, 3.0), (-5.0, 0.5)), limited=(1, 1)):
    model = SimpleNamespace(actuator_ctrllimited=np.array(limited, dtype=np.uint8),
                            actuator_ctrlrange=np.array(ranges, dtype=float))
    spec = SimpleNamespace(actuators=("tau1", "tau2"), mjcf=Path("arm.xml"))
    return SimpleNamespace(model=model, actuator_ids=np.array([0, 1]), spec=spec)


class Scripted:
    """Returns the scripted commands in turn; keeps what it saw."""

    def __init__(self, commands):
        self.commands, self.seen, self.resets, self.k = [np.asarray(c, float) for c in commands], [], 0, 0

    def reset(self):
        self.resets += 1
        self.k = 0

    def control(self, obs):
        self.seen.append(obs)
        cmd = self.commands[self.k]
        self.k += 1
        return cmd


def _obs(k):
    return Observation(t=0.001 * k, q=np.array([0.1, 0.2]) * k, qd=np.array([1.0, -1.0]),
                       lam=np.array([10.0]), q_ref=np.zeros(1), qd_ref=np.zeros(1), qdd_ref=np.zeros(1))


COMMANDS = [(4.0, -6.0), (2.0, 0.25), (-2.0, 1.0), (0.5, -0.5)]


def _run(wrapper, steps=4):
    return [wrapper.control(_obs(k)).copy() for k in range(steps)], wrapper


def test_mjcf_bounds_are_the_asymmetric_ctrlranges(task):
    low, high = torque_bounds(_plant(), replace(task, torque_limit="mjcf"))
    assert list(low) == [-1.0, -5.0] and list(high) == [3.0, 0.5]
    with pytest.raises(SpecError, match=r"task\.torque_limit: 'mjcf' needs ctrlrange on every actuator; "
                                        r"\['tau2'\] of arm\.xml have none"):
        torque_bounds(_plant(limited=(1, 0)), replace(task, torque_limit="mjcf"))
    low, high = torque_bounds(_plant(), replace(task, torque_limit=(2.0, 0.5)))
    assert list(low) == [-2.0, -0.5] and list(high) == [2.0, 0.5]
    assert torque_bounds(_plant(), task) is None


def test_a_delay_of_one_step_and_the_mjcf_saturation(task):
    t = replace(task, delay=1, torque_limit="mjcf")
    out, w = _run(Realism(Scripted(COMMANDS), _plant(), t))
    # applied at step k: the command of step k - 1 (zero at step 0), clipped to [-1, 3] x [-5, 0.5]
    assert [list(o) for o in out] == [[0.0, 0.0], [3.0, -5.0], [2.0, 0.25], [-1.0, 0.5]]
    assert list(w.tau_command) == [0.5, -0.5] and list(w.diagnostics()["tau_command"]) == [0.5, -0.5]


def test_no_delay_and_symmetric_limits(task):
    t = replace(task, torque_limit=(2.0, 0.5))
    out, w = _run(Realism(Scripted(COMMANDS), _plant(), t))
    assert [list(o) for o in out] == [[2.0, -0.5], [2.0, 0.25], [-2.0, 0.5], [0.5, -0.5]]


@pytest.mark.parametrize("delay", [2, 3])
def test_a_delay_of_k_steps(task, delay):
    out, w = _run(Realism(Scripted(COMMANDS), _plant(), replace(task, delay=delay)))
    want = [[0.0, 0.0]] * delay + [list(c) for c in COMMANDS[:4 - delay]]
    assert [list(o) for o in out] == want


def test_tau_command_is_the_controllers_output_before_saturation(task):
    w = Realism(Scripted(COMMANDS), _plant(), replace(task, torque_limit=(1.0, 1.0)))
    w.control(_obs(0))
    assert list(w.tau_command) == [4.0, -6.0]


def test_noise_is_the_documented_draw_again_after_reset(task):
    nz = NoiseSpec(q=0.01, qd=0.1, lam=0.5, seed=3)
    inner = Scripted(COMMANDS * 2)
    w = Realism(inner, _plant(), replace(task, noise=nz))
    for _ in range(2):
        inner.seen.clear()
        w.reset()
        _run(w, 3)
        g = np.random.default_rng(3)
        for k, seen in enumerate(inner.seen):
            true = _obs(k)
            assert np.array_equal(seen.q, true.q + 0.01 * g.standard_normal(2))
            assert np.array_equal(seen.qd, true.qd + 0.1 * g.standard_normal(2))
            assert np.array_equal(seen.lam, true.lam + 0.5 * g.standard_normal(1))
            assert seen.t == true.t and np.array_equal(seen.q_ref, true.q_ref)
    assert inner.resets == 3  # at construction and at each reset


def test_which_tasks_need_the_wrapper(task):
    assert not needed(task)
    assert needed(replace(task, delay=1))
    assert needed(replace(task, torque_limit=(1.0, 1.0)))
    assert needed(replace(task, noise=NoiseSpec(qd=1e-3)))
