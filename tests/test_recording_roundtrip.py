"""Recordings round trip bit for bit (arrays with their dtypes, metadata floats), names with
dots keep their tail, the free columns follow the plant's order, every array keeps its unit
and labels in the exports, the recorder keeps what it was given, and a recording holds the
texts of the files its run used (also the package's own specs). Synthetic recordings."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from afc_mj.run.commands import plant_specs
from afc_mj.run.recording import Recorder, Recording, sources

N = 5


def _rec():
    t = 0.001 * np.arange(N)
    q = np.array([[0.1 + 0.2, 1 / 3, -2.5e-300], [np.pi, -0.0, 1e300], [np.nan, 7.0, 1 / 7],
                  [np.inf, -np.inf, 2.0**-1074], [1.0, 2.0, 3.0]])
    arrays = {"t": t, "q": q, "qd": np.arange(3.0 * N).reshape(N, 3) / 7,
              "projection_active": np.array([[True, False]] * N), "steps": np.arange(N, dtype=np.int64),
              "tau": np.float32([[0.1, 0.2]] * N)}
    meta = {"status": "complete", "window": 2 * np.pi, "seed": 2**63 - 1, "gain": 0.1 + 0.2,
            "plant": {"name": "p", "joints": ["a", "b", "c"], "free": ["c", "a"]},
            "arrays": {"q": {"unit": "rad or m", "labels": ["a", "b", "c"]},
                       "qd": {"unit": "rad/s or m/s", "labels": ["a", "b", "c"]},
                       "tau": {"unit": "N m or N", "labels": ["tau1"]},  # wrong length: indices
                       "projection_active": {"unit": "1", "labels": ["theta_c", "theta_m"]}}}
    return Recording(arrays, meta)


def test_save_and_load_are_bit_exact_with_a_dotted_name(tmp_path):
    rec = _rec()
    path = rec.save(tmp_path / "sub" / "case2.k_lambda=1.5")
    assert path == tmp_path / "sub" / "case2.k_lambda=1.5.npz" and path.is_file()
    back = Recording.load(path)
    assert set(back.arrays) == set(rec.arrays)
    for k, a in rec.arrays.items():
        b = back.arrays[k]
        assert b.dtype == a.dtype and b.shape == a.shape, k
        assert a.tobytes() == b.tobytes(), k  # bit for bit (NaN, -0.0, subnormals included)
    assert back.metadata == rec.metadata
    assert back.metadata["gain"] == 0.1 + 0.2 and back.metadata["seed"] == 2**63 - 1
    # numpy alone reads it, as the docstring says
    with np.load(path) as z:
        assert json.loads(str(z["metadata"]))["window"] == 2 * np.pi


def test_free_columns_follow_the_plants_order():
    rec = _rec()
    assert rec.free_index == (2, 0) and rec.free_names == ("c", "a")
    assert np.array_equal(rec["q_free"], rec.arrays["q"][:, [2, 0]], equal_nan=True)
    assert np.array_equal(rec["qd_free"], rec.arrays["qd"][:, [2, 0]])
    assert rec.unit("q") == "rad or m" and rec.unit("projection_active") == "1"


def test_pandas_export_keeps_every_column_label_and_unit():
    pytest.importorskip("pandas")
    rec = _rec()
    df = rec.to_pandas()
    assert list(df.index) == list(rec.arrays["t"])
    for j, name in enumerate("abc"):
        assert np.array_equal(df[f"q[{name}]"].to_numpy(), rec.arrays["q"][:, j], equal_nan=True)
    assert np.array_equal(df["tau[1]"].to_numpy(), rec.arrays["tau"][:, 1])  # labels of the wrong length
    assert "tau[tau1]" not in df
    assert df.attrs["units"]["qd"] == "rad/s or m/s" and df.attrs["units"]["tau"] == "N m or N"
    assert df.attrs["units"]["steps"] == ""  # no metadata: no unit


def test_xarray_export_keeps_units_and_labels():
    pytest.importorskip("xarray")
    rec = _rec()
    ds = rec.to_xarray()
    assert ds["q"].attrs["units"] == "rad or m" and ds["t"].attrs["units"] == "s"
    assert list(ds["projection_active"].coords["projection_active_col"].values) == ["theta_c", "theta_m"]
    assert np.array_equal(ds["q"].sel(q_col="c").values, rec.arrays["q"][:, 2])


def test_the_recorder_keeps_the_rows_and_dtypes_it_was_given():
    r = Recorder(10)
    for k in range(3):
        r.put("x", k, np.array([0.1 + 0.2 * k, 1 / 3]))
        r.put("flag", k, np.array([k % 2 == 0]))
    a = r.arrays(3)
    assert a["x"].shape == (3, 2) and a["x"].dtype == np.float64
    assert a["x"][2, 0] == 0.1 + 0.2 * 2 and a["x"][0, 1] == 1 / 3
    assert a["flag"].dtype == bool and list(a["flag"][:, 0]) == [True, False, True]


def test_sources_hold_the_mjcf_and_every_spec_file_text(tmp_path, monkeypatch):
    plant, task, ctrls = plant_specs("arm_circle")
    monkeypatch.chdir(tmp_path)  # not the project's folder: relative names do not resolve by luck
    src = sources(plant, task, *ctrls)
    assert src["mjcf"] == Path(plant.mjcf).read_text()
    assert src[plant.source] == Path(plant.source).read_text()
    # the package's own specs (the paper's cases) are named relative to the package
    pkg = [s for s in (task, *ctrls) if s.source.startswith("afc_mj/")]
    assert pkg, "arm_circle's task and controllers come from afc_mj/paper.py"
    import afc_mj.paper

    assert src[pkg[0].source] == Path(afc_mj.paper.__file__).read_text()
    # a spec file named relative to the working folder
    Path("my_task.toml").write_text("# my task\n")
    assert sources(plant, replace(task, source="my_task.toml"))["my_task.toml"] == "# my task\n"
    assert "<python>" not in sources(plant, replace(task, source="<python>"))
