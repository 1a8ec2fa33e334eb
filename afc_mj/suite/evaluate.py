"""``afc-mj evaluate CONTROLLER --suite v1 --out DIR``: every cell of a suite for a controller and
the built-in baselines, into a scorecard.

CONTROLLER is a built-in law (``fuzzy``, ``pd``, ``regressor``) or a factory
``factory(plant, task_spec, controller_spec) -> Controller`` (the protocol of
:func:`afc_mj.run.runs.simulate`'s ``factory=``) named ``path.py:Name`` (a Python file, imported
by path) or ``module:Name`` (an importable module). The factory receives the built plant, the
cell's task spec and the plant's controller spec in the suite (its ``fuzzy`` settings: gains
``p``, ``k0``, ``k_lambda``), and may raise ``NotImplementedError`` for a plant it does not
handle (the cell then reads ``n/a``). Any other exception, a fault or a bad torque is a failed
run with its cause.

Runs go to worker processes (:mod:`concurrent.futures`; a factory from a path is imported
again by path in each worker), ordered longest first; the results do not depend on ``--jobs``
or on the order in which runs finish, so two evaluations give byte-identical scorecards apart
from the ``Created`` and ``Machine`` lines. Each run is :func:`simulate_run`: the plant of the
spec (a unilateral plant when its MJCF says so, :mod:`afc_mj.physics.unilateral`), the built-in
law on the compiled engine or the factory's controller, the task's realism wrapper (noise,
saturation), the loop, the health flags; recordings are not kept, only their metrics
(:func:`afc_mj.suite.scorecard.run_result`).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib
import importlib.util
import json
import os
import platform
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from .. import __version__, realism
from ..cli_args import out_path, positive_int, positive_seconds
from ..control.build import available_laws
from ..files import quiet_mujoco
from ..physics.build import build_plant
from ..physics.unilateral import is_unilateral
from ..run import loop
from ..run.recording import spec_json
from ..run.runs import RunSpec, simulate
from ..specs.controller import ControllerSpec
from ..specs.errors import SpecError
from ..specs.plant import PlantSpec, check_timestep
from ..specs.task import NoiseSpec, SurfaceSpec, TaskSpec, check_against_plant
from . import scorecard
from .spec import LAWS, Cell, Suite, engine_version, load_suite, select, suites_folder
from .tuned import apply_factors, read_tuned

Reporter = Callable[[str], None]
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
# Relative cost of a second of simulation per plant (measured with the built-in laws), to
# start the longest runs first.
_COST = {"diff_drive": 1.4, "three_link_arm": 1.1, "wheel": 0.7}


def _one_line(err: BaseException) -> str:
    return f"{type(err).__name__}: {' '.join(str(err).split())}"


# ----------------------------------------------------------------------------- the controller


@dataclass(frozen=True)
class ControllerRef:
    """CONTROLLER as given (``text``), its label in the scorecard, and what workers load:
    ``target`` is the law's name, ``<absolute path>.py:Name`` or ``module:Name``. A tuned law
    (a ``tuned.toml``, :mod:`afc_mj.suite.tuned`) is the built-in law ``target`` labelled
    ``<law>_tuned``, with ``factors`` ((field path, factor), ...) applied to every plant's spec."""

    text: str
    label: str
    target: str
    builtin: bool
    factors: tuple[tuple[str, float], ...] = ()


_FACTORIES: dict[str, Callable] = {}


class ControllerExit(Exception):
    """The controller's module called ``sys.exit`` when imported (each run fails with it)."""


def _is_path(mod: str) -> bool:
    return mod.endswith(".py") or "/" in mod or "\\" in mod


