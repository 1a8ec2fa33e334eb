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
