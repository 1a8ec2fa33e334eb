"""The one error type of bad specs: its message names the file, the field and the problem."""

from __future__ import annotations

from ..files import is_plain_name


class SpecError(ValueError):
    """A spec (plant, task, controller) or the model behind it is invalid.

    ``str(err)`` is one line, ``"<file>: <field>: <problem>"``.
    """


def spec_error(source: str, field: str, problem: str) -> SpecError:
    return SpecError(f"{source}: {field}: {problem}")


# Names afc-mj itself uses inside an output folder, and the experiments' folders.
RESERVED = {"run.json", "metrics", "figures", "index.html", "report.md", "example1", "example2",
            "paper"}


def check_name(source: str, field: str, name, *, reserved: bool = True) -> None:
    """Raise unless ``name`` is a plain name usable as a file or folder name
    (:func:`afc_mj.files.is_plain_name`: letters, digits, "_", "-", "." not first, at most
    64) and, with ``reserved``, none of afc-mj's own names."""
    if not is_plain_name(name):
        raise spec_error(source, field, "must be a plain name (letters, digits, '_', '-', '.', "
                         f"at most 64, no path), got {name!r}")
    if reserved and name in RESERVED:
        raise spec_error(source, field, f"{name!r} is reserved for afc-mj's own files and the "
                         "paper's experiments; choose another name")
