"""Figures from recordings (PNG, headless: matplotlib's Agg backend), in one style.

Every time-series figure follows the same rules, so that no curve hides another and no
transient sets the scale:

* the desired signal is a wide grey band under the runs, each run a coloured line with its
  own dash pattern on top (a run that tracks perfectly shows as its dashes on the band);
* beside each tracking plot, an error panel: ``|x - x_d|`` of every run on a log scale;
* the y-limits of the main panel come from the data after ``STARTUP`` s (0.5 s) when the
  start-up would otherwise set the scale; the start-up (its first ``STARTUP`` s at full
  scale) then gets its own narrow panel, and the title says so;
* legends sit below the panels, outside the data; every axis has its physical unit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.mathtext import MathTextParser  # noqa: E402
from matplotlib.ticker import Locator  # noqa: E402
from PIL import Image  # noqa: E402
from PIL.PngImagePlugin import PngInfo  # noqa: E402

from ..control.fuzzy import FuzzyPartition  # noqa: E402
from ..files import atomic_path  # noqa: E402
from ..run.recording import Recording  # noqa: E402
from .metrics import per_contact_norm  # noqa: E402

STARTUP = 0.5  # s: the start-up transient that must not set a figure's scale
COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf"]
DASHES = ["-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 1))]
DESIRED = {"color": "0.55", "lw": 4.0, "alpha": 0.45, "solid_capstyle": "butt", "zorder": 1}
RC = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8,
      "xtick.labelsize": 8, "ytick.labelsize": 8, "axes.grid": True, "grid.alpha": 0.3,
      "figure.dpi": 110}
DPI = 110


def run_style(i: int) -> dict:
    """Line style of the ``i``-th run of a figure (colour, dashes, width)."""
    return {"color": COLORS[i % len(COLORS)], "ls": DASHES[i % len(DASHES)], "lw": 1.3, "zorder": 3}


@dataclass(frozen=True)
class Secondary:
    """A secondary y-axis: ``label`` and the maps between the primary unit and its unit."""

    label: str
    forward: Callable[[np.ndarray], np.ndarray]
    inverse: Callable[[np.ndarray], np.ndarray]


# zlib level 1: about a third of level 6's encoding time for files about 1.3x larger.
PNG_COMPRESS_LEVEL = 1
_PNG_INFO = PngInfo()
_PNG_INFO.add_text("Software", f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/")


# One mathtext parser for every figure: Agg gives each renderer (each figure) its own, and
# the parser caches its layouts per parser, so each figure would parse its log axes' labels
# ($10^{-3}$, ...) again (about 5 ms each, the same 14 or so in every figure).
_MATHTEXT: MathTextParser | None = MathTextParser("path")


def _figure(**kwargs) -> Figure:
    """A figure of its own Agg canvas at :data:`DPI`, constrained layout (outside pyplot: no
    figure manager to make and destroy), sharing :data:`_MATHTEXT`."""
    fig = Figure(dpi=DPI, layout="constrained", **kwargs)
    renderer = FigureCanvasAgg(fig).get_renderer()
    if _MATHTEXT is not None and isinstance(getattr(renderer, "mathtext_parser", None),
                                            MathTextParser):
        renderer.mathtext_parser = _MATHTEXT
    return fig


# Titles at their default place (y = 1) without matplotlib's search for a place above the
# axes' decorations: the search measures every y axis once more at each of the constrained
# layout's two passes and at the draw, and moves a title only above an x axis drawn on top or
# a y offset text (``1e-6``, ``+1e3``). :func:`_render` draws with it and draws again with the
# search when a figure has either of them, so every figure is the one matplotlib would draw.
_FIXED_TITLES = {"axes.titley": 1.0}


def _needs_title_search(fig) -> bool:
    """After a draw: does any axes have a decoration a title may have to move above?"""
    for ax in fig.axes:
        for a in (ax, *ax.child_axes):
            off = a.yaxis.offsetText
            if off.get_visible() and off.get_text():
                return True
            if a.xaxis.get_visible() and (a.xaxis.get_ticks_position() in ("top", "unknown")
                                          or a.xaxis.get_label_position() == "top"):
                return True
    return False


def _render(build: Callable[[], Figure], path: Path) -> Path:
    """``build()`` makes the figure (under :data:`RC`); drawn once and written by :func:`_save`
    (a figure that needs matplotlib's title search is built and drawn again with it)."""
    with plt.rc_context({**RC, **_FIXED_TITLES}):
        fig = build()
        fig.canvas.draw()
        if not _needs_title_search(fig):
            return _save(fig, path)
        plt.close(fig)
    with plt.rc_context(RC):
        return _save(build(), path)


def _save(fig, path: Path) -> Path:
    """Write ``fig`` as a PNG of its own size at :data:`DPI` (atomically) and close it.

    One constrained layout and one draw (none if :func:`_render` has drawn it): ``savefig``
    lays out and draws a figure with a layout engine twice (a dry run, then the real one), and
    ``bbox_inches="tight"`` would measure it a third time for nothing (the constrained layout
    already keeps everything inside the figure)."""
    try:
        if fig.dpi != DPI:
            fig.set_dpi(DPI)
        canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
        if fig.stale:
            canvas.draw()
        image = Image.fromarray(np.asarray(canvas.buffer_rgba()), "RGBA")
        with atomic_path(path) as tmp:
            image.save(tmp, format="png", pnginfo=_PNG_INFO, dpi=(DPI, DPI),
                       compress_level=PNG_COMPRESS_LEVEL)
    finally:
        plt.close(fig)
    return path


class _InView(Locator):
    """The ticks of another locator that fall in the axis' view.

    matplotlib updates every tick a locator returns at each pass of the constrained layout and
    at the draw, and draws only those in view; a log axis' locators return a decade and more
    beyond each end (some 30 minor ticks of 8 per decade). The formatters of a log axis label
    each tick from its value and the view alone, and the view is the inner locator's (its
    ``nonsingular`` and ``view_limits``), so the ticks drawn are the same."""

    def __init__(self, inner: Locator):
        self.inner = inner

    def set_axis(self, axis) -> None:
        super().set_axis(axis)
        self.inner.set_axis(axis)

    def tick_values(self, vmin, vmax):
        return self.inner.tick_values(vmin, vmax)

    # The autoscaling asks the major locator for these (a log axis widens to whole decades).
    def nonsingular(self, v0, v1):
        return self.inner.nonsingular(v0, v1)

    def view_limits(self, vmin, vmax):
        return self.inner.view_limits(vmin, vmax)

    def set_params(self, **kwargs) -> None:
        self.inner.set_params(**kwargs)

    def __call__(self):
        locs = np.asarray(self.inner())
        if self.axis is None or not locs.size:
            return locs
        scale = self.axis.get_transform()
        lo, hi = sorted(scale.transform(self.axis.get_view_interval()))
        pad = 1e-6 * (hi - lo)  # matplotlib draws ticks within 1e-10 of the span outside
        with np.errstate(all="ignore"):
            x = np.asarray(scale.transform(locs), dtype=float)
        return locs[(x >= lo - pad) & (x <= hi + pad)]


def _log_ticks_in_view(axis) -> None:
    """A log axis' major and minor locators limited to the view (:class:`_InView`)."""
    axis.set_major_locator(_InView(axis.get_major_locator()))
    axis.set_minor_locator(_InView(axis.get_minor_locator()))


def _legend_below(fig, handles, labels) -> None:
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 4),
                   frameon=False)


