"""Nothing lost or mixed in one output folder (issue 18, section 2).

* One command at a time writes to a folder: ``afc-mj run``, ``study`` and ``evaluate`` take
  an OS lock (``fcntl.flock`` on ``DIR/.afc-mj.lock``); a second command stops at once with
  one line naming the first's pid, and writes nothing. Tested with two real processes.
* Resume reuses a recording only if the file is the one the manifest recorded (SHA-256).
* The stale-temp cleanup removes only afc-mj's own temporary files.
* A ``run.json`` edited by hand is one line naming the field; ``--overwrite`` rebuilds it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from afc_mj import cli
from afc_mj.files import LOCK_NAME, FolderLock

QUICK = ["--duration", "0.05", "--no-plots", "--jobs", "1"]
CASES = ("case1", "case2", "case3", "case4", "case5", "case2_perturbed")  # afc_mj.paper, Example 1


def one_line_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[")]
    assert len(lines) == 1 and lines[0].startswith("afc-mj: error: "), err
    assert "Traceback" not in err
    return lines[0]


def listing(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _wait_for_lock(out: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    """Until ``proc`` holds the folder's lock (its pid is written in the lock file)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        lock = out / LOCK_NAME
        if lock.exists() and f"pid {proc.pid}" in lock.read_text():
            return
        if proc.poll() is not None:
            raise AssertionError(f"the first command ended early: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError("the first command never took the lock")


def _start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "afc_mj.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _holder(out: Path) -> subprocess.Popen:
    """Another process holding the folder's lock, as a command that runs would."""
    out.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen([sys.executable, "-c", "import sys, time\n"
                             "from afc_mj.files import FolderLock\n"
                             f"lock = FolderLock({str(out)!r}).acquire('afc-mj run paper')\n"
                             "time.sleep(120)\n"])


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    proc.wait(timeout=60)


def test_a_second_run_on_a_busy_folder_stops_naming_the_first(tmp_path, capsys):
    """Two ``afc-mj run`` processes on one folder: the second stops with one line naming the
    first's pid and writes nothing; after the first ends, the same command runs (the OS
    released the lock with the process) and its manifest lists every one of its runs."""
    out = tmp_path / "out"
    first = _start(["run", "--plant", "wheel", "--controller", "pd", "--engine", "reference",
                    "--duration", "300", "--no-plots", "--jobs", "1", "--out", str(out)])
    try:
        _wait_for_lock(out, first)
        t_end = time.monotonic() + 60  # then it marks the manifest running and simulates
        while not ((out / "run.json").exists() and '"running"' in (out / "run.json").read_text()):
            assert time.monotonic() < t_end and first.poll() is None, "the first run did not begin"
            time.sleep(0.05)
        before = listing(out)
        code = cli.main(["run", "example1", "--out", str(out), *QUICK])
        line = one_line_error(capsys.readouterr().err)
        assert code == 2 and f"pid {first.pid}" in line and "another afc-mj command" in line, line
        assert listing(out) == before  # the refused command wrote nothing
    finally:
        _stop(first)
    assert cli.main(["run", "example1", "--out", str(out), *QUICK]) == 0
    runs = json.loads((out / "run.json").read_text())["runs"]
    assert sorted(k for k in runs if k.startswith("example1/")) == sorted(f"example1/{c}.npz" for c in CASES)


@pytest.mark.parametrize("argv", [
    ["study", "k_lambda", "--quick", "--workers", "1", "--no-plots", "--no-progress"],
    ["evaluate", "pd", "--quick", "--cells", "arm_circle/nominal", "--jobs", "1", "--no-plot"],
    ["run", "--plant", "wheel", "--controller", "pd", *QUICK],
], ids=["study", "evaluate", "run"])
def test_every_command_respects_the_lock_of_another_process(argv, tmp_path, capsys):
    out = tmp_path / "out"
    holder = _holder(out)
    try:
        _wait_for_lock(out, holder)
        before = listing(out)
        code = cli.main([*argv, "--out", str(out)])
        line = one_line_error(capsys.readouterr().err)
        assert code == 2 and f"pid {holder.pid}" in line, line
        assert listing(out) == before
    finally:
        _stop(holder)


def test_the_lock_goes_with_its_process(tmp_path):
    """A killed holder leaves no stale lock: the OS drops a flock with the process."""
    out = tmp_path / "out"
    holder = _holder(out)
    _wait_for_lock(out, holder)
    with pytest.raises(RuntimeError, match=f"pid {holder.pid}"):
        FolderLock(out).acquire()
    holder.kill()
    holder.wait(timeout=60)
    lock = FolderLock(out).acquire("me")
    assert f"pid {os.getpid()}: me" in (out / LOCK_NAME).read_text()
    lock.release()


# ----------------------------------------------------------------------------- resume


def test_a_replaced_recording_is_run_again(tmp_path, capsys):
    """case1.npz replaced by the case1 of another duration (0.08 s: 80 rows at 1 kHz): the
    manifest's hash still matches the command, the file does not, so case1 is run again and
    holds the 50 rows of 0.05 s; the five others are kept byte for byte."""
    out, other = tmp_path / "out", tmp_path / "other"
    assert cli.main(["run", "example1", "--out", str(out), *QUICK]) == 0
    assert cli.main(["run", "example1", "--out", str(other), "--duration", "0.08", "--no-plots",
                     "--jobs", "1"]) == 0
    shutil.copy(other / "example1" / "case1.npz", out / "example1" / "case1.npz")
    kept = {c: (out / "example1" / f"{c}.npz").read_bytes() for c in CASES[1:]}
    capsys.readouterr()
    assert cli.main(["run", "example1", "--out", str(out), *QUICK]) == 0
    err = capsys.readouterr().err
    assert "5 run(s) already complete" in err and "] case1:" in err, err
    with np.load(out / "example1" / "case1.npz") as z:
        assert len(z["t"]) == 50
    assert {c: (out / "example1" / f"{c}.npz").read_bytes() for c in CASES[1:]} == kept


def test_stale_temp_cleanup_keeps_the_users_tmp_files(tmp_path):
    out = tmp_path / "out"
    assert cli.main(["run", "example1", "--out", str(out), *QUICK]) == 0
    mine = [out / ".notes.tmp", out / "example1" / ".draft.npz.tmp", out / "example1" / "x.tmp"]
    for p in mine:
        p.write_text("the user's")
    ours = out / "example1" / ".case1.npz.afc-mj-k1ll3d.tmp"
    ours.write_bytes(b"PK\x03\x04half")
    assert cli.main(["run", "example1", "--out", str(out), *QUICK]) == 0
    assert not ours.exists()
    assert all(p.read_text() == "the user's" for p in mine)


# ----------------------------------------------------------------------------- manifest


@pytest.fixture(scope="module")
def done_example1(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("done") / "out"
    assert cli.main(["run", "example1", "--out", str(out), *QUICK]) == 0
    return out


@pytest.mark.parametrize("entry,field", [
    ('"complete"', "runs.example1/case1.npz: expected an object"),
    ("null", "runs.example1/case1.npz: expected an object"),
    ("[1, 2]", "runs.example1/case1.npz: expected an object"),
    ('{"status": "complete"}', "runs.example1/case1.npz.hash: expected a string"),
    ('{"hash": 7, "status": "complete"}', "runs.example1/case1.npz.hash: expected a string"),
    ('{"hash": "ab", "status": "done"}', "runs.example1/case1.npz.status: expected one of"),
    ('{"hash": "ab", "status": "complete", "sha256": 5}', "runs.example1/case1.npz.sha256"),
], ids=["string", "null", "list", "no-hash", "hash-number", "status-unknown", "sha-number"])
def test_a_hand_edited_manifest_is_one_line_naming_the_field(entry, field, done_example1, tmp_path,
                                                             capsys):
    out = tmp_path / "out"
    shutil.copytree(done_example1, out)
    doc = json.loads((out / "run.json").read_text())
    doc["runs"]["example1/case1.npz"] = json.loads(entry)
    (out / "run.json").write_text(json.dumps(doc))
    before = listing(out)
    capsys.readouterr()
    code = cli.main(["run", "example1", "--out", str(out), *QUICK])
    line = one_line_error(capsys.readouterr().err)
    assert code == 2 and f"{out / 'run.json'}: manifest: {field}" in line and "--overwrite" in line, line
    assert listing(out) == before
    if entry != "null":
        return
    # --overwrite rebuilds the manifest: every run again, and a manifest that validates
    assert cli.main(["run", "example1", "--out", str(out), *QUICK, "--overwrite"]) == 0
    from afc_mj.run.output import manifest_errors

    doc = json.loads((out / "run.json").read_text())
    assert manifest_errors(doc) == [] and len(doc["runs"]) == len(CASES)
