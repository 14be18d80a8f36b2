"""Memory and time a command will need, estimated before it starts.

A run that cannot fit is refused in one line that states the estimate and the limit,
before any large allocation (``nmes cohort --subjects 1000000000000`` once died of
MemoryError, ``nmes run --set sim.duration_s=86400`` grew past 7 GB in 25 s).

The limits: memory, 80 % of the memory available when the command starts
(``NMES_MEMORY_LIMIT_MB`` overrides it); time, 7 days (``NMES_TIME_LIMIT_S``). The rates
are deliberately conservative measurements on the 2-core reference machine; the time
estimate only refuses what is absurd, it is not a prediction to plan by.
"""

from __future__ import annotations

import os

from nmes.errors import ConfigError

# Single runs (nmes run, nmes hw run's emulator): bytes per simulated tick and member.
# The loop keeps logs of q, q', q_meas, u_cmd, u_applied and x (B, T, .) plus the
# reference samples (T, 5, n_q); writing makes the pandas frame and the Arrow table
# (two more copies of the columns). Measured: 354 B/tick for the knee (n_q = n_u = 1,
# n_x = 2), tracemalloc over a 20 s and a 40 s rise-dual-period run.
_COPIES = 3
# Cohorts: the per-leg table (~30 float columns) kept until the Parquet file is written,
# plus one descriptor per chunk.
_COHORT_BYTES_PER_LEG = 8 * 40
_CHUNK_DESCRIPTOR_BYTES = 2048
# Rates: ticks per second of a single trial on the engine (measured 936,000, the 30 s
# knee + RISE trial with every tick kept; a fifth of it here, for heavier scenarios), and
# subject-seconds per second of cohorts (the previous kernel's 12,545 on two cores; half).
SINGLE_TICKS_PER_S = 200_000.0
COHORT_SUBJECT_S_PER_S = 6_000.0
DEFAULT_TIME_LIMIT_S = 7 * 86400.0


def memory_limit_bytes() -> float:
    env = os.environ.get("NMES_MEMORY_LIMIT_MB")
    if env:
        try:
            return float(env) * 1e6
        except ValueError:
            raise ConfigError("NMES_MEMORY_LIMIT_MB", f"must be a number (got {env!r})") from None
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = float(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError):
            avail = 8e9
    return 0.8 * avail


def time_limit_s() -> float:
    env = os.environ.get("NMES_TIME_LIMIT_S")
    if env:
        try:
            return float(env)
        except ValueError:
            raise ConfigError("NMES_TIME_LIMIT_S", f"must be a number (got {env!r})") from None
    return DEFAULT_TIME_LIMIT_S


def _fmt(x: float) -> str:
    """1,234.5, or 1.2e+300 past a million (a 1e-300 s step gave a 300-digit figure)."""
    return f"{x:,.1f}" if x < 1e6 else f"{x:.1e}"


def fmt_bytes(b: float) -> str:
    for unit, k in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if b >= k:
            return f"{_fmt(b / k)} {unit}"
    return f"{_fmt(b / 1e3)} kB"


def fmt_seconds(s: float) -> str:
    for unit, k in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if s >= k:
            return f"{_fmt(s / k)} {unit}"
    return f"{s:.1f} s"


def check(field: str, what: str, *, bytes_: float, seconds: float) -> None:
    """Refuse when ``bytes_`` or ``seconds`` exceed the limits (one line, both figures)."""
    mem, tl = memory_limit_bytes(), time_limit_s()
    est = f"about {fmt_bytes(bytes_)} of memory and {fmt_seconds(seconds)}"
    if bytes_ > mem:
        why = ("set by NMES_MEMORY_LIMIT_MB" if os.environ.get("NMES_MEMORY_LIMIT_MB")
               else "80% of the available memory; NMES_MEMORY_LIMIT_MB sets it")
        raise ConfigError(field, f"{what} needs {est}; the memory limit is {fmt_bytes(mem)} "
                                 f"({why})")
    if seconds > tl:
        why = ("set by NMES_TIME_LIMIT_S" if os.environ.get("NMES_TIME_LIMIT_S")
               else "NMES_TIME_LIMIT_S sets it")
        raise ConfigError(field, f"{what} needs {est}; the time limit is {fmt_seconds(tl)} "
                                 f"({why})")


def single_run(built) -> tuple[float, float]:
    """(bytes, seconds) of simulating and writing one built scenario."""
    T = built.duration_s / built.dt
    n_q, n_u = built.plant.n_q, built.plant.n_u
    n_x = len(built.plant.state_names)
    per_tick = 8.0 * (5 * n_q + built.batch * (4 * n_q + 2 * n_u + n_x + n_q)) * _COPIES
    nsub = max(1, round(built.dt / built.integration_step_s))
    if getattr(built.plant, "state_delay_s", 0) > 0:  # the state history, every substep
        per_tick += 8.0 * nsub * built.batch * n_x
    # a tick costs about as much as two RK4 substeps
    return T * per_tick, T * built.batch * (1 + nsub) / 2 / SINGLE_TICKS_PER_S


def check_single_run(built, field: str = "sim.duration_s") -> None:
    b, s = single_run(built)
    check(field, f"a {built.duration_s:g} s trial of {built.batch} member(s)", bytes_=b,
          seconds=s)


def cohort(subjects: int, sim, chunk: int, runs: int = 1,
           trace_bytes_per_chunk: float = 0.0) -> tuple[float, float]:
    """(bytes, seconds) of ``runs`` cohorts of ``subjects`` (two legs each) of the
    scenario's ``sim`` section (the rate is for dt = 1 ms, one RK4 step per tick)."""
    legs = 2.0 * subjects
    ntasks = runs * -(-subjects // chunk)
    b = legs * runs * _COHORT_BYTES_PER_LEG + ntasks * _CHUNK_DESCRIPTOR_BYTES
    b += trace_bytes_per_chunk
    h = sim.integration_step_s or sim.dt_s
    cost = (1e-3 / sim.dt_s) * (1 + round(sim.dt_s / h)) / 2
    return b, runs * legs * sim.duration_s * cost / COHORT_SUBJECT_S_PER_S
