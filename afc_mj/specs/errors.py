"""The one error type of bad specs: its message names the file, the field and the problem."""

from __future__ import annotations


class SpecError(ValueError):
    """A spec (plant, task, controller) or the model behind it is invalid.

    ``str(err)`` is one line, ``"<file>: <field>: <problem>"``.
    """


def spec_error(source: str, field: str, problem: str) -> SpecError:
    return SpecError(f"{source}: {field}: {problem}")
