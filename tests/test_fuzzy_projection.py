"""Fuzzy bases (Lemma 2.1, Sec. VI), the partitioned approximator (Sec. V) and the
projection laws (22)/(35): pure numpy, no MuJoCo."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

from afc_mj import paper
from afc_mj.control.approximator import BlockSpec, PartitionedFuzzyApproximator
from afc_mj.control.build import make_approximator
from afc_mj.control.fuzzy import FuzzyPartition, Membership, grid_basis
from afc_mj.control.projection import HardProjection, SmoothProjection, euler_step
from afc_mj.control.regressors import ArmRegressor
from afc_mj.physics.arm import ArmParameters
from afc_mj.physics.build import build_plant
from afc_mj.run.commands import bundled_plant


def _partition(spec, side: str) -> FuzzyPartition:
    return FuzzyPartition(dict(getattr(spec, side))[next(iter(dict(getattr(spec, side))))].memberships)


def example1_position_sets() -> FuzzyPartition:
    return _partition(paper.EXAMPLE1_PARTITION, "position")


def example1_velocity_sets() -> FuzzyPartition:
    return _partition(paper.EXAMPLE1_PARTITION, "velocity")


def example2_heading_sets() -> FuzzyPartition:
    return _partition(paper.EXAMPLE2_PARTITION, "position")


def example2_heading_rate_sets() -> FuzzyPartition:
    return _partition(paper.EXAMPLE2_PARTITION, "velocity")


def _case_approximator(name: str):
    case = paper.case(name)
    plant = build_plant(bundled_plant(case.plant), check=False)
    return make_approximator(plant, case.task, case.controller)

# Sums of a handful of O(1) normalized terms: a few ulps of 1.
SUM_TOL = 1e-12

PAPER_SETS = {
    "example1_position": example1_position_sets,
    "example1_velocity": example1_velocity_sets,
    "example2_heading": example2_heading_sets,
    "example2_heading_rate": example2_heading_rate_sets,
}


def _paper_position_memberships(x: float) -> np.ndarray:
    """mu_{A_1^1..5}(q^1), typed from Sec. VI, Example 1."""
    return np.array([
        1 / (1 + np.exp(5 * (x + 2))),
        np.exp(-2 * (x + 1) ** 2),
        np.exp(-2 * x**2),
        np.exp(-2 * (x - 1) ** 2),
        1 / (1 + np.exp(-5 * (x - 2))),
    ])


def _paper_velocity_memberships(x: float) -> np.ndarray:
    """mu_{A_2^1..3}(qdot^1), typed from Sec. VI, Example 1."""
    return np.array([
        1 / (1 + np.exp(5 * (x + 1))),
        np.exp(-(x**2)),
        1 / (1 + np.exp(-5 * (x - 1))),
    ])


class TestFuzzyPartitions:
    # The overflow warning is the subject of test_basis_is_warning_free, not of this test.
    @pytest.mark.filterwarnings("ignore:overflow encountered in exp:RuntimeWarning")
    @pytest.mark.parametrize("make", PAPER_SETS.values(), ids=PAPER_SETS.keys())
    def test_basis_sums_to_one(self, make):
        fs = make()
        rng = np.random.default_rng(0)
        points = np.concatenate([np.linspace(-6.0, 6.0, 241), rng.uniform(-10, 10, 500)])
        for x in points:
            b = fs.basis(x)
            assert b.shape == (len(fs),)
            assert np.all(b >= 0)
            assert abs(b.sum() - 1.0) < SUM_TOL, f"x = {x}"

    @pytest.mark.parametrize("make", PAPER_SETS.values(), ids=PAPER_SETS.keys())
    def test_basis_is_warning_free(self, make):
        # The basis is evaluated every control step; an input ten units from the centres (a
        # large transient, or a diverging run) must not raise floating-point warnings (they
        # become errors under `python -W error` / `filterwarnings = error`).
        fs = make()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            for x in np.linspace(-10.0, 10.0, 81):
                fs.basis(x)

    @pytest.mark.parametrize(
        "make, formula",
        [(example1_position_sets, _paper_position_memberships),
         (example1_velocity_sets, _paper_velocity_memberships)],
        ids=["position_A1", "velocity_A2"],
    )
    def test_example1_sets_are_the_printed_formulas(self, make, formula):
        fs = make()
        for x in np.linspace(-4.0, 4.0, 161):
            # Same elementary functions evaluated in a different order: rounding only.
            np.testing.assert_allclose(fs.membership(x), formula(x), rtol=1e-12, atol=1e-300)
            # Membership.__call__ (scalar path) agrees with the vectorized FuzzyPartition path.
            np.testing.assert_allclose([m(x) for m in fs.memberships], fs.membership(x),
                                       rtol=1e-12, atol=1e-300)

    def test_uniform_reproduces_example1_position_sets(self):
        uniform = FuzzyPartition.uniform(-2.0, 2.0, 5)
        paper = example1_position_sets()
        assert len(uniform) == len(paper) == 5
        got = [(m.shape, m.center, m.slope) for m in uniform.memberships]
        # centres -2..2, shoulders with slope -5 / +5, gaussians with slope 2 (Remark 6.1).
        assert got == [("sigmoid", -2.0, -5.0), ("gaussian", -1.0, 2.0), ("gaussian", 0.0, 2.0),
                       ("gaussian", 1.0, 2.0), ("sigmoid", 2.0, 5.0)]
        assert got == [(m.shape, m.center, m.slope) for m in paper.memberships]

    def test_uniform_reproduces_example1_velocity_sets(self):
        # Documented: Example 1's qdot^1 sets are uniform(-1, 1, 3, gaussian_scale=1).
        uniform = FuzzyPartition.uniform(-1.0, 1.0, 3, gaussian_scale=1.0)
        got = [(m.shape, m.center, m.slope) for m in uniform.memberships]
        assert got == [("sigmoid", -1.0, -5.0), ("gaussian", 0.0, 1.0), ("sigmoid", 1.0, 5.0)]
        assert got == [(m.shape, m.center, m.slope) for m in example1_velocity_sets().memberships]

    def test_uniform_scales_with_spacing(self):
        # h = 0.5: gaussian slope 2 / h^2 = 8, shoulder slope 5 / h = 10.
        fs = FuzzyPartition.uniform(-1.0, 1.0, 5)
        assert [m.slope for m in fs.memberships] == [-10.0, 8.0, 8.0, 8.0, 10.0]

    @pytest.mark.parametrize(
        "args, match",
        [((2.0, -2.0, 5), r"low < high"), ((0.0, float("nan"), 5), r"low < high"),
         ((-2.0, 2.0, 1), r"at least 2 sets")],
        ids=["reversed", "nan", "one_set"],
    )
    def test_uniform_rejects_bad_input(self, args, match):
        with pytest.raises(ValueError, match=match):
            FuzzyPartition.uniform(*args)

    @pytest.mark.parametrize(
        "kwargs, match",
        [(dict(shape="triangle", center=0.0, slope=1.0), "shape"),
         (dict(shape="gaussian", center=0.0, slope=-1.0), "positive"),
         (dict(shape="sigmoid", center=0.0, slope=0.0), "nonzero"),
         (dict(shape="sigmoid", center=float("inf"), slope=1.0), "finite")],
        ids=["unknown_shape", "negative_gaussian", "zero_slope", "infinite_center"],
    )
    def test_membership_rejects_bad_parameters(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            Membership(**kwargs)


def _slow_grid_basis(sets, x):
    """The normalized basis of Lemma 2.1 over the full rule grid, with explicit loops."""
    weights = []
    for rule in itertools.product(*(range(len(s)) for s in sets)):
        w = 1.0
        for s, i, xi in zip(sets, rule, x, strict=True):
            w *= s.memberships[i](xi)
        weights.append(w)
    weights = np.array(weights)
    return weights / weights.sum()


class TestGridBasis:
    @pytest.mark.parametrize(
        "makers",
        [(example1_position_sets,),
         (example1_position_sets, example1_velocity_sets),
         (example2_heading_sets, example2_heading_rate_sets, example1_velocity_sets)],
        ids=["one_input", "example1_q_qdot", "three_inputs"],
    )
    def test_equals_normalized_product_over_rule_grid(self, makers):
        sets = [m() for m in makers]
        rng = np.random.default_rng(1)
        for _ in range(200):
            x = rng.uniform(-3.0, 3.0, size=len(sets))
            fast = grid_basis(sets, x)
            # Same products, summed in another order: rounding only.
            np.testing.assert_allclose(fast, _slow_grid_basis(sets, x), rtol=1e-12, atol=1e-15)
            assert abs(fast.sum() - 1.0) < SUM_TOL

    def test_wrong_number_of_inputs_raises(self):
        with pytest.raises(ValueError):
            grid_basis([example1_position_sets(), example1_velocity_sets()], [0.0])


class TestExample1Approximator:
    @pytest.fixture
    def approx(self) -> PartitionedFuzzyApproximator:
        return _case_approximator("case2")

    def test_sizes(self, approx):
        assert approx.n_params == 50
        assert approx.rule_count == 25  # Remark 6.1: 5 + 15 + 5 rules
        names = [g.name for g in approx.groups]
        assert names == ["ML", "CL", "GL"]
        sizes = [g.index.stop - g.index.start for g in approx.groups]
        assert sizes == [10, 30, 10]
        # The groups tile theta in order, without gaps.
        assert [g.index.start for g in approx.groups] == [0, 10, 40]
        Y = approx.regressor(np.array([0.3]), np.array([-0.2]), np.array([1.0]), np.array([1.0]))
        assert Y.shape == (2, 50)

    def test_group_adaptation_settings_are_the_papers(self, approx):
        # Sec. VI: gamma = 10 for every block, M_theta = 200 / 400 / 200, delta = 10.
        for g, bound in zip(approx.groups, (200.0, 400.0, 200.0), strict=True):
            assert g.gamma == 10.0
            assert isinstance(g.projection, SmoothProjection)
            assert (g.projection.bound, g.projection.delta) == (bound, 10.0)

    def test_regressor_equals_papers_block_formulas(self, approx):
        rng = np.random.default_rng(2)
        for _ in range(100):
            q1, qd1, z1, z2 = rng.uniform(-3.0, 3.0, size=4)
            mu_m = _paper_position_memberships(q1)
            y_m = mu_m / mu_m.sum()                        # y_m1..y_m5 with D_M
            mu_c = np.kron(mu_m, _paper_velocity_memberships(qd1))
            y_c = mu_c / mu_c.sum()                        # 15 rules R_fC^{ij}, j fastest
            Y_ML = np.kron(np.eye(2), z1 * y_m[None, :])   # [[Y_m, 0], [0, Y_m]]
            Y_CL = np.kron(np.eye(2), z2 * y_c[None, :])
            Y_GL = np.kron(np.eye(2), y_m[None, :])        # [[Y_g, 0], [0, Y_g]]
            expected = np.hstack([Y_ML, Y_CL, Y_GL])
            got = approx.regressor(np.array([q1]), np.array([qd1]), np.array([z1]),
                                   np.array([z2]))
            # Same closed forms, different evaluation order: rounding of O(3) entries.
            np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)

    def test_regressor_is_linear_in_zeta(self, approx):
        q1, qd1 = np.array([0.7]), np.array([0.4])
        Y1 = approx.regressor(q1, qd1, np.array([1.0]), np.array([0.0]))
        Y2 = approx.regressor(q1, qd1, np.array([0.0]), np.array([1.0]))
        Y0 = approx.regressor(q1, qd1, np.array([0.0]), np.array([0.0]))
        Yab = approx.regressor(q1, qd1, np.array([2.5]), np.array([-1.5]))
        # Y = zeta1 Y_M' + zeta2 Y_C' + Y_G: exact up to rounding.
        np.testing.assert_allclose(Yab, 2.5 * (Y1 - Y0) - 1.5 * (Y2 - Y0) + Y0, atol=1e-14)


def _loop_regressor(pos, vel, n_out, n_free, q1, qd1, z1, z2):
    """``[Y_M Y_C Y_G]`` of the approximator docstring / (51)-(53), with plain loops.

    Column order: block, then zeta index k, then output i, then rule (first input slowest).
    """
    def rule_weights(inputs):
        """inputs: (value, FuzzyPartition) pairs, first input slowest in the rule order."""
        w = []
        for rule in itertools.product(*(range(len(s)) for _, s in inputs)):
            prod = 1.0
            for (x, s), r in zip(inputs, rule, strict=True):
                prod *= s.memberships[r](x)
            w.append(prod)
        w = np.array(w)
        return w / w.sum()

    position_inputs = [(q1[idx], s) for idx, s in pos]
    velocity_inputs = [(qd1[idx], s) for idx, s in vel]
    y_m = rule_weights(position_inputs)
    y_c = rule_weights(position_inputs + velocity_inputs)
    cols = []
    for zeta, y in ((z1, y_m), (z2, y_c)):
        for k in range(n_free):
            for i in range(n_out):
                for r in range(len(y)):
                    col = np.zeros(n_out)
                    col[i] = zeta[k] * y[r]
                    cols.append(col)
    for i in range(n_out):
        for r in range(len(y_m)):
            col = np.zeros(n_out)
            col[i] = y_m[r]
            cols.append(col)
    return np.array(cols).T


class TestGeneralApproximator:
    """kappa = 2 free coordinates, n_out = 3 outputs, two position inputs."""

    @pytest.fixture
    def setup(self):
        pos = [(0, example1_position_sets()), (1, FuzzyPartition.uniform(-1.0, 1.0, 3))]
        vel = [(1, example1_velocity_sets())]
        blocks = {b: BlockSpec(1.0 + i, SmoothProjection(10.0 * (i + 1), 1.0))
                  for i, b in enumerate("MCG")}
        approx = PartitionedFuzzyApproximator(n_out=3, n_free=2, position_sets=pos,
                                              velocity_sets=vel, blocks=blocks)
        return approx, pos, vel

    def test_sizes(self, setup):
        approx, _, _ = setup
        r_m, r_c = 5 * 3, 5 * 3 * 3
        assert (approx.rules_m, approx.rules_c) == (r_m, r_c)
        assert approx.n_params == 2 * 3 * r_m + 2 * 3 * r_c + 3 * r_m
        assert approx.rule_count == r_m + r_c + r_m
        assert [g.gamma for g in approx.groups] == [1.0, 2.0, 3.0]

    def test_regressor_equals_plain_loops(self, setup):
        approx, pos, vel = setup
        rng = np.random.default_rng(3)
        for _ in range(30):
            q1, qd1, z1, z2 = (rng.uniform(-2.0, 2.0, size=2) for _ in range(4))
            got = approx.regressor(q1, qd1, z1, z2)
            expected = _loop_regressor(pos, vel, 3, 2, q1, qd1, z1, z2)
            assert got.shape == expected.shape == (3, approx.n_params)
            # Same products in another order: rounding only.
            np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)

    def test_joint_group(self):
        spec = BlockSpec(5.0, SmoothProjection(1.0, 1.0))
        approx = PartitionedFuzzyApproximator(
            n_out=2, n_free=1, position_sets=[(0, example1_position_sets())],
            velocity_sets=[(0, example1_velocity_sets())],
            blocks={"M": spec, "C": spec}, joint=spec)
        assert len(approx.groups) == 1
        assert approx.groups[0].index == slice(0, approx.n_params)
        assert approx.n_params == 10 + 30

    @pytest.mark.parametrize(
        "kwargs, match",
        [(dict(blocks={"X": None}), "subset of M, C, G"),
         (dict(blocks={}), "nonempty"),
         (dict(position_sets=[(2, example1_position_sets())]), "not a free coordinate"),
         (dict(velocity_sets=[]), "C block needs fuzzy sets"),
         (dict(n_out=0), "must be >= 1")],
        ids=["unknown_block", "no_block", "bad_index", "C_without_velocity", "no_output"],
    )
    def test_bad_configuration(self, kwargs, match):
        spec = BlockSpec(1.0, SmoothProjection(1.0, 1.0))
        base = dict(n_out=2, n_free=1, position_sets=[(0, example1_position_sets())],
                    velocity_sets=[(0, example1_velocity_sets())],
                    blocks={"M": spec, "C": spec, "G": spec})
        base.update(kwargs)
        with pytest.raises(ValueError, match=match):
            PartitionedFuzzyApproximator(**base)


def test_case5_regressor_is_exact_for_the_true_masses():
    """Remark 3.5: Y(q1, qd1, zeta1, zeta2) [m1, m2] = M L zeta1 + C L zeta2 + G on the circle."""
    params = ArmParameters()
    reg = _case_approximator("case5")
    assert isinstance(reg, ArmRegressor)
    rng = np.random.default_rng(4)
    L = np.array([1.0, 0.0])
    for _ in range(100):
        q1, qd1, z1, z2 = rng.uniform(-3.0, 3.0, size=4)
        q, qd = np.array([q1, params.q2_star]), np.array([qd1, 0.0])
        F = (params.mass_matrix(q) @ L * z1 + params.coriolis(q, qd) @ L * z2
             + params.gravity(q))
        Y = reg.regressor(np.array([q1]), np.array([qd1]), np.array([z1]), np.array([z2]))
        # Closed forms of O(50) N m regrouped: rounding only.
        np.testing.assert_allclose(Y @ [params.m1, params.m2], F, rtol=1e-12, atol=1e-12)


# --- projection -------------------------------------------------------------------------------

N_SAMPLES = 2000
DIM = 12
BOUND, DELTA = 200.0, 10.0


def _projection_samples(seed: int, radius_sq: tuple[float, float]):
    """theta with ||theta||^2 uniform in ``radius_sq``, random raw updates, theta* in the ball."""
    rng = np.random.default_rng(seed)
    for _ in range(N_SAMPLES):
        direction = rng.normal(size=DIM)
        theta = direction / np.linalg.norm(direction) * np.sqrt(rng.uniform(*radius_sq))
        raw = rng.normal(size=DIM) * 10.0 ** rng.uniform(-3, 3)
        if rng.random() < 0.3:  # purely outward updates, the case projection exists for
            raw = abs(rng.normal()) * theta
        star = rng.normal(size=DIM)
        # ||theta*||^2 <= M, a third of them on the sphere (the worst case).
        star *= np.sqrt(BOUND) / np.linalg.norm(star) * (1.0 if rng.random() < 0.33
                                                          else rng.random() ** (1 / DIM))
        yield theta, raw, star


# Products of O(sqrt(M)) = O(14) vectors with raw updates up to 1e3: rounding ~1e-10 of
# |raw| |theta|; the properties hold with margin 0 in exact arithmetic.
def _round_tol(raw, theta):
    return 1e-12 * (1 + np.linalg.norm(raw)) * (1 + theta @ theta)


class TestSmoothProjection:
    law = SmoothProjection(BOUND, DELTA)

    def test_norm_non_increasing_outside_the_invariant_ball(self):
        checked = 0
        for theta, raw, _ in _projection_samples(5, (BOUND + DELTA, 2 * (BOUND + DELTA))):
            rate, _ = self.law.rate(theta, raw)
            # d/dt ||theta||^2 = 2 theta . thetadot <= 0 once ||theta||^2 >= M + delta.
            assert theta @ rate <= _round_tol(raw, theta)
            checked += 1
        assert checked == N_SAMPLES

    @pytest.mark.parametrize(
        "radius_sq", [(0.0, BOUND), (BOUND, BOUND + DELTA), (BOUND + DELTA, 3 * BOUND)],
        ids=["inside", "boundary_layer", "beyond"])
    def test_lyapunov_term_never_increased(self, radius_sq):
        """(x2^T L^T Y + thetadot^T / gamma) theta_tilde <= 0 with raw = -gamma Y^T L x2."""
        projected = 0
        for theta, raw, star in _projection_samples(6, radius_sq):
            rate, active = self.law.rate(theta, raw)
            removed = raw - rate
            assert removed @ (theta - star) >= -_round_tol(raw, theta)
            projected += active
        if radius_sq[0] >= BOUND:  # non-vacuity: the projection really acted on outward raws
            assert projected > N_SAMPLES // 4
        else:
            assert projected == 0  # inside the ball (35) is the raw law

    def test_continuous_across_the_layer(self):
        rng = np.random.default_rng(7)
        for _ in range(200):
            theta = rng.normal(size=DIM)
            raw = abs(rng.normal()) * theta + 0.1 * rng.normal(size=DIM)
            if raw @ theta <= 0:
                continue
            # At ||theta||^2 = M the correction vanishes (continuity with the raw law) ...
            at_m = theta / np.linalg.norm(theta) * np.sqrt(BOUND * (1 + 1e-12))
            np.testing.assert_allclose(self.law.rate(at_m, raw)[0], raw, atol=1e-9)
            # ... and at ||theta||^2 = M + delta the whole radial part is removed (tangent).
            at_md = theta / np.linalg.norm(theta) * np.sqrt(BOUND + DELTA)
            rate = self.law.rate(at_md, raw)[0]
            assert abs(rate @ at_md) <= _round_tol(raw, at_md)

    def test_euler_random_walk_stays_in_the_ball(self):
        rng = np.random.default_rng(8)
        theta = np.zeros(DIM)
        worst, active = 0.0, 0
        for _ in range(20000):
            # Raw updates biased outward so the walk keeps pressing on the boundary.
            raw = 50.0 * rng.normal(size=DIM) + 20.0 * theta
            theta, was_active = euler_step(theta, raw, self.law, dt=1e-2)
            worst = max(worst, float(theta @ theta))
            active += was_active
        # The rescale lands on the sphere up to rounding of a square root (relative 1e-15).
        assert worst <= (BOUND + DELTA) * (1 + 1e-12)
        assert worst > BOUND  # non-vacuity: the walk reached the boundary layer
        assert active > 0


class TestHardProjection:
    law = HardProjection(BOUND)

    def test_lyapunov_term_never_increased_on_the_sphere(self):
        projected = 0
        for theta, raw, star in _projection_samples(9, (BOUND, BOUND)):
            rate, active = self.law.rate(theta, raw)
            assert (raw - rate) @ (theta - star) >= -_round_tol(raw, theta)
            if active:
                # On the sphere with an outward raw update, (22) is tangent to the sphere.
                assert abs(rate @ theta) <= _round_tol(raw, theta)
            projected += active
        # Sampled norms equal M only up to rounding, so about half of the outward samples
        # sit just inside; still many are projected.
        assert projected > N_SAMPLES // 10

    def test_inside_is_the_raw_law(self):
        for theta, raw, _ in _projection_samples(10, (0.0, 0.99 * BOUND)):
            rate, active = self.law.rate(theta, raw)
            assert not active
            np.testing.assert_array_equal(rate, raw)

    def test_euler_random_walk_stays_in_the_ball(self):
        rng = np.random.default_rng(11)
        theta = np.zeros(DIM)
        worst = 0.0
        for _ in range(20000):
            raw = 50.0 * rng.normal(size=DIM) + 20.0 * theta
            theta, _ = euler_step(theta, raw, self.law, dt=1e-2)
            worst = max(worst, float(theta @ theta))
        # Rounding of the rescale only (see the smooth law's walk).
        assert worst <= BOUND * (1 + 1e-12)
        assert worst > 0.99 * BOUND


@pytest.mark.parametrize(
    "make, match",
    [(lambda: SmoothProjection(0.0, 10.0), r"bound M_theta must be > 0, got 0\.0"),
     (lambda: SmoothProjection(-5.0, 10.0), r"bound M_theta must be > 0, got -5\.0"),
     (lambda: SmoothProjection(float("nan"), 10.0), r"bound M_theta must be > 0, got nan"),
     (lambda: SmoothProjection(200.0, 0.0), r"delta must be > 0, got 0\.0"),
     (lambda: SmoothProjection(200.0, float("nan")), r"delta must be > 0, got nan"),
     (lambda: HardProjection(0.0), r"bound M_theta must be > 0"),
     (lambda: HardProjection(-1.0), r"bound M_theta must be > 0")],
    ids=["smooth_zero_bound", "smooth_negative_bound", "smooth_nan_bound", "zero_delta",
         "nan_delta", "hard_zero_bound", "hard_negative_bound"],
)
def test_invalid_projection_parameters(make, match):
    with pytest.raises(ValueError, match=match):
        make()
