"""Example 2 of Sec. VI: the vertical wheel, Cases 6 and 7 with the fuzzy law and baselines.

Only wiring: parameters (:class:`Example2Case`), :class:`afc_mj.wheel.WheelPlant`, the
nonholonomic law of Corollary 4.1 (:class:`afc_mj.controllers.NonholonomicController`) with
the partitioned approximator ``Y2 = [Y_MR Y_CR]`` of Example 2, the PD-only law, or the
regressor law with ``Theta = [m + I_theta, I_phi]``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from .approximator import BlockSpec, DiagonalInertiaRegressor, PartitionedFuzzyApproximator
from .controllers import Gains, NonholonomicController
from .fuzzy import example2_heading_rate_sets, example2_heading_sets
from .projection import HardProjection
from .signals import SinusoidReference, SquareWaveDisturbance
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

REFERENCE = SinusoidReference(amplitude=(1.0, 1.0), omega=(1.0, 1.0), phase=(0.0, np.pi / 2),
                              offset=(0.0, 0.0))
# d1, d2 as in Example 1, d3 = -d2, d4 = -d1, on x, y, theta, phi.
DISTURBANCE = SquareWaveDisturbance(high=(0.5, 0.25, -0.25, -0.5), low=(0.0, -0.25, 0.25, 0.0))
FREE = (2, 3)  # z = [theta, phi] in q = [x, y, theta, phi]


def make_approximator(case: Example2Case):
    """``Y2`` of the case's law: the fuzzy ``[Y_MR Y_CR]`` (36 weights), the regressor, or None."""
    projection = HardProjection(case.bound)
    if case.law == "pd":
        return None
    if case.law == "regressor":
        return DiagonalInertiaRegressor(n_free=2, gamma=case.gamma, projection=projection)
    spec = BlockSpec(case.gamma, projection)
    return PartitionedFuzzyApproximator(
        n_out=2, n_free=2,
        position_sets=[(1, example2_heading_sets())],
        velocity_sets=[(1, example2_heading_rate_sets())],
        blocks={"M": spec, "C": spec}, joint=spec, suffix="R",
    )


def make_controller(case: Example2Case, dt: float) -> NonholonomicController:
    """Law (48) with ``R^T B = I`` (Example 2)."""
    return NonholonomicController(free=FREE, gains=Gains(case.p, case.k0), reference=REFERENCE,
                                  approximator=make_approximator(case), dt=dt)


def simulate(case: Example2Case | str, *, duration: float = 20.0, control_dt: float = 1e-3,
             progress: ProgressFn | None = None) -> Recording:
    """Run one case from rest at ``q = 0`` and record it."""
    if isinstance(case, str):
        case = get_case(case)
    plant = WheelPlant(control_dt=control_dt)
    controller = make_controller(case, plant.control_dt)
    return run(plant, controller, duration=duration, disturbance=DISTURBANCE,
               q0=np.zeros(4), qd0=np.zeros(4), progress=progress,
               metadata={"example": "example2", "case": asdict(case), "plant": "models/wheel.xml",
                         "free_coordinates": ["theta", "phi"],
                         "rule_count": getattr(controller.approximator, "rule_count", 0)})


def get_case(name: str) -> Example2Case:
    try:
        return CASES[name]
    except KeyError:
        raise KeyError(f"unknown Example 2 case {name!r}; known: {', '.join(CASES)}") from None
