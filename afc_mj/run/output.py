"""The output folder: checked before any simulation, described by a manifest, resumable.

Policy for ``--out DIR`` (documented in README.md, "Output folder"):

* ``DIR`` must be a folder that exists or can be made, and be writable; this is checked
  before any simulation.
* ``DIR/run.json`` (the manifest) lists every run the folder holds, keyed by its file
  (``example1/case2.npz``), with the hash of its resolved specs, its status and fault, and
  the folder's status: ``running``, ``complete``, ``failed`` (with the reason) or
  ``interrupted``, the command, the versions and the start and end times.
* A run whose file, hash and status (``complete``) match the manifest is not repeated
  (resume: rerunning an interrupted command finishes the rest); its recording is read back
  for the tables and figures.
* A run whose key is in the manifest with other specs (another duration, gain, engine...)
  is refused before any simulation, unless ``--overwrite`` (which replaces it).
* A non-empty folder without a manifest holds something else: refused unless
  ``--overwrite`` (files afc-mj did not write are then left alone).
* Tables and figures are rewritten from all the runs of the command at its end.
* One command at a time writes to a folder: an OS lock (``DIR/.afc-mj.lock``,
  :class:`afc_mj.files.FolderLock`) is held from the manifest's first read to the command's
  end; a second command on the same folder stops at once with one line naming the first's
  pid. ``afc-mj study`` and ``afc-mj evaluate`` take the same lock.
* A recording is reused only if its file still is the one the manifest recorded (its
  SHA-256, ``sha256``), so a file replaced by hand is run again.
* A manifest that does not validate (an entry that is not an object, a missing hash) is
  one line naming the field; ``--overwrite`` rebuilds it (every run is then run again).
* Temporary files a killed command left (``.<name>.afc-mj-<random>.tmp``) are removed when
  the next command begins; other hidden or ``.tmp`` files are left alone.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from .. import __version__
from ..files import FolderLock, FolderLocked, remove_stale_temps, write_text
from ..specs.errors import SpecError
from .recording import Recording, spec_json

MANIFEST = "run.json"
SCHEMA = "afc_mj.manifest/1"


def run_hash(run, duration: float | None, engine: str) -> str:
    """SHA-256 of what determines a run's result: its three specs, the MJCF text, the
    duration and the engine (16 hex digits)."""
    try:
        mjcf = Path(run.plant.mjcf).read_text()
    except OSError:
        mjcf = ""
    blob = json.dumps({"plant": spec_json(run.plant), "task": spec_json(run.task),
                       "controller": spec_json(run.controller), "mjcf": mjcf,
                       "duration": duration, "engine": engine}, sort_keys=True, default=str)
    blob = blob.replace(str(run.plant.source), "").replace(str(run.task.source), "")
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def check_folder(out: Path, *, create: bool = False) -> None:
    """Raise :class:`SpecError` unless ``out`` is a writable folder, or could be made one.

    A folder that does not exist is not made unless ``create``: a command checks every input
    first and makes ``out`` only when it begins to write. An existing folder is probed (a
    file written and removed in it)."""
    if not str(out).strip():
        raise SpecError(f"{str(out)!r}: --out: an empty folder name; give a folder")
    try:
        _check_folder(Path(out), create)
    except OSError as err:  # a name too long, a broken mount, ...
        raise SpecError(f"{out}: --out: unusable path ({err.strerror or err})") from None


def _check_folder(out: Path, create: bool) -> None:
    nearest = None
    for parent in [out, *out.parents]:
        if parent.exists() and not parent.is_dir():
            what = "is a file" if parent == out else f"lies under the file {parent}"
            raise SpecError(f"{out}: --out: {what}; expected a folder")
        if parent.exists():
            nearest = parent
            break
    if not create and nearest != out:  # made only when the command begins to write
        if nearest is not None and not os.access(nearest, os.W_OK | os.X_OK):
            raise SpecError(f"{out}: --out: cannot create the folder (its parent {nearest} is "
                            "not writable)")
        return
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SpecError(f"{out}: --out: cannot create the folder ({err.strerror})") from None
    probe = out / f".afc_mj_write_test_{os.getpid()}"
    try:
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise SpecError(f"{out}: --out: the folder is not writable ({err.strerror})") from None


def lock_folder(out: Path, what: str) -> FolderLock:
    """Make ``out`` and take its lock (:class:`afc_mj.files.FolderLock`), or raise
    :class:`SpecError` naming the process that holds it."""
    check_folder(out, create=True)
    try:
        return FolderLock(out).acquire(what)
    except FolderLocked as err:
        raise SpecError(str(err)) from None
    except OSError as err:
        raise SpecError(f"{out}: --out: cannot lock the folder ({err.strerror or err})") from None


_STATUSES = ("complete", "flagged", "failed")


def manifest_errors(data: Any) -> list[str]:
    """The fields of a manifest document that do not validate (``runs.<key>.<field>``)."""
    if not isinstance(data, dict):
        return [f"(top level): expected an object, got {type(data).__name__}"]
    if data.get("schema") != SCHEMA:
        return [f"schema: expected {SCHEMA!r}, got {data.get('schema')!r}"]
    runs = data.get("runs")
    if not isinstance(runs, dict):
        return [f"runs: expected an object, got {type(runs).__name__}"]
    errs = []
    for key, e in runs.items():
        where = f"runs.{key}"
        if not isinstance(e, dict):
            errs.append(f"{where}: expected an object, got {json.dumps(e)[:40]}")
        elif not isinstance(e.get("hash"), str):
            errs.append(f"{where}.hash: expected a string, got {json.dumps(e.get('hash'))[:40]}")
        elif e.get("status") not in _STATUSES:
            errs.append(f"{where}.status: expected one of {', '.join(_STATUSES)}, got "
                        f"{json.dumps(e.get('status'))[:40]}")
        elif not isinstance(e.get("sha256"), (str, type(None))):
            errs.append(f"{where}.sha256: expected a string, got {json.dumps(e.get('sha256'))[:40]}")
    return errs


def file_sha256(path: Path) -> str | None:
    """SHA-256 of a file's bytes (None when it cannot be read)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


