"""Any controller on any described plant: ``afc-mj run --plant plant.toml --controller NAME``.

Only wiring: :func:`afc_mj.constrained.build_plant`, :func:`afc_mj.factory.make_controller`,
:func:`afc_mj.simulate.run`, the metrics table and generic figures (free coordinates against
their references, torques, lambda, and the slip for rolling plants).

Output: ``out/<plant name>/<controller>.npz``, ``metrics.{csv,md}`` (one row per controller,
columns as in README.md), ``figures/<controller>_*.png``.
"""

from __future__ import annotations

from dataclasses import asdict
from importlib import resources
from pathlib import Path

from . import factory
from . import plotting as P
from .constrained import build_plant
from .description import PlantDescription, PlantError, load_description
from .metrics import run_metrics, write_table
from .simulate import ProgressFn, Recording, run


def bundled_plants() -> dict[str, Path]:
    """Plant descriptions shipped in ``models/`` (``*.toml`` and ``*/*.toml``), by plant name."""
    root = Path(str(resources.files("afc_mj.models")))
    found = {}
    for path in sorted([*root.glob("*.toml"), *root.glob("*/*.toml")]):
        found[path.stem] = path
    return found


def resolve(plant: str | Path) -> PlantDescription:
    """A description from a TOML path or the name of a bundled plant."""
    path = Path(plant)
    if path.suffix == ".toml" or path.exists():
        return load_description(path)
    bundled = bundled_plants()
    if str(plant) in bundled:
        return load_description(bundled[str(plant)])
    raise PlantError(f"no plant description {str(plant)!r}: give a .toml path or one of "
                     f"{', '.join(bundled)}")


def available_laws(desc: PlantDescription) -> list[str]:
    """Controllers that can run on ``desc`` (``regressor`` only where the plant supplies one)."""
    return [law for law in factory.LAWS if law != "regressor" or desc.regressor is not None]


def simulate_plant(desc: PlantDescription, law: str, *, duration: float | None = None,
                   progress: ProgressFn | None = None) -> Recording:
    """One run of controller ``law`` on the plant of ``desc`` from its keyframe."""
    plant = build_plant(desc)
    controller = factory.make_controller(desc, plant, law)
    return run(plant, controller, duration=duration or desc.duration,
               disturbance=factory.disturbance(desc), lambda_d=factory.lambda_d(desc),
               progress=progress,
               metadata={"example": desc.name, "plant": str(desc.mjcf.name),
                         "description": desc.source,
                         "case": {"name": law, "law": law, "gains": asdict(desc.gains)},
                         "free_coordinates": list(desc.free),
                         "rule_count": getattr(controller.approximator, "rule_count", 0)})


def figures(desc: PlantDescription, law: str, rec: Recording, out: Path) -> list[Path]:
    """Generic figures of one run."""
    out.mkdir(parents=True, exist_ok=True)
    label = [f"{law} on {desc.name}"]
    files = []
    for j, name in enumerate(desc.free):
        files.append(P.series([rec], label, "q_free", j, f"{name}", f"{desc.name}: {name}",
                              out / f"{law}_{name}.png", desired=("q_ref", j)))
    for j, name in enumerate(desc.actuators):
        files.append(P.series([rec], label, "tau", j, f"{name}", f"{desc.name}: {name}",
                              out / f"{law}_{name}.png"))
    for j in range(rec["lambda"].shape[1]):
        files.append(P.series([rec], label, "lambda", j, f"lambda[{j}]",
                              f"{desc.name}: lambda[{j}]", out / f"{law}_lambda{j}.png",
                              desired=("lambda_d", j) if "lambda_d" in rec.arrays else None))
    if "slip" in rec.arrays:
        files.append(P.slip([rec], label, f"{desc.name}: slip speed", out / f"{law}_slip.png"))
    return files


def run_plant(plant: str | Path, laws: list[str], out: str | Path, *,
              duration: float | None = None, plots: bool = True, report=None) -> list[dict]:
    """Run each controller in ``laws`` on ``plant`` into ``out/<name>``; return metrics rows."""
    desc = resolve(plant)
    for law in laws:
        if law not in available_laws(desc):
            factory.make_approximator(desc, law)  # raises the specific error
    folder = Path(out) / desc.name
    rows = []
    for law in laws:
        rec = simulate_plant(desc, law, duration=duration)
        rec.save(folder / f"{law}.npz")
        rows.append(run_metrics(rec))
        if plots:
            figures(desc, law, rec, folder / "figures")
        if report:
            report(f"[{desc.name}] {law}: done")
    write_table(rows, folder / "metrics")
    return rows
