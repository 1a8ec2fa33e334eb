"""Example 2 of Sec. VI: the vertical wheel, Cases 6 and 7 with the fuzzy law and baselines.

Only wiring: parameters (:class:`Example2Case`) applied to the bundled description
``models/wheel.toml``, :class:`afc_mj.wheel.WheelPlant`, and the controllers of
:mod:`afc_mj.factory`: the law of Corollary 4.1 with the partitioned approximator
``Y2 = [Y_MR Y_CR]`` of Example 2, the PD-only law, or the regressor law with
``Theta = [m + I_theta, I_phi]``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from functools import cache
from typing import Literal

import numpy as np

from . import factory
from .description import PlantDescription, load_description
from .plant import model_path
from .simulate import ProgressFn, Recording, run
from .wheel import WheelPlant

Law = Literal["fuzzy", "pd", "regressor"]


@dataclass(frozen=True)
class Example2Case:
    """One simulated case of Example 2 (units: s, 1/s, N m s/rad)."""

    name: str
    description: str
    law: Law
    p: float
    k0: float
    gamma: float = 10.0     # adaptation gain gamma_2
    bound: float = 1600.0   # M_theta of the projection (47)


def _cases():
    for num, p, k0 in ((6, 1.0, 5.0), (7, 2.0, 20.0)):
        for law, what in (("fuzzy", "adaptive fuzzy (Cor. 4.1)"), ("pd", "PD part only"),
                          ("regressor", "regressor-adaptive, Theta = [m + I_theta, I_phi]")):
            yield Example2Case(f"case{num}_{law}", f"{what}, p={p:g}, k0={k0:g}", law, p=p, k0=k0)


CASES: dict[str, Example2Case] = {c.name: c for c in _cases()}

@cache
def base_description() -> PlantDescription:
    """The bundled ``models/wheel.toml``."""
    return load_description(model_path("wheel.toml"))


def disturbance():
    """The square-wave disturbance of the example (from the description)."""
    return factory.disturbance(base_description())


def description(case: Example2Case, control_dt: float = 1e-3) -> PlantDescription:
    """The wheel's description with the case's gains."""
    bounds = {"Theta": case.bound, "inertia": case.bound}
    return replace(base_description().with_gains(p=case.p, k0=case.k0, gamma=case.gamma,
                                                  bounds=bounds), control_dt=control_dt)


def make_approximator(case: Example2Case):
    """``Y2`` of the case's law: the fuzzy ``[Y_MR Y_CR]`` (36 weights), the regressor, or None."""
    return factory.make_approximator(description(case), case.law)


def make_controller(case: Example2Case, dt: float, plant: WheelPlant | None = None):
    """Law (48) with ``R^T B = I`` (Example 2)."""
    plant = WheelPlant(description=description(case, dt)) if plant is None else plant
    return factory.make_controller(description(case, dt), plant, case.law)


def simulate(case: Example2Case | str, *, duration: float = 20.0, control_dt: float = 1e-3,
             progress: ProgressFn | None = None) -> Recording:
    """Run one case from rest at ``q = 0`` and record it."""
    if isinstance(case, str):
        case = get_case(case)
    desc = description(case, control_dt)
    plant = WheelPlant(description=desc)
    controller = factory.make_controller(desc, plant, case.law)
    return run(plant, controller, duration=duration, disturbance=factory.disturbance(desc),
               q0=np.zeros(4), qd0=np.zeros(4), progress=progress,
               metadata={"example": "example2", "case": asdict(case), "plant": "models/wheel.xml",
                         "free_coordinates": ["theta", "phi"],
                         "rule_count": getattr(controller.approximator, "rule_count", 0)})


def get_case(name: str) -> Example2Case:
    try:
        return CASES[name]
    except KeyError:
        raise KeyError(f"unknown Example 2 case {name!r}; known: {', '.join(CASES)}") from None
