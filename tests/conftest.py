"""Shared fixtures: Example 1 closed-loop runs are the expensive part of the suite.

One run of ``PAPER_DURATION`` simulated seconds costs ~0.8 s of wall time, so runs are
cached for the whole session and shared between test files: the Case 2 run at
``k_lambda = 40`` is the same run in the force study and in the paper's claims.
"""

from __future__ import annotations

import numpy as np
import pytest

from afc_mj.run.commands import simulate_case

# One period 2 pi of the square-wave disturbance plus one second, so a window after t = 2 pi
# (the second "high" half-period of d) is seen in every run; short enough to keep the
# simulation files at a few seconds each.
PAPER_DURATION = 2 * np.pi + 1.0


@pytest.fixture(scope="session")
def paper_duration() -> float:
    """Simulated seconds of the shared Example 1 runs (see ``PAPER_DURATION``)."""
    return PAPER_DURATION


@pytest.fixture(scope="session")
def case_run():
    """``case_run(name, duration=PAPER_DURATION, controller=None, task=None)``: a cached
    :func:`afc_mj.run.commands.simulate_case`. Runs are keyed by the full specs (frozen,
    hashable). Tests must not modify the returned arrays."""
    cache: dict = {}

    def run(name: str, duration: float = PAPER_DURATION, *, controller=None, task=None):
        key = (name, float(duration), controller, task)
        if key not in cache:
            cache[key] = simulate_case(name, duration=duration, controller=controller, task=task)
        return cache[key]

    return run


@pytest.fixture
def rng():
    """A seeded generator: every random test is reproducible."""
    return np.random.default_rng(20261212)
