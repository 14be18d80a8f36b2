"""Figures in the dissertation's layouts."""

from __future__ import annotations

import numpy as np

DEG = 180.0 / np.pi


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def trial_figure(res, path, *, subject: int = 0, title: str = "", joint: int = 0):
    """Three panels as in Figs. 3-1...3-10: desired vs actual angle, error, input."""
    plt = _plt()
    t = res.t
    end = int(res.end_index[subject])
    qd = res.q_des[:, 0, joint] * DEG
    q = res.q[subject, :, joint] * DEG
    fig, ax = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True)
    ax[0].plot(t[:end], qd[:end], "--", color="0.3", label="desired")
    ax[0].plot(t[:end], q[:end], color="C0", label="actual")
    ax[0].set_ylabel("knee angle (deg)" if res.q.shape[2] == 1 else f"joint {joint + 1} (deg)")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t[:end], (qd - q)[:end], color="C3")
    ax[1].axhline(0.0, color="0.6", lw=0.8)
    ax[1].set_ylabel("error (deg)")
    u = res.u_cmd[subject, :, min(joint, res.u_cmd.shape[2] - 1)]
    ax[2].plot(t[:end], u[:end], color="C2", lw=0.9, label="computed")
    ua = res.u_applied[subject, :, min(joint, res.u_cmd.shape[2] - 1)]
    ax[2].plot(t[:end], ua[:end], color="0.5", lw=0.6, alpha=0.8, label="applied")
    ax[2].set_ylabel(f"input ({res.input_unit})")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper right", fontsize=8)
    if title:
        ax[0].set_title(title, fontsize=10)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
