"""Shared fixtures: Example 1 closed-loop runs are the expensive part of the suite.

One run of ``PAPER_DURATION`` simulated seconds costs ~0.8 s of wall time (about 0.1 ms per
1 ms control step), so runs are cached for the whole session and shared between the force
study (``test_force_law.py``) and the paper's claims (``test_example1_claims.py``): the
Case 2 run at ``k_lambda = 40`` is the same run in both files.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from afc_mj import example1

# One period 2 pi of the square-wave disturbance plus one second, so a window after t = 2 pi
# (the second "high" half-period of d) is seen in every run; short enough to keep the
# simulation files at a few seconds each.
PAPER_DURATION = 2 * np.pi + 1.0


@pytest.fixture(scope="session")
def paper_duration() -> float:
    """Simulated seconds of the shared Example 1 runs (see ``PAPER_DURATION``)."""
    return PAPER_DURATION


@pytest.fixture(scope="session")
def example1_run():
    """``example1_run(case, duration=PAPER_DURATION)``: a cached :func:`afc_mj.example1.simulate`.

    ``case`` is a case name or an :class:`afc_mj.example1.Example1Case`; runs are keyed by the
    case's full parameter set, so two cases differing only in ``name`` still run separately.
    Tests must not modify the returned arrays.
    """
    cache: dict = {}

    def run(case, duration: float = PAPER_DURATION):
        if isinstance(case, str):
            case = example1.get_case(case)
        key = (tuple(sorted(dataclasses.asdict(case).items())), float(duration))
        if key not in cache:
            cache[key] = example1.simulate(case, duration=duration)
        return cache[key]

    return run


@pytest.fixture
def rng():
    """A seeded generator: every random test is reproducible."""
    return np.random.default_rng(20261212)
