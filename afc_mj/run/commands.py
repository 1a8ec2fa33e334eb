"""What ``afc-mj run`` does: the paper's examples, or one plant with a task and controllers.

Output layout::

    out/example1/<case>.npz        one recording per case (afc_mj.run.recording.Recording)
    out/example1/metrics.{csv,md}  one row per case
    out/example1/figures/*.png     Fig. 5(a)-(k)
    out/example2/...               the same for Example 2 (Fig. 7)
    out/metrics.{csv,md}           combined table (``afc-mj run paper``)
    out/<plant>/<controller>.npz, metrics.{csv,md}, figures/   (``afc-mj run --plant``)
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

from .. import paper
from ..control.build import available_laws
from ..files import TEMP_GLOB, is_path, is_temp_name, quiet_mujoco
from ..physics.mjcf import bundled_plants, resolve_plant_file
from ..report.metrics import run_metrics, write_table
from ..specs.controller import LAWS, ControllerSpec
from ..specs.errors import SpecError
from ..specs.plant import PlantSpec, check_timestep
from ..specs.task import TaskSpec
from ..specs.toml import load_controller, load_file, load_plant, load_task
from .output import Manifest, run_hash
from .recording import Recording
from .runs import Reporter, RunSpec, preflight, run_all, simulate, stderr_report, worker_init

PAPER = tuple(paper.EXAMPLES)


def bundled_plant(name: str) -> PlantSpec:
    """The spec of a bundled plant (``arm_circle``, ``wheel``, ``three_link_arm``, ``diff_drive``)."""
    quiet_mujoco()  # the Python API's way in: no MUJOCO_LOG.TXT in the working folder
    return load_plant(resolve_plant_file(name))


def case_run(name: str, *, task: TaskSpec | None = None,
             controller: ControllerSpec | None = None) -> RunSpec:
    """The paper's case ``name`` as a run, optionally with another task or controller."""
    quiet_mujoco()
    c = paper.case(name)
    return RunSpec(bundled_plant(c.plant), task or c.task, controller or c.controller,
                   c.example, c.name)


def simulate_case(name: str, *, duration: float | None = None, task: TaskSpec | None = None,
                  controller: ControllerSpec | None = None, engine: str = "compiled"):
    """Simulate the paper's case ``name`` (see :func:`case_run`); the recording."""
    return simulate(case_run(name, task=task, controller=controller), duration=duration,
                    engine=engine)


def paper_runs(example: str) -> list[RunSpec]:
    """The paper's cases of ``example`` as runs on the bundled plants."""
    quiet_mujoco()
    plants: dict[str, PlantSpec] = {}
    runs = []
    for c in paper.cases(example):
        if c.plant not in plants:
            plants[c.plant] = load_plant(bundled_plants()[c.plant])
        runs.append(RunSpec(plants[c.plant], c.task, c.controller, example, c.name))
    return runs


def check_plan(groups: list[tuple[str, list[RunSpec]]], out: Path, *, duration, engine: str,
               overwrite: bool, command: list[str]) -> Manifest:
    """Everything before the first simulation: every run's checks (:func:`preflight`), the
    output folder, and the manifest's reuse policy; then the manifest says ``running``.

    ``groups`` are ``(folder name, runs)`` pairs (the runs of ``out/<folder name>``)."""
    for plant in {id(r.plant): r.plant for _, runs in groups for r in runs}.values():
        check_timestep(plant)
    preflight([r for _, runs in groups for r in runs], duration, engine)
    manifest = Manifest(out, overwrite=overwrite, command=command)
    manifest.plan([(f"{name}/{r.case}.npz", run_hash(r, duration, engine))
                   for name, runs in groups for r in runs])
    manifest.begin()
    return manifest


class _Recordings(dict):
    """The recordings of a folder, each loaded when a figure first asks for it."""

    def __init__(self, folder: Path):
        super().__init__()
        self.folder = folder

    def __missing__(self, case: str) -> Recording:
        rec = self[case] = Recording.load(self.folder / f"{case}.npz")
        return rec


# A figure worker's recordings, by folder, each loaded once for all the figures it draws
# (a figure reads two or three cases; a worker lives for one command's figures).
_WORKER_RECORDINGS: dict[Path, _Recordings] = {}