def load_factory(target: str) -> Callable:
    """The factory named by ``path.py:Name`` or ``module:Name`` (cached per process)."""
    if target in _FACTORIES:
        return _FACTORIES[target]
    mod, _, name = target.rpartition(":")
    try:
        if _is_path(mod):
            modname = "afc_mj_user_" + hashlib.sha1(mod.encode()).hexdigest()[:12]
            module = sys.modules.get(modname)
            if module is None:
                spec = importlib.util.spec_from_file_location(modname, mod)
                if spec is None or spec.loader is None:
                    raise SpecError(f"{mod}: CONTROLLER: not a Python file")
                module = importlib.util.module_from_spec(spec)
                sys.modules[modname] = module  # dataclasses and pickling look modules up by name
                try:
                    spec.loader.exec_module(module)
                except BaseException:
                    del sys.modules[modname]
                    raise
        else:
            module = importlib.import_module(mod)
    except SpecError:
        raise
    except SystemExit as err:  # scored as a failed run of every cell, not an exit of afc-mj
        raise ControllerExit(f"{mod}: the module called sys.exit({err.code!r}) when imported") from None
    except Exception as err:  # noqa: BLE001 (a user's module may raise anything on import)
        raise SpecError(f"{mod}: CONTROLLER: cannot import it: {_one_line(err)}") from None
    obj = getattr(module, name, None)
    if obj is None:
        raise SpecError(f"{mod}: CONTROLLER: has no attribute {name!r}")
    if not callable(obj):
        raise SpecError(f"{mod}: CONTROLLER: {name!r} is not callable (expected a factory(plant, "
                        "task_spec, controller_spec) -> Controller)")
    _FACTORIES[target] = obj
    return obj


def parse_controller(text: str) -> ControllerRef:
    """Check CONTROLLER and import a factory once here (one-line :class:`SpecError` if bad)."""
    if text in LAWS:
        return ControllerRef(text, text, text, True)
    if text.endswith(".toml"):  # afc-mj tune's DIR/tuned.toml
        tuned = read_tuned(text)
        return ControllerRef(text, tuned.label, tuned.law, True, tuned.factors)
    mod, sep, name = text.rpartition(":")
    if not sep or not mod or not name.isidentifier():
        raise SpecError(f"{text}: CONTROLLER: expected a built-in law ({', '.join(LAWS)}), a tuned.toml, "
                        "path.py:Name or module:Name")
    if _is_path(mod):
        path = Path(mod).expanduser()
        if not path.is_file():
            raise SpecError(f"{mod}: CONTROLLER: file not found")
        target = f"{path.resolve()}:{name}"
    else:
        target = text
    try:
        load_factory(target)
    except ControllerExit:
        pass  # every run of it fails with cause "exit" (run_job), in the scorecard
    # a factory called like a built-in law must not take that law's column
    return ControllerRef(text, name if name not in LAWS else f"custom:{name}", target, False)


# ----------------------------------------------------------------------------- runs of a cell


@dataclass(frozen=True)
class Job:
    """One run: cell ``cell`` (index), Monte Carlo ``draw``, law ``label`` (``target`` None for
    a built-in law), its specs."""

    cell: int
    draw: int
    label: str
    target: str | None
    plant: PlantSpec
    task: TaskSpec
    controller: ControllerSpec
    cost: float


@cache
def base_specs(plant_file: str) -> tuple[PlantSpec, TaskSpec, ControllerSpec]:
    """A plant's spec, task and ``fuzzy`` controller spec (:func:`afc_mj.run.commands.plant_specs`)."""
    from ..run.commands import plant_specs

    plant, task, controllers = plant_specs(plant_file, controller="fuzzy")
    return plant, task, controllers[0]


