"""MJCF files: compiling a model with one-line errors, and the plants bundled in ``models/``.

Name resolution (``afc-mj run --plant P``): a ``P`` ending in ``.toml`` or containing a path
separator is a path; any other ``P`` is the name of a bundled plant. A folder or file that
happens to be called like a bundled plant in the current directory never shadows it.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from importlib import resources
from pathlib import Path
from typing import Any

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


# --- the plant's model: the MJCF with the edits its spec asks for -------------------------------


def _edited(spec) -> bool:
    """Whether the plant's model is not its MJCF file as written: a Menagerie robot, motors
    for position servos (``actuation = "torque"``), or a surface constraint."""
    from .menagerie import is_menagerie

    return (is_menagerie(str(spec.mjcf)) or getattr(spec, "actuation", "mjcf") == "torque"
            or (spec.holonomic is not None and spec.holonomic.surface is not None))


def plant_mjspec(spec) -> tuple[mujoco.MjSpec, dict[str, Any]]:
    """The plant's MJCF as an ``MjSpec`` (its file, or a Menagerie robot from the local cache,
    :mod:`afc_mj.physics.menagerie`) with its position servos made motors when the spec says
    ``actuation = "torque"``, and what was done (``menagerie``, ``actuator_swaps``)."""
    from .menagerie import is_menagerie, menagerie_spec, swap_position_servos

    notes: dict[str, Any] = {}
    ref = str(spec.mjcf)
    if is_menagerie(ref):
        s, notes["menagerie"] = menagerie_spec(ref, source=spec.source, field="plant.mjcf")
    else:
        path = Path(spec.mjcf)
        if not path.is_file():
            raise SpecError(f"{spec.source}: plant.mjcf: file not found: {path}")
        try:
            s = mujoco.MjSpec.from_file(str(path))
        except ValueError as err:
            raise SpecError(f"{spec.source}: plant.mjcf: MuJoCo could not compile {path.name}: "
                            f"{' '.join(str(err).split())}") from None
    if getattr(spec, "actuation", "mjcf") == "torque":
        notes["actuator_swaps"] = swap_position_servos(s, spec.actuators, source=spec.source)
    return s, notes


@functools.lru_cache(maxsize=16)
def _compile(spec, text: str) -> tuple[mujoco.MjModel, dict[str, Any]]:
    del text  # part of the key only: the file's content, so an edited file recompiles
    s, notes = plant_mjspec(spec)
    if spec.holonomic is not None and spec.holonomic.surface is not None:
        from .surface import add_surface, added_elements

        kept, s = add_surface(spec, s)
        notes["surface"] = added_elements(spec, kept)
    try:
        model = s.compile()
    except ValueError as err:
        raise SpecError(f"{spec.source}: plant.mjcf: MuJoCo could not compile the plant's model: "
                        f"{' '.join(str(err).split())}") from None
    notes["mjcf"] = s.to_xml()
    return model, notes


def _key(spec):
    ref = Path(str(spec.mjcf))
    text = ref.read_text() if ref.is_file() else str(spec.mjcf)
    return dataclasses.replace(spec, scale=()), text


def compile_plant(spec) -> tuple[mujoco.MjModel, dict[str, Any] | None]:
    """The plant's model (a copy the caller may edit) and the edits made to its MJCF (None
    when it is the file as written, compiled by :func:`load_model`): ``menagerie``,
    ``actuator_swaps``, ``surface`` (:func:`afc_mj.physics.surface.added_elements`) and
    ``mjcf``, the edited model's MJCF text. Model error (``plant.scale``) is the plant's to
    apply. The edited compile is cached by the spec and the file's content."""
    if not _edited(spec):
        return load_model(spec.mjcf), None
    model, notes = _compile(*_key(spec))
    return copy.copy(model), notes


def plant_edits(spec) -> dict[str, Any] | None:
    """The edits of :func:`compile_plant` without a copy of the model."""
    return _compile(*_key(spec))[1] if _edited(spec) else None
