"""The compiled control path (``afc_mj.control.kernels`` via ``afc_mj.control.compiled``)
against the numpy reference classes, side by side on random observation sequences.

No MuJoCo: controllers are built directly and fed random observations (random q, qd,
lambda with a NaN "no measurement yet" at the first step, random J, L and references), so the
compiled and reference controllers see exactly the same inputs every step.
"""

from __future__ import annotations

import numpy as np
import pytest

from afc_mj.control import kernels as K
from afc_mj.control.approximator import BlockSpec, PartitionedFuzzyApproximator
from afc_mj.control.compiled import compile_controller
from afc_mj.control.force import ForceFeedback
from afc_mj.control.fuzzy import FuzzyPartition, Membership, grid_basis
from afc_mj.control.laws import HolonomicController, NonholonomicController
from afc_mj.control.projection import HardProjection, SmoothProjection, euler_step
from afc_mj.control.regressors import ArmRegressor, DiagonalInertiaRegressor
from afc_mj.protocols import Observation
from afc_mj.specs.controller import Gains

# Tolerance of compiled vs reference. Both evaluate the same formulas; elementwise steps
# round identically, but the sums the reference leaves to BLAS/numpy (``Y @ theta``,
# ``theta @ theta``, ``J.T @ lambda_c``, ``L @ xbar2``; BLAS uses FMA and blocked orders) are
# sequential loops in the kernels, and numpy's exp differs from libm's by up to 1 ulp. Each
# entry is a sum of at most a few thousand terms of magnitude <~ 1e2, so one step differs by
# <~ 1e-13 absolute (ATOL, for entries near a cancellation) and a few 1e-16 relative; over
# 300 steps of the adaptation (a contraction-free but bounded map) these accumulate at most
# linearly, ~1e-13 relative. RTOL = 1e-10 leaves three orders of margin, while a wrong sign,
# index or coefficient in a kernel changes results at 1e-3 or more.
RTOL, ATOL = 1e-10, 1e-12
STEPS = 300
DT = 1e-3
# ||theta_g||^2 within this relative distance of a hard bound M: "on the sphere" (below).
ON_SPHERE = 1e-12


# --- random builders ---------------------------------------------------------------------------


def _partition(rng, count: int) -> FuzzyPartition:
    ms = []
    for _ in range(count):
        center = float(rng.uniform(-1.5, 1.5))
        if rng.random() < 0.5:
            ms.append(Membership("sigmoid", center, float(rng.choice([-1, 1]) * rng.uniform(1, 6))))
        else:
            ms.append(Membership("gaussian", center, float(rng.uniform(0.5, 4))))
    return FuzzyPartition(ms)


def _projection(rng, kind: str, saturate: bool):
    bound = float(rng.uniform(0.05, 0.5)) if saturate else 1e6
    if kind == "smooth":
        return SmoothProjection(bound, float(rng.uniform(0.02, 0.2)) if saturate else 10.0)
    return HardProjection(bound)


def _fuzzy(rng, n_out: int, n_free: int, *, suffix: str, saturate: bool, joint: bool,
           kinds: tuple[str, ...] = ("smooth", "hard")) -> PartitionedFuzzyApproximator:
    """Random partitions: 1-2 position inputs, 0-2 velocity inputs, 1-4 sets each."""
    pos = [(int(rng.integers(n_free)), _partition(rng, int(rng.integers(1, 5))))
           for _ in range(int(rng.integers(1, 3)))]
    vel = [(int(rng.integers(n_free)), _partition(rng, int(rng.integers(1, 5))))
           for _ in range(int(rng.integers(0, 3)))]
    letters = [b for b in "MCG" if (b != "C" or vel) and rng.random() < 0.75] or ["M"]

    def spec() -> BlockSpec:
        gamma = float(rng.uniform(50, 300)) if saturate else float(rng.uniform(1, 20))
        return BlockSpec(gamma, _projection(rng, str(rng.choice(kinds)), saturate))

    blocks = {b: spec() for b in letters}
    return PartitionedFuzzyApproximator(n_out=n_out, n_free=n_free, position_sets=pos,
                                        velocity_sets=vel, blocks=blocks,
                                        joint=spec() if joint else None, suffix=suffix)


def _gains(rng) -> Gains:
    return Gains(p=float(rng.uniform(0.5, 5)), k0=float(rng.uniform(1, 30)),
                 k_lambda=float(rng.uniform(0, 50)))


