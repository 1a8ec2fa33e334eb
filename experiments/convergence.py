"""Physics convergence: every bundled plant and built-in law at several physics timesteps,
the control period fixed.

For every bundled plant (``afc-mj list``) the runs of its default task are repeated with the
MJCF's physics timestep set to each of ``--timesteps`` (ms) while ``control_dt`` stays (the
plant takes ``control_dt / timestep`` physics substeps per control step): the paper's cases
for ``arm_circle`` and ``wheel``, every law the plant supports (``--controller all``) for the
others. The plant's own timestep runs its own file; any other runs a temporary copy of it in
which only ``<option timestep>`` differs (checked: the compiled copy equals the plant's model
in every other field). The table (Markdown, with the command, the durations and the machine
load at its top) gives per run the headline metrics of :mod:`afc_mj.report.metrics` (the
last-period RMS tracking error of each free coordinate, the RMS force error of holonomic
plants, the RMS slip of rolling ones) at every timestep, and the relative difference of the
plant's own timestep's value from the finest timestep's.

    python experiments/convergence.py [--out docs/convergence.md] [--timesteps 1 0.5 0.25 0.1]
        [--plants NAME ...] [--duration S] [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from afc_mj import paper
from afc_mj.files import write_text
from afc_mj.physics.mjcf import bundled_plants
from afc_mj.report.metrics import run_metrics
from afc_mj.run.commands import case_run, plant_runs, plant_specs
from afc_mj.run.loop import RunFailed
from afc_mj.run.runs import RunSpec, simulate

# A 1 ms value within this of the finest timestep's counts as converged (issue 20).
TOLERANCE = 0.02


def plant_run_specs(name: str) -> list[RunSpec]:
    """The runs of plant ``name``: the paper's cases on the paper's plants, else one run per
    law the plant supports, on the plant file's task and gains."""
    cases = [c.name for c in paper.CASES if c.plant == name]
    if cases:
        return [case_run(c) for c in cases]
    return plant_runs(*plant_specs(name, None, "all"))


def metric_names(row: dict) -> list[str]:
    """The headline columns of a metrics row: last-period RMS error per free coordinate, then
    the force error (holonomic) and the RMS slip (rolling) where the row has them."""
    errs = [k for k in row if k.startswith("rms_err_") and k.endswith("_last")]
    return errs + [k for k in ("rms_force_err_last", "rms_slip") if k in row]


def _model_fields(m: mujoco.MjModel) -> dict[str, bytes]:
    out = {}
    for name in dir(m):
        if name.startswith("_"):
            continue
        try:
            a = getattr(m, name)
        except Exception:  # noqa: BLE001 (properties unavailable on this model)
            continue
        if isinstance(a, np.ndarray):
            out[name] = a.tobytes()
    for name in dir(m.opt):
        a = getattr(m.opt, name)
        if not name.startswith("_") and name != "timestep" and not callable(a):
            out[f"opt.{name}"] = np.asarray(a).tobytes()
    return out


def timestep_copy(mjcf: Path, timestep: float, folder: Path) -> Path:
    """A copy of ``mjcf`` in ``folder`` whose ``<option timestep>`` is ``timestep`` (s), every
    other attribute as written; raises ``ValueError`` if the copy compiles to a model that
    differs from the original in anything but the timestep (e.g. a relative file path)."""
    tree = ET.parse(mjcf)
    option = tree.getroot().find("option")
    if option is None:
        option = ET.SubElement(tree.getroot(), "option")
    option.set("timestep", repr(timestep))
    out = folder / f"{mjcf.stem}_{timestep!r}.xml"
    tree.write(out, encoding="unicode")
    m0, m1 = mujoco.MjModel.from_xml_path(str(mjcf)), mujoco.MjModel.from_xml_path(str(out))
    if m1.opt.timestep != timestep or _model_fields(m0) != _model_fields(m1):
        raise ValueError(f"{mjcf}: option.timestep: the copy at {timestep} s does not compile to "
                         "the same model")
    return out


def _one(args) -> tuple[tuple[int, float], dict, float, float]:
    """Worker: metrics of one run (a failed run's up to its fault), its wall time and its
    simulated time (s)."""
    key, run, duration = args
    t0 = time.perf_counter()
    try:
        rec = simulate(run, duration=duration)
    except RunFailed as err:
        rec = err.recording
    simulated = rec.metadata["steps"] * rec.metadata["control_dt"]
    return key, run_metrics(rec), time.perf_counter() - t0, simulated


