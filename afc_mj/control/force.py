"""Discrete-time realization of the force feedback of (23),
``lambda_c = lambda_d - k_lambda (lambda - lambda_d)``.

On a rigid constraint the multiplier is an *instantaneous* function of the torque. In the
reduced model (9), premultiplying by ``L^T`` removes ``J^T lambda`` and ``J^T lambda_c``
(PH3), so the motion does not depend on ``lambda_c``, and the multiplier splits as

    lambda = lambda_c + e,

where ``e`` is the part of the contact force caused by everything but the ``-J^T lambda_c``
term of (23) (dynamics, disturbance, the other torque terms): the constraint absorbs the
commanded force one-to-one. Law (23) is therefore an algebraic loop. Its continuous-time
solution is ``lambda_c = lambda_d - k_lambda/(1 + k_lambda) e``, which gives

    lambda - lambda_d = e / (1 + k_lambda),

the 1/(1 + k_lambda) force error of Theorem 3.1, item 3.

The measured multiplier (``efc_force``) is one physics step old. Using it literally,
``lambda_c[n] = lambda_d - k_lambda (lambda[n-1] - lambda_d)``, gives the recursion
``eps[n] = e - k_lambda eps[n-1]`` for the force error, unstable for ``k_lambda > 1``.
:class:`ForceFeedback` (``mode="implicit"``, the default) instead solves the loop with the
latest estimate ``e_hat = lambda[n-1] - lambda_c[n-1]`` (the measured force minus the part
this controller commanded during that step), an estimate that lags ``e`` by one step only.
This is exact for constant ``e`` and stable for every ``k_lambda >= 0``.
``mode="literal"`` keeps the naive law for comparison.
"""

from __future__ import annotations

from typing import Literal

import numpy as np


class ForceFeedback:
    """``lambda_c`` of (23), realized in discrete time (module docstring).

    Parameters
    ----------
    k_lambda:
        Force feedback gain (``>= 0``).
    mode:
        ``"implicit"`` (sound, default) or ``"literal"`` (unstable for ``k_lambda > 1``).
    """

    def __init__(self, k_lambda: float, *, mode: Literal["implicit", "literal"] = "implicit"):
        if not (np.isfinite(k_lambda) and k_lambda >= 0):
            raise ValueError(f"k_lambda must be finite and >= 0, got {k_lambda}")
        if mode not in ("implicit", "literal"):
            raise ValueError(f"force feedback mode must be 'implicit' or 'literal', got {mode!r}")
        self.k_lambda = float(k_lambda)
        self.mode = mode
        self._gain = self.k_lambda / (1.0 + self.k_lambda)
        self._last_command: np.ndarray | None = None

    def reset(self, m: int) -> None:
        """Forget history."""
        self._last_command = np.zeros(m)

    def command(self, lam_measured: np.ndarray, lam_d: np.ndarray) -> np.ndarray:
        """``lambda_c`` given the latest measured multiplier and ``lambda_d``, shape ``(m,)``.

        A non-finite measurement means "none yet" (before the first physics step): the
        command is then the feedforward ``lambda_d``.
        """
        if self._last_command is None:
            self.reset(lam_measured.shape[0])
        if not np.all(np.isfinite(lam_measured)):
            lam_c = np.array(lam_d, dtype=float)
        elif self.mode == "literal":
            lam_c = lam_d - self.k_lambda * (lam_measured - lam_d)
        else:
            e_hat = lam_measured - self._last_command
            lam_c = lam_d - self._gain * e_hat
        self._last_command = lam_c
        return lam_c