def _holonomic(rng, approximator, n: int, kappa: int, mode: str) -> HolonomicController:
    gains = _gains(rng)
    free = rng.permutation(n)[:kappa]
    return HolonomicController(free=free, gains=gains, force=ForceFeedback(gains.k_lambda, mode=mode),
                               n=n, n_rows=n - kappa, approximator=approximator, dt=DT)


def _nonholonomic(rng, approximator, n: int, kappa: int, RtB_inv=None) -> NonholonomicController:
    free = rng.permutation(n)[:kappa]
    return NonholonomicController(free=free, gains=_gains(rng), approximator=approximator, dt=DT,
                                  RtB_inv=RtB_inv)


def _observations(rng, n: int, kappa: int, m: int, steps: int = STEPS) -> list[Observation]:
    """Random observations; lambda is NaN at the first step and partly NaN mid-run."""
    out = []
    for k in range(steps):
        lam = 5 * rng.standard_normal(m)
        if k == 0:
            lam[:] = np.nan
        elif k == steps // 2 and m:
            lam[0] = np.nan
        out.append(Observation(
            t=k * DT, q=rng.standard_normal(n), qd=rng.standard_normal(n), lam=lam,
            q_ref=rng.standard_normal(kappa), qd_ref=rng.standard_normal(kappa),
            qdd_ref=rng.standard_normal(kappa), lambda_d=rng.standard_normal(m),
            J=rng.standard_normal((m, n)), L=rng.standard_normal((n, kappa))))
    return out


# --- side-by-side runner -----------------------------------------------------------------------


def _raw_updates(ref, obs) -> np.ndarray:
    """``-gamma Y^T v`` per group for the reference's state, computed from its public parts."""
    free, p = ref.free, ref.gains.p
    q1, qd1 = obs.q[free], obs.qd[free]
    xbar1 = q1 - obs.q_ref
    xbar2 = qd1 - obs.qd_ref + p * xbar1
    zeta1 = obs.qdd_ref - p * (qd1 - obs.qd_ref)
    zeta2 = obs.qd_ref - p * xbar1
    Y = ref.approximator.regressor(q1, qd1, zeta1, zeta2)
    v = obs.L @ xbar2 if isinstance(ref, HolonomicController) else xbar2
    grad = Y.T @ v
    raw = np.empty_like(grad)
    for g in ref.groups:
        raw[g.index] = -g.gamma * grad[g.index]
    return raw


def _hard_candidates(theta: np.ndarray, raw: np.ndarray, bound: float):
    """The two possible Euler steps of (22) from a theta on the sphere ||theta||^2 = M."""
    out = []
    for rate in (raw, raw - (raw @ theta) / (theta @ theta) * theta):
        new = theta + DT * rate
        norm_sq = new @ new
        out.append(new * np.sqrt(bound / norm_sq) if norm_sq > bound else new)
    return out


def _run_side_by_side(ref, comp, observations) -> dict[str, int]:
    """Step both controllers through ``observations`` asserting equal outputs and state.

    Hard projection on its sphere: the Euler step's rescale leaves ``||theta||^2`` within a
    few ulps of ``M``, so whether the next step of (22) projects (``||theta||^2 >= M``) is
    decided by the last bit of ``||theta||^2``, which BLAS and the kernel's loop round
    differently. Both branches are valid Euler steps of the law and both keep theta on the
    sphere and report the projection active, but they differ by O(dt^2) in theta. On such
    steps each group's compiled theta must equal one of the two branches computed here
    (and so must the reference's), and is then resynchronized to the reference's.
    """
    stats = {"steps": 0, "active": 0, "on_sphere": 0, "other_branch": 0, "fill": 0.0}
    for obs in observations:
        edges = []
        if ref.approximator is not None:
            for k, g in enumerate(ref.groups):
                th = ref.theta[g.index]
                if (isinstance(g.projection, HardProjection)
                        and abs(th @ th - g.projection.bound) <= ON_SPHERE * g.projection.bound):
                    edges.append(k)
            if edges:
                raw = _raw_updates(ref, obs)
                cands = {k: _hard_candidates(ref.theta[ref.groups[k].index].copy(),
                                             raw[ref.groups[k].index], ref.groups[k].projection.bound)
                         for k in edges}
        tau_ref = ref.control(obs)
        tau = comp.control(obs)
        np.testing.assert_allclose(tau, tau_ref, rtol=RTOL, atol=ATOL)
        for k in edges:
            index = ref.groups[k].index
            new_ref, new = ref.theta[index], comp.theta[index]
            if np.allclose(new, new_ref, rtol=RTOL, atol=ATOL):
                continue
            stats["other_branch"] += 1
            for x in (new, new_ref):
                assert any(np.allclose(x, c, rtol=RTOL, atol=ATOL) for c in cands[k])
            comp.theta[index] = new_ref
        stats["on_sphere"] += bool(edges)
        np.testing.assert_allclose(comp.theta, ref.theta, rtol=RTOL, atol=ATOL)
        d_ref, d = ref.diagnostics(), comp.diagnostics()
        assert d.keys() == d_ref.keys()
        if "projection_active" in d:
            np.testing.assert_array_equal(d["projection_active"], d_ref["projection_active"])
            assert d["projection_active"].dtype == d_ref["projection_active"].dtype
            np.testing.assert_allclose(d["theta_norm_sq"], d_ref["theta_norm_sq"], rtol=RTOL, atol=ATOL)
            stats["active"] += bool(d["projection_active"].any())
            radius_sq = np.array([g.projection.radius_sq for g in ref.groups])
            stats["fill"] = max(stats["fill"], float(np.max(d_ref["theta_norm_sq"] / radius_sq)))
        if "lambda_c" in d:
            # Elementwise arithmetic only: bit-identical.
            np.testing.assert_array_equal(d["lambda_c"], d_ref["lambda_c"])
        stats["steps"] += 1
    return stats


