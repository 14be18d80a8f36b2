"""Study figures in the dissertation's layouts (ch. 3-6). Inputs are in report units:
angles and errors in degrees (radians for ch. 6, as the dissertation plots them), time
in seconds, the input in its named unit."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from nmes.report.figures import _finish, _plt, outside_legend


def panels(path, columns: Sequence[dict], *, order=("angle", "error", "input"),
           suptitle: str = "", angle_unit: str = "deg", width: float = 6.5) -> None:
    """Stacked panels per column (Figs. 3-1...3-13, 4-2...4-7, 5-9, 5-10).

    Each column: {"t", "q_des", "q", "u", "unit", "title"}; "angle" = desired (dashed)
    vs actual (solid), "error" = desired minus actual, "input" = computed input, and any
    other key of the column names an extra panel {"label", "y"} (e.g. the fatigue state).
    Legends sit outside the axes (figures.py); the error panels state e = q_d - q.
    """
    plt = _plt()
    nc, nr = len(columns), len(order)
    fig, ax = plt.subplots(nr, nc, figsize=(width * nc + 1.4, 2.2 * nr + 0.9), sharex="col",
                           squeeze=False, layout="constrained")
    for j, col in enumerate(columns):
        t = col["t"]
        for i, kind in enumerate(order):
            a = ax[i, j]
            if kind == "angle":
                a.plot(t, col["q_des"], "--", color="0.3", lw=1.0, label="desired")
                a.plot(t, col["q"], color="C0", lw=1.0, label="actual")
                a.set_ylabel(f"angle ({angle_unit})")
                if j == nc - 1:
                    outside_legend(a)
            elif kind == "error":
                a.plot(t, col["q_des"] - col["q"], color="C3", lw=0.9, label="e = q_d - q")
                a.axhline(0.0, color="0.6", lw=0.6)
                a.set_ylabel(f"error ({angle_unit})")
                if j == nc - 1:
                    outside_legend(a, title="positive: below q_d", title_fontsize=7)
            elif kind == "input":
                a.plot(t, col["u"], color="C2", lw=0.9)
                a.set_ylabel(f"input ({col.get('unit', 'V')})")
            else:
                extra = col[kind]
                a.plot(t, extra["y"], color="C4", lw=1.0)
                a.set_ylabel(extra["label"])
            a.grid(alpha=0.3)
        ax[0, j].set_title(col.get("title", ""), fontsize=9)
        ax[-1, j].set_xlabel("time (s)")
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    _finish(fig, path, 90)


def grid_lines(path, cells: Sequence[Sequence[dict]], *, suptitle: str = "") -> None:
    """A grid of line plots (Figs. 5-2...5-4, 6-1...6-6). Each cell: {"t", "lines":
    [(label, y, style)], "ylabel", "title"}. Legends sit outside the axes (figures.py)."""
    plt = _plt()
    nr, nc = len(cells), len(cells[0])
    multi = any(len(c["lines"]) > 1 for row in cells for c in row)
    fig, ax = plt.subplots(nr, nc, figsize=(5.2 * nc + (1.8 * nc if multi else 0),
                                            2.5 * nr + 0.6), squeeze=False,
                           layout="constrained")
    for i, row in enumerate(cells):
        for j, cell in enumerate(row):
            a = ax[i, j]
            for label, y, style in cell["lines"]:
                a.plot(cell["t"], y, style, lw=0.9, label=label)
            a.set_ylabel(cell.get("ylabel", ""))
            a.set_title(cell.get("title", ""), fontsize=9)
            a.set_xlabel("time (s)")
            a.grid(alpha=0.3)
            if len(cell["lines"]) > 1:
                outside_legend(a)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    _finish(fig, path, 90)


def bars(path, labels: Sequence[str], means, sds, *, xlabel: str, ylabel: str,
         title: str = "", published=None) -> None:
    """Mean with SD error bars per group (Figs. 5-6...5-8); ``published`` overlays the
    dissertation's values as markers where it gives them."""
    plt = _plt()
    fig, a = plt.subplots(figsize=(8.0, 3.4), layout="constrained")
    x = np.arange(len(labels))
    a.bar(x, means, yerr=sds, capsize=3, color="C0", alpha=0.8, label="simulated (mean, SD)")
    if published is not None:
        pub = np.asarray(published, dtype=float)
        ok = np.isfinite(pub)
        a.plot(x[ok], pub[ok], "k^", label="dissertation")
    a.set_xticks(x, labels)
    a.set_xlabel(xlabel)
    a.set_ylabel(ylabel)
    a.set_title(title, fontsize=9)
    outside_legend(a)
    a.grid(alpha=0.3, axis="y")
    _finish(fig, path, 90)