def memberships(sets: FuzzyPartition, lo: float, hi: float, xlabel: str, title: str, path: Path) -> Path:
    """Membership functions of one input over ``[lo, hi]`` (Fig. 5(a), (b)); legend outside."""
    x = np.linspace(lo, hi, 801)

    def build() -> Figure:
        fig = _figure(figsize=(7.5, 3.0))
        ax = fig.subplots()
        for i, m in enumerate(sets.memberships):
            ax.plot(x, m(x), label=m.label, **{**run_style(i), "lw": 1.6})
        ax.set(xlabel=xlabel, ylabel="membership (1)", title=title, ylim=(-0.02, 1.05), xlim=(lo, hi))
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
        return fig

    return _render(build, path)


def _limits(t: np.ndarray, ys: Sequence[np.ndarray], skip: float) -> tuple[tuple[float, float] | None, bool]:
    """y-limits of the data after ``skip`` s, and whether earlier data fall outside them."""
    late = [y[(t > skip) & np.isfinite(y)] for y in ys]
    late = [y for y in late if y.size]
    if t[-1] <= 2 * skip or not late:
        return None, False
    lo, hi = min(float(y.min()) for y in late), max(float(y.max()) for y in late)
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.05
    lo, hi = lo - pad, hi + pad
    early = [y[(t <= skip) & np.isfinite(y)] for y in ys]
    clipped = any(y.size and (y.min() < lo or y.max() > hi) for y in early)
    return ((lo, hi) if clipped else None), clipped