def _check_protocol(ref, comp) -> None:
    assert comp.diagnostics_schema == ref.diagnostics_schema
    assert comp.rule_count == ref.rule_count
    np.testing.assert_array_equal(comp.free, ref.free)
    np.testing.assert_array_equal(comp.theta, ref.theta)


# --- fuzzy laws --------------------------------------------------------------------------------


CASES = [(seed, saturate) for seed in range(6) for saturate in (False, True)]


@pytest.mark.parametrize(("seed", "saturate"), CASES)
def test_holonomic_fuzzy_matches_reference(seed, saturate):
    rng = np.random.default_rng([1, seed])
    kappa = int(rng.integers(1, 3))
    n = int(rng.integers(kappa + 1, 4))  # n_out = n in (23); m = n - kappa >= 1
    approx = _fuzzy(rng, n, kappa, suffix="L", saturate=saturate, joint=bool(seed % 2))
    ref = _holonomic(rng, approx, n, kappa, mode=("implicit", "literal")[seed % 3 == 2])
    ref.reset(theta0=0.01 * rng.standard_normal(approx.n_params))
    comp = compile_controller(ref)
    _check_protocol(ref, comp)
    stats = _run_side_by_side(ref, comp, _observations(rng, n, kappa, n - kappa))
    if saturate:
        assert stats["active"] > STEPS // 2


@pytest.mark.parametrize(("seed", "saturate"), CASES)
def test_nonholonomic_fuzzy_matches_reference(seed, saturate):
    rng = np.random.default_rng([2, seed])
    kappa = int(rng.integers(1, 3))
    n = kappa + int(rng.integers(0, 3))
    approx = _fuzzy(rng, kappa, kappa, suffix="R", saturate=saturate, joint=bool(seed % 2))
    RtB_inv = None if seed % 3 == 0 else np.eye(kappa) + 0.3 * rng.standard_normal((kappa, kappa))
    ref = _nonholonomic(rng, approx, n, kappa, RtB_inv)
    comp = compile_controller(ref)
    _check_protocol(ref, comp)
    stats = _run_side_by_side(ref, comp, _observations(rng, n, kappa, 0))
    if saturate:
        assert stats["active"] > STEPS // 2


@pytest.mark.parametrize("kind", ["smooth", "hard"])
@pytest.mark.parametrize("law", ["holonomic", "nonholonomic"])
def test_projection_saturates_like_reference(law, kind):
    """Small bound, large gamma: theta reaches the invariant ball within a few steps and stays
    there, so the projection branch and the rescale onto the ball act on most steps."""
    rng = np.random.default_rng([3, law == "holonomic", kind == "hard"])
    kappa = 2
    n = 3 if law == "holonomic" else 2
    approx = _fuzzy(rng, n, kappa, suffix="L", saturate=True, joint=kind == "hard", kinds=(kind,))
    ref = (_holonomic(rng, approx, n, kappa, "implicit") if law == "holonomic"
           else _nonholonomic(rng, approx, n, kappa))
    comp = compile_controller(ref)
    stats = _run_side_by_side(ref, comp, _observations(rng, n, kappa, n - kappa if law == "holonomic" else 0))
    assert stats["active"] > 0.8 * STEPS
    assert stats["fill"] == pytest.approx(1.0, rel=1e-9)  # theta reached the ball's surface
    if kind == "hard":
        assert stats["on_sphere"] > 0.8 * STEPS
        # The rounding-decided branch differs on some steps but not on most.
        assert stats["other_branch"] < 0.5 * stats["on_sphere"]


