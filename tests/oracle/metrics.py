"""Reference tracking metrics (ch. 3, Tables 3-2...3-7), one numpy expression per
definition, to test the engine's streaming accumulators against."""

from __future__ import annotations

import numpy as np

DEG_PER_RAD = 180.0 / np.pi


def _rms(a) -> float:
    a = np.asarray(a, dtype=float)
    with np.errstate(over="ignore"):
        return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def metrics(t, q_des, q, u, *, settle_s: float, dq_des, u_applied) -> dict:
    """The metrics of one subject's samples (1-D arrays, rad and the input's unit)."""
    e = (np.asarray(q_des) - np.asarray(q)) * DEG_PER_RAD
    ss = np.asarray(t) >= settle_s
    ext, flx = np.asarray(dq_des) > 0, np.asarray(dq_des) < 0
    u = np.asarray(u)
    return {
        "rms_error_deg": _rms(e),  # over the whole trial
        "max_steady_state_error_deg": float(np.max(np.abs(e[ss]))) if ss.any() else np.nan,
        "rms_steady_state_error_deg": _rms(e[ss]),
        "rms_input": _rms(u),
        "max_steady_state_input": float(np.max(u[ss])) if ss.any() else np.nan,
        "max_abs_input": float(np.max(np.abs(u))) if u.size else np.nan,
        "settle_s": float(settle_s),
        "rms_applied_input": _rms(u_applied),
        "rms_error_extension_deg": _rms(e[ext & ss]),  # Table 3-7: q_d' > 0 ...
        "rms_error_flexion_deg": _rms(e[flx & ss]),  # ... and q_d' < 0, after settling
    }


def result_metrics(res, *, settle_s: float) -> list[dict]:
    """:func:`metrics` of every subject of a result, per joint (``_j<k>`` suffixes when
    there are several), up to each subject's end."""
    out = []
    n = res.q.shape[2]
    for b in range(res.batch):
        end = int(res.end_index[b])
        row = {"status": res.status[b]}
        for j in range(n):
            c = min(j, res.u_cmd.shape[2] - 1)
            m = metrics(res.t[:end], res.q_des[:end, 0, j], res.q[b, :end, j],
                        res.u_cmd[b, :end, c], settle_s=settle_s,
                        dq_des=res.q_des[:end, 1, j], u_applied=res.u_applied[b, :end, c])
            row.update({f"{k}{'' if n == 1 else f'_j{j + 1}'}": v for k, v in m.items()})
        out.append(row)
    return out
