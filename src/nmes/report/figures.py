"""Figures in the dissertation's layouts, made to be read.

Conventions shared by every figure of the package (study_figures.py too):

- the error is e = q_d - q (the dissertation's (3-5), (4-3), (5-3)): positive while the
  joint is below the desired angle; its panels say so;
- legends sit outside the axes, to the right, so they never cover data;
  :func:`legend_overlaps` checks that on a drawn figure;
- the steady-state window (t >= settle_s, where the maximum steady-state error of
  Tables 3-2...3-7 is taken) is shaded where the figure knows it.
"""

from __future__ import annotations

from collections.abc import Sequence

from nmes.units import DEG_PER_RAD

ERROR_LABEL = "e = q_d - q"
STEADY_COLOR = "0.9"
FIG_W_IN = 8.6  # the run figure's width (in)
LEGEND_W_IN = 2.05  # right margin for its legends, the longest at fontsize 7 (in)


def _plt():
    try:
        import matplotlib
    except ValueError as exc:  # a setting it refuses at import (MPLBACKEND=nope)
        from nmes.errors import NmesError

        why = " ".join(str(exc).split(";")[0].split())
        raise NmesError(f"matplotlib cannot start: {why} (nmes draws its figures with "
                        "Agg; unset MPLBACKEND or mend the setting)") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def outside_legend(ax, **kw) -> None:
    """A legend to the right of ``ax``, outside its data area (never over a line)."""
    kw.setdefault("fontsize", 7)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              frameon=False, **kw)


def legend_overlaps(fig) -> list[str]:
    """Axes whose legend overlaps their own or another axes' data area ([] if none)."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    boxes = [(i, a.get_window_extent(r)) for i, a in enumerate(fig.axes)]
    bad = []
    for i, a in enumerate(fig.axes):
        leg = a.get_legend()
        if leg is None:
            continue
        lb = leg.get_window_extent(r)
        for j, ab in boxes:
            ov_w = min(lb.x1, ab.x1) - max(lb.x0, ab.x0)
            ov_h = min(lb.y1, ab.y1) - max(lb.y0, ab.y0)
            if ov_w > 0.5 and ov_h > 0.5:  # pixels; touching edges are no overlap
                bad.append(f"legend of axes {i} overlaps the data area of axes {j}")
    return bad


def _finish(fig, path, dpi: int) -> None:
    plt = _plt()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def run_title(name: str, mirrors: str = "", *, seed: int | None = None,
              overrides: Sequence[str] = ()) -> str:
    """The run figure's title: scenario (what it mirrors), seed and --set overrides."""
    head = f"{name} ({mirrors})" if mirrors else name
    sets = ", ".join(overrides) if overrides else "none"
    tail = f"seed {seed}; " if seed is not None else ""
    return f"{head}\n{tail}overrides: {sets}"


def trial_figure(res, path, *, subject: int = 0, title: str = "", joint: int | None = None,
                 settle_s: float | None = None, metrics: dict | None = None):
    """Desired vs measured angle, error and input, per joint (Figs. 3-1...3-10, 5-9).

    Every joint of ``res`` gets an angle and an error panel (``joint`` picks one), with
    its RMS and maximum steady-state error above the error panel (the numbers of
    metrics.json: analysis.metrics.compute_metrics); every input channel gets a panel
    with the applied input (after limits, pulse hold and the physical delay) drawn over
    the computed one. ``settle_s`` shades the steady-state window. ``metrics``: the
    subject's row of :func:`nmes.analysis.metrics.result_metrics` with this ``settle_s``,
    if the caller has it (else the figure computes the numbers it prints: the same law,
    which needs numba's import; ``nmes run``'s drawing process has only matplotlib's).
    """
    plt = _plt()
    t = res.t
    end = int(res.end_index[subject])
    t_end = t[:end]
    n_j = res.q.shape[2]
    joints = list(range(n_j)) if joint is None else [joint]
    n_u = res.u_cmd.shape[2]
    inputs = list(range(n_u)) if joint is None else [min(joint, n_u - 1)]
    rows = 2 * len(joints) + len(inputs)
    height = 1.75 * rows + 1.1
    fig, ax = plt.subplots(rows, 1, figsize=(FIG_W_IN, height), sharex=True, squeeze=False)
    # Fixed margins (inches) in place of a layout engine, which draws the figure several
    # times to measure it (measured: 0.45 s against 0.25 s for the 30 s knee trial): room
    # for the two-line title, the metrics above each error panel and the legends at right.
    fig.subplots_adjust(left=0.75 / FIG_W_IN, right=1.0 - LEGEND_W_IN / FIG_W_IN,
                        top=1.0 - 0.55 / height, bottom=0.5 / height,
                        hspace=0.32 / ((height - 1.05) / rows - 0.32))
    ax = ax[:, 0]
    steady = settle_s is not None and end > 0 and settle_s < t_end[-1]
    for i, a in enumerate(ax):
        if steady:  # labelled once, in the top legend
            a.axvspan(settle_s, t_end[-1], color=STEADY_COLOR, zorder=0, lw=0,
                      label=f"steady state (t >= {settle_s:g} s)" if i == 0 else None)
        a.grid(alpha=0.3)
    for r, j in enumerate(joints):
        name = "knee angle" if n_j == 1 else f"joint {j + 1}"
        qd = res.q_des[:end, 0, j]
        q = res.q[subject, :end, j]
        a = ax[2 * r]
        a.plot(t_end, qd * DEG_PER_RAD, "--", color="0.25", lw=1.1, label="desired q_d")
        a.plot(t_end, q * DEG_PER_RAD, color="C0", lw=1.1, label="measured q")
        a.set_ylabel(f"{name} (deg)")
        outside_legend(a)
        e = ax[2 * r + 1]
        e.plot(t_end, (qd - q) * DEG_PER_RAD, color="C3", lw=0.9, label=ERROR_LABEL)
        e.axhline(0.0, color="0.5", lw=0.7)
        e.set_ylabel(f"{name} error (deg)" if n_j > 1 else "error (deg)")
        outside_legend(e, title="positive: below q_d", title_fontsize=7)
        if end > 10:
            sfx = "" if n_j == 1 else f"_j{j + 1}"
            if metrics is not None:
                m = {k: metrics[k + sfx] for k in ("rms_error_deg", "max_steady_state_error_deg")}
            else:
                from nmes.analysis.metrics import compute_metrics

                u = res.u_cmd[subject, :end, min(j, n_u - 1)]
                m = compute_metrics(t_end, qd, q, u, settle_s=settle_s if settle_s is not None
                                    else 4.0)
            txt = f"{name}: RMS error {m['rms_error_deg']:.2f} deg"
            if steady:
                txt += (f", max steady-state error {m['max_steady_state_error_deg']:.2f} deg "
                        f"(t >= {settle_s:g} s)")
            e.set_title(txt, fontsize=8, loc="left")
    for r, k in enumerate(inputs):
        a = ax[2 * len(joints) + r]
        uc = res.u_cmd[subject, :end, k]
        ua = res.u_applied[subject, :end, k]
        a.plot(t_end, uc, color="C2", lw=2.4, alpha=0.45, zorder=2, label="computed")
        a.plot(t_end, ua, color="k", lw=0.8, zorder=3, drawstyle="steps-post",
               label="applied (limits, hold, delay)")
        lab = "input" if n_u == 1 else f"input {k + 1}"
        a.set_ylabel(f"{lab} ({res.input_unit})")
        outside_legend(a)
    ax[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title, fontsize=9)
    _finish(fig, path, 110)
