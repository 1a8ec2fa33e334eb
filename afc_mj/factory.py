"""Controllers for any described plant, by name: ``fuzzy``, ``pd``, ``regressor``.

* ``fuzzy``: the adaptive fuzzy law, Theorem 3.1 (23) for holonomic plants, Corollary 4.1
  (47)-(48) for nonholonomic ones, with the partitioned approximator of Sec. V built from
  the description's fuzzy partition (``kappa`` free coordinates, ``n`` or ``kappa`` outputs).
* ``pd``: the same robust part with the approximator off (Case 4).
* ``regressor``: the classical regressor-adaptive law (Remark 3.5), only for plants whose
  description names a built-in regressor (``plant.regressor``, see :data:`REGRESSORS`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

from .approximator import (
    ArmRegressor,
    BlockSpec,
    DiagonalInertiaRegressor,
    PartitionedFuzzyApproximator,
)
from .arm import ArmParameters
from .controllers import Gains, HolonomicController, NonholonomicController
from .description import PlantDescription, PlantError
from .force import ForceFeedback
from .projection import HardProjection, SmoothProjection
from .signals import SinusoidReference, SquareWaveDisturbance, constant

LAWS = ("fuzzy", "pd", "regressor")


def _projection(desc: PlantDescription, bound: float):
    g = desc.gains
    return SmoothProjection(bound, g.delta) if g.projection == "smooth" else HardProjection(bound)


def _two_link_arm(desc: PlantDescription):
    p = ArmParameters()
    bound = desc.gains.bounds.get("masses", desc.gains.bounds.get("Theta", 200.0))
    return ArmRegressor(l1=p.l1, l2=p.l2, q2_star=p.q2_star, g=p.g, gamma=desc.gains.gamma,
                        projection=_projection(desc, bound))


def _diagonal_inertia(desc: PlantDescription):
    bound = desc.gains.bounds.get("inertia", desc.gains.bounds.get("Theta", 1600.0))
    return DiagonalInertiaRegressor(n_free=len(desc.free), gamma=desc.gains.gamma,
                                    projection=_projection(desc, bound))


REGRESSORS: dict[str, Callable[[PlantDescription], object]] = {
    # Case 5 of Example 1: Theta = [m1, m2] on the paper's nominal arm and circle.
    "two_link_arm": _two_link_arm,
    # Example 2: R^T H = diag(Theta) zeta1 with Theta = [m + I_theta, I_phi].
    "diagonal_inertia": _diagonal_inertia,
}


def make_approximator(desc: PlantDescription, law: str):
    """``Y`` and its parameter groups for ``law``, or None for ``pd``."""
    if law not in LAWS:
        raise PlantError(f"unknown controller {law!r}; known: {', '.join(LAWS)}")
    if law == "pd":
        return None
    if law == "regressor":
        if desc.regressor is None:
            raise PlantError(f"{desc.source}: plant.regressor: plant {desc.name!r} supplies no "
                             "regressor, so the 'regressor' controller is not available")
        if desc.regressor not in REGRESSORS:
            raise PlantError(f"{desc.source}: plant.regressor: unknown regressor "
                             f"{desc.regressor!r}; known: {', '.join(REGRESSORS)}")
        return REGRESSORS[desc.regressor](desc)
    holonomic = desc.kind == "holonomic"
    suffix = "L" if holonomic else "R"
    bounds = desc.gains.bounds
    letters = ("M", "C", "G") if holonomic else ("M", "C") + (("G",) if "GR" in bounds else ())
    position, velocity = desc.fuzzy_inputs()
    joint = None
    if "Theta" in bounds:
        joint = BlockSpec(desc.gains.gamma, _projection(desc, bounds["Theta"]))
        blocks = {b: joint for b in letters}
    else:
        missing = [b + suffix for b in letters if b + suffix not in bounds]
        if missing:
            raise PlantError(f"{desc.source}: gains.bounds: no M_theta for group(s) {missing}")
        blocks = {b: BlockSpec(desc.gains.gamma, _projection(desc, bounds[b + suffix]))
                  for b in letters}
    try:
        return PartitionedFuzzyApproximator(
            n_out=len(desc.joints) if holonomic else len(desc.free), n_free=len(desc.free),
            position_sets=position, velocity_sets=velocity, blocks=blocks, joint=joint,
            suffix=suffix)
    except ValueError as err:
        raise PlantError(f"{desc.source}: fuzzy: {err}") from None


def reference(desc: PlantDescription) -> SinusoidReference:
    r = desc.reference
    return SinusoidReference(r.amplitude, r.omega, r.phase, r.offset)


def disturbance(desc: PlantDescription) -> SquareWaveDisturbance:
    d = desc.disturbance
    return SquareWaveDisturbance(d.high, d.low, d.period)


def make_controller(desc: PlantDescription, plant, law: str, *,
                    force_mode: Literal["implicit", "literal"] = "implicit"):
    """The controller ``law`` for ``plant`` (built from ``desc``, already reset once)."""
    approximator = make_approximator(desc, law)
    gains = Gains(desc.gains.p, desc.gains.k0)
    if desc.kind == "holonomic":
        if plant.nominal_J is None:
            plant.reset()
        force = ForceFeedback(desc.gains.k_lambda, constant(desc.holonomic.lambda_d),
                              mode=force_mode)
        return HolonomicController(free=desc.free_index, gains=gains, force=force,
                                   reference=reference(desc), L=plant.nominal_L,
                                   J=plant.nominal_J, approximator=approximator,
                                   dt=plant.control_dt)
    return NonholonomicController(free=desc.free_index, gains=gains, reference=reference(desc),
                                  approximator=approximator, dt=plant.control_dt,
                                  RtB_inv=plant.RtB_inv)


def lambda_d(desc: PlantDescription):
    """``lambda_d(t)`` for holonomic plants, else None."""
    return constant(desc.holonomic.lambda_d) if desc.kind == "holonomic" else None
