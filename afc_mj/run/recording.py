"""The typed recording of one run: required arrays, named extras, units and specs in the
metadata, saved as ``.npz`` (numpy alone loads it).

Row ``k`` holds the state at ``t[k] = k dt``, the torque and disturbance applied over
``[t[k], t[k] + dt)`` and the constraint force MuJoCo computed for that interval. The
metadata (JSON) holds the three resolved specs, the MJCF and TOML texts (so a recording is
self-contained), the seed, the versions and the platform, the evaluation window, and for
every array its unit and column labels (``metadata["arrays"]``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..files import atomic_path

SCHEMA = "afc_mj.recording/1"

# name: (unit, what), for the arrays every recording has.
REQUIRED = {
    "t": ("s", "time of the row"),
    "q": ("rad or m", "generalized coordinates, plant spec's joint order"),
    "qd": ("rad/s or m/s", "generalized velocities"),
    "q_ref": ("rad or m", "reference of the free coordinates"),
    "qd_ref": ("rad/s or m/s", "its derivative"),
    "tau": ("N m or N", "controller output (actuator order)"),
    "d": ("N m or N", "disturbance on q"),
    "lambda": ("plant lambda units", "constraint force over the row's period"),
    "qpos": ("MuJoCo qpos", "full model state, for replay"),
    "qvel": ("MuJoCo qvel", "full model velocities"),
}


@dataclass
class Recording:
    """Time series of one run: ``arrays[name]`` has shape ``(N, ...)``, one row per step.

    ``rec["q_free"]`` and ``rec["qd_free"]`` are the free columns of ``q``/``qd``.
    """

    arrays: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name in ("q_free", "qd_free"):
            return self.arrays[name[:-5]][:, list(self.free_index)]
        return self.arrays[name]

    def __contains__(self, name: str) -> bool:
        return name in self.arrays

    @property
    def free_index(self) -> tuple[int, ...]:
        p = self.metadata["plant"]
        return tuple(p["joints"].index(f) for f in p["free"])

    @property
    def free_names(self) -> tuple[str, ...]:
        return tuple(self.metadata["plant"]["free"])

    def unit(self, name: str) -> str:
        return self.metadata["arrays"][name]["unit"]

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (``.npz``) atomically: every array plus ``metadata`` (JSON string).

        The file is written under a temporary name in the same folder and renamed into place,
        so a crash leaves either the old file or the new one, never half of one. Load with
        numpy alone: ``z = np.load(path); json.loads(str(z["metadata"]))``.
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, metadata=np.array(json.dumps(self.metadata, indent=1)), **self.arrays)
        return path

    def _columns(self, name: str) -> list[str]:
        """Column labels of array ``name`` (its metadata labels, else indices)."""
        a = self.arrays[name]
        width = int(np.prod(a.shape[1:])) if a.ndim > 1 else 1
        labels = self.metadata.get("arrays", {}).get(name, {}).get("labels") or []
        if len(labels) != width:
            labels = [str(i) for i in range(width)]
        return labels

    def to_pandas(self):
        """One ``pandas.DataFrame`` indexed by ``t`` (s): a column ``"<array>[<label>]"`` per
        column of every array (the ``[data]`` extra); units in ``df.attrs["units"]``."""
        import pandas as pd

        cols, units = {}, {}
        for name, a in self.arrays.items():
            if name == "t":
                continue
            flat = a.reshape(len(a), -1)
            for j, label in enumerate(self._columns(name)):
                cols[f"{name}[{label}]"] = flat[:, j]
            units[name] = self.metadata.get("arrays", {}).get(name, {}).get("unit", "")
        df = pd.DataFrame(cols, index=pd.Index(self.arrays["t"], name="t"))
        df.attrs["units"] = units
        return df

    def to_xarray(self):
        """An ``xarray.Dataset`` with dimension ``t`` (s) and one labelled dimension per array
        (``<array>_col``, coordinates from the metadata labels), the ``[data]`` extra.

        Each variable has a ``long_name`` (what it is) and its unit: ``units`` when all its
        columns share one, and always a ``<array>_unit`` coordinate with each column's unit
        (``q`` of the wheel: m, m, rad, rad). The attributes hold the run's identity, the
        versions, the seed, the periods, the status, fault and flags, and the plant, task and
        controller specs and the MJCF and TOML sources as JSON text (what NetCDF stores).
        Write it with ``ds.to_netcdf(path)`` (needs a NetCDF engine such as netCDF4 or scipy).
        """
        import xarray as xr

        meta = self.metadata
        docs = meta.get("arrays", {})
        data = {}
        for name, a in self.arrays.items():
            if name == "t":
                continue
            flat = a.reshape(len(a), -1)
            dim = f"{name}_col"
            doc = docs.get(name, {})
            unit = doc.get("unit", "")
            units = doc.get("units")
            if not (isinstance(units, list) and len(units) == flat.shape[1]):
                units = [unit] * flat.shape[1]
            attrs = {"long_name": doc.get("what") or name.replace("_", " ")}
            if len(set(units)) == 1:
                attrs["units"] = units[0] if units else unit
            data[name] = xr.DataArray(flat, dims=("t", dim),
                                      coords={dim: self._columns(name), f"{name}_unit": (dim, units)},
                                      attrs=attrs)
        attrs = {k: str(meta.get(k, "")) for k in ("example", "case", "law", "status", "engine",
                                                   "controller_class", "schema", "afc_mj_version",
                                                   "mujoco_version", "numpy_version", "python",
                                                   "platform")}
        for k in ("control_dt", "physics_timestep", "steps", "duration", "window", "rule_count"):
            if isinstance(meta.get(k), int | float) and not isinstance(meta.get(k), bool):
                attrs[k] = meta[k]
        attrs["seed"] = "none" if meta.get("seed") is None else str(meta["seed"])
        for k in ("plant", "task", "controller", "sources", "fault", "flags"):
            attrs[k] = json.dumps(meta.get(k), sort_keys=True)
        return xr.Dataset(data, coords={"t": ("t", self.arrays["t"], {"units": "s",
                                                                       "long_name": "time"})},
                          attrs=attrs)

    @classmethod
    def load(cls, path: str | Path) -> Recording:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k != "metadata"}
            metadata = json.loads(str(z["metadata"]))
        return cls(arrays, metadata)


class Recorder:
    """Preallocated arrays for ``steps`` rows, filled one row at a time."""

    def __init__(self, steps: int):
        self.steps = steps
        self.buf: dict[str, np.ndarray] = {}

    def put(self, name: str, k: int, value) -> None:
        b = self.buf.get(name)
        if b is None:
            value = np.asarray(value)
            b = self.buf[name] = np.empty((self.steps, *value.shape), dtype=value.dtype)
        b[k] = value

    def arrays(self, rows: int) -> dict[str, np.ndarray]:
        return {k: v[:rows] for k, v in self.buf.items()}


def spec_json(spec) -> dict[str, Any] | None:
    """A spec as JSON-ready data (paths as strings, tuples as lists)."""
    if spec is None:
        return None

    def conv(v):
        if isinstance(v, Path):
            return str(v)
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        return v

    return {"type": type(spec).__name__, **conv(dataclasses.asdict(spec))}


def _text(path) -> str | None:
    path = Path(path)
    if not path.is_absolute() and path.parts[:1] == ("afc_mj",):  # a module of the package
        path = Path(__file__).resolve().parents[2] / path
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError):
        return None


def sources(plant_spec, *specs) -> dict[str, str | None]:
    """The MJCF text and the text of every spec file (by source name) a run used."""
    out = {"mjcf": _text(plant_spec.mjcf)}
    for s in (plant_spec, *specs):
        if s is not None and s.source not in out and not s.source.startswith("<"):
            out[s.source] = _text(s.source)
    return out