def series(recs: Sequence[Recording], labels: Sequence[str], key: str, column: int,
           ylabel: str, title: str, path: Path, *, desired: tuple[str, int] | None = None,
           desired_value: float | None = None, error_label: str | None = None,
           secondary: Secondary | None = None) -> Path:
    """One column of ``key`` against time for several runs (module docstring's rules).

    ``desired``: (array, column) of the desired signal (or a constant ``desired_value``);
    with one, an error panel ``|x - x_d|`` (log scale) labelled ``error_label`` is drawn.
    ``secondary``: a second y-axis in another unit (e.g. lambda in N).
    """
    t = recs[0]["t"]
    ys = [rec[key][:, column] for rec in recs]
    ts = [rec["t"] for rec in recs]
    ref = None
    if desired is not None:
        ref = recs[0][desired[0]][:, desired[1]]
    elif desired_value is not None:
        ref = np.full_like(t, desired_value, dtype=float)
    ylim, clipped = _limits(t, ys + ([ref] if ref is not None else []), STARTUP)
    widths = [3.0] + ([0.9] if clipped else []) + ([2.0] if ref is not None else [])

    def build() -> Figure:
        fig = _figure(figsize=(2.6 * sum(widths) / 1.6 + 1.0, 3.2))
        axes = list(fig.subplots(1, len(widths), gridspec_kw={"width_ratios": widths},
                                 squeeze=False)[0])
        ax = axes.pop(0)
        start = axes.pop(0) if clipped else None
        err_ax = axes.pop(0) if ref is not None else None
        for a in [ax] + ([start] if start is not None else []):
            if ref is not None:
                a.plot(t, ref, label="desired", **DESIRED)
            for i, (ti, y) in enumerate(zip(ts, ys, strict=True)):
                a.plot(ti, y, label=labels[i], **run_style(i))
        ax.set(xlabel="t (s)", ylabel=ylabel, xlim=(t[0], t[-1]))
        ax.set_title(title + (f"  (y-scale from t > {STARTUP:g} s)" if clipped else ""))
        if ylim is not None:
            ax.set_ylim(*ylim)
        if secondary is not None:
            ax.secondary_yaxis("right", functions=(secondary.forward, secondary.inverse)).set_ylabel(
                secondary.label)
        if start is not None:
            start.set(xlim=(t[0], STARTUP), xlabel="t (s)", title=f"start-up, 0-{STARTUP:g} s, full scale")
        if err_ax is not None:
            for i, (rec, ti, y) in enumerate(zip(recs, ts, ys, strict=True)):
                r = (rec[desired[0]][:, desired[1]] if desired is not None else
                     np.full_like(ti, desired_value, dtype=float))
                e = np.abs(y - r)
                err_ax.semilogy(ti, np.where(e > 0, e, np.nan), **{**run_style(i), "lw": 1.0})
            _log_ticks_in_view(err_ax.yaxis)
            err_ax.set(xlabel="t (s)", ylabel=error_label or f"|error| ({_unit(ylabel)})",
                       title="tracking error (log scale)", xlim=(t[0], t[-1]))
        handles, names = ax.get_legend_handles_labels()
        _legend_below(fig, handles, names)
        return fig

    return _render(build, path)


def _unit(label: str) -> str:
    """The unit in a label's last parentheses: ``"q1 (rad)"`` -> ``"rad"``."""
    if label.endswith(")") and "(" in label:
        return label[label.rindex("(") + 1:-1]
    return "same unit"


def path_xy(recs: Sequence[Recording], labels: Sequence[str], title: str, path: Path, *,
            x: int = 0, y: int = 1) -> Path:
    """Path of ``q[x], q[y]`` in the plane (Example 2: the contact point), start marked."""
    def build() -> Figure:
        fig = _figure(figsize=(5.2, 5.2))
        ax = fig.subplots()
        for i, (rec, label) in enumerate(zip(recs, labels, strict=True)):
            q = rec["q"]
            ax.plot(q[:, x], q[:, y], label=label, **run_style(i))
            ax.plot(q[-1, x], q[-1, y], "o", color=run_style(i)["color"], ms=4)
        ax.plot(recs[0]["q"][0, x], recs[0]["q"][0, y], "k*", ms=8, label="start")
        ax.set(xlabel="x (m)", ylabel="y (m)", title=title + " (dots: end)")
        ax.set_aspect("equal", adjustable="datalim")
        handles, names = ax.get_legend_handles_labels()
        _legend_below(fig, handles, names)
        return fig

    return _render(build, path)


def slip(recs: Sequence[Recording], labels: Sequence[str], title: str, path: Path) -> Path:
    """Slip speed ``|v_contact|`` of each rolling contact (as the metrics table measures it),
    on a log scale, each contact named by its geom pair."""
    def build() -> Figure:
        fig = _figure(figsize=(7.5, 3.2))
        ax = fig.subplots()
        k_style = 0
        for rec, label in zip(recs, labels, strict=True):
            speeds = per_contact_norm(rec["slip"])
            pairs = rec.metadata["arrays"].get("normal_force", {}).get("labels") or [
                f"contact {k}" for k in range(speeds.shape[1])]
            for k in range(speeds.shape[1]):
                name = label if speeds.shape[1] == 1 else f"{label}, {pairs[k]}"
                s = speeds[:, k]
                ax.semilogy(rec["t"], np.where(s > 0, s, np.nan), label=name,
                            **{**run_style(k_style), "lw": 1.0})
                k_style += 1
        _log_ticks_in_view(ax.yaxis)
        ax.set(xlabel="t (s)", ylabel="slip speed (m/s, log scale)", title=title,
               xlim=(recs[0]["t"][0], recs[0]["t"][-1]))
        handles, names = ax.get_legend_handles_labels()
        _legend_below(fig, handles, names)
        return fig

    return _render(build, path)
