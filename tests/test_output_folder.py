"""The output folder's policy (afc_mj/run/output.py, README "Output folder") and the files
afc-mj writes (afc_mj/files.py): the resume key follows every spec that changes a result and
not where the spec files lie; a run is reused only when complete or flagged with the same
key and the same file; other specs, another schema and other files are refused; a refused
command rewrites nothing; stale temporary files go, a user's stay; file modes follow the
umask; a failed write leaves nothing. No simulation: recordings are synthetic."""

from __future__ import annotations

import json
import os
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from afc_mj.files import atomic_path, is_temp_name, write_text
from afc_mj.run.commands import plant_specs
from afc_mj.run.output import MANIFEST, Manifest, check_folder, check_size, run_hash
from afc_mj.run.recording import Recording
from afc_mj.run.runs import RunSpec
from afc_mj.specs import SpecError

KEY = "example1/case2.npz"


@pytest.fixture(scope="module")
def run() -> RunSpec:
    plant, task, ctrls = plant_specs("arm_circle")
    return RunSpec(plant, task, ctrls[0], "example1", "case2")


# ----------------------------------------------------------------------------- the resume key


def test_the_run_hash_follows_every_spec_duration_and_engine(run):
    h = run_hash(run, 1.0, "compiled")
    assert re.fullmatch(r"[0-9a-f]{16}", h)
    assert run_hash(run, 1.0, "compiled") == h
    c = run.controller
    others = [run_hash(run, 1.0, "reference"), run_hash(run, 2.0, "compiled"),
              run_hash(run, None, "compiled"),
              run_hash(replace(run, controller=replace(c, gains=replace(c.gains, k0=c.gains.k0 + 1))), 1.0,
                       "compiled"),
              run_hash(replace(run, task=replace(run.task, lambda_d=(12.0,))), 1.0, "compiled"),
              run_hash(replace(run, plant=replace(run.plant, scale=(("link2.mass", 1.5),))), 1.0, "compiled")]
    assert h not in others and len(set(others)) == len(others)


def test_the_run_hash_follows_the_mjcf_text(run, tmp_path):
    xml = tmp_path / "arm.xml"
    text = Path(run.plant.mjcf).read_text()
    xml.write_text(text)
    r = replace(run, plant=replace(run.plant, mjcf=xml))
    h = run_hash(r, 1.0, "compiled")
    xml.write_text(text.replace("<actuator>", "<actuator>\n    <!-- edited -->"))
    assert run_hash(r, 1.0, "compiled") != h


def test_the_run_hash_does_not_depend_on_where_the_spec_files_lie(run):
    a = replace(run, plant=replace(run.plant, source="one/arm.toml"),
                task=replace(run.task, source="one/t.toml"))
    b = replace(run, plant=replace(run.plant, source="two/x/arm.toml"),
                task=replace(run.task, source="two/x/t.toml"))
    assert run_hash(a, 1.0, "compiled") == run_hash(b, 1.0, "compiled")


# ----------------------------------------------------------------------------- the manifest


def _rec(value=0.0, steps=3):
    return Recording({"t": np.arange(steps) * 1e-3, "q": np.full((steps, 2), value)},
                     {"status": "complete", "steps": steps})


def _first_command(out, status="complete", flags=None, key=KEY, h="h1", content=None):
    m = Manifest(out, overwrite=False, command=["afc-mj", "run"])
    m.begin()
    rec = _rec()
    if content is None:
        rec.save(out / key)
    else:
        (out / key).parent.mkdir(parents=True, exist_ok=True)
        (out / key).write_bytes(content)
    m.record(key, h, rec, status=status, flags=flags)
    m.finish("complete")


def _plan(out, keys_hashes, overwrite=False):
    m = Manifest(out, overwrite=overwrite, command=["afc-mj", "run"])
    try:
        return m.plan(keys_hashes)
    finally:
        m.close()


@pytest.mark.parametrize("status, reused", [("complete", True), ("flagged", True), ("failed", False)])
def test_resume_reuses_complete_and_flagged_runs_only(tmp_path, status, reused):
    _first_command(tmp_path, status)
    assert _plan(tmp_path, [(KEY, "h1")]) == ({KEY} if reused else set())


