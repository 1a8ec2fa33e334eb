"""Noise, delay and saturation (afc_mj.realism) on any run: what they do to the arrays."""

import dataclasses

import numpy as np
import pytest

from afc_mj import paper
from afc_mj.run.commands import simulate_case
from afc_mj.specs import NoiseSpec, SpecError, load_task

BASE = paper.EXAMPLE1_TASK


def _run(**changes):
    return simulate_case("case2", duration=0.3, task=dataclasses.replace(BASE, **changes))


def test_delay_applies_the_command_k_steps_later_and_zero_before():
    # On the wheel: on the arm, a 3 ms delay destabilizes the k_lambda = 40 force loop (its
    # implicit realization assumes the command acts within one step) and the run stops.
    r = simulate_case("case7_pd", duration=0.3,
                      task=dataclasses.replace(paper.EXAMPLE2_TASK, delay=3))
    np.testing.assert_array_equal(r["tau"][:3], 0.0)
    np.testing.assert_array_equal(r["tau"][3:], r["tau_command"][:-3])


def test_saturation_clips_each_actuator():
    r = _run(torque_limit=(15.0, 25.0))
    assert np.abs(r["tau_command"][:, 0]).max() > 15.0  # the limit binds in this run
    np.testing.assert_array_equal(r["tau"], np.clip(r["tau_command"], [-15, -25], [15, 25]))


def test_noise_reaches_the_controller_only_and_is_seeded():
    clean = _run()
    a = _run(noise=NoiseSpec(q=1e-3, qd=1e-3, lam=0.1, seed=7))
    b = _run(noise=NoiseSpec(q=1e-3, qd=1e-3, lam=0.1, seed=7))
    c = _run(noise=NoiseSpec(q=1e-3, qd=1e-3, lam=0.1, seed=8))
    np.testing.assert_array_equal(a["q"], b["q"])  # same seed, same run
    assert not np.array_equal(a["q"], c["q"]) and not np.array_equal(a["q"], clean["q"])
    # The recorded q is the plant's true state: it lies on the circle to rounding.
    l2 = 2 + 2 * np.cos(a["q"][:, 1])
    np.testing.assert_allclose(l2, 2.0, atol=1e-9)
    # Noise on q of 1e-3 rad moves the torque by about k0 p 1e-3 = 0.04 N m, not more than 1 N m.
    assert 0 < np.abs(a["tau"] - clean["tau"])[10:].mean() < 1.0


def test_mjcf_limit_needs_a_ctrlrange():
    with pytest.raises(SpecError, match="task.torque_limit: 'mjcf' needs ctrlrange on every "
                                        r"actuator; \['tau1', 'tau2'\] of arm_circle.xml have none"):
        _run(torque_limit="mjcf")


@pytest.mark.parametrize("text, message", [
    ("delay = 1.5", "task.delay: expected an integer, got 1.5"),
    ("delay = -1", "task.delay: must be an integer number of control steps >= 0, got -1"),
    ("torque_limit = [10.0]", None),
    ("torque_limit = 'max'", "task.torque_limit: expected a list of limits or 'mjcf', got 'max'"),
    ("[task.noise]\nq = -1.0", "task.noise.q: must be a standard deviation >= 0, got -1.0"),
    ("[task.noise]\nseed = true", "task.noise.seed: expected an integer, got True"),
], ids=["float-delay", "negative-delay", "limit-count", "limit-word", "negative-noise", "bool-seed"])
def test_realism_fields_are_checked(tmp_path, text, message):
    path = tmp_path / "t.toml"
    head, _, tail = text.partition("\n")
    body = ("[task]\nname = 'x'\n" + (head + "\n" if not head.startswith("[") else "")
            + "[task.reference]\namplitude = [1.0]\n[task.disturbance]\nhigh = [0.0, 0.0]\n"
            "low = [0.0, 0.0]\n" + (text + "\n" if head.startswith("[") else ""))
    path.write_text(body)
    if message is None:  # the count is checked against the plant's actuators
        from afc_mj.run.commands import bundled_plant
        from afc_mj.specs.task import check_against_plant

        with pytest.raises(SpecError, match=r"task.torque_limit: needs one limit per actuator"):
            check_against_plant(load_task(path), bundled_plant("arm_circle"))
        return
    with pytest.raises(SpecError, match=message):
        load_task(path)
