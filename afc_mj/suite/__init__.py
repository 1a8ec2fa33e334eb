"""Benchmark suites and scorecards: ``afc-mj evaluate CONTROLLER --suite v1 --out DIR``.

* :mod:`.spec`: a suite file (``suites/v1.toml``): cells = bundled plant x condition, each
  with the metrics it scores; its version is a hash of the cell definitions.
* :mod:`.evaluate`: runs every cell for a controller and the built-in baselines (processes).
* :mod:`.scorecard`: per-cell metrics, the normalized score, and the Markdown / CSV / JSON
  scorecard (with its schema and validator) and the comparison figure.
"""

from .spec import Cell, Suite, load_suite, resolve_suite

__all__ = ["Cell", "Suite", "load_suite", "resolve_suite"]
