"""Tabular export of a recording: pandas and xarray views with labels and units."""

import numpy as np
import pytest

from afc_mj.run.commands import simulate_case

pd = pytest.importorskip("pandas")
xr = pytest.importorskip("xarray")


@pytest.fixture(scope="module")
def rec():
    return simulate_case("case7_fuzzy", duration=0.05)


def test_to_pandas_has_every_column_labelled(rec):
    df = rec.to_pandas()
    assert df.index.name == "t" and len(df) == 50
    np.testing.assert_array_equal(df["q[theta]"], rec["q"][:, 2])
    np.testing.assert_array_equal(df["lambda[wheel/ground y]"], rec["lambda"][:, 1])
    width = sum(int(np.prod(a.shape[1:])) if a.ndim > 1 else 1 for k, a in rec.arrays.items() if k != "t")
    assert df.shape[1] == width
    assert df.attrs["units"]["lambda"] == "N"


def test_to_xarray_labels_dimensions_and_units(rec):
    ds = rec.to_xarray()
    assert ds["q"].dims == ("t", "q_col") and list(ds["q"].q_col.values) == ["x", "y", "theta", "phi"]
    np.testing.assert_array_equal(ds["tau"].sel(tau_col="tau2").values, rec["tau"][:, 1])
    assert ds["slip"].attrs["units"] == "m/s (world x, y)" and ds.t.attrs["units"] == "s"
    assert ds.attrs["case"] == "case7_fuzzy"


def _joint_units(mjcf_text: str, joints) -> list[str]:
    """From the MJCF text alone: a joint is a hinge unless its type (or its class's) is
    "slide"; hinges in rad, slides in m. (The bundled plants set the type per joint.)"""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(mjcf_text)
    types = {j.get("name"): j.get("type", "hinge") for j in root.iter("joint") if j.get("name")}
    return ["m" if types[j] == "slide" else "rad" for j in joints]


def test_to_xarray_has_one_unit_per_column_and_the_run_in_its_attributes(rec):
    import json

    ds = rec.to_xarray()
    meta = rec.metadata
    units = _joint_units(meta["sources"]["mjcf"], meta["plant"]["joints"])
    assert units == ["m", "m", "rad", "rad"]  # x, y slide; theta, phi hinge (models/wheel.xml)
    assert list(ds["q_unit"].values) == units
    assert list(ds["qd_unit"].values) == [f"{u}/s" for u in units]
    assert list(ds["d_unit"].values) == ["N" if u == "m" else "N m" for u in units]
    assert "units" not in ds["q"].attrs  # mixed columns: no single unit that would be wrong
    assert ds["tau"].attrs["units"] == "N m" and list(ds["q_ref_unit"].values) == ["rad", "rad"]
    assert all(ds[v].attrs["long_name"] for v in ds.data_vars)
    assert json.loads(ds.attrs["plant"]) == meta["plant"]
    assert json.loads(ds.attrs["task"]) == meta["task"]
    assert json.loads(ds.attrs["sources"]) == meta["sources"]
    assert ds.attrs["mujoco_version"] == meta["mujoco_version"] and ds.attrs["seed"] == "none"
    assert ds.attrs["control_dt"] == meta["control_dt"] == 0.001


def test_an_arm_has_a_single_unit_per_array():
    ds = simulate_case("case2", duration=0.01).to_xarray()
    assert ds["q"].attrs["units"] == "rad" and ds["qd"].attrs["units"] == "rad/s"
    assert ds["d"].attrs["units"] == "N m" and ds["tau"].attrs["units"] == "N m"
