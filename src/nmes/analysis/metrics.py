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

The sums and maxima are the engine's own law (:func:`nmes.engine.tick.accumulate` over
the samples, then :func:`nmes.engine.build.finalize`): a trial's metrics from its traces
are the numbers its streaming metrics gave, to the bit. The per-equation reference they
are tested against lives in the test suite (tests/oracle/metrics.py).
"""

from __future__ import annotations

import numpy as np

from nmes.engine import jit, tick
from nmes.engine.build import finalize
from nmes.units import DEG_PER_RAD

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


def _samples(name: str, a, n: int | None = None) -> np.ndarray:
    a = np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1))
    if n is not None and a.size != n:
        raise ValueError(f"compute_metrics: {name} has {a.size} samples, t has {n}")
    return a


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
    """Metrics of one subject: t (T,) s, q_des, q (T,) rad, u (T,) command.

    Multi-joint trials call this per joint. Returns a flat dict of floats; the
    extension / flexion RMS errors need ``dq_des`` (rad/s), the RMS applied input needs
    ``u_applied``. A NaN sample makes every metric it enters NaN (a simulation's
    accumulated samples are finite: a subject's trial ends at its first non-finite
    command or state).
    """
    t = _samples("t", t)
    n = t.size
    qd, qq, uu = _samples("q_des", q_des, n), _samples("q", q, n), _samples("u", u, n)
    e = (qd - qq) * DEG_PER_RAD  # the engine's error of sample k, deg
    ua = uu if u_applied is None else _samples("u_applied", u_applied, n)
    ss = t >= settle_s
    if dq_des is None:
        ext = flx = np.zeros(n, dtype=np.bool_)
    else:
        d = _samples("dq_des", dq_des, n)
        ext, flx = d > 0, d < 0
    acc = np.zeros((tick.N_ACC, 1))
    acc[list(tick.MAX_ROWS)] = -np.inf
    alive = np.ones(n, dtype=np.bool_)
    jit.compiled(tick.accumulate_trace)(acc, alive, e, uu, ua, ss, ext, flx)
    m = {k: float(v[0]) for k, v in finalize(acc, settle_s).items()}
    # the accumulator's maxima pass over a NaN (it never meets one in a simulation)
    for key, a in (("max_steady_state_error_deg", e[ss]), ("max_steady_state_input", uu[ss]),
                   ("max_abs_input", uu)):
        if np.isnan(a).any():
            m[key] = float("nan")
    out = {k: m[k] for k in ("rms_error_deg", "max_steady_state_error_deg",
                             "rms_steady_state_error_deg", "rms_input",
                             "max_steady_state_input", "max_abs_input", "settle_s")}
    out.update(oscillation(t, e, settle_s=settle_s))
    if u_applied is not None:
        out["rms_applied_input"] = m["rms_applied_input"]
    if dq_des is not None:
        out["rms_error_extension_deg"] = m["rms_error_extension_deg"]
        out["rms_error_flexion_deg"] = m["rms_error_flexion_deg"]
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
