"""Tuned gains: the file ``afc-mj tune`` writes (``DIR/tuned.toml``), read back by
``afc-mj evaluate DIR/tuned.toml`` (docs/evaluate.md, "Tuning").

A tuned law is a built-in law and one factor per tunable field
(:data:`afc_mj.specs.controller.TUNABLE`): on every plant, the field's value is the factor
times the plant's own value of it (its ``[controller]`` table's, or the paper's case), so one
set of factors serves every plant of a suite. The file::

    [tuned]
    law = "fuzzy"                    # a built-in law with tunable fields
    suite = "v1"                     # what it was tuned on (for the reader; not checked)
    ...
    [factors]                        # what evaluate applies: field path -> factor (> 0)
    "gains.k0" = 1.7
    [plants.arm_circle]              # the resulting values per plant (for the reader)
    "gains.k0" = 34.0

Only ``[tuned] law`` and ``[factors]`` are read; the rest documents the tuning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..specs.controller import LAWS, TUNABLE, ControllerSpec, with_field
from ..specs.errors import spec_error
from ..specs.toml import read_toml

SUFFIX = "_tuned"  # the scorecard's label of a tuned law: fuzzy_tuned

Factors = tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class Tuned:
    """A tuned law read from a file: ``law``, its ``factors`` ((path, factor), ...)."""

    law: str
    factors: Factors
    source: str

    @property
    def label(self) -> str:
        return self.law + SUFFIX


def field_value(spec: ControllerSpec, path: str) -> float:
    """The number at ``path`` (``"gains.k0"``) of ``spec``."""
    table, _, name = path.partition(".")
    return float(getattr(getattr(spec, table), name))


def apply_factors(spec: ControllerSpec, factors: Factors) -> ControllerSpec:
    """``spec`` with each field at ``path`` multiplied by its factor (:func:`with_field`)."""
    for path, factor in factors:
        spec = with_field(spec, path, factor * field_value(spec, path))
    return spec


def read_tuned(path: str | Path) -> Tuned:
    """A ``tuned.toml`` (module docstring); one-line :class:`SpecError` naming the field."""
    doc, src = read_toml(path)
    head = doc.get("tuned")
    if not isinstance(head, dict):
        raise spec_error(src, "tuned", "the file has no [tuned] table (expected a tuned.toml "
                         "written by afc-mj tune)")
    law = head.get("law")
    if law not in LAWS:
        raise spec_error(src, "tuned.law", f"expected a built-in law ({', '.join(LAWS)}), got {law!r}")
    known = [p for p, _, _ in TUNABLE.get(law, ())]
    raw = doc.get("factors")
    if not isinstance(raw, dict) or not raw:
        raise spec_error(src, "factors", "expected a table of field path = factor")
    factors = []
    for key, v in raw.items():
        if key not in known:
            raise spec_error(src, f"factors.{key}", f"not a tunable field of {law!r} (tunable: "
                             f"{', '.join(known) or 'none'})")
        if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
            raise spec_error(src, f"factors.{key}", f"must be a finite number > 0, got {v!r}")
        factors.append((key, float(v)))
    return Tuned(law, tuple(sorted(factors, key=lambda kv: known.index(kv[0]))), src)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"not a TOML number: {v!r}")
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        return '""'
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


def toml_text(header: list[str], tables: dict[str, dict]) -> str:
    """A TOML document: comment lines ``header``, then ``[name]`` tables of plain values
    (keys quoted: they hold dots)."""
    lines = [f"# {h}" if h else "#" for h in header]
    for name, table in tables.items():
        lines += ["", f"[{name}]"]
        lines += [f'"{k}" = {_toml_value(v)}' for k, v in table.items()]
    return "\n".join(lines) + "\n"

