"""Typed, immutable specs: :class:`PlantSpec` (the MJCF and its parts), :class:`TaskSpec`
(what to track and what disturbs), :class:`ControllerSpec` (the law and its settings), and
their TOML loaders."""

from .controller import (
                         LAWS,
                         TUNABLE,
                         AdaptationSpec,
                         ControllerSpec,
                         Gains,
                         PartitionSpec,
                         SetsSpec,
                         SlidingSpec,
                         with_field,
)
from .errors import SpecError
from .plant import HolonomicConstraint, PlantSpec, RollingConstraint
from .task import DisturbanceSpec, InitialState, NoiseSpec, ReferenceSpec, SurfaceSpec, TaskSpec
from .toml import SpecFile, load_controller, load_file, load_plant, load_task

__all__ = [
    "LAWS", "TUNABLE", "AdaptationSpec", "ControllerSpec", "DisturbanceSpec", "Gains", "HolonomicConstraint",
    "InitialState", "NoiseSpec", "PartitionSpec", "PlantSpec", "ReferenceSpec", "RollingConstraint",
    "SetsSpec", "SlidingSpec", "SpecError", "SpecFile", "SurfaceSpec", "TaskSpec", "load_controller",
    "load_file", "load_plant", "load_task", "with_field",
]
