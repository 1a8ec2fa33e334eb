"""Gymnasium environments of the bundled plants (the ``[gym]`` extra: ``gymnasium``).

Importing this package registers, each with its plant's default task
(:func:`afc_mj.run.commands.plant_specs`):

=============================  =======================================================
id                             plant
=============================  =======================================================
``afc_mj/ArmCircle-v0``        Example 1: two-link arm on the circle (``arm_circle``)
``afc_mj/Wheel-v0``            Example 2: vertical rolling wheel (``wheel``)
``afc_mj/ThreeLinkArm-v0``     three-link arm on a circle (``three_link_arm``)
``afc_mj/DiffDrive-v0``        differential-drive robot (``diff_drive``)
=============================  =======================================================

``gymnasium.make("afc_mj/Wheel-v0", frame_skip=10, render_mode="rgb_array")`` passes its
keywords to :class:`afc_mj.envs.gym_env.ConstrainedEnv`; build one for any plant and task
with ``ConstrainedEnv(plant_spec, task_spec)``. These ``-v0`` environments are exact (raw
torques, the task's own start, ``afc-mj run`` bit for bit).

The ``-v1`` ids (``afc_mj/ArmCircle-v1``, ``Wheel-v1``, ``ThreeLinkArm-v1``, ``DiffDrive-v1``)
are made for learning agents (:class:`afc_mj.envs.learning.LearningEnv`): normalized float32
actions, a bounded reward, phase features instead of time, termination at divergence,
seeded random starts, ``max_episode_steps`` = :data:`LEARNING_STEPS`. Their keywords
(``frame_skip``, ``reset_noise_scale``, ``camera_name``, ``plant`` = a bundled name or a plant
``.toml`` path, ...) go to :func:`afc_mj.envs.learning.learning_env`.
``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` steps N of them
at once (:func:`afc_mj.envs.vector.vector_env`: the batched engine for every bundled plant, or a
``SyncVectorEnv`` for what it cannot batch; ``nthread`` sets its threads).
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as err:  # pragma: no cover (the extra is missing)
    raise ImportError("afc_mj.envs needs the [gym] extra: pip install 'afc_mj[gym]' "
                      "(gymnasium)") from err

from .gym_env import ConstrainedEnv, bundled_env
from .learning import DURATION, FRAME_SKIP, LearningEnv, learning_env

ENV_IDS = {
    "afc_mj/ArmCircle-v0": "arm_circle",
    "afc_mj/Wheel-v0": "wheel",
    "afc_mj/ThreeLinkArm-v0": "three_link_arm",
    "afc_mj/DiffDrive-v0": "diff_drive",
}

LEARNING_IDS = {env_id.replace("-v0", "-v1"): plant for env_id, plant in ENV_IDS.items()}
# Steps of a -v1 episode: DURATION (10 s) in actions of FRAME_SKIP control periods of 1 ms (the
# control period of every bundled plant; tests/test_gym_learning.py checks it).
LEARNING_STEPS = round(DURATION / (FRAME_SKIP * 1e-3))


def register_envs() -> None:
    """Register :data:`ENV_IDS` and :data:`LEARNING_IDS` with Gymnasium (idempotent)."""
    for env_id, plant in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="afc_mj.envs.gym_env:bundled_env",
                               kwargs={"plant": plant})
    for env_id, plant in LEARNING_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="afc_mj.envs.learning:learning_env",
                               vector_entry_point="afc_mj.envs.vector:vector_env",
                               kwargs={"plant": plant}, max_episode_steps=LEARNING_STEPS)


register_envs()

__all__ = ["ENV_IDS", "LEARNING_IDS", "LEARNING_STEPS", "ConstrainedEnv", "LearningEnv",
           "bundled_env", "learning_env", "register_envs"]
