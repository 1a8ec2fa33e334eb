"""The figures' fast path draws what matplotlib draws by default, and ``afc-mj run paper``
writes every file it documents, each figure a whole PNG.

The fast path (afc_mj/report/plotting.py): titles at their default place without
matplotlib's search for a place (searched again when a figure has a y offset text), a log
axis' ticks limited to its view, one mathtext parser for every figure. Each is held here to
the reference: the same figure drawn with matplotlib's defaults, pixel for pixel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from afc_mj import cli, paper
from afc_mj.report import paper_figures as F
from afc_mj.report import plotting as P
from afc_mj.run.recording import Recording


def _recording(y: np.ndarray, ref: np.ndarray, t: np.ndarray) -> Recording:
    meta = {"plant": {"joints": ["q1"], "free": ["q1"]}}
    return Recording({"t": t, "q": y[:, None], "q_ref": ref[:, None]}, meta)


def _cases():
    t = np.arange(0.0, 3.0, 1e-3)
    ref = np.sin(t)
    spiky = ref + 1e-3 * np.cos(3 * t)
    spiky[:40] = 30.0  # a start-up panel
    offset = 2e4 + 1e-3 * np.sin(t)  # a y offset text over the main panel's title
    return {
        "start-up, log error, secondary axis": (
            [_recording(spiky, ref, t), _recording(ref + 1e-5 * t, ref, t)],
            dict(secondary=P.Secondary("f (N)", lambda x: 2 * np.asarray(x),
                                       lambda y: np.asarray(y) / 2))),
        "offset text, a constant error": ([_recording(offset, offset + 1e-4, t)], {}),
        "an error over two decades": (
            [_recording(ref + 1e-3 * (1 + 60 * np.abs(np.sin(t))), ref, t)], {}),
    }


def _png(path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im)


@pytest.mark.parametrize("case", list(_cases()))
def test_a_series_figure_is_the_one_matplotlib_draws_by_default(case, tmp_path, monkeypatch):
    recs, extra = _cases()[case]
    labels = [f"run {i}" for i in range(len(recs))]

    def draw(path):
        return P.series(recs, labels, "q_free", 0, "q1 (rad)", "a title as long as the paper's "
                        "longest, over the panel", path, desired=("q_ref", 0), **extra)

    searched = []
    needs = P._needs_title_search
    monkeypatch.setattr(P, "_needs_title_search", lambda fig: searched.append(needs(fig))
                        or searched[-1])
    fast = _png(draw(tmp_path / "fast.png"))
    assert searched == [case.startswith("offset text")]  # only a figure with an offset text is searched

    monkeypatch.setattr(P, "_FIXED_TITLES", {})  # matplotlib's own title placement
    monkeypatch.setattr(P, "_log_ticks_in_view", lambda axis: None)  # its own log locators
    monkeypatch.setattr(P, "_MATHTEXT", None)  # each renderer's own parser
    reference = _png(draw(tmp_path / "reference.png"))
    assert fast.shape == reference.shape
    assert np.array_equal(fast, reference)


def test_a_log_axis_draws_the_same_ticks_from_fewer(tmp_path):
    t = np.linspace(0.0, 2.0, 2001)
    e = np.abs(np.sin(5 * t)) * 1e-1 + 1e-7

    def draw(in_view: bool):
        fig = P._figure(figsize=(4, 3))
        ax = fig.subplots()
        ax.semilogy(t, e)
        if in_view:
            P._log_ticks_in_view(ax.yaxis)
        fig.canvas.draw()
        locs = len(ax.yaxis.get_majorticklocs()), len(ax.yaxis.get_minorticklocs())
        return np.asarray(fig.canvas.buffer_rgba()).copy(), locs

    every, every_locs = draw(False)
    fewer, fewer_locs = draw(True)
    assert np.array_equal(every, fewer)
    assert fewer_locs[0] <= every_locs[0] and fewer_locs[1] < every_locs[1]


@pytest.mark.parametrize("example", list(F.PLANS))
def test_the_figures_longest_first_are_every_figure_once(example):
    order = F.figure_order(example)
    assert sorted(order) == list(range(F.figure_count(example)))
    weights = [F._weight(F.PLANS[example](Path())[i]) for i in order]
    assert weights == sorted(weights, reverse=True)


def test_run_paper_writes_every_documented_file_and_whole_figures(tmp_path):
    assert cli.main(["run", "paper", "--out", str(tmp_path), "--duration", "0.2",
                     "--jobs", "2"]) == 0
    expected = {"run.json", ".afc-mj.lock", "index.html", "report.md", "metrics.csv",
                "metrics.md"}
    figures = []
    for example in paper.EXAMPLES:
        expected |= {f"{example}/{c.name}.npz" for c in paper.cases(example)}
        expected |= {f"{example}/metrics.csv", f"{example}/metrics.md"}
        for _, args, kwargs in F.PLANS[example](tmp_path / example / "figures"):
            png = next(a for a in (*args, *kwargs.values()) if str(a).endswith(".png"))
            figures.append(png)
            expected.add(png.relative_to(tmp_path).as_posix())
    written = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()}
    assert written == expected
    assert len(figures) == 27
    for png in figures:
        with Image.open(png) as im:
            im.verify()
        with Image.open(png) as im:
            assert im.format == "PNG" and im.mode == "RGBA"
            # the figure's own size (no tight crop): 3.0, 3.2 or 5.2 in high at DPI
            assert im.size[1] in {round(h * P.DPI) for h in (3.0, 3.2, 5.2)}
            assert np.asarray(im)[..., 3].min() == 255
