"""Runs from specs: one plant + one task + one controller, labelled, simulated, saved.

:class:`RunSpec` is the unit of work (the same for the paper's cases and for ``--plant``
runs); :func:`simulate` builds the three pieces and calls the loop; :func:`run_all` runs a
list of them (in parallel processes when asked), saving each recording and returning them.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from ..control.build import build_controller
from ..physics.build import build_plant
from ..specs.controller import ControllerSpec
from ..specs.plant import PlantSpec
from ..specs.task import TaskSpec, check_against_plant
from ..tasks import Task
from . import loop
from .recording import Recording, spec_json

Reporter = Callable[[str], None]
ControllerFactory = Callable[..., object]


@dataclass(frozen=True)
class RunSpec:
    """One run: the three specs and the labels of its row in the metrics table."""

    plant: PlantSpec
    task: TaskSpec
    controller: ControllerSpec
    example: str
    case: str


def simulate(run: RunSpec, *, duration: float | None = None,
             factory: ControllerFactory | None = None, engine: str = "compiled") -> Recording:
    """Build the plant, the task and the controller of ``run`` and simulate them.

    ``factory(plant, task_spec, controller_spec)`` builds the controller (default: the
    built-in laws on ``engine``, ``"compiled"`` or ``"reference"``). ``duration`` overrides
    the task's. Raises
    :class:`afc_mj.run.loop.RunFailed` on a fault, :class:`afc_mj.specs.SpecError` on specs
    that do not fit together.
    """
    check_against_plant(run.task, run.plant)
    plant = build_plant(run.plant)
    if factory is None:
        controller = build_controller(plant, run.task, run.controller, engine=engine)
    else:
        controller = factory(plant, run.task, run.controller)
        engine = "custom"
    meta = {"example": run.example, "case": run.case, "law": run.controller.law,
            "controller": spec_json(run.controller), "engine": engine}
    return loop.run(plant, controller, Task(run.task), duration=duration, metadata=meta)


def _one(args) -> tuple[str, Recording, float]:
    run, duration, engine = args
    t0 = time.perf_counter()
    rec = simulate(run, duration=duration, engine=engine)
    return run.case, rec, time.perf_counter() - t0


def stderr_report(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_all(runs: Sequence[RunSpec], folder: Path, *, duration: float | None = None,
            jobs: int | None = None, report: Reporter | None = stderr_report,
            label: str = "", engine: str = "compiled") -> dict[str, Recording]:
    """Simulate ``runs`` (in ``jobs`` processes), saving ``folder/<case>.npz`` as each ends.

    Results do not depend on ``jobs`` (each run is deterministic and independent).
    """
    folder.mkdir(parents=True, exist_ok=True)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(runs)))
    work = [(r, duration, engine) for r in runs]
    recs: dict[str, Recording] = {}

    def finished(case: str, rec: Recording, seconds: float) -> None:
        recs[case] = rec
        rec.save(folder / f"{case}.npz")
        if report:
            report(f"[{label} {len(recs)}/{len(work)}] {case}: {seconds:.1f} s")

    if jobs == 1:
        for w in work:
            finished(*_one(w))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for result in pool.map(_one, work):
                finished(*result)
    return {r.case: recs[r.case] for r in runs}
