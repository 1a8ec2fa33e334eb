"""Generic figures of a run on any plant: the free coordinates against their references,
the torques, lambda (against lambda_d), and the slip of rolling plants."""

from __future__ import annotations

from pathlib import Path

from ..run.recording import Recording
from . import plotting as P


def figures(rec: Recording, name: str, out: Path) -> list[Path]:
    """The figures of one recording into ``out`` (file names start with ``name``)."""
    out.mkdir(parents=True, exist_ok=True)
    meta = rec.metadata
    plant = meta["plant"]["name"]
    label = [f"{name} on {plant}"]
    arrays = meta["arrays"]
    files = []
    for j, c in enumerate(rec.free_names):
        files.append(P.series([rec], label, "q_free", j, c, f"{plant}: {c}",
                              out / f"{name}_{c}.png", desired=("q_ref", j)))
    for j, a in enumerate(arrays["tau"]["labels"]):
        files.append(P.series([rec], label, "tau", j, a, f"{plant}: {a}", out / f"{name}_{a}.png"))
    for j, lab in enumerate(arrays["lambda"]["labels"]):
        files.append(P.series([rec], label, "lambda", j, f"lambda {lab} ({arrays['lambda']['unit']})",
                              f"{plant}: lambda {lab}", out / f"{name}_lambda{j}.png",
                              desired=("lambda_d", j) if "lambda_d" in rec else None))
    if "slip" in rec:
        files.append(P.slip([rec], label, f"{plant}: slip speed", out / f"{name}_slip.png"))
    return files
