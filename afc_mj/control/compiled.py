"""Compiled controllers: the reference laws of :mod:`afc_mj.control.laws` run by the numba
kernels of :mod:`afc_mj.control.kernels`.

:func:`compile_controller` takes a built :class:`~afc_mj.control.laws.HolonomicController`
(Theorem 3.1, eq. (23)) or :class:`~afc_mj.control.laws.NonholonomicController` (Corollary
4.1, eqs. (47)-(48)) and copies every parameter it uses (the fuzzy partitions and block
layout of a :class:`~afc_mj.control.approximator.PartitionedFuzzyApproximator` or of the RBF
network :class:`~afc_mj.control.approximator.PartitionedRBFApproximator`, or an
:class:`~afc_mj.control.regressors.ArmRegressor` /
:class:`~afc_mj.control.regressors.DiagonalInertiaRegressor`, or none; the parameter
groups' slices, gains and projections; ``p``, ``k0``, ``dt``, ``E``, ``(R^T B)^{-1}``, the
force feedback's ``k_lambda`` and mode, the sliding-mode term's ``eta``, ``phi``, the reset
weights ``theta_init``) into arrays, together with its current state (``theta``, projection
activity, the force feedback's last command). The returned object
follows the same controller protocol (``reset``, ``control``, ``diagnostics``,
``diagnostics_schema``, ``rule_count``, ``theta``, ``free``) and gives the same numbers up to
the summation order of the sums the reference leaves to BLAS (a few ulps per step).

Approximators, projections, force laws or controller classes other than these (including
subclasses, which may override the formulas) are rejected with :class:`TypeError`, so that a
caller can fall back to the reference engine.

:func:`compile_all` compiles (or loads from numba's on-disk cache) every kernel and returns
the seconds it took.
"""

from __future__ import annotations

import time

import numpy as np

from . import kernels as K
from .approximator import PartitionedFuzzyApproximator, PartitionedRBFApproximator
from .force import ForceFeedback
from .laws import HolonomicController, NonholonomicController
from .projection import HardProjection, SmoothProjection
from .regressors import ArmRegressor, DiagonalInertiaRegressor

_SHAPES = {"sigmoid": K.SIGMOID, "gaussian": K.GAUSSIAN}


def _encode_approximator(approx) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """``(spec, inputs, coef, n_out)`` of :mod:`afc_mj.control.kernels` for ``approx``."""
    spec = np.zeros(K.SPEC_SIZE, dtype=np.int64)
    spec[[K.SPEC_START_M, K.SPEC_START_C, K.SPEC_START_G]] = -1
    inputs = np.zeros((0, 3), dtype=np.int64)
    coef = np.zeros((0, 3))
    if approx is None:
        spec[K.SPEC_KIND] = K.NONE
        return spec, inputs, coef, 0
    kind = type(approx)
    if kind is PartitionedFuzzyApproximator or kind is PartitionedRBFApproximator:
        rows, table = [], []
        positions, velocities = approx.position_partitions, approx.velocity_partitions
        for idx, partition in (*positions, *velocities):
            table.append((int(idx), len(rows), len(partition)))
            rows += [(_SHAPES[m.shape], float(m.center), float(m.slope))
                     for m in partition.memberships]
        inputs = np.array(table, dtype=np.int64).reshape(-1, 3)
        coef = np.array(rows, dtype=float).reshape(-1, 3)
        rules_m = int(np.prod([len(s) for _, s in positions]))
        rules_v = int(np.prod([len(s) for _, s in velocities] or [1]))
        if rules_m != approx.rules_m or rules_m * rules_v != approx.rules_c:
            raise ValueError("inconsistent fuzzy approximator: rule counts do not match its sets")
        spec[K.SPEC_KIND] = K.FUZZY
        spec[K.SPEC_N_OUT] = approx.n_out
        spec[K.SPEC_N_PARAMS] = approx.n_params
        spec[K.SPEC_RULES_M] = rules_m
        spec[K.SPEC_RULES_V] = rules_v
        for block, offset in (("M", K.SPEC_START_M), ("C", K.SPEC_START_C), ("G", K.SPEC_START_G)):
            if block in approx.block_index:
                spec[offset] = approx.block_index[block].start
        spec[K.SPEC_N_POS] = len(positions)
        spec[K.SPEC_N_VEL] = len(velocities)
        spec[K.SPEC_MAX_SETS] = int(inputs[:, 2].max())
        spec[K.SPEC_UNNORMALIZED] = int(kind is PartitionedRBFApproximator)
        return spec, inputs, coef, approx.n_out
    if kind is ArmRegressor:
        q2s = approx.q2s
        # cos/sin of q2* exactly as the reference evaluates them (np.cos of the float).
        coef = np.array([[approx.l1, approx.l2, q2s, approx.g, np.cos(q2s), np.sin(q2s)]], dtype=float)
        spec[K.SPEC_KIND] = K.ARM
        spec[K.SPEC_N_OUT] = 2
        spec[K.SPEC_N_PARAMS] = approx.n_params
        return spec, inputs, coef, 2
    if kind is DiagonalInertiaRegressor:
        spec[K.SPEC_KIND] = K.DIAGONAL
        spec[K.SPEC_N_OUT] = approx.n_params
        spec[K.SPEC_N_PARAMS] = approx.n_params
        return spec, inputs, coef, approx.n_params
    raise TypeError(
        f"compile_controller: no compiled kernel for approximator type {kind.__qualname__!r} "
        "(known: PartitionedFuzzyApproximator, PartitionedRBFApproximator, ArmRegressor, "
        "DiagonalInertiaRegressor, or None); "
        "use the reference controller for it"
    )