class Manifest:
    """``DIR/run.json``: what the folder holds (module docstring)."""

    def __init__(self, out: Path, *, overwrite: bool, command: list[str]):
        self.out, self.overwrite = Path(out), overwrite
        self.path = self.out / MANIFEST
        check_folder(self.out)
        self._read()  # every refusal before the folder is touched
        self.lock = lock_folder(self.out, " ".join(command) or "afc-mj run")
        try:
            self._read()  # again under the lock: another command may have written meanwhile
        except BaseException:
            self.close()
            raise
        self.command = command

    def _read(self) -> None:
        out, overwrite = self.out, self.overwrite
        self.data: dict[str, Any] = {"schema": SCHEMA, "runs": {}}
        if self.path.exists():
            try:
                data = json.loads(self.path.read_text())
            except (OSError, ValueError) as err:
                if not overwrite:
                    raise SpecError(f"{self.path}: manifest: cannot be read ({' '.join(str(err).split())}); "
                                    "use --overwrite (rebuilds it) or another --out folder") from None
                data = None
            errs = manifest_errors(data) if data is not None else []
            if errs and not overwrite:
                more = f" (and {len(errs) - 1} more)" if len(errs) > 1 else ""
                raise SpecError(f"{self.path}: manifest: {errs[0]}{more}: not an afc-mj manifest "
                                "(edited by hand?); use --overwrite (rebuilds it: every run is run "
                                "again) or another --out folder")
            if data is not None and not errs:
                self.data = data
        elif out.is_dir():
            foreign = [p.name for p in out.iterdir() if not p.name.startswith(".")]
            if foreign and not overwrite:
                raise SpecError(f"{out}: --out: the folder holds files afc-mj did not write "
                                f"({', '.join(sorted(foreign)[:3])}{', ...' if len(foreign) > 3 else ''});"
                                " use --overwrite or another folder")

    def close(self) -> None:
        """Release the folder's lock (also when the process ends)."""
        self.lock.release()

    def begin(self) -> None:
        """Mark the folder as running this command (after every check passed) and remove
        temporary files a killed earlier run left (``.<name>.afc-mj-<random>.tmp``, afc-mj's
        own; a user's ``.notes.tmp`` stays)."""
        remove_stale_temps(self.out)
        self.data.update({
            "status": "running", "reason": None, "command": self.command, "started": _now(),
            "ended": None, "afc_mj_version": __version__, "mujoco_version": mujoco.__version__,
            "numpy_version": np.__version__, "python": sys.version.split()[0],
            "platform": platform.platform(),
        })
        self.save()

    def save(self) -> None:
        write_text(self.path, json.dumps(self.data, indent=1, sort_keys=True) + "\n")

    def plan(self, keys_hashes: list[tuple[str, str]]) -> set[str]:
        """The keys whose recordings can be reused; raise on runs with other specs.

        A recording is reused when the manifest lists it as complete (or flagged) with the
        same hash and the file's SHA-256 is the one recorded when it was written."""
        runs = self.data["runs"]
        clash = [k for k, h in keys_hashes if k in runs and runs[k].get("hash") != h]
        if clash and not self.overwrite:
            more = f" and {len(clash) - 1} more" if len(clash) > 1 else ""
            self.close()
            raise SpecError(f"{self.out}: --out: {clash[0]}{more} made with other specs (another "
                            "duration, gain, task or engine); use --overwrite to replace, or "
                            "another folder")
        reuse = set()
        for k, h in keys_hashes:
            e = runs.get(k)
            if e and e.get("hash") == h and e.get("status") in ("complete", "flagged") \
                    and e.get("sha256") and file_sha256(self.out / k) == e["sha256"] \
                    and _loads(self.out / k):
                reuse.add(k)
        return reuse

    def record(self, key: str, run_hash_: str, rec: Recording | None, *, status: str,
               fault: dict | None = None, flags: list | None = None) -> None:
        """Enter a run whose recording ``DIR/<key>`` is saved (its SHA-256 is kept)."""
        self.data["runs"][key] = {"hash": run_hash_, "status": status, "fault": fault,
                                  "flags": flags or [], "sha256": file_sha256(self.out / key),
                                  "steps": None if rec is None else rec.metadata.get("steps"),
                                  "finished": _now()}
        self.save()

    def finish(self, status: str, reason: str | None = None) -> None:
        if self.data.get("status") != "running":  # refused before begin(): leave it as it was
            self.close()
            return
        # The folder is locked, so afc-mj temp files left now are this command's: a worker
        # killed mid-write (interrupted, failed) left them. Nothing half-written stays.
        remove_stale_temps(self.out)
        self.data.update(status=status, reason=reason, ended=_now())
        self.save()
        self.close()