def test_reset_matches_reference():
    rng = np.random.default_rng(4)
    approx = _fuzzy(rng, 3, 2, suffix="L", saturate=True, joint=False, kinds=("smooth",))
    ref = _holonomic(rng, approx, 3, 2, "implicit")
    comp = compile_controller(ref)
    obs = _observations(rng, 3, 2, 1, steps=100)
    _run_side_by_side(ref, comp, obs[:50])
    theta0 = 0.01 * rng.standard_normal(approx.n_params)
    ref.reset(theta0)
    comp.reset(theta0)
    np.testing.assert_array_equal(comp.theta, ref.theta)
    _run_side_by_side(ref, comp, obs[50:])
    ref.reset()
    comp.reset()
    np.testing.assert_array_equal(comp.theta, 0.0)
    np.testing.assert_array_equal(comp.diagnostics()["lambda_c"], 0.0)
    _run_side_by_side(ref, comp, obs[:20])


# --- classical regressors ----------------------------------------------------------------------


@pytest.mark.parametrize("saturate", [False, True])
def test_arm_regressor_matches_reference(saturate):
    rng = np.random.default_rng([5, saturate])
    approx = ArmRegressor(l1=float(rng.uniform(0.5, 1.5)), l2=float(rng.uniform(0.5, 1.5)),
                          q2_star=float(rng.uniform(-2, 2)), g=9.81,
                          gamma=300.0 if saturate else 10.0,
                          projection=_projection(rng, "smooth", saturate))
    ref = _holonomic(rng, approx, 2, 1, "implicit")
    comp = compile_controller(ref)
    _check_protocol(ref, comp)
    stats = _run_side_by_side(ref, comp, _observations(rng, 2, 1, 1))
    assert (stats["active"] > STEPS // 2) == saturate


@pytest.mark.parametrize(("kappa", "kind"), [(1, "smooth"), (2, "hard"), (2, "smooth")])
def test_diagonal_regressor_matches_reference(kappa, kind):
    rng = np.random.default_rng([6, kappa, kind == "hard"])
    approx = DiagonalInertiaRegressor(n_free=kappa, gamma=300.0, projection=_projection(rng, kind, True))
    ref = _nonholonomic(rng, approx, 4, kappa)
    comp = compile_controller(ref)
    _check_protocol(ref, comp)
    stats = _run_side_by_side(ref, comp, _observations(rng, 4, kappa, 0))
    assert stats["active"] > STEPS // 2


# --- PD-only laws (Case 4) ---------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["implicit", "literal"])
@pytest.mark.parametrize("kappa", [1, 2])
def test_holonomic_pd_is_bit_identical(kappa, mode):
    """With one constraint row every entry of ``J^T lambda_c`` (and of ``E xbar2``) is a
    single product, so the kernel performs exactly the reference's operations: same bits."""
    rng = np.random.default_rng([7, kappa, mode == "literal"])
    ref = _holonomic(rng, None, kappa + 1, kappa, mode)
    comp = compile_controller(ref)
    _check_protocol(ref, comp)
    for obs in _observations(rng, kappa + 1, kappa, 1):
        np.testing.assert_array_equal(comp.control(obs), ref.control(obs))
        d, d_ref = comp.diagnostics(), ref.diagnostics()
        assert d.keys() == d_ref.keys() == {"lambda_c"}
        np.testing.assert_array_equal(d["lambda_c"], d_ref["lambda_c"])


def test_holonomic_pd_two_rows_within_tolerance():
    """Two constraint rows: numpy hands ``J^T lambda_c`` to BLAS, whose gemv uses FMA, so the
    sum of two products can round differently from the kernel's: equal within tolerance."""
    rng = np.random.default_rng(8)
    ref = _holonomic(rng, None, 3, 1, "implicit")
    comp = compile_controller(ref)
    _run_side_by_side(ref, comp, _observations(rng, 3, 1, 2))


@pytest.mark.parametrize("diagonal", [True, False])
def test_nonholonomic_pd(diagonal):
    """``(R^T B)^{-1} u``: bit-identical for a diagonal matrix (single products); a full one
    goes through BLAS (FMA) in the reference: equal within tolerance."""
    rng = np.random.default_rng([9, diagonal])
    RtB_inv = np.diag(rng.uniform(0.5, 2, 2)) if diagonal else rng.standard_normal((2, 2))
    ref = _nonholonomic(rng, None, 4, 2, RtB_inv)
    comp = compile_controller(ref)
    _check_protocol(ref, comp)
    assert comp.diagnostics() == ref.diagnostics() == {}
    for obs in _observations(rng, 4, 2, 0):
        if diagonal:
            np.testing.assert_array_equal(comp.control(obs), ref.control(obs))
        else:
            np.testing.assert_allclose(comp.control(obs), ref.control(obs), rtol=RTOL, atol=ATOL)


# --- building blocks ---------------------------------------------------------------------------


def test_fuzzy_basis_kernels_match_reference():
    """Memberships, normalized bases (eq. (2)) and the Kronecker grid, to a few ulps (numpy's
    exp and libm's differ by up to 1 ulp)."""
    rng = np.random.default_rng(10)
    for _ in range(50):
        parts = [_partition(rng, int(rng.integers(1, 6))) for _ in range(int(rng.integers(1, 4)))]
        sets = np.array([(K.SIGMOID if m.shape == "sigmoid" else K.GAUSSIAN, m.center, m.slope)
                         for p in parts for m in p.memberships])
        starts = np.cumsum([0] + [len(p) for p in parts])
        inputs = np.array([(j, starts[j], len(p)) for j, p in enumerate(parts)], dtype=np.int64)
        x = 3 * rng.standard_normal(len(parts))
        mu = np.zeros(8)
        K.membership(x[0], sets[:len(parts[0])], mu)
        np.testing.assert_allclose(mu[:len(parts[0])], parts[0].membership(x[0]), rtol=1e-13, atol=0)
        K.basis(x[0], sets[:len(parts[0])], mu)
        np.testing.assert_allclose(mu[:len(parts[0])], parts[0].basis(x[0]), rtol=1e-13, atol=0)
        out = np.zeros(int(np.prod([len(p) for p in parts])))
        assert K.grid_basis(x, inputs, sets, mu, out) == out.size
        np.testing.assert_allclose(out, grid_basis(parts, x), rtol=1e-13, atol=0)


@pytest.mark.parametrize("kind", ["smooth", "hard"])
def test_euler_step_kernel_matches_reference(kind):
    """Inside, outside and on the way out of the ball, away from the knife edge ||theta||^2 = M:
    the projected rate (22)/(35) and the rescale are checked directly."""
    rng = np.random.default_rng([11, kind == "hard"])
    for _ in range(200):
        size = int(rng.integers(1, 20))
        proj = SmoothProjection(1.0, 0.3) if kind == "smooth" else HardProjection(1.0)
        theta = rng.standard_normal(size)
        theta *= np.sqrt(rng.choice([0.5, 0.99, 1.1, 1.25, 1.5])) / np.linalg.norm(theta)
        raw = rng.standard_normal(size) * rng.choice([0.1, 100.0])
        new_ref, active_ref = euler_step(theta, raw, proj, 0.01)
        new = theta.copy()
        active = K.euler_step(new, raw.copy(), K.SMOOTH if kind == "smooth" else K.HARD, proj.bound,
                              getattr(proj, "delta", 0.0), 0.01, np.zeros(size))
        assert active == active_ref
        np.testing.assert_allclose(new, new_ref, rtol=RTOL, atol=ATOL)


# --- unsupported types -------------------------------------------------------------------------


class _CustomApproximator:
    """A user's own approximator: only the reference engine can run it."""

    def __init__(self):
        self.n_params = 2
        self.groups = DiagonalInertiaRegressor(n_free=2, gamma=1.0, projection=HardProjection(1.0)).groups

    def regressor(self, q1, qd1, zeta1, zeta2):
        return np.diag(zeta1**2)


class _TweakedFuzzy(PartitionedFuzzyApproximator):
    """A subclass may override the formulas, so it is not compiled either."""


def test_unknown_approximator_raises_type_error():
    ref = NonholonomicController(free=[0, 1], gains=Gains(), approximator=_CustomApproximator(), dt=DT)
    with pytest.raises(TypeError, match="_CustomApproximator"):
        compile_controller(ref)
    rng = np.random.default_rng(12)
    tweaked = _TweakedFuzzy(n_out=2, n_free=2, position_sets=[(1, _partition(rng, 3))],
                            velocity_sets=[(0, _partition(rng, 2))],
                            blocks={"M": BlockSpec(1.0, HardProjection(1.0))})
    ref = NonholonomicController(free=[0, 1], gains=Gains(), approximator=tweaked, dt=DT)
    with pytest.raises(TypeError, match="_TweakedFuzzy"):
        compile_controller(ref)
    with pytest.raises(TypeError, match="controller type"):
        compile_controller(object())