def cell_task(cell: Cell, task: TaskSpec, draw: int = 0) -> TaskSpec:
    """The plant's task changed by the cell's condition (:mod:`afc_mj.suite.spec`); a
    ``sensor_noise`` cell's draw ``k`` has the noise seed ``seed + k``."""
    t = replace(task, duration=cell.duration, window=cell.window)
    p, cond = cell.params, cell.condition
    if cond == "perturbed_surface":
        t = replace(t, surface=SurfaceSpec(p["amplitude"], p["omega"]))
    elif cond == "disturbance":
        d = t.disturbance
        t = replace(t, disturbance=replace(d, high=tuple(p["scale"] * x for x in d.high),
                                           low=tuple(p["scale"] * x for x in d.low)))
    elif cond == "sensor_noise":
        t = replace(t, noise=NoiseSpec(p["q"], p["qd"], p["lam"], p["seed"] + draw))
    elif cond == "saturation":
        t = replace(t, torque_limit=tuple(p["torque_limit"]))
    elif cond == "contact_force":
        t = replace(t, lambda_d=tuple(p["lambda_d"]))
    return t


def cell_plants(cell: Cell, plant: PlantSpec) -> list[PlantSpec]:
    """One plant spec per draw (``model_error``: the bodies' mass and inertia factors)."""
    if cell.condition != "model_error":
        return [plant]
    bodies = cell.params["bodies"]
    out = []
    for row in cell.scale_factors():
        extra = tuple((f"{b}.{fld}", f) for b, f in zip(bodies, row, strict=True)
                      for fld in ("mass", "inertia"))
        out.append(replace(plant, scale=plant.scale + extra))
    return out


def laws_of(suite: Suite, ref: ControllerRef) -> list[str]:
    """Scorecard columns: the controller, then the baselines it is not."""
    return [ref.label, *[b for b in suite.baselines if b != ref.label]]


# Refused before any run (with the count): draws of one cell, runs of one evaluation.
MAX_DRAWS = 10_000
MAX_RUNS = 1_000_000


def plan(suite: Suite, ref: ControllerRef) -> tuple[list[Job], dict[tuple[int, str], str]]:
    """Every run of the evaluation, and the laws a plant does not supply ((cell, law) -> why).

    Checks every cell's specs against its plant (building each plant spec once) before any
    simulation: errors name the suite file and the cell.
    """
    from ..run.output import check_size

    jobs, unavailable = [], {}
    built: set[str] = set()
    total = sum(c.draws for c in suite.cells) * len(laws_of(suite, ref))
    if total > MAX_RUNS:
        raise SpecError(f"{suite.path}: cells: the evaluation would make {total:.3g} runs (cells x "
                        f"draws x laws); the limit is {MAX_RUNS:,}: fewer draws, or --cells")
    for k, cell in enumerate(suite.cells):
        task = plant = None
        try:
            if cell.draws > MAX_DRAWS:
                raise SpecError(f"draws: {cell.draws:.3g} draws; the limit is {MAX_DRAWS:,} per cell")
            plant, task, ctrl = base_specs(cell.plant_file)
            t = cell_task(cell, task)
            check_size(RunSpec(plant, t, ctrl, suite.name, cell.id), None)
            plants = cell_plants(cell, plant)
            check_against_plant(t, plant)
            key = json.dumps(spec_json(plants[0]), sort_keys=True, default=str)
            if key not in built:
                built.add(key)
                check_timestep(plants[0])
                build_plant(plants[0])
        except SpecError as err:
            text = str(err)
            for src in {str(x.source) for x in (task, plant) if x is not None}:
                text = text.removeprefix(f"{src}: ")  # the field is the cell's, not the base file's
            text = text.replace("use --duration", "use a duration of")
            raise SpecError(f"{suite.path}: cell[{k}] ({cell.id}): {text}") from None
        laws = available_laws(plant)
        for label in laws_of(suite, ref):
            tuned = label == ref.label and bool(ref.factors)
            law = ref.target if tuned else label
            builtin = law in LAWS and (ref.builtin or label != ref.label)
            if builtin and law not in laws:
                unavailable[(k, label)] = f"plant {plant.name!r} supplies no {law}"
                continue
            c = replace(ctrl, law=law, name="") if builtin else replace(ctrl, name="")
            if tuned:
                c = apply_factors(c, ref.factors)
            cost = cell.duration * _COST.get(plant.name, 0.5) * (1.0 if builtin else 1.5)
            for draw in range(cell.draws):
                p = plants[draw] if len(plants) > 1 else plants[0]
                td = cell_task(cell, task, draw) if draw else t
                jobs.append(Job(k, draw, label, None if builtin else ref.target, p, td, c, cost))
    return jobs, unavailable


