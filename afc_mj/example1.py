"""Example 1 of Sec. VI: the two-link arm on a circle, Cases 1-5 and the perturbed surface.

This module only wires pieces: parameters (:class:`Example1Case`) applied to the bundled
plant description ``models/arm_circle.toml``, the plant (:class:`afc_mj.arm.ArmCirclePlant`),
the controllers of :mod:`afc_mj.factory`, and :func:`afc_mj.simulate.run`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from functools import cache
from typing import Literal

import numpy as np

from . import factory
from .arm import ArmCirclePlant, ArmParameters
from .description import PlantDescription, load_description
from .plant import model_path
from .simulate import ProgressFn, Recording, run

Law = Literal["fuzzy", "pd", "regressor"]


@dataclass(frozen=True)
class Example1Case:
    """One simulated case of Example 1 (units: s, 1/s, N m s/rad, paper multiplier units)."""

    name: str
    description: str
    law: Law
    p: float
    k0: float
    k_lambda: float = 40.0
    lambda_d: float = 10.0           # desired multiplier (paper units)
    perturbation_amplitude: float = 0.0   # dphi(t) = a sin(w t), m^2 (Corollary 3.2)
    perturbation_omega: float = 3.0       # rad/s
    gamma: float = 10.0              # adaptation gain of every block
    bound_ml: float = 200.0          # M_theta of theta_ML
    bound_cl: float = 400.0          # M_theta of theta_CL
    bound_gl: float = 200.0          # M_theta of theta_GL
    bound_regressor: float = 200.0   # M_theta of Case 5
    delta: float = 10.0              # smoothed projection boundary layer (35)
    force_mode: Literal["implicit", "literal"] = "implicit"


CASES: dict[str, Example1Case] = {
    c.name: c
    for c in (
        Example1Case("case1", "adaptive fuzzy, p=1, k0=10", "fuzzy", p=1.0, k0=10.0),
        Example1Case("case2", "adaptive fuzzy, p=2, k0=20", "fuzzy", p=2.0, k0=20.0),
        Example1Case("case3", "adaptive fuzzy, p=4, k0=40", "fuzzy", p=4.0, k0=40.0),
        Example1Case("case4", "robust PD part only, gains of case 2", "pd", p=2.0, k0=20.0),
        Example1Case("case5", "regressor-adaptive (Remark 3.5), gains of case 2", "regressor",
                     p=2.0, k0=20.0),
        Example1Case("case2_perturbed", "case 2 on the surface perturbed by 0.2 sin 3t",
                     "fuzzy", p=2.0, k0=20.0, perturbation_amplitude=0.2),
    )
}

PARAMS = ArmParameters()


@cache
def base_description() -> PlantDescription:
    """The bundled ``models/arm_circle.toml``."""
    return load_description(model_path("arm_circle.toml"))


def disturbance():
    """The square-wave disturbance of the example (from the description)."""
    return factory.disturbance(base_description())


def description(case: Example1Case, control_dt: float = 1e-3) -> PlantDescription:
    """The arm's description with the case's gains, force target and surface perturbation."""
    base = base_description()
    bounds = {"ML": case.bound_ml, "CL": case.bound_cl, "GL": case.bound_gl,
              "masses": case.bound_regressor}
    holonomic = replace(base.holonomic, lambda_d=(case.lambda_d,),
                        perturbation=(case.perturbation_amplitude, case.perturbation_omega))
    return replace(base.with_gains(p=case.p, k0=case.k0, k_lambda=case.k_lambda,
                                   gamma=case.gamma, delta=case.delta, bounds=bounds),
                   holonomic=holonomic, control_dt=control_dt)


def make_approximator(case: Example1Case):
    """``Y1`` for the case's law: partitioned fuzzy (Sec. VI), Case-5 regressor, or None."""
    return factory.make_approximator(description(case), case.law)


def make_plant(case: Example1Case, control_dt: float = 1e-3) -> ArmCirclePlant:
    return ArmCirclePlant(description=description(case, control_dt))


def make_controller(case: Example1Case, dt: float, plant: ArmCirclePlant | None = None):
    """Law (23) of the case on the nominal circle: ``L = [1, 0]^T``, ``J = J(q2*) = [0, -2]``."""
    plant = make_plant(case, dt) if plant is None else plant
    return factory.make_controller(description(case, dt), plant, case.law,
                                   force_mode=case.force_mode)


def simulate(case: Example1Case | str, *, duration: float = 20.0, control_dt: float = 1e-3,
             progress: ProgressFn | None = None) -> Recording:
    """Run one case from ``q1(0) = qd1(0) = 0`` and record it.

    The elbow starts on the (possibly moving) surface with the velocity it requires, so that
    ``(q(0), qd(0))`` lies on the constraint manifold (5) as Theorem 3.1 assumes: on
    ``2 + 2 cos q2 = 2 + a sin(w t)``, ``q2(0) = pi/2`` and ``qd2(0) = -a w / 2``.
    """
    if isinstance(case, str):
        case = get_case(case)
    desc = description(case, control_dt)
    plant = ArmCirclePlant(description=desc)
    controller = factory.make_controller(desc, plant, case.law, force_mode=case.force_mode)
    q0, qd0 = initial_state(case)
    rec = run(plant, controller, duration=duration, disturbance=factory.disturbance(desc),
              q0=q0, qd0=qd0, lambda_d=factory.lambda_d(desc), progress=progress,
              metadata={"example": "example1", "case": asdict(case),
                        "plant": "models/arm_circle.xml", "free_coordinates": ["q1"],
                        "rule_count": getattr(controller.approximator, "rule_count", 0)})
    return rec


def initial_state(case: Example1Case, params: ArmParameters = PARAMS):
    """``(q(0), qd(0))`` on the surface ``phi(q) = dphi(t)`` at ``t = 0`` with ``q1 = qd1 = 0``.

    ``l1^2 + l2^2 + 2 l1 l2 cos q2 = r^2 + a sin(w t)`` gives ``q2(0) = q2*`` and
    ``-2 l1 l2 sin(q2) qd2 = a w`` at ``t = 0``.
    """
    q2 = params.q2_star
    qd2 = -case.perturbation_amplitude * case.perturbation_omega / (2 * params.l1 * params.l2 * np.sin(q2))
    return np.array([0.0, q2]), np.array([0.0, qd2])


def get_case(name: str) -> Example1Case:
    try:
        return CASES[name]
    except KeyError:
        raise KeyError(f"unknown Example 1 case {name!r}; known: {', '.join(CASES)}") from None


def with_k_lambda(case: Example1Case, k_lambda: float) -> Example1Case:
    """A copy of ``case`` with another force gain (for the 1/(1 + k_lambda) study)."""
    return replace(case, name=f"{case.name}_klambda{k_lambda:g}", k_lambda=k_lambda)
