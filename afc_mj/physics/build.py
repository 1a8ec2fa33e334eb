"""Build a plant from its spec, with the load-time checks of ``docs/plants.md``."""

from __future__ import annotations

import mujoco

from ..specs.errors import SpecError
from ..specs.plant import PlantSpec
from .holonomic import HolonomicPlant
from .rolling import NonholonomicPlant
from .unilateral import UnilateralPlant, is_unilateral


def build_plant(spec: PlantSpec, *, model: mujoco.MjModel | None = None, check: bool = True):
    """The plant of ``spec`` (:class:`HolonomicPlant` or :class:`NonholonomicPlant`).

    ``check`` verifies that the keyframe lies on the constraint (holonomic) or rolls without
    slipping (nonholonomic); failures raise :class:`afc_mj.specs.SpecError`.
    """
    from ..control.build import REGRESSORS

    if spec.regressor is not None and spec.regressor not in REGRESSORS:
        raise SpecError(f"{spec.source}: plant.regressor: unknown regressor {spec.regressor!r}; "
                        f"known: {', '.join(REGRESSORS)}")
    if is_unilateral(spec):  # a ring the end effector presses on through contact
        cls = UnilateralPlant
    else:
        cls = HolonomicPlant if spec.kind == "holonomic" else NonholonomicPlant
    plant = cls(spec, model)
    if check:
        plant.check_keyframe()
    return plant