def simulate_run(plant_spec: PlantSpec, task: TaskSpec, controller: ControllerSpec,
                 factory: Callable | None = None, name: str = "run"):
    """One closed-loop run, its recording (status ``failed`` at a fault, not raised).

    :func:`afc_mj.run.runs.simulate` itself: the built-in laws on the fused loop where it
    applies, else on the reference loop (the recording's ``loop`` and ``loop_reason`` say
    which and why), a factory's controller on the reference loop.
    """
    try:
        return simulate(RunSpec(plant_spec, task, controller, "suite", name), factory=factory)
    except loop.RunFailed as err:  # simulate applied the health flags to its recording
        return err.recording


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


# Wall-clock seconds one run may take (``--run-timeout``) before it is stopped and scored as
# a failure with cause ``timeout``: the slowest v1 cell takes a few seconds with the built-in
# laws and well under a minute with a Python controller on this project's machines.
RUN_TIMEOUT = 600.0


class RunTimeout(Exception):
    """A run took longer than its time limit (raised by SIGALRM inside the run)."""


def _on_alarm(signum, frame):
    raise RunTimeout()


@contextlib.contextmanager
def _time_limit(timeout: float | None):
    """Raise :class:`RunTimeout` in the block after ``timeout`` s of wall time, through
    SIGALRM, which is the main thread's (a worker process's or the caller's): elsewhere, or
    with None, no limit. Yields the limit in force."""
    timeout = timeout if threading.current_thread() is threading.main_thread() else None
    previous = None
    if timeout:
        previous = signal.signal(signal.SIGALRM, _on_alarm)
        signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        yield timeout
    finally:
        if timeout:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)


def _failure(cause: str, detail: str) -> dict[str, Any]:
    return {"status": "failed", "cause": cause, "t_fault": None, "flags": [], "detail": detail,
            **dict.fromkeys(scorecard.RUN_METRICS)}


def run_job(job: Job, timeout: float | None = RUN_TIMEOUT
            ) -> tuple[tuple[int, int, str], dict[str, Any], float]:
    """Worker: one job's metrics (or ``n/a``, or a failure with its cause).

    Causes besides the plant's faults: ``exception`` (the factory or the controller raised;
    the detail is the exception), ``exit`` (it called ``sys.exit``), ``timeout`` (the run took
    more than ``timeout`` s of wall time; None: no limit; a call from a thread other than the
    main one has no limit, SIGALRM being the main thread's)."""
    quiet_mujoco()
    t0 = time.perf_counter()
    with _time_limit(timeout) as limit:
        try:
            factory = None if job.target is None else load_factory(job.target)
            rec = simulate_run(job.plant, job.task, job.controller, factory, name=job.label)
            res = scorecard.run_result(rec)
        except NotImplementedError as err:
            res = {"status": "n/a", "detail": _one_line(err)}
        except RunTimeout:
            res = _failure("timeout", f"the run took more than {limit:g} s of wall time (--run-timeout)")
        except SystemExit as err:  # a controller must not end the evaluation
            res = _failure("exit", f"the controller called sys.exit({err.code!r})")
        except ControllerExit as err:
            res = _failure("exit", str(err))
        except Exception as err:  # noqa: BLE001 (a user's controller may raise anything)
            if job.target is None and not isinstance(err, SpecError):
                raise  # a bug of the built-in laws is not a score
            res = _failure("exception", _one_line(err))
    return (job.cell, job.draw, job.label), res, time.perf_counter() - t0