def _encode_groups(groups, n_params: int) -> tuple[np.ndarray, np.ndarray]:
    """``(groups_i, groups_f)``: rows ``[start, stop, projection code]``, ``[gamma, M, delta]``."""
    gi = np.zeros((len(groups), 3), dtype=np.int64)
    gf = np.zeros((len(groups), 3))
    for k, g in enumerate(groups):
        start, stop, step = g.index.indices(n_params)
        if step != 1:
            raise ValueError(f"parameter group {g.name!r}: slice step must be 1, got {step}")
        proj = g.projection
        if type(proj) is SmoothProjection:
            code, delta = K.SMOOTH, float(proj.delta)
        elif type(proj) is HardProjection:
            code, delta = K.HARD, 0.0
        else:
            raise TypeError(f"compile_controller: no compiled kernel for projection type "
                            f"{type(proj).__qualname__!r} of group {g.name!r} "
                            "(known: SmoothProjection, HardProjection)")
        gi[k] = (start, stop, code)
        gf[k] = (float(g.gamma), float(proj.bound), delta)
    return gi, gf


class _CompiledTracking:
    """State, parameters and diagnostics shared by both compiled laws."""

    def __init__(self, ctrl):
        self.free = np.array(ctrl.free, dtype=np.int64)
        self.gains = ctrl.gains
        self.dt = float(ctrl.dt)
        self.approximator = ctrl.approximator
        self.groups = tuple(ctrl.groups)
        self.diagnostics_schema = dict(ctrl.diagnostics_schema)
        self._rule_count = int(ctrl.rule_count)
        self._spec, self._inputs, self._coef, self._n_out = _encode_approximator(ctrl.approximator)
        n_params = int(self._spec[K.SPEC_N_PARAMS])
        self._groups_i, self._groups_f = _encode_groups(self.groups, n_params)
        self._theta = np.array(ctrl.theta, dtype=float)
        self._theta_init = np.array(ctrl.theta_init, dtype=float)
        if self._theta.shape != (n_params,) or self._theta_init.shape != (n_params,):
            raise ValueError(f"controller theta has shape {self._theta.shape} (theta_init "
                             f"{self._theta_init.shape}), its approximator {n_params} parameters")
        sliding = ctrl.sliding
        # law[5:7] of the kernels: eta = 0 leaves the switching term out.
        self._switch = (0.0, 0.0) if sliding is None else (float(sliding.eta), float(sliding.phi))
        self._active = np.array(ctrl.projection_active, dtype=bool)
        self._norms = np.zeros(len(self.groups))

    @property
    def rule_count(self) -> int:
        """Fuzzy IF-THEN rules of the approximator (0 without a fuzzy one), as the reference's."""
        return self._rule_count

    @property
    def theta(self) -> np.ndarray:
        """The current weights (the live state array; same layout as the reference's)."""
        return self._theta

    @theta.setter
    def theta(self, value: np.ndarray) -> None:
        value = np.asarray(value, dtype=float)
        if value.shape != self._theta.shape:
            raise ValueError(f"theta must have shape {self._theta.shape}, got {value.shape}")
        self._theta[:] = value

    @property
    def projection_active(self) -> np.ndarray:
        """Per group: whether the last update projected or was rescaled (live state array)."""
        return self._active

    @property
    def theta_init(self) -> np.ndarray:
        """The weights :meth:`reset` restores (the reference's ``theta_init``; a copy)."""
        return self._theta_init.copy()

    def reset(self, theta0: np.ndarray | None = None) -> None:
        """Restore the initial state; ``theta0`` defaults to ``theta_init``, zero unless the
        reference was given one (Sec. VI: ``theta(0) = 0``)."""
        if theta0 is None:
            self._theta[:] = self._theta_init
        else:
            self.theta = theta0
        self._active[:] = False

    def diagnostics(self) -> dict[str, np.ndarray]:
        """``theta_norm_sq`` and ``projection_active`` per parameter group (when adaptive)."""
        if not self.groups:
            return {}
        K.group_norms_sq(self._theta, self._groups_i, self._norms)
        return {"theta_norm_sq": self._norms.copy(), "projection_active": self._active.copy()}

    def warm_up(self) -> float:
        """Compile (or load from cache) every kernel now; seconds taken (:func:`compile_all`)."""
        return compile_all()

    def kernel_arrays(self) -> dict[str, np.ndarray]:
        """The arrays :meth:`control` passes to its kernel step function, by the kernel's
        parameter names: the live state (``theta``, ``active``, ``work``, and for the
        holonomic law ``force_last``, ``lam_c``), written in place by every step, and the
        constants. A fused loop (:mod:`afc_mj.run.fast`) calls the same kernel on them, so
        the controller's state after such a run is what :meth:`control` would have left."""
        return {"free": self.free, "law": self._law, "spec": self._spec, "inputs": self._inputs,
                "coef": self._coef, "groups_i": self._groups_i, "groups_f": self._groups_f,
                "theta": self._theta, "active": self._active, "work": self._work}


