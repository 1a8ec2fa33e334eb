"""afc_mj: a MuJoCo benchmark for controllers of constrained mechanical systems.

Reproduces Chang & Chen, "Robust tracking designs for both holonomic and nonholonomic
constrained mechanical systems: adaptive fuzzy approach": plants are MJCF models whose
constraints are MuJoCo constraints; controllers read arrays and return torques.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("afc_mj")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