def batchable(job: Job) -> bool:
    """Whether ``job`` may go through the batched engine with the other draws of its cell:
    a built-in law on a task with realism options (noise, delay, torque limit), which
    :func:`simulate_run` runs on the reference loop, on a plant that is not unilateral (the
    engine has no contact plant)."""
    return job.target is None and realism.needed(job.task) and not is_unilateral(job.plant)


def units(jobs: list[Job]) -> list[list[int]]:
    """The jobs (indices) as units of work, longest first: the :func:`batchable` draws of one
    (cell, law) together, every other job alone. A batched run costs about
    :data:`BATCHED_COST` of its reference-loop run (docs/evaluate.md, "Engines")."""
    groups: dict[tuple, list[int]] = {}
    for i, j in enumerate(jobs):
        key = ("batch", j.cell, j.label) if batchable(j) else ("one", i)
        groups.setdefault(key, []).append(i)

    def cost(idx: list[int]) -> float:
        return sum(jobs[i].cost * (BATCHED_COST if batchable(jobs[i]) else 1.0) for i in idx)

    return sorted(groups.values(), key=lambda idx: (-cost(idx), idx[0]))


# CPU of a realism run on the batched engine over the same run on the reference loop (measured:
# 11 s against 101 s for 64 runs of 10 s, docs/evaluate.md, "Engines"), to order the units.
BATCHED_COST = 0.15


def run_batch(batch: list[Job], timeout: float | None = RUN_TIMEOUT
              ) -> list[tuple[tuple[int, int, str], dict[str, Any], float]]:
    """Worker: :func:`run_job`'s result for every job of ``batch`` (one :func:`units` unit).

    Several jobs, or one :func:`batchable` job, go through the batched engine
    (:func:`afc_mj.run.batched.simulate_batch`: per run the recording ``simulate_run`` gives,
    to rounding; docs/evaluate.md, "Engines"); when it declines them or raises, or takes more
    than ``timeout`` s, each job is :func:`run_job`."""
    if len(batch) > 1 or (batch and batchable(batch[0])):
        out = _engine_batch(batch, timeout)
        if out is not None:
            return out
    return [run_job(j, timeout) for j in batch]


def _engine_batch(batch: list[Job], timeout: float | None):
    try:
        from ..run.batched import simulate_batch
    except ImportError:
        return None
    quiet_mujoco()
    t0 = time.perf_counter()
    try:
        with _time_limit(timeout):
            recs = simulate_batch([RunSpec(j.plant, j.task, j.controller, "suite", j.label)
                                   for j in batch], nthread=1)
            res = [scorecard.run_result(rec) for rec in recs]
    except Exception:  # noqa: BLE001 (declined, timed out, or a run it cannot set up: run by run)
        return None
    seconds = (time.perf_counter() - t0) / len(batch)
    return [((j.cell, j.draw, j.label), r, seconds) for j, r in zip(batch, res, strict=True)]


class WorkerDied(RuntimeError):
    """A worker process ended without returning its runs (killed, out of memory)."""


def execute(jobs: list[Job], *, workers: int | None = None, report: Reporter | None = None,
            on_done: Callable[[tuple, dict, float], None] | None = None,
            timeout: float | None = RUN_TIMEOUT) -> dict[tuple, dict]:
    """Run ``jobs`` (longest first, in :func:`units`) in ``workers`` processes; results by
    (cell, draw, law). ``timeout``: wall seconds per run (:func:`run_job`)."""
    work = units(jobs)
    workers = max(1, min(workers or os.cpu_count() or 1, len(work) or 1))
    results: dict[tuple, dict] = {}

    def done(key, res, seconds):
        results[key] = res
        if on_done:
            on_done(key, res, seconds)

    if workers == 1:
        for idx in work:
            for r in run_batch([jobs[i] for i in idx], timeout):
                done(*r)
        return results
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)
    try:
        futures = [pool.submit(run_batch, [jobs[i] for i in idx], timeout) for idx in work]
        for fut in as_completed(futures):
            for r in fut.result():
                done(*r)
    except BrokenProcessPool:
        _stop(pool)
        raise WorkerDied("a worker process died (killed or out of memory); rerun the evaluation") from None
    except BaseException:
        _stop(pool)
        raise
    pool.shutdown(wait=True)
    return results