def _loads(path: Path) -> bool:
    try:
        with np.load(path) as z:
            json.loads(str(z["metadata"]))
        return True
    except Exception:  # noqa: BLE001 (any unreadable file is simply rerun)
        return False


# Bytes one recording may take in memory (the arrays of every row); above it a run is refused
# before it starts, with the estimate and how to lower it.
MAX_RECORDING_BYTES = 2 * 1024**3


def check_size(run, duration: float | None) -> None:
    """Refuse a run shorter than one control period, or whose recording would exceed
    :data:`MAX_RECORDING_BYTES`."""
    p, t = run.plant, run.task
    seconds = t.duration if duration is None else duration
    steps = seconds / p.control_dt
    if round(steps) < 1:
        where = "--duration" if duration is not None else f"{t.source}: task.duration"
        raise SpecError(f"{where}: {seconds:g} s is shorter than one control period "
                        f"({p.control_dt:g} s of plant {p.name!r})")
    n, k, r = len(p.joints), len(p.free), len(p.actuators)
    m = 2 * len(p.rolling.contacts) if p.rolling else len(p.holonomic.equalities) * 6
    # t, q, qd, q_ref, qd_ref, tau, d, lambda, lambda_d, readings, diagnostics, qpos, qvel
    # (qpos/qvel bounded by 2 n + 14 for the free joints' extra coordinates).
    per_row = 8 * (1 + 4 * n + 2 * k + r + 8 * m + 8 + 2 * (2 * n + 14))
    need = steps * per_row
    if need > MAX_RECORDING_BYTES:
        most = MAX_RECORDING_BYTES / per_row * p.control_dt
        where = "--duration" if duration is not None else f"{t.source}: task.duration"
        raise SpecError(f"{where}: {seconds:g} s at {p.control_dt:g} s per step "
                        f"needs about {need / 1024**3:.3g} GiB for the recording of "
                        f"{p.name}/{run.case} ({per_row} B per step); the limit is "
                        f"{MAX_RECORDING_BYTES / 1024**3:g} GiB: use --duration {most:.0f} or less")
