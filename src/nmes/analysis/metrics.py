"""Tracking metrics as the dissertation defines them (ch. 3, Tables 3-2...3-7).

- RMS error over the whole trial (deg);
- maximum steady-state error: max |e| after a settling time (4 s in Table 3-2,
  1.5 s in Table 3-4) (deg);
- RMS input and maximum steady-state input (the computed controller output, in its
  unit, as the dissertation plots the "computed voltage prior to modulation");
- RMS error in the extension (q_d' > 0) and flexion (q_d' < 0) phases (Table 3-7);
- an oscillation measure (not in the dissertation): the dominant frequency and amplitude
  of the error after settling, above :data:`OSC_MIN_HZ`, and a flag when that amplitude
  reaches :data:`OSC_FLAG_DEG` (a delay-driven limit cycle rather than tracking lag).
"""

from __future__ import annotations

import numpy as np

from nmes.units import DEG_PER_RAD

# The name the project's units module uses (DESIGN.md); this package has none yet.

# The trajectories of ch. 3 have periods of 1.5-6 s (0.17-0.67 Hz): tracking lag lives
# there and at its first harmonics; the 70 ms delay's limit cycles run at 2-4 Hz. The
# band starts above the fastest reference's second harmonic (1.33 Hz).
OSC_MIN_HZ = 1.5
# A sustained error oscillation of 1 deg amplitude is a third of Table 3-2's RMS error:
# visible on the published error plots, which show none.
OSC_FLAG_DEG = 1.0


def oscillation(t, e_deg, *, settle_s: float = 4.0, min_hz: float = OSC_MIN_HZ,
                flag_deg: float = OSC_FLAG_DEG) -> dict:
    """Dominant error oscillation after ``settle_s``: frequency (Hz), amplitude (deg) and
    a flag.

    The error after settling is detrended, Hann-windowed and Fourier-transformed. The
    frequency is the spectral peak at f >= ``min_hz``; the amplitude is that of the
    sinusoid with the power of the whole band f >= ``min_hz`` (sqrt(2) x its RMS, by
    Parseval), so a limit cycle whose frequency wanders with the trajectory still counts
    whole. ``oscillating`` is True when that amplitude is at least ``flag_deg``.
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(e_deg, dtype=float)
    sel = t >= settle_s
    nan = {"oscillation_hz": float("nan"), "oscillation_amplitude_deg": float("nan"),
           "oscillating": False}
    if sel.sum() < 16:
        return nan
    ts, es = t[sel], e[sel]
    dt = float(np.median(np.diff(ts)))
    es = es - np.polyval(np.polyfit(ts - ts[0], es, 1), ts - ts[0])
    w = np.hanning(es.size)
    spec = np.fft.rfft(es * w)
    f = np.fft.rfftfreq(es.size, dt)
    band = np.flatnonzero(f >= min_hz)
    if band.size == 0:
        return nan
    k = int(band[np.argmax(np.abs(spec[band]))])
    # Parseval: one-sided band energy / window energy = the band's mean square.
    ms = 2.0 * np.sum(np.abs(spec[band]) ** 2) / (es.size * np.sum(w * w))
    amp = float(np.sqrt(2.0 * ms))
    return {"oscillation_hz": float(f[k]), "oscillation_amplitude_deg": amp,
            "oscillating": bool(amp >= flag_deg)}


def _rms(a) -> float:
    a = np.asarray(a, dtype=float)
    with np.errstate(over="ignore"):  # a command near the float range: inf, as it is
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
    e = (np.asarray(q_des) - np.asarray(q)) * DEG_PER_RAD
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
    out.update(oscillation(t, e, settle_s=settle_s))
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
