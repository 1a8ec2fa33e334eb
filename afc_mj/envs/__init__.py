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
with ``ConstrainedEnv(plant_spec, task_spec)``.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as err:  # pragma: no cover (the extra is missing)
    raise ImportError("afc_mj.envs needs the [gym] extra: pip install 'afc_mj[gym]' "
                      "(gymnasium)") from err

from .gym_env import ConstrainedEnv, bundled_env

ENV_IDS = {
    "afc_mj/ArmCircle-v0": "arm_circle",
    "afc_mj/Wheel-v0": "wheel",
    "afc_mj/ThreeLinkArm-v0": "three_link_arm",
    "afc_mj/DiffDrive-v0": "diff_drive",
}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (idempotent)."""
    for env_id, plant in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="afc_mj.envs.gym_env:bundled_env",
                               kwargs={"plant": plant})


register_envs()

__all__ = ["ENV_IDS", "ConstrainedEnv", "bundled_env", "register_envs"]