def _draw(name: str, folder: Path, index: int, recordings: dict[Path, _Recordings]) -> str:
    from ..report.paper_figures import draw_figure

    recs = recordings.get(folder)
    if recs is None:
        recs = recordings[folder] = _Recordings(folder)
    return str(draw_figure(name, index, recs, folder / "figures"))


def _figures_job(args) -> str:
    """Worker: draw figure ``index`` of example ``name`` from the recordings in its folder."""
    return _draw(*args, _WORKER_RECORDINGS)


def _figures_worker_init() -> None:
    worker_init()
    _WORKER_RECORDINGS.clear()


class _Figures:
    """The paper's figures, one job per figure, drawn in a process pool of ``jobs`` workers
    while the simulations of the next example run (or here, one after the other, with one job).
    The figures of an example are submitted longest first
    (:func:`afc_mj.report.paper_figures.figure_order`), so that the last ones, drawn when
    nothing else runs, are short and the workers end together; each worker loads a recording
    once for all its figures.

    Each figure is written atomically (:func:`afc_mj.files.atomic_path`); on an error or an
    interruption the figures not started are cancelled and those being drawn are finished (a
    SIGTERM to the group ends them through ``SystemExit``, which removes their temporary file).
    A worker killed outright (the simulations' pool stops every child process of this one when
    it is interrupted) can leave its temporary file: once the pool is down, they are removed."""

    def __init__(self, jobs: int | None, report):
        self.workers = jobs or os.cpu_count() or 1
        self.report = report
        self.pool: ProcessPoolExecutor | None = None
        self.drawn: list[tuple[str, Path, list]] = []
        self.recordings: dict[Path, _Recordings] = {}  # those drawn here (``jobs=1``)

    @staticmethod
    def prepare() -> None:
        """Import the figures' modules (matplotlib) here, before the pool forks, so that its
        workers start with them; :func:`_run_examples` calls it while the first example's runs
        go on, rather than between the examples' runs."""
        from ..report import paper_figures  # noqa: F401

    def submit(self, name: str, folder: Path) -> None:
        self.prepare()
        from ..report.paper_figures import figure_order

        work = [(name, folder, i) for i in figure_order(name)]
        if self.workers <= 1:
            self.drawn.append((name, folder, [_draw(*w, self.recordings) for w in work]))
            return
        if self.pool is None:
            self.pool = ProcessPoolExecutor(max_workers=self.workers,
                                            initializer=_figures_worker_init)
        self.drawn.append((name, folder, [self.pool.submit(_figures_job, w) for w in work]))

    def __enter__(self) -> _Figures:
        return self

    def __exit__(self, kind, err, tb) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=kind is not None)
        if kind is not None:
            for _, folder, _ in self.drawn:
                for tmp in (folder / "figures").glob(TEMP_GLOB):
                    if is_temp_name(tmp.name):
                        tmp.unlink(missing_ok=True)

    def wait(self) -> None:
        """Every figure submitted is drawn (raises the first figure's error); report them."""
        for name, folder, files in self.drawn:
            for f in files:
                if not isinstance(f, str):
                    f.result()
            if self.report:
                self.report(f"[{name}] {len(files)} figures in {folder / 'figures'}")


# The fused kernel of each kind of plant (afc_mj.run.fast), and the one signature they are
# called with: (step, mode, the address table).
_KERNELS = {"holonomic": "holonomic_kernel", "nonholonomic": "rolling_kernel"}


def _kernel_signature():
    from numba import types

    return (types.int64, types.int64, types.Array(types.int64, 1, "C"))


def _load_kernels(kinds) -> None:
    """Compile (or load from numba's cache) the fused kernels of these plant kinds here."""
    from . import fast

    for kind in sorted(kinds):
        k = getattr(fast, _KERNELS.get(kind, ""), None)
        if k is not None:
            k.compile(_kernel_signature())


def _compile_job(kinds) -> None:
    """Child process: compile these kernels into numba's on-disk cache, for the parent."""
    worker_init()
    _load_kernels(kinds)