def plant_timesteps(own_ms: float, timesteps_ms: list[float]) -> list[float]:
    """The timesteps (ms, coarsest first) a plant runs at: ``timesteps_ms`` and its own; when
    its own is the finest of them, also a half and a quarter of it (a reference finer than
    the plant's own step)."""
    ts = {*timesteps_ms, own_ms}
    if own_ms <= min(ts):
        ts |= {own_ms / 2, own_ms / 4}
    return sorted(ts, reverse=True)


def measure(plants: list[str], timesteps_ms: list[float], *, duration: float | None = None,
            jobs: int = 2) -> list[dict]:
    """Every run of every plant at every timestep (:func:`plant_timesteps`); one dict per run:
    ``{"plant", "case", "own_ms", "timesteps", "metrics": {ms: metrics row}, "wall": {ms: s},
    "simulated": {ms: s}}``."""
    out: list[dict] = []
    work = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in plants:
            runs = plant_run_specs(name)
            spec = runs[0].plant
            own = float(mujoco.MjModel.from_xml_path(str(spec.mjcf)).opt.timestep) * 1e3
            own = round(own, 12)
            steps = plant_timesteps(own, timesteps_ms)
            copies = {}
            for ms in steps:
                n = spec.control_dt / (ms * 1e-3)
                if abs(n - round(n)) > 1e-9 * n:
                    raise SystemExit(f"--timesteps: {ms:g} ms does not divide {name}'s control "
                                     f"period {spec.control_dt * 1e3:g} ms")
                copies[ms] = (spec.mjcf if ms == own else
                              timestep_copy(spec.mjcf, spec.control_dt / round(n), Path(tmp)))
            for r in runs:
                out.append({"plant": name, "case": r.case, "own_ms": own, "timesteps": steps,
                            "metrics": {}, "wall": {}, "simulated": {}})
                for ms in steps:
                    run = replace(r, plant=replace(r.plant, mjcf=copies[ms]))
                    work.append(((len(out) - 1, ms), run, duration))
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                results = list(pool.map(_one, work))
        else:
            results = [_one(w) for w in work]
    for (i, ms), row, wall, simulated in results:
        out[i]["metrics"][ms] = row
        out[i]["wall"][ms] = wall
        out[i]["simulated"][ms] = simulated
    return out


def _g(v: float) -> str:
    return f"{v:.4g}" if np.isfinite(v) else "n/a"


def _pct(v: float) -> str:
    return f"{v:.2%}" if np.isfinite(v) else ""


