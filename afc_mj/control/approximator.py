"""Linearly parametrized approximators ``Fhat = Y(x) theta`` used by the adaptive laws.

* :class:`PartitionedFuzzyApproximator` is the partitioned fuzzy logic system of Sec. V:
  ``Fhat = Y_ML theta_ML + Y_CL theta_CL + Y_GL theta_GL`` (eqs. (51)-(53)) for the
  holonomic law, and ``Hhat = Y_MR theta_MR + Y_CR theta_CR (+ Y_GR theta_GR)`` for the
  nonholonomic one (Corollary 4.1). For ``kappa`` free coordinates and ``n_out`` outputs,

  - ``Y_M = [zeta1_1 (I ⊗ y_m^T) ... zeta1_kappa (I ⊗ y_m^T)]``, shape ``(n_out, kappa n_out R_m)``,
  - ``Y_C = [zeta2_1 (I ⊗ y_c^T) ... zeta2_kappa (I ⊗ y_c^T)]``, shape ``(n_out, kappa n_out R_c)``,
  - ``Y_G = I ⊗ y_g^T`` with ``y_g = y_m``, shape ``(n_out, n_out R_m)``,

  where ``y_m`` is the normalized basis over the position sets (``R_m`` rules) and ``y_c``
  the basis over the position x velocity sets (``R_c`` rules). ``I ⊗ y^T`` gives each output
  its own weights, as ``Y_ML = [[Y_m, 0], [0, Y_m]]`` in Example 1.
* :class:`PartitionedRBFApproximator` is the adaptive RBF network of the same structure
  (Sanner & Slotine 1992; Ge, Lee & Harris 1998): the same blocks, inputs and grid of
  centres, with the unnormalized Gaussian basis
  ``phi_l(x) = prod_i exp(-((x_i - c_il) / sigma_i)^2)`` in place of ``y_m``, ``y_c``.
* The classical regressors of the baselines are in :mod:`afc_mj.control.regressors`.

Each approximator lists its parameter *groups*: the slices of ``theta`` that get their own
adaptation gain and projection ((54)-(56): one per block in Example 1; Example 2 projects the
whole ``theta_2`` at once).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .fuzzy import FuzzyPartition, Membership, grid_basis
from .projection import Projection


@dataclass(frozen=True)
class ParameterGroup:
    """A slice of theta adapted with gain ``gamma`` under ``projection``."""

    name: str
    index: slice
    gamma: float
    projection: Projection


class Approximator(Protocol):
    """``Y(q1, qd1, zeta1, zeta2)`` of shape ``(n_out, n_params)``; see the module docstring."""

    n_params: int
    groups: tuple[ParameterGroup, ...]

    def regressor(
        self, q1: np.ndarray, qd1: np.ndarray, zeta1: np.ndarray, zeta2: np.ndarray
    ) -> np.ndarray: ...


@dataclass(frozen=True)
class BlockSpec:
    """Adaptation settings of one block (``gamma``, projection) of the partitioned system."""

    gamma: float
    projection: Projection


class PartitionedFuzzyApproximator:
    """The partitioned fuzzy approximator of Sec. V.

    Parameters
    ----------
    n_out:
        Number of outputs (``n`` for (23), ``n - m`` for (48)).
    n_free:
        Number of free coordinates ``kappa`` (length of ``zeta1``, ``zeta2``).
    position_sets, velocity_sets:
        ``(free-coordinate index, FuzzyPartition)`` pairs: the inputs of the rule grids. The
        position sets feed ``y_m`` (and ``y_g``); position x velocity sets feed ``y_c``.
    blocks:
        Which blocks to build, mapping ``"M"``, ``"C"``, ``"G"`` to a :class:`BlockSpec`, or
        ``None`` with ``joint`` given to adapt all blocks as one group.
    joint:
        If given, one :class:`BlockSpec` for the whole theta (Corollary 4.1, Example 2).
    suffix:
        Appended to the block letters to name the groups: ``"L"`` gives ``ML, CL, GL``
        (Sec. V, holonomic), ``"R"`` gives ``MR, CR, GR`` (nonholonomic).
    """

    def __init__(
        self,
        *,
        n_out: int,
        n_free: int,
        position_sets: Sequence[tuple[int, FuzzyPartition]],
        velocity_sets: Sequence[tuple[int, FuzzyPartition]],
        blocks: dict[str, BlockSpec],
        joint: BlockSpec | None = None,
        suffix: str = "L",
    ):
        if n_out < 1 or n_free < 1:
            raise ValueError(f"n_out and n_free must be >= 1, got {n_out}, {n_free}")
        unknown = set(blocks) - {"M", "C", "G"}
        if unknown or not blocks:
            raise ValueError(f"blocks must be a nonempty subset of M, C, G; got {sorted(blocks)}")
        for idx, _ in (*position_sets, *velocity_sets):
            if not 0 <= idx < n_free:
                raise ValueError(f"fuzzy input index {idx} is not a free coordinate (0..{n_free - 1})")
        if not position_sets:
            raise ValueError("at least one position input needs fuzzy sets")
        if "C" in blocks and not velocity_sets:
            raise ValueError("the C block needs fuzzy sets on at least one velocity")
        self.n_out, self.n_free = n_out, n_free
        self._pos_idx = [i for i, _ in position_sets]
        self._pos_sets = [s for _, s in position_sets]
        self._vel_idx = [i for i, _ in velocity_sets]
        self._vel_sets = [s for _, s in velocity_sets]
        self.rules_m = int(np.prod([len(s) for s in self._pos_sets]))
        self.rules_c = self.rules_m * int(np.prod([len(s) for s in self._vel_sets] or [1]))
        self.order = tuple(b for b in ("M", "C", "G") if b in blocks)
        sizes = {
            "M": n_free * n_out * self.rules_m,
            "C": n_free * n_out * self.rules_c,
            "G": n_out * self.rules_m,
        }
        groups, start = [], 0
        self.block_index: dict[str, slice] = {}
        for b in self.order:
            self.block_index[b] = slice(start, start + sizes[b])
            start += sizes[b]
        self.n_params = start
        if joint is not None:
            groups.append(ParameterGroup("Theta", slice(0, start), joint.gamma, joint.projection))
        else:
            for b in self.order:
                spec = blocks[b]
                groups.append(ParameterGroup(b + suffix, self.block_index[b], spec.gamma,
                                             spec.projection))
        self.groups = tuple(groups)
        # Y is sparse with a fixed pattern: precompute where each block's entries go.
        self._pattern = {b: self._block_pattern(b, sizes[b]) for b in self.order}

    def _block_pattern(self, block: str, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Row and column of every nonzero of a block, in (output, zeta index, rule) order."""
        start = self.block_index[block].start
        n, rules = self.n_out, (self.rules_c if block == "C" else self.rules_m)
        kappa = 1 if block == "G" else self.n_free
        i, k, r = np.meshgrid(np.arange(n), np.arange(kappa), np.arange(rules), indexing="ij")
        cols = start + k * n * rules + i * rules + r
        assert cols.max() < start + size
        return i.ravel(), cols.ravel()

    @property
    def position_partitions(self) -> list[tuple[int, FuzzyPartition]]:
        """``(free index, partition)`` of every position input (feeding ``y_m``)."""
        return list(zip(self._pos_idx, self._pos_sets, strict=True))

    @property
    def velocity_partitions(self) -> list[tuple[int, FuzzyPartition]]:
        """``(free index, partition)`` of every velocity input (feeding ``y_c``)."""
        return list(zip(self._vel_idx, self._vel_sets, strict=True))

    @property
    def rule_count(self) -> int:
        """Number of fuzzy IF-THEN rules: ``R_m`` per M/G block plus ``R_c`` for C (Remark 6.1)."""
        counts = {"M": self.rules_m, "C": self.rules_c, "G": self.rules_m}
        return sum(counts[b] for b in self.order)

    def basis(self, q1: np.ndarray, qd1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(y_m, y_c)``: normalized bases over the position grid and position x velocity grid."""
        y_m = grid_basis(self._pos_sets, q1[self._pos_idx])
        if not self._vel_sets:
            return y_m, y_m
        y_v = grid_basis(self._vel_sets, qd1[self._vel_idx])
        return y_m, np.multiply.outer(y_m, y_v).ravel()

    def regressor(
        self, q1: np.ndarray, qd1: np.ndarray, zeta1: np.ndarray, zeta2: np.ndarray
    ) -> np.ndarray:
        """``Y = [Y_M Y_C Y_G]`` of shape ``(n_out, n_params)`` (eqs. (51)-(53))."""
        y_m, y_c = self.basis(q1, qd1)
        Y = np.zeros((self.n_out, self.n_params))
        for b in self.order:
            rows, cols = self._pattern[b]
            if b == "M":
                vals = np.multiply.outer(zeta1, y_m).ravel()
            elif b == "C":
                vals = np.multiply.outer(zeta2, y_c).ravel()
            else:
                vals = y_m
            Y[rows, cols] = np.concatenate([vals] * self.n_out)  # the same entries on every output
        return Y


def rbf_partition(partition: FuzzyPartition) -> FuzzyPartition:
    """The Gaussian RBF units of one input, placed on a fuzzy partition's centres.

    One unit ``exp(-((x - c_j) / sigma)^2)`` per fuzzy set, ``c_j`` its centre (shoulders
    included), all with the width ``sigma = (max c - min c) / (count - 1)``, the mean spacing
    of the centres (the spacing ``h`` of a uniform partition): neighbouring units cross at
    ``exp(-1/4) = 0.78``. The units do not sum to 1 (the fuzzy basis does): on five uniform
    centres the sum is 1.77 (``sqrt(pi)``) in the middle, 1.39 at the end centres and 0.39 one
    spacing beyond them.
    Stored as gaussian memberships of slope ``1 / sigma^2``. Needs two distinct centres.
    """
    centers = np.array([m.center for m in partition.memberships])
    spread = float(centers.max() - centers.min())
    if len(centers) < 2 or not spread > 0:
        raise ValueError(f"an RBF input needs at least two distinct centres, got {centers.tolist()}")
    sigma = spread / (len(centers) - 1)
    return FuzzyPartition([Membership("gaussian", float(c), 1.0 / sigma**2, f"rbf {c:g}")
                           for c in centers])


class PartitionedRBFApproximator(PartitionedFuzzyApproximator):
    """Adaptive RBF network with the structure of Sec. V's partitioned approximator.

    Sanner & Slotine, "Gaussian networks for direct adaptive control", IEEE TNN 3(6), 1992;
    Ge, Lee & Harris, *Adaptive Neural Network Control of Robotic Manipulators*, 1998, ch. 3-4:
    ``Fhat = Y_M theta_M + Y_C theta_C + Y_G theta_G`` with the blocks, outputs, groups and
    column layout of :class:`PartitionedFuzzyApproximator` (eqs. (51)-(53)), but ``y_m`` and
    ``y_c`` are unnormalized Gaussian grids,
    ``phi_l(x) = prod_i exp(-((x_i - c_il) / sigma_i)^2)``, over the same inputs and the same
    grid of centres (:func:`rbf_partition` gives the centres and the widths ``sigma_i``).
    Unlike the fuzzy basis, ``sum_l phi_l`` is not 1 and falls to 0 away from the centres.

    Takes the fuzzy partitions as :class:`PartitionedFuzzyApproximator` does; the update law,
    projection and bounds are unchanged (built-in: the fuzzy law's gains and bounds).
    """

    def __init__(self, *, n_out: int, n_free: int,
                 position_sets: Sequence[tuple[int, FuzzyPartition]],
                 velocity_sets: Sequence[tuple[int, FuzzyPartition]],
                 blocks: dict[str, BlockSpec], joint: BlockSpec | None = None,
                 suffix: str = "L"):
        super().__init__(n_out=n_out, n_free=n_free,
                         position_sets=[(i, rbf_partition(s)) for i, s in position_sets],
                         velocity_sets=[(i, rbf_partition(s)) for i, s in velocity_sets],
                         blocks=blocks, joint=joint, suffix=suffix)

    def basis(self, q1: np.ndarray, qd1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(y_m, y_c)``: unnormalized Gaussian grids over the positions and positions x velocities."""
        y_m = grid_basis(self._pos_sets, q1[self._pos_idx], normalized=False)
        if not self._vel_sets:
            return y_m, y_m
        y_v = grid_basis(self._vel_sets, qd1[self._vel_idx], normalized=False)
        return y_m, np.multiply.outer(y_m, y_v).ravel()
