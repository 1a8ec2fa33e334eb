"""MJCF files: compiling a model with one-line errors, and the plants bundled in ``models/``.

Name resolution (``afc-mj run --plant P``): a ``P`` ending in ``.toml`` or containing a path
separator is a path; any other ``P`` is the name of a bundled plant. A folder or file that
happens to be called like a bundled plant in the current directory never shadows it.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import mujoco

from ..files import is_path
from ..specs.errors import SpecError


def models_root() -> Path:
    return Path(str(resources.files("afc_mj.models")))


def model_path(name: str) -> Path:
    """Path of a bundled model file (``"arm_circle.xml"``) in the ``models/`` folder."""
    path = models_root() / name
    if not path.is_file():
        raise FileNotFoundError(f"no bundled model file named {name!r}")
    return path


def bundled_plants() -> dict[str, Path]:
    """Plant TOML files shipped in ``models/`` (``*.toml`` and ``*/*.toml``), by file stem."""
    root = models_root()
    return {p.stem: p for p in sorted([*root.glob("*.toml"), *root.glob("*/*.toml")])}


def resolve_plant_file(plant: str | Path) -> Path:
    """A plant TOML path from a path or a bundled plant's name (module docstring)."""
    text = str(plant)
    if is_path(text):
        return Path(text)
    bundled = bundled_plants()
    if text in bundled:
        return bundled[text]
    raise SpecError(f"{text}: --plant: no bundled plant of that name (give a .toml path, or one "
                    f"of {', '.join(bundled)})")


def load_model(path: str | Path) -> mujoco.MjModel:
    """Compile an MJCF file, with a one-line error naming the file on failure."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"file not found: {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:  # MuJoCo reports XML/compile errors as ValueError
        one_line = " ".join(str(err).split())  # MuJoCo's message spans lines
        raise ValueError(f"MuJoCo could not compile {path.name}: {one_line}") from None