class _Kernels:
    """The fused kernels the paper's runs use, each compiled once, in this process before its
    workers fork (they inherit it), rather than by every worker; a first run after installing
    (an empty cache) compiles the second kind of plant's kernel in a child process at the same
    time as the first kind's here, and this process then loads it from the cache."""

    def __init__(self, kinds_in_order: list[set[str]], jobs: int | None):
        self.loaded: set[str] = set()
        self.child = None
        self.later = set().union(*kinds_in_order[1:]) - kinds_in_order[0] if kinds_in_order \
            else set()
        if self.later and (jobs or os.cpu_count() or 1) > 1:
            import multiprocessing

            self.child = multiprocessing.Process(target=_compile_job, args=(self.later,),
                                                 daemon=True)
            self.child.start()

    def need(self, kinds: set[str]) -> None:
        kinds = kinds - self.loaded
        if not kinds:
            return
        if self.child is not None and kinds & self.later:
            self.child.join()
            self.child = None
        _load_kernels(kinds)
        self.loaded |= kinds

    def close(self) -> None:
        if self.child is not None:
            self.child.terminate()
            self.child.join()
            self.child = None


def _to_simulate(runs: list[RunSpec], name: str, *, duration, engine, manifest) -> set[str]:
    """The plant kinds of the runs of ``name`` that the fused kernels will simulate (not the
    runs a manifest reuses)."""
    if engine != "compiled":
        return set()
    keys = [(f"{name}/{r.case}.npz", run_hash(r, duration, engine)) for r in runs]
    reuse = manifest.plan(keys) if manifest is not None else set()
    return {r.plant.kind for r, (k, _) in zip(runs, keys, strict=True) if k not in reuse}


def _then(report: Reporter | None, action) -> Reporter:
    """``report``, and ``action()`` once, after the first message: a run finished (the runs'
    workers go on meanwhile), or the runs an earlier command left complete (before any run)."""
    pending = [action]

    def wrapped(msg: str) -> None:
        if report:
            report(msg)
        while pending:
            pending.pop()()

    return wrapped


def _simulate_example(name: str, out: Path, *, duration, jobs, report, engine, manifest):
    runs = paper_runs(name)
    folder = out / name
    recs = run_all(runs, folder, duration=duration, jobs=jobs, report=report, label=name,
                   engine=engine, manifest=manifest, prefix=f"{name}/")
    rows = [run_metrics(recs[r.case]) for r in runs]
    write_table(rows, folder / "metrics")
    return rows


def _run_examples(names: list[str], out: Path, *, duration, plots, jobs, report, engine,
                  manifest) -> list[dict]:
    """The examples' runs one example after the other, each example's figures drawn while the
    next one's runs go on; the metrics rows."""
    kinds = [_to_simulate(paper_runs(n), n, duration=duration, engine=engine, manifest=manifest)
             for n in names]
    kernels = _Kernels(kinds, jobs)
    rows: list[dict] = []
    try:
        with _Figures(jobs, report) as figures:
            for k, (name, needed) in enumerate(zip(names, kinds, strict=True)):
                if (jobs or os.cpu_count() or 1) > 1:  # else the runs load them here anyway
                    kernels.need(needed)
                # matplotlib is imported while the first example's runs go on
                says = _then(report, figures.prepare) if plots and k == 0 and \
                    figures.workers > 1 else report
                rows += _simulate_example(name, out, duration=duration, jobs=jobs, report=says,
                                          engine=engine, manifest=manifest)
                if plots:
                    figures.submit(name, out / name)
            if len(names) > 1:
                write_table(rows, out / "metrics")
            figures.wait()
    finally:
        kernels.close()
    return rows


def run_example(name: str, out: str | Path, *, duration: float | None = None, plots: bool = True,
                jobs: int | None = None, report: Reporter | None = stderr_report,
                engine: str = "compiled", manifest: Manifest | None = None) -> list[dict]:
    """Every case of ``name`` (``example1``/``example2``) into ``out/name``; the metrics rows."""
    return _run_examples([name], Path(out), duration=duration, plots=plots, jobs=jobs,
                         report=report, engine=engine, manifest=manifest)


