"""Runs from specs: one plant + one task + one controller, labelled, simulated, saved.

:class:`RunSpec` is the unit of work (the same for the paper's cases and for ``--plant``
runs); :func:`simulate` builds the three pieces and calls the loop; :func:`run_all` runs a
list of them (in parallel processes when asked), saving each recording and returning them.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from .. import realism
from ..control.build import build_controller
from ..files import quiet_mujoco
from ..physics.build import build_plant
from ..physics.mjplant import PlantWarning
from ..specs.controller import ControllerSpec
from ..specs.plant import PlantSpec
from ..specs.task import TaskSpec, check_against_plant
from ..tasks import Task
from . import fast, health, loop
from .output import Manifest, check_size, run_hash
from .recording import Recording, sources, spec_json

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
    quiet_mujoco()  # the Python API too: MuJoCo's log never lands in the working folder
    check_against_plant(run.task, run.plant)
    plant = build_plant(run.plant)
    if factory is None:
        controller = build_controller(plant, run.task, run.controller, engine=engine)
    else:
        controller = factory(plant, run.task, run.controller)
        engine = "custom"
    if realism.needed(run.task):
        controller = realism.Realism(controller, plant, run.task)
    meta = {"example": run.example, "case": run.case, "law": run.controller.law,
            "controller": spec_json(run.controller), "engine": engine,
            "sources": sources(run.plant, run.task, run.controller)}
    try:
        task = Task(run.task)
        # The fused compiled loop when it handles the combination, else the reference loop
        # (same arrays and metadata; tests/test_fast_loop.py compares them).
        rec = None
        if engine == "compiled":
            why = fast.unsupported(plant, controller, task)
            if why is None:
                rec = fast.fast_run(plant, controller, task, duration=duration,
                                    metadata={**meta, "loop": "fused"}, name=run.case)
                why = "the fused loop handed the run back (a state it cannot reproduce the plant's use of)"
            meta["loop_reason"] = why
        if rec is None:
            rec = loop.run(plant, controller, task, duration=duration,
                           metadata={**meta, "loop": "reference"}, name=run.case)
    except loop.RunFailed as err:
        health.apply(err.recording)
        raise
    return health.apply(rec)


def preflight(runs: Sequence[RunSpec], duration: float | None, engine: str) -> None:
    """Every check that needs no simulation, for every run, before anything is written:
    sizes, the specs against each other and against the model, the controller's build.
    The plants' warnings (:class:`afc_mj.physics.mjplant.PlantWarning`) are printed on stderr,
    each once, as ``afc-mj: warning: <file>: <field>: <problem>``; the runs do not repeat them."""
    shown: set[str] = set()
    for r in runs:
        check_size(r, duration)
        check_against_plant(r.task, r.plant)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", PlantWarning)
            plant = build_plant(r.plant)
        for w in caught:
            if issubclass(w.category, PlantWarning) and str(w.message) not in shown:
                shown.add(str(w.message))
                print(f"afc-mj: warning: {w.message}", file=sys.stderr, flush=True)
            elif not issubclass(w.category, PlantWarning):
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        plant.reset(Task(r.task))
        controller = build_controller(plant, r.task, r.controller, engine=engine)
        if realism.needed(r.task):
            realism.Realism(controller, plant, r.task)


def _one(args) -> tuple[str, Recording, float]:
    """Worker: one run; a fault returns the recording up to it (status ``failed``)."""
    run, duration, engine = args
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():  # preflight has shown the plant's warnings once
            warnings.simplefilter("ignore", PlantWarning)
            rec = simulate(run, duration=duration, engine=engine)
    except loop.RunFailed as err:
        rec = err.recording
    return run.case, rec, time.perf_counter() - t0


def _exit_quietly(signum, frame):
    raise SystemExit(128 + signum)  # unwinds: a file being written is removed, not left half


def worker_init() -> None:
    # Ctrl-C reaches the whole process group: only the parent handles it (it stops the
    # workers), so the terminal shows one line, not a traceback per worker. SIGTERM ends a
    # worker through SystemExit, so the atomic writes of a figure worker clean up.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_quietly)


def stderr_report(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class WorkerDied(RuntimeError):
    """A worker process ended without returning its runs (killed, out of memory)."""


def run_all(runs: Sequence[RunSpec], folder: Path, *, duration: float | None = None,
            jobs: int | None = None, report: Reporter | None = stderr_report,
            label: str = "", engine: str = "compiled", manifest: Manifest | None = None,
            prefix: str = "") -> dict[str, Recording]:
    """Simulate ``runs`` (in ``jobs`` processes), saving ``folder/<case>.npz`` as each ends.

    With a ``manifest``, runs it lists as complete with the same specs are read back instead
    of simulated, and every finished run is recorded in it at once (``prefix`` is the
    folder's path relative to the manifest's). Results do not depend on ``jobs``. A run that
    fails (a plant fault) is saved up to the fault and reported; the others go on.
    """
    for r in runs:
        check_size(r, duration)
    folder.mkdir(parents=True, exist_ok=True)
    keys = {r.case: f"{prefix}{r.case}.npz" for r in runs}
    hashes = {r.case: run_hash(r, duration, engine) for r in runs}
    reuse = manifest.plan([(keys[c], hashes[c]) for c in keys]) if manifest else set()
    recs: dict[str, Recording] = {}
    for r in runs:
        if keys[r.case] in reuse:
            recs[r.case] = Recording.load(folder / f"{r.case}.npz")
    todo = [r for r in runs if r.case not in recs]
    if report and recs:
        report(f"[{label}] {len(recs)} run(s) already complete in {folder}, kept")
    done = len(recs)

    def finished(case: str, rec: Recording, seconds: float) -> None:
        nonlocal done
        done += 1
        recs[case] = rec
        rec.save(folder / f"{case}.npz")
        status = rec.metadata["status"]
        if manifest:
            manifest.record(keys[case], hashes[case], rec, status=status, fault=rec.metadata["fault"],
                            flags=rec.metadata.get("flags"))
        if report:
            what = (f"{seconds:.1f} s" if status == "complete" else f"FAILED: {_fault_text(rec)}"
                    if status == "failed" else f"{seconds:.1f} s, FLAGGED: "
                    + "; ".join(f"{f['cause']} from t = {f['t']:.3f} s" for f in rec.metadata["flags"]))
            meta = rec.metadata
            if meta.get("engine") == "compiled" and meta.get("loop") == "reference":
                # no silent slow path: a compiled run the fused loop did not take says why
                what += f" (on the reference loop: {meta.get('loop_reason')})"
            report(f"[{label} {done}/{len(runs)}] {case}: {what}")

    work = [(r, duration, engine) for r in todo]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(work) or 1))
    if jobs == 1:
        for w in work:
            finished(*_one(w))
    elif work:
        pool = ProcessPoolExecutor(max_workers=jobs, initializer=worker_init)
        try:
            futures = [pool.submit(_one, w) for w in work]
            for fut in as_completed(futures):
                finished(*fut.result())
        except BrokenProcessPool:
            _stop(pool)
            raise WorkerDied(f"[{label}] a worker process died (killed or out of memory); "
                             "rerun the same command to finish the remaining runs") from None
        except BaseException:  # interrupted: stop the workers, keep what is saved
            _stop(pool)
            raise
        pool.shutdown(wait=True)
    return {r.case: recs[r.case] for r in runs}


def _stop(pool: ProcessPoolExecutor) -> None:
    """End the simulation workers now (they write no files: the parent saves), then let the
    pool's manager thread finish, so that nothing of it is left for the interpreter's exit."""
    for child in multiprocessing.active_children():
        child.kill()
    pool.shutdown(wait=True, cancel_futures=True)


def _fault_text(rec: Recording) -> str:
    f = rec.metadata["fault"]
    return f"{f['cause']} at t = {f['t']:.4f} s: {f['detail']}"
