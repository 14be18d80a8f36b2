"""Tracking metrics as the dissertation defines them (ch. 3, Tables 3-2...3-7).

- RMS error over the whole trial (deg);
- maximum steady-state error: max |e| after a settling time (4 s in Table 3-2,
  1.5 s in Table 3-4) (deg);
- RMS input and maximum steady-state input (the computed controller output, in its
  unit, as the dissertation plots the "computed voltage prior to modulation");
- RMS error in the extension (q_d' > 0) and flexion (q_d' < 0) phases (Table 3-7).
"""

from __future__ import annotations

import numpy as np

DEG = 180.0 / np.pi


def _rms(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def compute_metrics(
    t: np.ndarray,
    q_des: np.ndarray,
    q: np.ndarray,
    u: np.ndarray,
    *,
    settle_s: float = 4.0,
    dq_des: np.ndarray | None = None,
    u_applied: np.ndarray | None = None,
) -> dict:
    """Metrics of one subject: t (T,), q_des, q (T,) rad, u (T,) command.

    Multi-joint trials call this per joint. Returns a flat dict of floats.
    """
    e = (np.asarray(q_des) - np.asarray(q)) * DEG
    ss = np.asarray(t) >= settle_s
    out = {
        "rms_error_deg": _rms(e),
        "max_steady_state_error_deg": float(np.max(np.abs(e[ss]))) if ss.any() else float("nan"),
        "rms_steady_state_error_deg": _rms(e[ss]),
        "rms_input": _rms(u),
        "max_steady_state_input": float(np.max(u[ss])) if ss.any() else float("nan"),
        "max_abs_input": float(np.max(np.abs(u))) if np.size(u) else float("nan"),
        "settle_s": float(settle_s),
    }
    if u_applied is not None:
        out["rms_applied_input"] = _rms(u_applied)
    if dq_des is not None:
        ext, flx = np.asarray(dq_des) > 0, np.asarray(dq_des) < 0
        out["rms_error_extension_deg"] = _rms(e[ext & ss])
        out["rms_error_flexion_deg"] = _rms(e[flx & ss])
    return out


def result_metrics(res, *, settle_s: float = 4.0) -> list[dict]:
    """Per-subject metrics of a :class:`nmes.sim.results.Result` (joint 0 / input 0 for
    single-joint plants; ``_j<k>`` suffixes for the others), up to each abort."""
    out = []
    n = res.q.shape[2]
    for b in range(res.batch):
        end = int(res.end_index[b])
        row: dict = {"status": res.status[b]}
        for j in range(n):
            mj = compute_metrics(
                res.t[:end],
                res.q_des[:end, 0, j],
                res.q[b, :end, j],
                res.u_cmd[b, :end, min(j, res.u_cmd.shape[2] - 1)],
                settle_s=settle_s,
                dq_des=res.q_des[:end, 1, j],
                u_applied=res.u_applied[b, :end, min(j, res.u_cmd.shape[2] - 1)],
            )
            suffix = "" if n == 1 else f"_j{j + 1}"
            row.update({f"{k}{suffix}": v for k, v in mj.items()})
        out.append(row)
    return out