def run_paper(out: str | Path, *, duration: float | None = None, plots: bool = True,
              jobs: int | None = None, report: Reporter | None = stderr_report,
              engine: str = "compiled", manifest: Manifest | None = None) -> list[dict]:
    """Both examples into ``out``, plus the combined table ``out/metrics.{csv,md}``.

    Example 1's figures are drawn while Example 2's runs go on."""
    return _run_examples(list(PAPER), Path(out), duration=duration, plots=plots, jobs=jobs,
                         report=report, engine=engine, manifest=manifest)


def plant_specs(plant: str | Path, task: str | Path | None = None,
                controller: str | Path | None = None) -> tuple[PlantSpec, TaskSpec, list[ControllerSpec]]:
    """The plant, its task and the controllers of ``afc-mj run --plant P [--task T]
    [--controller C]``.

    ``task``: a TOML file with a ``[task]`` table; default: the plant file's own ``[task]``,
    else the paper's task for the paper's plants (:data:`afc_mj.paper.PLANT_DEFAULTS`).
    ``controller``: a law name (``fuzzy``, ``pd``, ``regressor``), ``all`` (every law the
    plant supports), or a TOML file with a ``[controller]`` table; default: the law of the
    plant file's ``[controller]`` (its ``law``, ``fuzzy`` when it names none), else fuzzy. A
    law name takes its gains from the plant file's ``[controller]`` (or the paper's case).
    """
    quiet_mujoco()  # the Python API's way in: no MUJOCO_LOG.TXT in the working folder
    f = load_file(resolve_plant_file(plant))
    if f.plant is None:
        raise SpecError(f"{f.path}: plant: the file has no [plant] table")
    p = f.plant
    default_case = paper.case(paper.PLANT_DEFAULTS[p.name]) if p.name in paper.PLANT_DEFAULTS else None
    if task is not None:
        t = load_task(task)
    elif f.task is not None:
        t = f.task
    elif default_case is not None:
        t = default_case.task
    else:
        raise SpecError(f"{f.path}: task: the plant file has no [task] table; give --task T.toml")
    base = f.controller or (default_case.controller if default_case else None)
    # no --controller: the law the plant file's [controller] names (fuzzy when it names none)
    choice = (f.controller.law if f.controller is not None else "fuzzy") if controller is None \
        else str(controller)
    if is_path(choice):
        return p, t, [load_controller(choice)]
    if choice != "all" and choice not in LAWS:
        raise SpecError(f"{choice}: --controller: expected one of {', '.join(LAWS)}, all, or a "
                        ".toml file with a [controller] table")
    if base is None:
        raise SpecError(f"{f.path}: controller: the plant file has no [controller] table; give "
                        "--controller C.toml")
    laws = available_laws(p) if choice == "all" else [choice]
    return p, t, [replace(base, law=law, name="") for law in laws]


def plant_runs(plant: PlantSpec, task: TaskSpec, controllers: list[ControllerSpec]) -> list[RunSpec]:
    """One run per controller, named by the controller's label (unique)."""
    labels = [c.label for c in controllers]
    if len(set(labels)) != len(labels):
        raise SpecError(f"{plant.source}: controller: two controllers share the name "
                        f"{labels}; give each a name")
    return [RunSpec(plant, task, c, plant.name, c.label) for c in controllers]


def run_plant(plant: PlantSpec, task: TaskSpec, controllers: list[ControllerSpec],
              out: str | Path, *, duration: float | None = None, plots: bool = True,
              jobs: int | None = None, report: Reporter | None = stderr_report,
              engine: str = "compiled", manifest: Manifest | None = None) -> list[dict]:
    """Each controller on ``plant`` under ``task`` into ``out/<plant name>``; the rows."""
    from ..report.plant_figures import comparison, figures

    runs = plant_runs(plant, task, controllers)
    folder = Path(out) / plant.name
    recs = run_all(runs, folder, duration=duration, jobs=jobs, report=report, label=plant.name,
                   engine=engine, manifest=manifest, prefix=f"{plant.name}/")
    rows = [run_metrics(recs[r.case]) for r in runs]
    write_table(rows, folder / "metrics")
    if plots:
        for r in runs:
            figures(recs[r.case], r.case, folder / "figures")
        if len(runs) > 1:
            comparison({r.case: recs[r.case] for r in runs}, folder / "figures")
    return rows
