"""Build a plant from its spec, with the load-time checks of ``docs/plants.md``."""

from __future__ import annotations

import mujoco

from ..specs.plant import PlantSpec
from .holonomic import HolonomicPlant
from .mobile import MobilePlant
from .rolling import NonholonomicPlant
from .unilateral import UnilateralPlant, is_unilateral


def build_plant(spec: PlantSpec, *, model: mujoco.MjModel | None = None, check: bool = True):
    """The plant of ``spec`` (:class:`HolonomicPlant`, :class:`NonholonomicPlant`,
    :class:`MobilePlant` for ``kind = "mobile"``, or :class:`UnilateralPlant` when the spec's
    MJCF carries its marker).

    ``check`` verifies that the keyframe lies on the constraint (holonomic) or rolls without
    slipping (nonholonomic); failures raise :class:`afc_mj.specs.SpecError`.
    """
    if is_unilateral(spec):  # a ring the end effector presses on through contact
        cls = UnilateralPlant
    elif spec.kind == "mobile":  # a rolling base and a holonomic constraint at once
        cls = MobilePlant
    else:
        cls = HolonomicPlant if spec.kind == "holonomic" else NonholonomicPlant
    plant = cls(spec, model)
    if check:
        plant.check_keyframe()
    return plant