@pytest.mark.parametrize("status", ["complete", "flagged", "failed"])
def test_a_run_with_other_specs_is_refused_unless_overwrite(tmp_path, status):
    _first_command(tmp_path, status)
    with pytest.raises(SpecError, match=f"{KEY} made with other specs"):
        _plan(tmp_path, [(KEY, "h2")])
    assert _plan(tmp_path, [(KEY, "h2")], overwrite=True) == set()


def test_a_recording_replaced_or_unreadable_is_run_again(tmp_path):
    _first_command(tmp_path)
    _rec(value=1.0).save(tmp_path / KEY)  # a valid recording, but not the one recorded
    assert _plan(tmp_path, [(KEY, "h1")]) == set()
    other = tmp_path / "other"
    _first_command(other, content=b"not a recording")  # recorded as it is: same bytes, unreadable
    assert _plan(other, [(KEY, "h1")]) == set()


def test_the_manifest_keeps_flags_and_steps(tmp_path):
    flags = [{"cause": "sliding", "t": 0.5, "detail": "x"}]
    _first_command(tmp_path, "flagged", flags=flags)
    entry = json.loads((tmp_path / MANIFEST).read_text())["runs"][KEY]
    assert entry["flags"] == flags and entry["steps"] == 3 and entry["status"] == "flagged"


def test_other_files_and_another_schema_are_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(SpecError, match=r"files afc-mj did not write \(notes\.txt\)"):
        Manifest(tmp_path, overwrite=False, command=[])
    other = tmp_path / "other"
    other.mkdir()
    (other / MANIFEST).write_text(json.dumps({"schema": "someone.else/1", "runs": {}}))
    with pytest.raises(SpecError, match=r"run\.json: manifest: schema"):
        Manifest(other, overwrite=False, command=[])


def test_a_refused_command_leaves_the_manifest_as_it_was(tmp_path):
    _first_command(tmp_path)
    before = (tmp_path / MANIFEST).read_bytes()
    m = Manifest(tmp_path, overwrite=False, command=["afc-mj", "run", "again"])
    m.finish("failed", "refused before it began")
    assert (tmp_path / MANIFEST).read_bytes() == before


def test_begin_removes_afc_mjs_stale_temporary_files_only(tmp_path):
    _first_command(tmp_path)
    stale = [tmp_path / "example1" / ".case3.npz.afc-mj-k2j4.tmp", tmp_path / ".run.json.afc-mj-x1.tmp"]
    mine = [tmp_path / "example1" / ".notes.tmp", tmp_path / ".draft.tmp"]
    for p in stale + mine:
        p.write_text("")
    m = Manifest(tmp_path, overwrite=False, command=[])
    m.begin()
    m.finish("complete")
    assert not any(p.exists() for p in stale) and all(p.exists() for p in mine)


def test_the_folder_must_be_a_folder(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(SpecError, match=r"--out: is a file; expected a folder"):
        check_folder(f)
    with pytest.raises(SpecError, match=r"--out: lies under the file .*file; expected a folder"):
        check_folder(f / "sub")


def test_run_length_limits(run):
    with pytest.raises(SpecError, match="shorter than one control period"):
        check_size(run, 0.4e-3)  # 0.4 of the 1 ms period
    check_size(run, 0.6e-3)  # rounds to one period
    check_size(run, 60.0)
    # 25 000 s at 1 ms is 2.5e7 rows; even 96 B per row (t, q, qd, q_ref, qd_ref, tau, d as
    # float64, without lambda, qpos, qvel) is 2.4e9 B > 2 GiB
    with pytest.raises(SpecError, match="GiB"):
        check_size(run, 25_000.0)


# ----------------------------------------------------------------------------- the files


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_have_opens_usual_mode(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        p = write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert p.stat().st_mode & 0o777 == mode


def test_a_failed_write_leaves_neither_file_nor_temporary(tmp_path):
    (tmp_path / "keep.txt").write_text("old")
    with pytest.raises(RuntimeError), atomic_path(tmp_path / "keep.txt") as tmp:
        assert is_temp_name(tmp.name) and tmp.name.startswith(".keep.txt")
        tmp.write_text("half")
        raise RuntimeError("killed mid-write")
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]
    assert (tmp_path / "keep.txt").read_text() == "old"