class CompiledHolonomicController(_CompiledTracking):
    """:class:`~afc_mj.control.laws.HolonomicController` (eq. (23)) on the numba kernels.

    Built by :func:`compile_controller`; see :func:`afc_mj.control.kernels.holonomic_step`.
    """

    def __init__(self, ctrl: HolonomicController):
        super().__init__(ctrl)
        force = ctrl.force
        if type(force) is not ForceFeedback:
            raise TypeError(f"compile_controller: no compiled kernel for force feedback type "
                            f"{type(force).__qualname__!r} (known: ForceFeedback)")
        self.n, self.n_rows = int(ctrl.n), int(ctrl.n_rows)
        if self._spec[K.SPEC_KIND] != K.NONE and self._n_out != self.n:
            raise ValueError(f"approximator has {self._n_out} outputs, the holonomic law needs n = {self.n}")
        self.E = np.array(ctrl.E, dtype=float)
        self.force = force
        k_lambda = float(force.k_lambda)
        # The implicit gain exactly as ForceFeedback computes it.
        self._law = np.array([ctrl.gains.p, ctrl.gains.k0, self.dt, k_lambda, k_lambda / (1.0 + k_lambda),
                              *self._switch], dtype=float)
        self._literal = force.mode == "literal"
        last = getattr(force, "_last_command", None)
        self._force_last = np.zeros(self.n_rows) if last is None else np.array(last, dtype=float)
        self._lam_c = np.array(ctrl.lambda_c, dtype=float)
        kappa = len(self.free)
        self._work = np.zeros(K.step_work_size(self._spec, kappa, self.n))
        self._uses_L = self._spec[K.SPEC_KIND] != K.NONE
        self._no_L = np.zeros((self.n, kappa))

    @property
    def lambda_c(self) -> np.ndarray:
        """The force command ``lambda_c`` of the last step, shape ``(m,)``."""
        return self._lam_c

    def reset(self, theta0: np.ndarray | None = None) -> None:
        super().reset(theta0)
        self._force_last[:] = 0.0
        self._lam_c[:] = 0.0

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Those of the adaptive part, plus the force command ``lambda_c`` of (23)."""
        return {**super().diagnostics(), "lambda_c": self._lam_c.copy()}

    def kernel_arrays(self) -> dict[str, np.ndarray]:
        """Those of :meth:`_CompiledTracking.kernel_arrays` plus ``E``, ``force_last``,
        ``lam_c``, ``literal`` (0-d bool array) and ``L``: the ``(n, kappa)`` zeros passed
        for ``L`` when the law has no approximator (``None`` when it needs ``obs.L``)."""
        return {**super().kernel_arrays(), "E": self.E, "force_last": self._force_last,
                "lam_c": self._lam_c, "literal": np.array(self._literal),
                "L": None if self._uses_L else self._no_L}

    def control(self, obs) -> np.ndarray:
        """Torque ``tau`` of (23), shape ``(n,)``; then advances ``theta`` by one period."""
        if obs.J is None or obs.lambda_d is None:
            raise ValueError("the holonomic law needs obs.J and obs.lambda_d")
        L = obs.L if self._uses_L else self._no_L
        if L is None:
            raise ValueError("the adaptive holonomic law needs obs.L")
        tau = np.empty(self.n)
        K.holonomic_step(obs.q, obs.qd, obs.lam, obs.q_ref, obs.qd_ref, obs.qdd_ref, obs.lambda_d,
                         obs.J, L, self.free, self._law, self._literal, self.E, self._spec,
                         self._inputs, self._coef, self._groups_i, self._groups_f, self._theta,
                         self._active, self._force_last, self._lam_c, self._work, tau)
        return tau


class CompiledNonholonomicController(_CompiledTracking):
    """:class:`~afc_mj.control.laws.NonholonomicController` ((47)-(48)) on the numba kernels.

    Built by :func:`compile_controller`; see :func:`afc_mj.control.kernels.nonholonomic_step`.
    """

    def __init__(self, ctrl: NonholonomicController):
        super().__init__(ctrl)
        kappa = len(self.free)
        if self._spec[K.SPEC_KIND] != K.NONE and self._n_out != kappa:
            raise ValueError(f"approximator has {self._n_out} outputs, the nonholonomic law needs "
                             f"kappa = {kappa}")
        self.RtB_inv = np.array(ctrl.RtB_inv, dtype=float)
        self._law = np.array([ctrl.gains.p, ctrl.gains.k0, self.dt, 0.0, 0.0, *self._switch], dtype=float)
        self._work = np.zeros(K.step_work_size(self._spec, kappa, kappa))
        self._kappa = kappa

    def kernel_arrays(self) -> dict[str, np.ndarray]:
        """Those of :meth:`_CompiledTracking.kernel_arrays` plus ``RtB_inv``."""
        return {**super().kernel_arrays(), "RtB_inv": self.RtB_inv}

    def control(self, obs) -> np.ndarray:
        """Torque ``tau`` of (48), shape ``(kappa,)``; then advances ``theta`` by one period."""
        tau = np.empty(self._kappa)
        K.nonholonomic_step(obs.q, obs.qd, obs.q_ref, obs.qd_ref, obs.qdd_ref, self.free, self._law,
                            self.RtB_inv, self._spec, self._inputs, self._coef, self._groups_i,
                            self._groups_f, self._theta, self._active, self._work, tau)
        return tau


def compile_controller(ctrl) -> CompiledHolonomicController | CompiledNonholonomicController:
    """The compiled twin of a built reference controller (module docstring).

    Copies the parameters and current state of ``ctrl``; later changes to ``ctrl`` are not
    seen. Raises :class:`TypeError` for a controller, approximator, projection or force
    feedback type without a compiled kernel (fall back to ``ctrl`` itself then).
    """
    kind = type(ctrl)
    if kind is HolonomicController:
        return CompiledHolonomicController(ctrl)
    if kind is NonholonomicController:
        return CompiledNonholonomicController(ctrl)
    raise TypeError(f"compile_controller: no compiled kernel for controller type {kind.__qualname__!r} "
                    "(known: HolonomicController, NonholonomicController)")


def _tiny_inputs():
    """Smallest arrays of every kernel argument type, for :func:`compile_all`."""
    f1 = np.zeros(2)
    sets = np.array([[K.SIGMOID, -1.0, -5.0], [K.GAUSSIAN, 0.0, 2.0], [K.SIGMOID, 1.0, 5.0],
                     [K.SIGMOID, -1.0, -5.0], [K.SIGMOID, 1.0, 5.0]])
    inputs = np.array([[0, 0, 3], [0, 3, 2]], dtype=np.int64)
    spec = np.zeros(K.SPEC_SIZE, dtype=np.int64)
    spec[K.SPEC_KIND] = K.FUZZY
    spec[K.SPEC_N_OUT] = 2
    spec[K.SPEC_RULES_M] = 3
    spec[K.SPEC_RULES_V] = 2
    spec[K.SPEC_START_M] = 0  # 1 * 2 * 3 = 6 columns
    spec[K.SPEC_START_C] = 6  # 1 * 2 * 6 = 12 columns
    spec[K.SPEC_START_G] = 18  # 2 * 3 = 6 columns
    spec[K.SPEC_N_PARAMS] = 24
    spec[K.SPEC_N_POS] = 1
    spec[K.SPEC_N_VEL] = 1
    spec[K.SPEC_MAX_SETS] = 3
    groups_i = np.array([[0, 6, K.SMOOTH], [6, 24, K.HARD]], dtype=np.int64)
    groups_f = np.array([[10.0, 1.0, 0.5], [10.0, 1.0, 0.0]])
    return f1, sets, inputs, spec, groups_i, groups_f


def compile_all() -> float:
    """Compile (or load from numba's cache) every kernel by running it once on tiny inputs.

    Returns the wall-clock seconds taken: the cold JIT cost with an empty cache, the cache
    load cost in a fresh process with a warm one, and about zero once loaded in this process.
    """
    t0 = time.perf_counter()
    f1, sets, inputs, spec, groups_i, groups_f = _tiny_inputs()
    n, kappa, m = 2, 1, 1
    theta = np.full(24, 0.1)
    active = np.zeros(2, dtype=bool)
    mu, out = np.zeros(8), np.zeros(32)
    # The building blocks, one by one.
    K.logistic(0.5)
    K.pairwise_sum(out, 0, 4)
    K.membership(0.3, sets[:3], mu)
    K.basis(0.3, sets[:3], mu)
    K.grid_basis(f1, inputs, sets, mu, out)
    K.grid_basis(f1, inputs, sets, mu, out, False)
    K.switching(f1, 1.0, 0.5, np.zeros(2))
    q1, zeta = np.array([0.3]), np.array([0.2])
    y_m, y_v, y_c = np.zeros(3), np.zeros(2), np.zeros(6)
    K.fuzzy_features(spec, inputs, sets, q1, q1, mu, y_m, y_v, y_c)
    K.fuzzy_apply(spec, y_m, y_c, zeta, zeta, theta, f1)
    K.fuzzy_apply_transpose(spec, y_m, y_c, zeta, zeta, f1, np.zeros(24))
    Y = np.zeros((2, 2))
    K.arm_regressor(np.array([1.0, 1.0, 0.5, 9.81, np.cos(0.5), np.sin(0.5)]), q1, q1, zeta, zeta, Y)
    K.dense_apply(Y, f1, f1)
    K.dense_apply_transpose(Y, f1, np.zeros(2))
    K.approximate(spec, inputs, sets, q1, q1, zeta, zeta, theta, f1, np.zeros(K.feature_size(spec)),
                  f1, np.zeros(24))
    K.smooth_rate(theta[:6], theta[:6].copy(), 1.0, 0.5, np.zeros(6))
    K.hard_rate(theta[:6], theta[:6].copy(), 1.0, np.zeros(6))
    K.euler_step(theta[:6].copy(), theta[:6].copy(), K.SMOOTH, 1.0, 0.5, 1e-3, np.zeros(6))
    K.adapt(theta.copy(), theta.copy(), groups_i, groups_f, 1e-3, np.zeros(24), active)
    K.group_norms_sq(theta, groups_i, np.zeros(2))
    K.force_command(np.array([np.nan]), np.ones(1), 40.0, 40.0 / 41.0, False, np.zeros(1), np.zeros(1))
    z = [np.zeros(kappa) for _ in range(9)]
    K.tracking_errors(np.zeros(n), np.zeros(n), z[0], z[1], z[2], np.zeros(kappa, dtype=np.int64), 2.0,
                      *z[3:])
    # The two laws, with every approximator kind (one specialization each, all branches run).
    law = np.array([2.0, 20.0, 1e-3, 40.0, 40.0 / 41.0, 0.0, 0.0])
    sliding = np.array([2.0, 20.0, 1e-3, 40.0, 40.0 / 41.0, 5.0, 0.1])
    rbf = spec.copy()
    rbf[K.SPEC_UNNORMALIZED] = 1
    free = np.zeros(kappa, dtype=np.int64)
    none = np.zeros(K.SPEC_SIZE, dtype=np.int64)
    none[[K.SPEC_START_M, K.SPEC_START_C, K.SPEC_START_G]] = -1
    arm = none.copy()
    arm[[K.SPEC_KIND, K.SPEC_N_OUT, K.SPEC_N_PARAMS]] = (K.ARM, 2, 2)
    diag = none.copy()
    diag[[K.SPEC_KIND, K.SPEC_N_OUT, K.SPEC_N_PARAMS]] = (K.DIAGONAL, 1, 1)
    arm_coef = np.array([[1.0, 1.0, 0.5, 9.81, np.cos(0.5), np.sin(0.5)]])
    no_inputs, no_coef = np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3))
    no_gi, no_gf = groups_i[:0].copy(), groups_f[:0].copy()
    cases = ((spec, inputs, sets, groups_i, groups_f, law),
             (rbf, inputs, sets, groups_i, groups_f, law),
             (arm, no_inputs, arm_coef, np.array([[0, 2, K.HARD]], dtype=np.int64), groups_f[1:].copy(), law),
             (arm, no_inputs, arm_coef, no_gi, no_gf, law),
             (none, no_inputs, no_coef, no_gi, no_gf, law),
             (none, no_inputs, no_coef, no_gi, no_gf, sliding))
    for s, inp, c, gi, gf, lw in cases:
        K.holonomic_step(np.zeros(n), np.zeros(n), np.array([np.nan]), np.zeros(kappa), np.zeros(kappa),
                         np.zeros(kappa), np.ones(m), np.ones((m, n)), np.ones((n, kappa)), free, lw,
                         False, np.ones((n, kappa)), s, inp, c, gi, gf, np.full(s[K.SPEC_N_PARAMS], 0.1),
                         np.zeros(len(gi), dtype=bool), np.zeros(m), np.zeros(m),
                         np.zeros(K.step_work_size(s, kappa, n)), np.zeros(n))
    diag_gi = np.array([[0, 1, K.SMOOTH]], dtype=np.int64)
    cases = ((diag, no_inputs, no_coef, diag_gi, groups_f[:1].copy(), law),
             (none, no_inputs, no_coef, no_gi, no_gf, law),
             (none, no_inputs, no_coef, no_gi, no_gf, sliding))
    for s, inp, c, gi, gf, lw in cases:
        K.nonholonomic_step(np.zeros(n), np.zeros(n), np.zeros(kappa), np.zeros(kappa), np.zeros(kappa),
                            free, lw, np.eye(kappa), s, inp, c, gi, gf, np.full(s[K.SPEC_N_PARAMS], 0.1),
                            np.zeros(len(gi), dtype=bool), np.zeros(K.step_work_size(s, kappa, kappa)),
                            np.zeros(kappa))
    return time.perf_counter() - t0
