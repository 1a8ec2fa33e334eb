"""The paper's cases as data: the only place the numbers of Chang & Chen's Sec. VI live.

Example 1 (two-link arm on a circle, ``models/arm_circle``): Cases 1-5 and Case 2 on the
perturbed surface ``dphi = 0.2 sin 3t``. Example 2 (vertical wheel, ``models/wheel``):
Cases 6 and 7, each with the adaptive fuzzy law and the PD-only and regressor baselines
(the paper runs only the fuzzy law there; the baselines are this benchmark's, with the
same gains). ``tests/test_paper_table.py`` checks every number against the paper.

The plants' physical numbers (masses, lengths, r, g) live in their MJCF files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .control.fuzzy import Membership
from .specs.controller import AdaptationSpec, ControllerSpec, Gains, PartitionSpec, SetsSpec, SlidingSpec
from .specs.task import DisturbanceSpec, InitialState, ReferenceSpec, SurfaceSpec, TaskSpec

SOURCE = "afc_mj/paper.py"
PERIOD = 2 * math.pi  # s, period T of the square-wave disturbances (both examples)

# ----------------------------------------------------------------------------- Example 1

EXAMPLE1_TASK = TaskSpec(
    name="example1",
    reference=ReferenceSpec(amplitude=(1.0,), omega=(1.0,), phase=(0.0,), offset=(0.0,)),  # sin t
    disturbance=DisturbanceSpec(high=(0.5, 0.25), low=(0.0, -0.25), period=PERIOD),  # d1, d2
    lambda_d=(10.0,),
    initial=InitialState(q=(0.0,), qd=(0.0,)),  # q1(0) = qd1(0) = 0; q2(0) on the surface
    duration=20.0,
    source=SOURCE,
)
EXAMPLE1_PERTURBED_TASK = replace(EXAMPLE1_TASK, name="example1_perturbed",
                                  surface=SurfaceSpec(amplitude=0.2, omega=3.0))  # 0.2 sin 3t

EXAMPLE1_PARTITION = PartitionSpec(
    position=(("q1", SetsSpec(memberships=(  # A_1^1 ... A_1^5, Fig. 5(a)
        Membership("sigmoid", -2.0, -5.0, "negative large"),  # 1 / (1 + exp(5 (q1 + 2)))
        Membership("gaussian", -1.0, 2.0, "near -1"),          # exp(-2 (q1 + 1)^2)
        Membership("gaussian", 0.0, 2.0, "near 0"),            # exp(-2 q1^2)
        Membership("gaussian", 1.0, 2.0, "near 1"),            # exp(-2 (q1 - 1)^2)
        Membership("sigmoid", 2.0, 5.0, "positive large"),     # 1 / (1 + exp(-5 (q1 - 2)))
    ))),),
    velocity=(("q1", SetsSpec(memberships=(  # A_2^1 ... A_2^3, Fig. 5(b)
        Membership("sigmoid", -1.0, -5.0, "negative"),         # 1 / (1 + exp(5 (qd1 + 1)))
        Membership("gaussian", 0.0, 1.0, "near 0"),            # exp(-qd1^2)
        Membership("sigmoid", 1.0, 5.0, "positive"),           # 1 / (1 + exp(-5 (qd1 - 1)))
    ))),),
)
# gamma_1m = gamma_1c = gamma_1g = 10, M_theta 200 / 400 / 200, delta = 10, smoothed (35);
# Case 5: gamma_1 = 10, M_theta = 200, delta = 10 with (35).
EXAMPLE1_ADAPTATION = AdaptationSpec(gamma=10.0, projection="smooth", delta=10.0,
                                     bounds=(("ML", 200.0), ("CL", 400.0), ("GL", 200.0),
                                             ("masses", 200.0)))


def _arm(law: str, p: float, k0: float) -> ControllerSpec:
    return ControllerSpec(law=law, gains=Gains(p=p, k0=k0, k_lambda=40.0),
                          adaptation=EXAMPLE1_ADAPTATION, partition=EXAMPLE1_PARTITION,
                          source=SOURCE)


# ----------------------------------------------------------------------------- Example 2

EXAMPLE2_TASK = TaskSpec(
    name="example2",
    reference=ReferenceSpec(amplitude=(1.0, 1.0), omega=(1.0, 1.0), phase=(0.0, math.pi / 2),
                            offset=(0.0, 0.0)),  # theta_d = sin t, phi_d = cos t
    # d1, d2 as in Example 1, d3 = -d2, d4 = -d1 on q = [x, y, theta, phi]
    disturbance=DisturbanceSpec(high=(0.5, 0.25, -0.25, -0.5), low=(0.0, -0.25, 0.25, 0.0),
                                period=PERIOD),
    initial=InitialState(q=(0.0, 0.0), qd=(0.0, 0.0)),  # theta = phi = thetad = phid = 0
    duration=20.0,
    source=SOURCE,
)

EXAMPLE2_PARTITION = PartitionSpec(
    position=(("phi", SetsSpec(memberships=(  # A_3^1 ... A_3^3
        Membership("sigmoid", -1.0, -5.0, "negative"),   # 1 / (1 + exp(5 (phi + 1)))
        Membership("gaussian", 0.0, 1.0, "near zero"),   # exp(-phi^2)
        Membership("sigmoid", 1.0, 5.0, "positive"),     # 1 / (1 + exp(-5 (phi - 1)))
    ))),),
    velocity=(("phi", SetsSpec(memberships=(  # A_4^1, A_4^2
        Membership("sigmoid", -0.5, -1.0, "negative"),   # 1 / (1 + exp(phid + 0.5))
        Membership("sigmoid", 0.5, 1.0, "positive"),     # 1 / (1 + exp(-(phid - 0.5)))
    ))),),
)
# gamma_2 = 10, M_theta = 1600 over all 36 weights, projection (47). The regressor baseline
# (not in the paper) uses the same gamma and bound.
EXAMPLE2_ADAPTATION = AdaptationSpec(gamma=10.0, projection="hard",
                                     bounds=(("Theta", 1600.0), ("inertia", 1600.0)))


# Not the paper's: the sliding_mode baseline's switching term on the wheel (SlidingSpec's rule).
# No gravity; A_R |zeta1| <~ 3 N m (A_R = diag(3, 1)), |R^T d| <= 1 N m: eta = 5 N m (N m of the
# wheel's torques). a_min = I_phi = 1 kg m^2 and k0 = 20: phi = 0.012 rad/s gives
# (20 + 5 / 0.012) 1 ms / 1 = 0.44.
EXAMPLE2_SLIDING = SlidingSpec(eta=5.0, phi=0.012)


def _wheel(law: str, p: float, k0: float) -> ControllerSpec:
    return ControllerSpec(law=law, gains=Gains(p=p, k0=k0), adaptation=EXAMPLE2_ADAPTATION,
                          partition=EXAMPLE2_PARTITION, sliding=EXAMPLE2_SLIDING, source=SOURCE)


# ----------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class PaperCase:
    """One simulated case: the example, the bundled plant, the task and the controller."""

    example: str
    name: str
    description: str
    plant: str
    task: TaskSpec
    controller: ControllerSpec


_LAW_TEXT = {"fuzzy": "adaptive fuzzy (Cor. 4.1)", "pd": "PD part only",
             "regressor": "regressor-adaptive, Theta = [m + I_theta, I_phi]"}

CASES: tuple[PaperCase, ...] = (
    PaperCase("example1", "case1", "adaptive fuzzy, p=1, k0=10", "arm_circle", EXAMPLE1_TASK,
              _arm("fuzzy", 1.0, 10.0)),
    PaperCase("example1", "case2", "adaptive fuzzy, p=2, k0=20", "arm_circle", EXAMPLE1_TASK,
              _arm("fuzzy", 2.0, 20.0)),
    PaperCase("example1", "case3", "adaptive fuzzy, p=4, k0=40", "arm_circle", EXAMPLE1_TASK,
              _arm("fuzzy", 4.0, 40.0)),
    PaperCase("example1", "case4", "robust PD part only, gains of case 2", "arm_circle",
              EXAMPLE1_TASK, _arm("pd", 2.0, 20.0)),
    PaperCase("example1", "case5", "regressor-adaptive (Remark 3.5), gains of case 2",
              "arm_circle", EXAMPLE1_TASK, _arm("regressor", 2.0, 20.0)),
    PaperCase("example1", "case2_perturbed", "case 2 on the surface perturbed by 0.2 sin 3t",
              "arm_circle", EXAMPLE1_PERTURBED_TASK, _arm("fuzzy", 2.0, 20.0)),
    *(PaperCase("example2", f"case{num}_{law}", f"{_LAW_TEXT[law]}, p={p:g}, k0={k0:g}", "wheel",
                EXAMPLE2_TASK, _wheel(law, p, k0))
      for num, p, k0 in ((6, 1.0, 5.0), (7, 2.0, 20.0)) for law in ("fuzzy", "pd", "regressor")),
)

EXAMPLES: dict[str, str] = {
    "example1": "two-link arm on a circle: Cases 1-5 and the perturbed surface (Fig. 5)",
    "example2": "vertical wheel rolling on a plane: Cases 6-7, fuzzy and baselines (Fig. 7)",
}

# The task and controller that `afc-mj run --plant NAME` uses for the paper's plants.
PLANT_DEFAULTS: dict[str, str] = {"arm_circle": "case2", "wheel": "case7_fuzzy"}


def cases(example: str) -> tuple[PaperCase, ...]:
    """The cases of ``example`` in the paper's order."""
    if example not in EXAMPLES:
        raise KeyError(f"unknown example {example!r}; known: {', '.join(EXAMPLES)}")
    return tuple(c for c in CASES if c.example == example)


def case(name: str) -> PaperCase:
    for c in CASES:
        if c.name == name:
            return c
    raise KeyError(f"unknown case {name!r}; known: {', '.join(c.name for c in CASES)}")