def _stop(pool: ProcessPoolExecutor) -> None:
    import multiprocessing

    pool.shutdown(wait=False, cancel_futures=True)
    for child in multiprocessing.active_children():
        child.terminate()


# ----------------------------------------------------------------------------- the evaluation


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.platform()}, {cpu}, {os.cpu_count()} CPUs"


def _strip_paths(d: dict) -> dict:
    d = dict(d)
    d.pop("source", None)
    if "mjcf" in d:
        try:
            d["mjcf"] = hashlib.sha256(Path(d["mjcf"]).read_bytes()).hexdigest()
        except OSError:
            d["mjcf"] = None
    return d


def specs_hash(jobs: list[Job], ref: ControllerRef) -> str:
    """SHA-256 (16 hex digits) of every run of a cell: specs (MJCF by content) and controller."""
    items = sorted(json.dumps({"law": j.label, "draw": j.draw,
                               "factory": None if j.target is None else ref.text,
                               "plant": _strip_paths(spec_json(j.plant)),
                               "task": _strip_paths(spec_json(j.task)),
                               "controller": _strip_paths(spec_json(j.controller))},
                              sort_keys=True, default=str) for j in jobs)
    return hashlib.sha256("\n".join(items).encode()).hexdigest()[:16]


def suite_file(suite: Suite) -> str:
    try:
        return f"suites/{suite.path.resolve().relative_to(suites_folder().resolve())}"
    except ValueError:
        return str(suite.path)


PROGRESS_EVERY = 10.0  # s between progress lines (runs done, elapsed, ETA) on stderr


