"""Built-in controllers from specs: :func:`build_controller` (plant, task, controller spec).

* ``fuzzy``: the adaptive fuzzy law, Theorem 3.1 (23) for holonomic plants, Corollary 4.1
  (47)-(48) for nonholonomic ones, with the partitioned approximator of Sec. V over the
  controller spec's fuzzy partition (defaults from the task's reference, Remark 6.1).
* ``pd``: the same robust part with the approximator off (Case 4).
* On a mobile plant (``kind = "mobile"``: a rolling base with a holonomic constraint) every
  law but the regressor ones is Theorem 3.1's on the actuated coordinates zeta, inside
  ``tau = (R^T B)^{-1} u`` (:class:`~afc_mj.control.laws.MobileController`).
* ``regressor``: the classical regressor-adaptive law (Remark 3.5), for plants whose spec
  names a built-in regressor (``plant.regressor``, see :data:`REGRESSORS`); its constants
  are measured from the plant's MJCF, not taken from the paper.

The field's standard controllers, as configurations of the same two law classes:

* ``computed_torque``: computed torque in the reduced coordinates with force feedback
  (McClamroch & Wang, "Feedback stabilization and tracking of constrained robots", IEEE TAC
  33(5), 1988), with the EXACT model: the oracle upper bound. The plant's regressor with
  ``theta`` fixed at the plant's true parameters ``theta*`` (:data:`TRUE_PARAMETERS`,
  measured from the built plant's ``MjModel``, which carries any model-error scale
  ``PlantSpec.scale``: the oracle knows the true plant) and no update law:
  ``tau = Y1 theta* - k0 E xbar2 - J^T lambda_c`` ((23) with the exact regressor term),
  ``tau = (R^T B)^{-1} (Y2 theta* - k0 xbar2)`` on rolling plants. With ``F = Y theta*``
  exact, ``L^T`` of the closed loop is ``L^T M L (xbar2' + k0 xbar2) = L^T d``: the error
  obeys ``e'' + (p + k0 / m_L) e' + (p k0 / m_L) e = L^T d / m_L`` with ``m_L = L^T M L``
  (for ``L^T E = I``). It bounds what knowing the model buys at the same gains, not what any
  law can do: the disturbance is met by ``k0`` alone, so a high-gain robust law can track
  closer under a disturbance (``sliding_mode``'s layer gain ``k0 + eta / phi`` is 2270 on
  the arm, against ``k0 = 20``). Where the plant has no regressor it is not available.
* ``sliding_mode``: a robust sliding-mode law with a boundary layer (Slotine & Li, *Applied
  Nonlinear Control*, 1991, ch. 7; Slotine, Int. J. Control 42(6), 1985) on the paper's
  sliding variable ``s = xbar2`` (16): ``tau = -k0 E s - eta E sat(s / phi) - J^T lambda_c``,
  on rolling plants ``u = -k0 s - eta sat(s / phi)``, ``tau = (R^T B)^{-1} u``; ``sat``
  clips to ``[-1, 1]`` per component. No model, no adaptation. ``eta`` and ``phi`` from
  ``[controller.sliding]``. Every plant.
* ``rbf``: the adaptive RBF network of the same structure as Sec. V's approximator
  (:class:`~afc_mj.control.approximator.PartitionedRBFApproximator`, Ge, Lee & Harris 1998;
  Sanner & Slotine 1992): the fuzzy law with the unnormalized Gaussian basis, the same
  centres, update law, gains and bounds. Every plant.

A factory of the same shape, ``factory(plant, task_spec, controller_spec) -> Controller``,
is how users plug in their own laws.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import mujoco
import numpy as np

from ..specs.controller import LAWS, ControllerSpec, SetsSpec
from ..specs.errors import SpecError, spec_error
from ..specs.plant import PlantSpec
from ..specs.task import TaskSpec
from .approximator import BlockSpec, PartitionedFuzzyApproximator, PartitionedRBFApproximator
from .force import ForceFeedback
from .fuzzy import FuzzyPartition
from .laws import HolonomicController, MobileController, NonholonomicController
from .projection import HardProjection, SmoothProjection
from .regressors import ArmRegressor, DiagonalInertiaRegressor


def _projection(spec: ControllerSpec, bound: float):
    a = spec.adaptation
    return SmoothProjection(bound, a.delta) if a.projection == "smooth" else HardProjection(bound)


def _need_bound(spec: ControllerSpec, group: str, plant: PlantSpec) -> float:
    b = spec.adaptation.bound(group)
    if b is None:
        raise spec_error(spec.source, "controller.adaptation.bounds", f"the {spec.law} law on "
                         f"plant {plant.name!r} needs M_theta for group {group!r}")
    return b


def _two_link_arm(plant, spec: ControllerSpec, *, fixed: bool = False):
    from ..physics.arm import two_link_constants  # measured from the MJCF at build time

    if plant.spec.kind != "holonomic" or plant.n != 2:
        raise spec_error(plant.spec.source, "plant.regressor", "'two_link_arm' fits a holonomic "
                         f"plant with 2 joints; {plant.spec.name!r} has {plant.n}")
    c = two_link_constants(plant)
    return ArmRegressor(l1=c["l1"], l2=c["l2"], q2_star=c["q2_star"], g=c["g"],
                        gamma=spec.adaptation.gamma,
                        projection=None if fixed else
                        _projection(spec, _need_bound(spec, "masses", plant.spec)))


def _diagonal_inertia(plant, spec: ControllerSpec, *, fixed: bool = False):
    if plant.spec.kind != "nonholonomic":
        raise spec_error(plant.spec.source, "plant.regressor", "'diagonal_inertia' fits a "
                         f"nonholonomic plant; {plant.spec.name!r} is holonomic")
    return DiagonalInertiaRegressor(n_free=plant.info.kappa, gamma=spec.adaptation.gamma,
                                    projection=None if fixed else
                                    _projection(spec, _need_bound(spec, "inertia", plant.spec)))


def _two_link_masses(plant) -> np.ndarray:
    """``Theta* = [m1, m2]`` (kg): the masses of the bodies the two joints move.

    Exact for point masses at the link tips (``models/arm_circle.xml``, ``arm_ring.xml``): the
    bodies' 1e-9 kg m^2 inertias about their centres, which (60) leaves out, make ``Y Theta*``
    differ from MuJoCo's ``M L zeta1 + C L zeta2 + G`` by about 3e-9 |zeta1| N m
    (``tests/test_baselines.py`` measures it)."""
    m = plant.model
    return np.array([float(m.body_mass[m.jnt_bodyid[j]]) for j in plant.joint_ids])


def _rolling_inertia(plant) -> np.ndarray:
    """``Theta* = diag(A_R)`` with ``A_R = R^T M R`` (kg m^2) at the plant's keyframe.

    ``M`` is MuJoCo's joint-space inertia on ``q`` and ``R`` the plant's rolling basis, both on
    a scratch copy of the plant's data (the plant itself is not touched). For the wheel
    ``A_R = diag(m + I_theta, I_phi)`` (r = 1) with zero off-diagonal entries at any heading,
    so the regressor ``diag(zeta1) Theta*`` is exact but for the 1e-9 kg carriages: they add
    4e-9 kg m^2 to the first entry at the keyframe, 3.6e-9 at other headings."""
    probe = copy.copy(plant)
    probe.data = d = mujoco.MjData(plant.model)
    if plant.keyframe is not None:
        mujoco.mj_resetDataKeyframe(plant.model, d, plant.keyframe)
    mujoco.mj_forward(plant.model, d)
    full = np.zeros((plant.model.nv, plant.model.nv))
    mujoco.mj_fullM(plant.model, d, full)
    R = probe.R()
    return np.diag(R.T @ full[np.ix_(plant.vadr, plant.vadr)] @ R).copy()


# Above this many fuzzy weights a partition is refused: Y alone would need MAX_WEIGHTS x n_out
# x 8 B per control step (the bundled plants use 50 to 1575).
MAX_WEIGHTS = 1_000_000

REGRESSORS: dict[str, Callable] = {
    # Case 5 of Example 1: Theta = [m1, m2]; l1, l2, q2* and g measured from the MJCF.
    "two_link_arm": _two_link_arm,
    # Example 2: R^T H = diag(Theta) zeta1 with Theta = [m + I_theta, I_phi].
    "diagonal_inertia": _diagonal_inertia,
}
# The true Theta* of each regressor on a built plant, for the computed-torque law.
TRUE_PARAMETERS: dict[str, Callable[..., np.ndarray]] = {
    "two_link_arm": _two_link_masses,
    "diagonal_inertia": _rolling_inertia,
}


def _sets(spec: SetsSpec, default_range: tuple[float, float], default_count: int,
          gaussian_scale: float) -> FuzzyPartition:
    if spec.memberships:
        return FuzzyPartition(spec.memberships)
    lo, hi = spec.range if spec.range is not None else default_range
    return FuzzyPartition.uniform(lo, hi, spec.count or default_count, gaussian_scale=gaussian_scale)


def fuzzy_inputs(plant: PlantSpec, task: TaskSpec, spec: ControllerSpec):
    """``(position, velocity)`` lists of ``(free index, FuzzyPartition)``, defaults filled in
    from the task's reference (Remark 6.1): positions over ``offset +- 2 max(a, 0.5)`` with
    gaussian scale 2, velocities over ``+- max(a omega, 0.5)`` with gaussian scale 1."""
    ref, part = task.reference, spec.partition
    pos_spec, vel_spec = dict(part.position), dict(part.velocity)
    for side, names in (("position", pos_spec), ("velocity", vel_spec)):
        for name in names:
            if name not in plant.free:
                raise spec_error(spec.source, f"controller.partition.{side}.{name}",
                                 f"{name!r} is not a free coordinate of plant {plant.name!r} "
                                 f"{list(plant.free)}")
    listed = bool(pos_spec or vel_spec)
    position, velocity = [], []
    for name in (list(pos_spec) if listed else list(plant.free)):
        j = plant.free.index(name)
        a, c = abs(ref.amplitude[j]), ref.offset[j]
        position.append((j, _sets(pos_spec.get(name, SetsSpec()),
                                  (c - 2 * max(a, 0.5), c + 2 * max(a, 0.5)),
                                  part.default_position_count, 2.0)))
    for name in (list(vel_spec) if listed else list(plant.free)):
        j = plant.free.index(name)
        v = max(abs(ref.amplitude[j] * ref.omega[j]), 0.5)
        velocity.append((j, _sets(vel_spec.get(name, SetsSpec()), (-v, v),
                                  part.default_velocity_count, 1.0)))
    return position, velocity


def make_approximator(plant, task: TaskSpec, spec: ControllerSpec):
    """``Y`` and its parameter groups for ``spec.law`` on ``plant``, or None for ``pd`` and
    ``sliding_mode``; for ``computed_torque`` the regressor without parameter groups."""
    pspec: PlantSpec = plant.spec
    if spec.law in ("pd", "sliding_mode"):
        return None
    if spec.law in ("regressor", "computed_torque"):
        _check_regressor(pspec, spec.law)
        return REGRESSORS[pspec.regressor](plant, spec, fixed=spec.law == "computed_torque")
    holonomic = pspec.kind != "nonholonomic"  # a mobile plant's law is Theorem 3.1's on zeta
    suffix = "L" if holonomic else "R"
    a = spec.adaptation
    gravity = a.bound("GR") is not None or (a.bound("Theta") is not None and holonomic)
    letters = ("M", "C", "G") if holonomic else ("M", "C") + (("G",) if gravity else ())
    position, velocity = fuzzy_inputs(pspec, task, spec)
    n_out, kappa = _outputs(pspec), len(pspec.free)
    rules_m = int(np.prod([len(s) for _, s in position], dtype=float))
    rules_c = rules_m * int(np.prod([len(s) for _, s in velocity] or [1], dtype=float))
    weights = n_out * (kappa * rules_m + kappa * rules_c + rules_m)
    if weights > MAX_WEIGHTS:
        raise spec_error(spec.source, "controller.partition", f"{rules_m} position x "
                         f"{rules_c // max(rules_m, 1)} velocity rules give {weights:.3g} weights "
                         f"on plant {pspec.name!r}, above the limit of {MAX_WEIGHTS:.0e}: use "
                         "fewer sets or fewer inputs")
    joint = None
    if a.bound("Theta") is not None:
        per_block = [g for g, _ in a.bounds if g[:1] in "MCG" and len(g) == 2]
        if per_block:
            raise spec_error(spec.source, "controller.adaptation.bounds", f"give either Theta "
                             f"(one group over all weights) or per-block bounds, not both "
                             f"(Theta and {per_block})")
        joint = BlockSpec(a.gamma, _projection(spec, a.bound("Theta")))
        blocks = {b: joint for b in letters}
    else:
        blocks = {b: BlockSpec(a.gamma, _projection(spec, _need_bound(spec, b + suffix, pspec)))
                  for b in letters}
    kind = PartitionedRBFApproximator if spec.law == "rbf" else PartitionedFuzzyApproximator
    try:
        return kind(
            n_out=n_out, n_free=len(pspec.free),
            position_sets=position, velocity_sets=velocity, blocks=blocks, joint=joint,
            suffix=suffix)
    except ValueError as err:
        raise spec_error(spec.source, "controller.partition", str(err)) from None


def _outputs(pspec: PlantSpec) -> int:
    """Outputs of the fuzzy approximator: F of (18) on every joint (holonomic), H of (47) on
    each free coordinate (nonholonomic), F on every actuated coordinate zeta (mobile: one
    actuator each)."""
    if pspec.kind == "mobile":
        return len(pspec.actuators)
    return len(pspec.joints) if pspec.kind == "holonomic" else len(pspec.free)


def _check_regressor(pspec: PlantSpec, law: str) -> None:
    if pspec.regressor is None:
        raise spec_error(pspec.source, "plant.regressor", f"plant {pspec.name!r} supplies no "
                         f"regressor, so the {law!r} controller is not available")
    if pspec.kind == "mobile":
        raise spec_error(pspec.source, "plant.regressor", f"plant {pspec.name!r} is mobile: the "
                         "built-in regressors fit an arm or a rolling base, not both at once")
    if pspec.regressor not in REGRESSORS:
        raise spec_error(pspec.source, "plant.regressor", f"unknown regressor "
                         f"{pspec.regressor!r}; known: {', '.join(REGRESSORS)}")


# Laws that need the plant's regressor (plant.regressor).
NEEDS_REGRESSOR = ("regressor", "computed_torque")


def available_laws(plant: PlantSpec) -> list[str]:
    """Built-in laws that can run on ``plant``, in :data:`LAWS` order (``regressor`` and
    ``computed_torque`` only where it supplies a regressor)."""
    return [law for law in LAWS if law not in NEEDS_REGRESSOR or plant.regressor]


ENGINES = ("compiled", "reference")


def build_controller(plant, task: TaskSpec, spec: ControllerSpec, *, engine: str = "compiled"):
    """The controller of ``spec`` for a built ``plant`` and ``task``.

    ``plant`` is a built plant (:func:`afc_mj.physics.build.build_plant`): its ``info``
    gives the sizes, ``free_index``, the control period and ``B``. ``engine``:
    ``"reference"`` is the readable numpy law of :mod:`afc_mj.control.laws`; ``"compiled"``
    (default) the same law on the numba kernels (:mod:`afc_mj.control.compiled`), equal to
    it up to summation order.
    """
    if engine not in ENGINES:
        raise SpecError(f"{engine}: --engine: expected one of {', '.join(ENGINES)}")
    ctrl = _reference_controller(plant, task, spec)
    if engine == "compiled":
        from .compiled import compile_controller

        if isinstance(ctrl, MobileController):  # the law on zeta compiled, the map around it not
            return MobileController(zeta=ctrl.zeta, inner=compile_controller(ctrl.inner),
                                    RtB_inv=ctrl.RtB_inv)
        return compile_controller(ctrl)
    return ctrl


def _mobile_controller(plant, spec: ControllerSpec, approximator, options) -> MobileController:
    """Theorem 3.1's law on the actuated coordinates zeta (the ones the actuators drive, rows
    of ``B``), inside ``tau = (R^T B)^{-1} u`` (:class:`MobileController`)."""
    info = plant.info
    zeta = np.flatnonzero(np.abs(info.B).sum(axis=1) > 0)
    RtB = info.B[zeta]  # R[zeta] = I
    if RtB.shape[0] != RtB.shape[1] or np.linalg.matrix_rank(RtB) < len(zeta):
        raise SpecError(f"{plant.spec.source}: plant.actuators: R^T B is not square and "
                        "invertible (one motor per actuated coordinate)")
    free = [list(zeta).index(i) for i in info.free_index]
    force = ForceFeedback(spec.gains.k_lambda, mode=spec.force_mode)
    inner = HolonomicController(free=free, gains=spec.gains, force=force, n=len(zeta),
                                n_rows=info.n_lambda, approximator=approximator,
                                dt=info.control_dt, **options)
    return MobileController(zeta=zeta, inner=inner, RtB_inv=np.linalg.inv(RtB))


def _reference_controller(plant, task: TaskSpec, spec: ControllerSpec):
    info = plant.info
    approximator = make_approximator(plant, task, spec)
    options = {
        "theta_init": (TRUE_PARAMETERS[plant.spec.regressor](plant)
                       if spec.law == "computed_torque" else None),
        "sliding": spec.sliding if spec.law == "sliding_mode" else None,
    }
    if plant.spec.kind == "holonomic":
        force = ForceFeedback(spec.gains.k_lambda, mode=spec.force_mode)
        return HolonomicController(free=info.free_index, gains=spec.gains, force=force, n=info.n,
                                   n_rows=info.n_lambda, approximator=approximator,
                                   dt=info.control_dt, **options)
    if plant.spec.kind == "mobile":
        return _mobile_controller(plant, spec, approximator, options)
    RtB = info.B[list(info.free_index)]
    try:
        RtB_inv = np.linalg.inv(RtB)
    except np.linalg.LinAlgError:
        raise SpecError(f"{plant.spec.source}: plant.actuators: R^T B is singular") from None
    return NonholonomicController(free=info.free_index, gains=spec.gains,
                                  approximator=approximator, dt=info.control_dt, RtB_inv=RtB_inv,
                                  **options)
