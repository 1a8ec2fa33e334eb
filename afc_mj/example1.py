"""Example 1 of Sec. VI: the two-link arm on a circle, Cases 1-5 and the perturbed surface.

This module only wires pieces: parameters (:class:`Example1Case`), the plant
(:class:`afc_mj.arm.ArmCirclePlant`), the controllers of :mod:`afc_mj.controllers` with the
approximators of :mod:`afc_mj.approximator`, and :func:`afc_mj.simulate.run`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Literal

import numpy as np

from .approximator import ArmRegressor, BlockSpec, PartitionedFuzzyApproximator
from .arm import ArmCirclePlant, ArmParameters
from .controllers import Gains, HolonomicController
from .force import ForceFeedback
from .fuzzy import example1_position_sets, example1_velocity_sets
from .projection import SmoothProjection
from .signals import SinusoidReference, SquareWaveDisturbance, constant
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

REFERENCE = SinusoidReference(amplitude=(1.0,), omega=(1.0,), phase=(0.0,), offset=(0.0,))
DISTURBANCE = SquareWaveDisturbance(high=(0.5, 0.25), low=(0.0, -0.25))
PARAMS = ArmParameters()


def make_approximator(case: Example1Case, params: ArmParameters = PARAMS):
    """``Y1`` for the case's law: partitioned fuzzy (Sec. VI), Case-5 regressor, or None."""
    if case.law == "pd":
        return None
    if case.law == "regressor":
        return ArmRegressor(l1=params.l1, l2=params.l2, q2_star=params.q2_star, g=params.g,
                            gamma=case.gamma,
                            projection=SmoothProjection(case.bound_regressor, case.delta))
    proj = {"M": case.bound_ml, "C": case.bound_cl, "G": case.bound_gl}
    return PartitionedFuzzyApproximator(
        n_out=2, n_free=1,
        position_sets=[(0, example1_position_sets())],
        velocity_sets=[(0, example1_velocity_sets())],
        blocks={b: BlockSpec(case.gamma, SmoothProjection(m, case.delta)) for b, m in proj.items()},
    )


def make_controller(case: Example1Case, dt: float, params: ArmParameters = PARAMS):
    """The law (23) of the case, on the nominal circle: ``L = [1, 0]^T``, ``J = J(q2*)``."""
    q_nominal = np.array([0.0, params.q2_star])
    J = params.jacobian(q_nominal)
    L = np.array([[1.0], [-J[0, 0] / J[0, 1]]])  # [I; -J2^-1 J1] = [1, 0]^T
    force = ForceFeedback(case.k_lambda, constant([case.lambda_d]), mode=case.force_mode)
    return HolonomicController(free=[0], gains=Gains(case.p, case.k0), force=force,
                               reference=REFERENCE, L=L, J=J,
                               approximator=make_approximator(case, params), dt=dt)


def make_plant(case: Example1Case, control_dt: float = 1e-3) -> ArmCirclePlant:
    a, w = case.perturbation_amplitude, case.perturbation_omega
    perturbation = (lambda t: a * np.sin(w * t)) if a != 0.0 else None
    return ArmCirclePlant(surface_perturbation=perturbation, control_dt=control_dt)


def simulate(case: Example1Case | str, *, duration: float = 20.0, control_dt: float = 1e-3,
             progress: ProgressFn | None = None) -> Recording:
    """Run one case from ``q1(0) = qd1(0) = 0`` and record it.

    The elbow starts on the (possibly moving) surface with the velocity it requires, so that
    ``(q(0), qd(0))`` lies on the constraint manifold (5) as Theorem 3.1 assumes: on
    ``2 + 2 cos q2 = 2 + a sin(w t)``, ``q2(0) = pi/2`` and ``qd2(0) = -a w / 2``.
    """
    if isinstance(case, str):
        case = get_case(case)
    plant = make_plant(case, control_dt)
    controller = make_controller(case, plant.control_dt)
    q0, qd0 = initial_state(case)
    rec = run(plant, controller, duration=duration, disturbance=DISTURBANCE, q0=q0, qd0=qd0,
              lambda_d=constant([case.lambda_d]), progress=progress,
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