def _duration(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{int(seconds // 60)} min {int(seconds % 60):02d} s"
    return f"{int(seconds // 3600)} h {int(seconds % 3600 // 60):02d} min"


def evaluate(suite: Suite, ref: ControllerRef, *, workers: int | None = None,
             report: Reporter | None = None, timeout: float | None = RUN_TIMEOUT,
             planned: tuple[list[Job], dict] | None = None) -> dict[str, Any]:
    """The scorecard document of ``ref`` and the baselines on every cell of ``suite``.

    ``timeout``: wall seconds per run (a longer run fails with cause ``timeout``); ``planned``:
    :func:`plan`'s result when the caller checked it already."""
    quiet_mujoco()
    t0 = time.perf_counter()
    jobs, unavailable = planned if planned is not None else plan(suite, ref)
    laws = laws_of(suite, ref)
    per_cell = {k: sum(1 for j in jobs if j.cell == k) for k in range(len(suite.cells))}
    finished = dict.fromkeys(per_cell, 0)
    cells_done = 0
    details: set[str] = set()
    if report:
        report(f"[{suite.name}] {len(suite.cells)} cells, {len(jobs)} runs, {ref.label} and "
               f"{', '.join(laws[1:])}, {workers or os.cpu_count()} job(s)")

    cost = {(j.cell, j.draw, j.label): j.cost for j in jobs}
    total_cost = sum(cost.values()) or 1.0
    progress = {"runs": 0, "cost": 0.0, "last": time.perf_counter()}

    def on_done(key, res, seconds):
        nonlocal cells_done
        k = key[0]
        finished[k] += 1
        progress["runs"] += 1
        progress["cost"] += cost.get(key, 0.0)
        now = time.perf_counter()
        if report and (now - progress["last"] >= PROGRESS_EVERY or progress["runs"] == 1):
            progress["last"] = now
            elapsed = now - t0
            # ETA from the runs' planned costs (simulated seconds x plant factor), not their count
            eta = elapsed * (total_cost - progress["cost"]) / max(progress["cost"], 1e-9)
            report(f"[{suite.name}] {progress['runs']}/{len(jobs)} runs, {_duration(elapsed)} "
                   f"elapsed, ETA {_duration(eta)}")
        if report and res.get("detail") and res["detail"] not in details:
            details.add(res["detail"])
            report(f"[{suite.name}] {suite.cells[k].id} {key[2]} draw {key[1]}: {res['status']}: "
                   f"{res['detail']}")
        if report and finished[k] == per_cell[k]:
            cells_done += 1
            report(f"[{suite.name} {cells_done}/{len(suite.cells)}] {suite.cells[k].id}: {per_cell[k]} runs, "
                   f"{time.perf_counter() - t0:.0f} s")

    results = execute(jobs, workers=workers, report=report, on_done=on_done, timeout=timeout)
    cells = []
    for k, cell in enumerate(suite.cells):
        entries = {}
        for law in laws:
            if (k, law) in unavailable:
                entries[law] = scorecard.aggregate(cell, None, suite.alpha, unavailable[(k, law)])
                continue
            runs = [results[(k, d, law)] for d in range(cell.draws)]
            na = [r for r in runs if r["status"] == "n/a"]
            if na:
                entries[law] = scorecard.aggregate(cell, None, suite.alpha, na[0]["detail"])
            else:
                entries[law] = scorecard.aggregate(cell, runs, suite.alpha)
        scorecard.add_scores(entries, suite.reference, suite.score)
        cells.append({"id": cell.id, "plant": cell.plant, "condition": cell.condition, "kind": cell.kind,
                      "params": cell.definition()["params"], "metrics": list(cell.metrics),
                      "duration": cell.duration, "window": cell.window, "draws": cell.draws,
                      "specs_hash": specs_hash([j for j in jobs if j.cell == k], ref), "results": entries})
        scorecard.add_intervals(cells[-1], suite.reference, suite.score)
    elapsed = time.perf_counter() - t0
    doc = {
        "schema": scorecard.SCHEMA_ID,
        "suite": {"name": suite.name, "version": suite.version, "base_version": suite.base_version,
                  "file": suite_file(suite), "quick": suite.quick,
                  "selected": suite.selected, "alpha": suite.alpha,
                  "reference": suite.reference, "baselines": list(suite.baselines), "cells": len(cells),
                  "engine": engine_version(), "score": suite.score},
        "controller": {"label": ref.label, "spec": ref.text, "builtin": ref.builtin},
        "laws": laws,
        "environment": {"afc_mj_version": __version__, "mujoco_version": mujoco.__version__,
                        "numpy_version": np.__version__, "python": sys.version.split()[0],
                        "machine": machine(),
                        "created": f"{time.strftime('%Y-%m-%dT%H:%M:%S%z')} ({len(jobs)} runs in "
                                   f"{elapsed:.1f} s wall, {workers or os.cpu_count()} job(s))"},
        "score": {"mode": suite.score,
                  "formula": (scorecard.SCORE_FORMULA if suite.score == "tracking"
                              else scorecard.MULTI_FORMULA),
                  "overall": scorecard.OVERALL_FORMULA, "reference": suite.reference,
                  "interval": scorecard.INTERVAL_TEXT},
        "metrics": scorecard.METRIC_DOCS,
        "cells": cells,
        "summary": scorecard.summary(cells, laws, suite.reference, suite.score),
    }
    return doc


# ----------------------------------------------------------------------------- command line


def add_evaluate_parser(subparsers) -> argparse.ArgumentParser:
    """``afc-mj evaluate``'s arguments (``subparsers`` from ``add_subparsers``)."""
    p = subparsers.add_parser(
        "evaluate", help="score a controller on a benchmark suite against the built-in laws",
        description="Run every cell of a suite for CONTROLLER and the built-in fuzzy, pd and "
                    "regressor laws; write DIR/scorecard.{md,csv,json,png} (docs/evaluate.md).")
    p.add_argument("controller", metavar="CONTROLLER",
                   help=f"a built-in law ({', '.join(LAWS)}), a factory path.py:Name / module:Name, "
                        "factory(plant, task_spec, controller_spec) -> Controller, or a tuned.toml "
                        "(afc-mj tune)")
    p.add_argument("--suite", default="v1", help="a bundled suite's name or a .toml file (default: v1)")
    p.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--jobs", type=positive_int, default=None, metavar="N",
                   help="parallel worker processes (default: number of CPUs; results are identical)")
    p.add_argument("--quick", action="store_true",
                   help="the suite's tiny version ([quick]: short runs, few draws) for smoke tests")
    p.add_argument("--cells", default=None,
                   help="only the cells whose id (plant/name) matches one of these comma-separated "
                        "patterns, e.g. 'arm_*/nominal,wheel/*'")
    p.add_argument("--limit", type=positive_int, default=None, metavar="N", help="only the first N cells")
    p.add_argument("--no-plot", action="store_true", help="skip the figure")
    p.add_argument("--run-timeout", type=positive_seconds, default=RUN_TIMEOUT, metavar="S",
                   help=f"wall seconds one run may take; a longer run fails with cause 'timeout' "
                        f"(default: {RUN_TIMEOUT:g})")
    return p


class _Terminated(BaseException):
    pass


def _on_term(signum, frame):
    raise _Terminated()


def evaluate_command(args: argparse.Namespace, report: Reporter | None = None) -> int:
    """Exit status: 0 scorecard written (failed runs are scored as failures); 1 a worker died;
    2 bad input (one line on stderr); 130 / 143 interrupted by SIGINT / SIGTERM."""
    from ..run.output import check_folder, lock_folder

    quiet_mujoco()
    report = report or (lambda msg: print(msg, file=sys.stderr, flush=True))
    previous = signal.signal(signal.SIGTERM, _on_term)
    lock = None
    try:
        # every check before the first write (nothing is created for a refused input)
        check_folder(args.out)
        ref = parse_controller(args.controller)
        suite = load_suite(args.suite, quick=args.quick)
        patterns = [p.strip() for p in args.cells.split(",") if p.strip()] if args.cells else None
        suite = select(suite, patterns, args.limit)
        planned = plan(suite, ref)
        lock = lock_folder(args.out, f"afc-mj evaluate {args.controller}")
        doc = evaluate(suite, ref, workers=args.jobs, report=report, planned=planned,
                       timeout=getattr(args, "run_timeout", RUN_TIMEOUT))
        paths = scorecard.write(doc, args.out, plot=not args.no_plot)
        from ..report.page import write_report

        write_report(args.out, title=f"afc_mj scorecard: {ref.label} on {doc['suite']['version']}")
    except KeyboardInterrupt:
        print("afc-mj: interrupted by SIGINT; no scorecard written", file=sys.stderr)
        return 130
    except _Terminated:
        print("afc-mj: interrupted by SIGTERM; no scorecard written", file=sys.stderr)
        return 143
    except (SpecError, WorkerDied) as err:
        if getattr(args, "debug", False):
            traceback.print_exc()
        print(f"afc-mj: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT if isinstance(err, SpecError) else EXIT_FAILED
    finally:
        signal.signal(signal.SIGTERM, previous)
        if lock is not None:
            lock.release()
    report(f"scorecard of {ref.label} on {doc['suite']['version']} in {paths[0].parent}")
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """``python -m afc_mj.suite.evaluate CONTROLLER ...`` (until ``afc-mj evaluate`` is wired)."""
    parser = argparse.ArgumentParser(prog="afc-mj")
    parser.add_argument("--debug", action="store_true")
    add_evaluate_parser(parser.add_subparsers(dest="command", required=True))
    return evaluate_command(parser.parse_args(["evaluate", *(sys.argv[1:] if argv is None else argv)]))


if __name__ == "__main__":
    sys.exit(main())
