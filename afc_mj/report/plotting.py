"""Figures of Sec. VI from recordings (PNG, headless: matplotlib's Agg backend)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..control.fuzzy import FuzzyPartition  # noqa: E402
from ..files import atomic_path  # noqa: E402
from ..run.recording import Recording  # noqa: E402
from .metrics import per_contact_norm  # noqa: E402

STYLES = ["--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 2))]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def memberships(sets: FuzzyPartition, lo: float, hi: float, xlabel: str, title: str, path: Path) -> Path:
    """Membership functions of one input over ``[lo, hi]`` (Fig. 5(a), (b))."""
    x = np.linspace(lo, hi, 801)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    for m in sets.memberships:
        ax.plot(x, m(x), label=m.label)
    ax.set(xlabel=xlabel, ylabel="membership", title=title, ylim=(-0.02, 1.05))
    ax.legend(fontsize=8, loc="center right")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def series(recs: Sequence[Recording], labels: Sequence[str], key: str, column: int,
           ylabel: str, title: str, path: Path, *, desired: tuple[str, int] | None = None,
           desired_value: float | None = None) -> Path:
    """One column of ``key`` against time for several runs, with the desired signal in a solid line."""
    fig, ax = plt.subplots(figsize=(6, 3.2))
    if desired is not None:
        ax.plot(recs[0]["t"], recs[0][desired[0]][:, desired[1]], "k-", lw=1.2, label="desired")
    if desired_value is not None:
        ax.axhline(desired_value, color="k", lw=1.2, label="desired")
    for i, (rec, label) in enumerate(zip(recs, labels, strict=True)):
        ax.plot(rec["t"], rec[key][:, column], linestyle=STYLES[i % len(STYLES)], lw=1.1, label=label)
    ax.set(xlabel="t (s)", ylabel=ylabel, title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def path_xy(recs: Sequence[Recording], labels: Sequence[str], title: str, path: Path) -> Path:
    """Contact-point path in the plane (Example 2)."""
    fig, ax = plt.subplots(figsize=(5, 5))
    for i, (rec, label) in enumerate(zip(recs, labels, strict=True)):
        ax.plot(rec["q"][:, 0], rec["q"][:, 1], linestyle=STYLES[i % len(STYLES)], label=label)
    ax.set(xlabel="x (m)", ylabel="y (m)", title=title, aspect="equal")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def slip(recs: Sequence[Recording], labels: Sequence[str], title: str, path: Path) -> Path:
    """Slip speed ``|v_contact|`` of each rolling contact (as the metrics table measures it)."""
    fig, ax = plt.subplots(figsize=(6, 3.2))
    for i, (rec, label) in enumerate(zip(recs, labels, strict=True)):
        speeds = per_contact_norm(rec["slip"])
        for k in range(speeds.shape[1]):
            name = label if speeds.shape[1] == 1 else f"{label}, contact {k}"
            ax.plot(rec["t"], speeds[:, k], linestyle=STYLES[(i + k) % len(STYLES)], label=name)
    ax.set(xlabel="t (s)", ylabel="slip speed (m/s)", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)
