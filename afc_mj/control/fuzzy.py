"""Fuzzy membership functions and normalized fuzzy basis functions.

The fuzzy logic systems of Lemma 2.1 (eq. (2)) use singleton fuzzification, product
inference and centre-average defuzzification, so a system with rule weights theta is
``y(x) = theta^T xi(x)`` where ``xi_l(x) = prod_i mu_{F_i^l}(x_i) / sum_l prod_i mu_{F_i^l}(x_i)``
is the normalized fuzzy basis. With a full grid of rules over several inputs the
denominator factorizes, so the basis is the Kronecker product of the per-input normalized
memberships; that is how Sec. VI builds ``y_m``, ``y_c`` (Example 1) and ``y_m``, ``y_ce``
(Example 2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

Shape = Literal["sigmoid", "gaussian"]


def _logistic(z: np.ndarray) -> np.ndarray:
    """``1 / (1 + exp(-z))`` without overflow and with full relative accuracy in both tails."""
    e = np.exp(-np.abs(z))
    r = 1.0 / (1.0 + e)
    return np.where(z >= 0, r, e * r)


@dataclass(frozen=True)
class Membership:
    """One membership function of a scalar input.

    ``shape="sigmoid"``: ``mu(x) = 1 / (1 + exp(-slope * (x - center)))``; a negative slope
    gives a left shoulder ("negative large"), a positive slope a right shoulder.
    ``shape="gaussian"``: ``mu(x) = exp(-slope * (x - center)**2)`` with ``slope > 0``.
    """

    shape: Shape
    center: float
    slope: float
    label: str = ""

    def __post_init__(self) -> None:
        if self.shape not in ("sigmoid", "gaussian"):
            raise ValueError(f"membership shape must be 'sigmoid' or 'gaussian', got {self.shape!r}")
        if not (np.isfinite(self.center) and np.isfinite(self.slope)):
            raise ValueError(f"membership {self.label!r}: center and slope must be finite")
        if self.slope == 0 or (self.shape == "gaussian" and self.slope < 0):
            raise ValueError(
                f"membership {self.label!r}: slope must be nonzero (and positive for a gaussian), "
                f"got {self.slope}"
            )

    def __call__(self, x: np.ndarray | float) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self.shape == "sigmoid":
            return _logistic(self.slope * (x - self.center))
        return np.exp(-self.slope * (x - self.center) ** 2)


class FuzzyPartition:
    """The fuzzy sets partitioning one scalar input, evaluated together.

    Parameters
    ----------
    memberships:
        The membership functions, in rule order.
    """

    def __init__(self, memberships: Sequence[Membership]):
        if len(memberships) == 0:
            raise ValueError("a fuzzy set needs at least one membership function")
        self.memberships = tuple(memberships)
        is_sigmoid = np.array([m.shape == "sigmoid" for m in self.memberships])
        self._sig = np.flatnonzero(is_sigmoid)
        self._gau = np.flatnonzero(~is_sigmoid)
        center = np.array([m.center for m in self.memberships])
        slope = np.array([m.slope for m in self.memberships])
        self._c_sig, self._s_sig = center[self._sig], slope[self._sig]
        self._c_gau, self._s_gau = center[self._gau], slope[self._gau]

    def __len__(self) -> int:
        return len(self.memberships)

    def membership(self, x: float) -> np.ndarray:
        """Membership degrees ``mu_i(x)``, shape ``(len(self),)``."""
        out = np.empty(len(self.memberships))
        out[self._sig] = _logistic(self._s_sig * (x - self._c_sig))
        u = x - self._c_gau
        out[self._gau] = np.exp(-self._s_gau * u * u)
        return out

    def basis(self, x: float) -> np.ndarray:
        """Normalized memberships ``mu_i(x) / sum_j mu_j(x)``, shape ``(len(self),)``; sums to 1."""
        mu = self.membership(x)
        return mu / mu.sum()

    @classmethod
    def uniform(cls, low: float, high: float, count: int, *, gaussian_scale: float = 2.0,
                shoulder_scale: float = 5.0) -> FuzzyPartition:
        """Default partition of ``[low, high]`` in the style of Sec. VI (Remark 6.1).

        ``count`` centres spread evenly over the expected range, sigmoid shoulders at the two
        ends and gaussians in between, with slopes that scale with the centre spacing ``h``
        so that neighbouring sets overlap as in Fig. 5: gaussian slope
        ``gaussian_scale / h**2``, shoulder slope ``shoulder_scale / h``. Example 1's sets are
        ``uniform(-2, 2, 5)`` on q1 and ``uniform(-1, 1, 3, gaussian_scale=1)`` on qd1
        (``afc_mj.paper`` holds the printed sets).
        """
        if not (np.isfinite(low) and np.isfinite(high)) or high <= low:
            raise ValueError(f"fuzzy range must satisfy low < high, got [{low}, {high}]")
        if count < 2:
            raise ValueError(f"a uniform fuzzy partition needs at least 2 sets, got {count}")
        centers = np.linspace(low, high, count)
        h = float(centers[1] - centers[0])
        ms = [Membership("sigmoid", float(centers[0]), -shoulder_scale / h, "low")]
        ms += [Membership("gaussian", float(c), gaussian_scale / h**2, f"near {c:g}")
               for c in centers[1:-1]]
        ms.append(Membership("sigmoid", float(centers[-1]), shoulder_scale / h, "high"))
        return cls(ms)


def grid_basis(sets: Sequence[FuzzyPartition], x: Sequence[float], *,
               normalized: bool = True) -> np.ndarray:
    """Normalized basis of the full rule grid over several inputs (Kronecker order).

    ``xi_{i1..ik}(x) = prod_j mu_{j,ij}(x_j) / sum over all rules``; because the rule grid is
    complete the denominator factorizes, so this is ``kron(basis_1(x_1), ..., basis_k(x_k))``.
    With ``normalized=False`` the products ``prod_j mu_{j,ij}(x_j)`` themselves, the
    unnormalized grid of the RBF network (:class:`afc_mj.control.approximator.PartitionedRBFApproximator`).
    Shape ``(prod len(sets),)``.
    """
    if len(sets) != len(x):
        raise ValueError(f"{len(sets)} fuzzy inputs but {len(x)} values")

    def one(s: FuzzyPartition, xi: float) -> np.ndarray:
        return s.basis(xi) if normalized else s.membership(xi)

    out = one(sets[0], x[0])
    for s, xi in zip(sets[1:], x[1:], strict=True):
        out = np.multiply.outer(out, one(s, xi)).ravel()  # kron of 1-D arrays
    return out