def table(entries: list[dict]) -> tuple[list[str], bool]:
    """Markdown table lines, and whether every tracking and force error at the plant's own
    timestep is within :data:`TOLERANCE` of the finest timestep's (the slip is only shown)."""
    columns = sorted({ms for e in entries for ms in e["timesteps"]}, reverse=True)
    head = ["plant", "run", "metric", *[f"{ms:g} ms" for ms in columns],
            "1 ms vs finest", "own vs finest"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    ok = True
    for e in entries:
        rows, finest, own = e["metrics"], min(e["timesteps"]), e["own_ms"]
        for metric in metric_names(rows[finest]):
            ref = rows[finest][metric]
            cells = []
            for ms in columns:
                if ms not in rows:
                    cells.append("")
                    continue
                v = _g(rows[ms].get(metric, float("nan")))
                if rows[ms]["status"] != "complete":
                    v += f" ({rows[ms]['status']})"
                cells.append(f"**{v}**" if ms == own else v)
            rel = {ms: abs(rows[ms][metric] - ref) / abs(ref) for ms in rows}
            bad = metric != "rms_slip" and not rel[own] <= TOLERANCE
            ok &= not bad
            lines.append("| " + " | ".join([e["plant"], e["case"], f"`{metric}`", *cells,
                                            _pct(rel.get(1.0, float("nan"))),
                                            _pct(rel[own]) + (" (over 2 %)" if bad else "")])
                         + " |")
    return lines, ok


def document(entries: list[dict], *, command: str, wall: float,
             load: tuple[tuple[float, ...], tuple[float, ...]], jobs: int,
             duration: float | None) -> tuple[str, bool]:
    """``docs/convergence.md``: the header (command, durations, load) and the table; and
    whether every plant converged (:func:`table`)."""
    lines, ok = table(entries)
    walls = [w for e in entries for w in e["wall"].values()]
    columns = sorted({ms for e in entries for ms in e["timesteps"]}, reverse=True)
    substeps = ", ".join(f"{ms:g} ms: {round(1 / ms)}" for ms in columns)
    own = sorted({(e["plant"], e["own_ms"]) for e in entries})
    lengths = ", ".join(f"{v:g} s" for v in sorted({round(v, 9) for e in entries
                                                  for v in e["simulated"].values()}))
    simulated = (f"{lengths} simulated (--duration)" if duration else
                 f"the task's duration ({lengths}) simulated")
    return "\n".join([
        "# Physics convergence of the bundled plants",
        "",
        f"Generated by `{command}` (do not edit by hand; the method is in the script's "
        "docstring).",
        "",
        f"- Runs: {len(entries)} runs (plant x law or paper case), each at several physics "
        f"timesteps, {len(walls)} simulations of {simulated}; the control period stays 1 ms "
        f"(physics substeps per control step: {substeps}); compiled engine, {jobs} processes. "
        f"Wall time {wall:.0f} s (one simulation: {min(walls):.1f} to {max(walls):.1f} s).",
        f"- Machine load (1, 5, 15 min averages, {os.cpu_count()} CPUs): "
        f"{', '.join(f'{x:.2f}' for x in load[0])} at the start, "
        f"{', '.join(f'{x:.2f}' for x in load[1])} at the end.",
        f"- MuJoCo {mujoco.__version__}. Each plant's own timestep (its MJCF; in bold): "
        + ", ".join(f"{p} {ms:g} ms" for p, ms in own) + ". A plant whose own timestep is its "
        "finest also runs at a half and a quarter of it.",
        "- Metrics (`afc_mj/report/metrics.py`): `rms_err_<c>_last`, the RMS tracking error of "
        "free coordinate c over the last disturbance period (rad); `rms_force_err_last`, the "
        "RMS force error over that window (the plant's lambda units); `rms_slip`, the RMS "
        "slip speed of the rolling contacts over the whole run (m/s).",
        "- \"vs finest\": |value - value at the run's finest timestep| / |value at the finest "
        f"timestep|. Converged: every tracking and force error at the plant's own timestep "
        f"within {TOLERANCE:.0%} of the finest timestep's (the slip is shown, not judged).",
        "- Engines: the fused compiled loop (`afc_mj/run/fast.py`) at every timestep, but for "
        "a plant with measured geometry (`three_link_arm`) at more than one substep, which the "
        "fused loop does not take: there the reference loop runs the same compiled laws "
        "(`afc_mj/run/runs.py`).",
        f"- Result: {'every plant converged' if ok else 'NOT every plant converged (marked over 2 %)'}.",
        "",
        *lines,
        "",
    ]), ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("docs/convergence.md"), help="Markdown file")
    ap.add_argument("--timesteps", type=float, nargs="+", default=[1.0, 0.5, 0.25, 0.1],
                    help="physics timesteps, ms (each must divide the control period)")
    ap.add_argument("--plants", nargs="+", default=list(bundled_plants()),
                    help="bundled plant names (default: all)")
    ap.add_argument("--duration", type=float, help="simulated seconds per run (default: the task's)")
    ap.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    args = ap.parse_args(argv)
    unknown = [p for p in args.plants if p not in bundled_plants()]
    if unknown:
        ap.error(f"--plants: no bundled plant named {', '.join(unknown)} (known: "
                 f"{', '.join(bundled_plants())})")
    if any(not ms > 0 for ms in args.timesteps) or len(set(args.timesteps)) < 2:
        ap.error("--timesteps: give at least two different positive timesteps (ms)")
    if args.duration is not None and not args.duration > 0:
        ap.error(f"--duration: must be a positive number of seconds, got {args.duration}")
    timesteps = sorted(set(args.timesteps), reverse=True)
    command = "python experiments/convergence.py " + shlex.join(sys.argv[1:] if argv is None else argv)
    load0, t0 = os.getloadavg(), time.perf_counter()
    entries = measure(args.plants, timesteps, duration=args.duration, jobs=max(1, args.jobs))
    wall = time.perf_counter() - t0
    text, _ = document(entries, command=command.strip(), wall=wall, load=(load0, os.getloadavg()),
                       jobs=max(1, args.jobs), duration=args.duration)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
