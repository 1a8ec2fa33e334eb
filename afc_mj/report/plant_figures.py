"""Generic figures of runs on any plant: the free coordinates against their references, the
torques, lambda (against lambda_d), and the slip of rolling plants; for one run
(:func:`figures`) or for several controllers on one plant (:func:`comparison`).

Labels and units come from the recording alone: the column labels of
``metadata["arrays"][name]["labels"]`` (joint, actuator, contact pair and axis names), the
units of ``metadata["arrays"][name]["unit"]``, and, for coordinates and torques, the joint
types of the MJCF the run used (hinge: rad and N m, slide: m and N).
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from ..run.recording import Recording
from . import plotting as P

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)


def _model(rec: Recording) -> mujoco.MjModel | None:
    text = (rec.metadata.get("sources") or {}).get("mjcf")
    try:
        if text:
            return mujoco.MjModel.from_xml_string(text)
        return mujoco.MjModel.from_xml_path(rec.metadata["plant"]["mjcf"])
    except (ValueError, KeyError):
        return None


def units(rec: Recording) -> dict[str, dict[str, str]]:
    """``{"joint": {name: "rad"|"m"}, "actuator": {name: "N m"|"N"}}`` from the run's MJCF
    (empty dicts when it cannot be compiled: the labels then carry the generic units)."""
    m = _model(rec)
    out: dict[str, dict[str, str]] = {"joint": {}, "actuator": {}}
    if m is None:
        return out
    for j in range(m.njnt):
        out["joint"][m.joint(j).name] = "rad" if int(m.jnt_type[j]) == _HINGE else "m"
    for a in range(m.nu):
        if int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
            j = int(m.actuator_trnid[a, 0])
            out["actuator"][m.actuator(a).name] = "N m" if int(m.jnt_type[j]) == _HINGE else "N"
    return out


def _labels(rec: Recording, name: str, default_count: int) -> list[str]:
    return list(rec.metadata["arrays"].get(name, {}).get("labels") or
                [f"{name}[{i}]" for i in range(default_count)])


def _plots(recs: list[Recording], names: list[str], prefix: str, out: Path) -> list[Path]:
    """The figures of runs on one plant (one curve per run) into ``out/<prefix>_*.png``."""
    out.mkdir(parents=True, exist_ok=True)
    rec = recs[0]
    meta = rec.metadata
    plant = meta["plant"]["name"]
    u = units(rec)
    arrays = meta["arrays"]
    files = []
    for j, c in enumerate(rec.free_names):
        unit = u["joint"].get(c, arrays["q"]["unit"])
        files.append(P.series(recs, names, "q_free", j, f"{c} ({unit})", f"{plant}: {c}",
                              out / f"{prefix}_{c}.png", desired=("q_ref", j),
                              error_label=f"|{c} - {c}_d| ({unit})"))
    for j, a in enumerate(_labels(rec, "tau", rec["tau"].shape[1])):
        unit = u["actuator"].get(a, arrays["tau"]["unit"])
        files.append(P.series(recs, names, "tau", j, f"{a} ({unit})", f"{plant}: actuator {a}",
                              out / f"{prefix}_{a}.png"))
    lam_unit = arrays["lambda"]["unit"]
    for j, lab in enumerate(_labels(rec, "lambda", rec["lambda"].shape[1])):
        has_d = "lambda_d" in rec
        files.append(P.series(recs, names, "lambda", j, f"lambda {lab} ({lam_unit})",
                              f"{plant}: constraint force, {lab}", out / f"{prefix}_lambda{j}.png",
                              desired=("lambda_d", j) if has_d else None,
                              error_label=f"|lambda - lambda_d| ({lam_unit})" if has_d else None))
        if "lambda_newton" in rec and not lam_unit.startswith("N"):
            files.append(P.series(recs, names, "lambda_newton", j, f"force {lab} (N)",
                                  f"{plant}: constraint force in N, {lab}",
                                  out / f"{prefix}_lambda{j}_newton.png"))
    if "slip" in rec:
        files.append(P.slip(recs, names, f"{plant}: slip speed", out / f"{prefix}_slip.png"))
    return files


def figures(rec: Recording, name: str, out: Path) -> list[Path]:
    """The figures of one recording into ``out`` (file names start with ``name``)."""
    return _plots([rec], [f"{name} on {rec.metadata['plant']['name']}"], name, out)


def comparison(recs: dict[str, Recording], out: Path) -> list[Path]:
    """Several controllers on one plant (``afc-mj run --plant P --controller all``): the same
    figures as :func:`figures`, every controller a curve, into ``out/compare_*.png``.

    ``recs``: controller name to recording, all of the same plant (``ValueError`` if not).
    """
    if not recs:
        return []
    plants = {r.metadata["plant"]["name"] for r in recs.values()}
    if len(plants) != 1:
        raise ValueError(f"comparison: the recordings are of several plants: {sorted(plants)}")
    return _plots(list(recs.values()), list(recs), "compare", out)
