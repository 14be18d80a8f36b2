"""Speed and scale of the one engine, measured in one run: ``python benchmarks/run.py``.

    probe_ns_before, _after       the machine's speed at the start and the end: ns per leg
                                  and tick of a 64-leg batch of the same trial on one core
                                  (the 2-core EPYC of docs/scale.md: 115-136 in normal
                                  periods, 150-250 in slow ones), so that runs in different
                                  periods can be told apart
    single_trial_rtf              simulated s per wall s, one 30 s knee + RISE trial
                                  (70 ms delay, 1 kHz, 30 Hz pulses, encoder) through
                                  ``simulate()`` (every tick kept, as ``nmes run`` does)
    compile_s                     first call (numba compile, or cache load)
    scenario_rtf_<name>           the same for every built-in scenario (its own duration)
    nmes_run_wall_s               ``nmes run rise-dual-period``: process start to exit,
                                  figure and Parquet written, after ``nmes compile``
                                  (kernel in numba's cache, package bytecode written)
    compile_all_s, load_all_s     every built-in scenario's kernels compiled by ``nmes
                                  compile --jobs 2`` (both cores) with an empty numba
                                  cache, then loaded by it from that cache
    compile_all_serial_s          the same kernels in one process, each scenario's first
                                  simulate(), as a fresh install meets them one by one
    cohort_subject_seconds_per_s  the same trial for 10,000 subjects (1,000 with --quick)
    cohort_peak_rss_mb            peak resident memory during that cohort (metrics only)
    vs_solve_ivp                  our single-trial speed / scipy solve_ivp restarted every
                                  sample (zero-order hold), same closed loop
    vs_python_control             ... / python-control nonlinear I/O systems (discrete
                                  controller, plant stepped with RK4)
    controller_step_us            median and p99 of one controller.step (B = 1), RISE and
                                  NN+RISE, as the real-time loop calls it

The single trial, every scenario, ``nmes run`` and the cohort are measured twice, at the
start of the run and again at its end, and the better round is reported (both are in the
JSON, under ``rounds``): the speed of the machines this is measured on changes in phases
of about a minute, which a measure's back-to-back repeats all fall into.

Both baselines are checked to produce our trajectory (stated tolerances) so the ratio
compares equal work. Baselines run a shorter trial (3 s, 2 s with --quick) and are
compared as real-time factors.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from nmes.experiments.registry import build, get_scenario, list_scenarios

# the baselines reuse the reference implementations of the test suite (tests/oracle)
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

SCENARIO = "rise-dual-period"
TARGETS = {"single_trial_rtf": 3000, "cohort_subject_seconds_per_s": 15000,
           "vs_solve_ivp": 300, "vs_python_control": 100, "rise_step_median_us": 10,
           "nn_rise_step_median_us": 50, "cohort_peak_rss_mb": 1000, "nmes_run_wall_s": 1.5,
           "compile_all_s": 60, "scenario_rtf_min": 1000}
# targets that are upper bounds (times, memory); every other target is a lower bound (a
# suffix test took cohort_subject_seconds_per_s for a time and printed "met" below it)
LOWER_IS_BETTER = {"rise_step_median_us", "nn_rise_step_median_us", "cohort_peak_rss_mb",
                   "nmes_run_wall_s", "compile_all_s"}


def built_trial(duration_s=30.0, batch_size=1):
    return build(get_scenario(SCENARIO, [f"sim.duration_s={duration_s}"]), batch=batch_size)


def bench_probe(repeats=3, batch=64, duration_s=5.0):
    """ns per leg and tick of a batch of legs of the trial on one core (the block loop
    that cohorts run, without the cohort's Python), best of ``repeats``."""
    from nmes.batch import from_built
    from nmes.engine import build as engine

    trial = from_built(built_trial(duration_s, batch))
    engine.run(trial, threads=False)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        engine.run(trial, threads=False)
        best = min(best, time.perf_counter() - t0)
    return best / (batch * trial.T) * 1e9


def bench_single(repeats=5):
    built = built_trial()
    t0 = time.perf_counter()
    res = built.simulate()
    compile_s = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = built.simulate()
        best = min(best, time.perf_counter() - t0)
    return {"single_trial_rtf": 30.0 / best, "single_trial_ms": best * 1e3,
            "compile_s": compile_s}, res


def bench_scenarios(repeats=3):
    """simulate() of every built-in scenario (its own duration), warm."""
    out = {}
    for s in list_scenarios():
        built = build(get_scenario(s["name"]))
        built.simulate()
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            built.simulate()
            best = min(best, time.perf_counter() - t0)
        out[s["name"]] = built.duration_s / best
    return out


_ALL = ("from nmes.experiments.registry import build, get_scenario, list_scenarios\n"
        "for s in list_scenarios():\n"
        "    build(get_scenario(s['name'], ['sim.duration_s=0.5'])).simulate()\n")


def bench_compile_all():
    """Every built-in scenario's kernels, empty cache: ``nmes compile --jobs 2``, then the
    same from its cache; and one process simulating every scenario (its own empty cache)."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for name in ("compile_all_s", "load_all_s"):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "nmes.cli", "compile", "--jobs", "2",
                            "--quiet"], env=env, check=True, capture_output=True)
            out[name] = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", _ALL], env=env, check=True)
        out["compile_all_serial_s"] = time.perf_counter() - t0
    return out


def bench_nmes_run(repeats=3):
    """``nmes run rise-dual-period`` wall time, process start to exit, after ``nmes
    compile`` (kernel cached, package bytecode written: where PYTHONDONTWRITEBYTECODE is
    set, as on this machine, Python would not write it on the first run)."""
    subprocess.run([sys.executable, "-m", "nmes.cli", "compile", SCENARIO, "--quiet"],
                   check=True, capture_output=True)
    best = np.inf
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "nmes.cli", "run", SCENARIO, "--out",
                            os.path.join(tmp, f"r{i}")], check=True, capture_output=True)
            best = min(best, time.perf_counter() - t0)
    return {"nmes_run_wall_s": best}


def bench_cohort(n):
    import psutil

    from nmes.cohort.study import run_study

    # compile (or load) the multi-threaded kernel first: 80 legs > one block of 64
    t0 = time.perf_counter()
    run_study(SCENARIO, subjects=40, seed=0, chunk=40, progress=False, variation=False,
              overrides=["sim.duration_s=0.2"])
    warm_s = time.perf_counter() - t0
    proc = psutil.Process()
    peak = [proc.memory_info().rss]
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            peak[0] = max(peak[0], proc.memory_info().rss)
            time.sleep(0.02)

    th = threading.Thread(target=sample, daemon=True)
    base = proc.memory_info().rss
    th.start()
    t0 = time.perf_counter()
    summary, _ = run_study(SCENARIO, subjects=n // 2, seed=0, chunk=1000, progress=False,
                           variation=False)
    wall = time.perf_counter() - t0
    stop.set()
    th.join()
    legs = summary["legs"]
    return {"cohort_trials": legs, "cohort_wall_s": wall,
            "cohort_subject_seconds_per_s": legs * 30.0 / wall,
            "cohort_peak_rss_mb": peak[0] / 2**20, "cohort_rss_before_mb": base / 2**20,
            "cohort_compile_s": warm_s}


# ----------------------------------------------------------------------- baselines


def _loop_pieces(duration_s):
    built = built_trial(duration_s)
    from nmes.sim.integrators import input_delay_samples
    from oracle.delay import DelayLine  # the baselines step the reference pieces

    T = int(round(duration_s / built.dt))
    d = input_delay_samples(built.input_delay_s, built.dt)
    refs = built.reference.sample_many(np.arange(T) * built.dt)
    pulses = built.stimulation.pulse_ticks(T, built.dt)
    return built, T, DelayLine(d, (1, 1)), refs, pulses


def solve_ivp_trial(duration_s):
    """The usual way: scipy solve_ivp (RK45) restarted every sample, input held (ZOH)."""
    from scipy.integrate import solve_ivp

    built, T, delay, refs, pulses = _loop_pieces(duration_s)
    plant, ctrl, sensor, stim, dt = (built.plant, built.controller, built.sensor,
                                     built.stimulation, built.dt)
    x = plant.initial_state(1)[0]
    s = sensor.init(1, x[None, :1])
    nan = np.full((1, 1), np.nan)
    y, s = sensor.read(s, x[None, :1], x[None, 1:2], nan, None, dt)
    c = ctrl.init(1, 0.0, y, refs[0])
    held = np.zeros((1, 1))
    zero = np.zeros((1, 1))
    q = np.empty(T)
    for k in range(T):
        t = k * dt
        if k:
            y, s = sensor.read(s, x[None, :1], x[None, 1:2], nan, None, dt)
        u, c = ctrl.step(c, t, dt, y, refs[k])
        if pulses[k]:
            held = stim.clamp(u)
        ua = delay.push(held).copy()
        q[k] = x[0]

        def f(tt, xx, ua=ua):
            return plant.derivative(tt, xx[None, :], ua, zero, xx[None, :])[0]

        x = solve_ivp(f, (t, t + dt), x, method="RK45", rtol=1e-8, atol=1e-10).y[:, -1]
    return q


def python_control_trial(duration_s):
    """python-control: the plant as a discrete nonlinear I/O system stepped by RK4, the
    encoder, RISE, pulse hold and delay line as a discrete I/O system, interconnected in
    feedback and simulated with ``input_output_response``."""
    import control as ct

    built, T, _, refs, pulses = _loop_pieces(duration_s)
    plant, ctrl, sensor, stim, dt = (built.plant, built.controller, built.sensor,
                                     built.stimulation, built.dt)
    from nmes.sim.integrators import input_delay_samples

    d = input_delay_samples(built.input_delay_s, dt)
    zero = np.zeros((1, 1))

    def f(t, x, u):
        return plant.derivative(t, x[None, :], np.array([[u]]), zero, x[None, :])[0]

    def plant_update(t, x, u, params):
        h = dt
        k1 = f(t, x, u[0])
        k2 = f(t + 0.5 * h, x + (0.5 * h) * k1, u[0])
        k3 = f(t + 0.5 * h, x + (0.5 * h) * k2, u[0])
        k4 = f(t + h, x + h * k3, u[0])
        return x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)

    x0 = plant.initial_state(1)[0]
    plant_sys = ct.nlsys(plant_update, lambda t, x, u, p: x[:1], inputs=["u"],
                         outputs=["q"], states=2, dt=dt, name="knee")
    # controller state: [q_prev, dq_f, nu, e2_0, held, delay line d entries, k]
    a = 1.0 - np.exp(-2.0 * np.pi * sensor.velocity_cutoff_hz * dt)
    k1g = ctrl.ks + 1.0

    def meas(xc, q):
        qm = sensor.quantise(q)
        dqf = xc[1] + a * ((qm - xc[0]) / dt - xc[1])
        return qm, dqf

    def command(t, xc, q):
        k = int(round(xc[-1]))
        qm, dqf = (xc[0], xc[1]) if k == 0 else meas(xc, q)
        e2 = (refs[k, 1, 0] - dqf) + ctrl.alpha1 * (refs[k, 0, 0] - qm)
        v = k1g * (e2 - xc[3]) + xc[2]
        return k, qm, dqf, e2, v

    def ctrl_update(t, xc, u, params):
        k, qm, dqf, e2, v = command(t, xc, u[0])
        xn = xc.copy()
        xn[0], xn[1] = qm, dqf
        xn[2] = xc[2] + dt * (k1g * ctrl.alpha2 * e2 + ctrl.beta * np.sign(e2))
        held = float(stim.clamp(np.array([v]))[0]) if pulses[k] else xc[4]
        xn[4] = held
        line = np.concatenate([[held], xc[5:5 + d]])  # newest first
        xn[5:5 + d] = line[:d]
        xn[-1] = k + 1
        return xn

    def ctrl_output(t, xc, u, params):
        k = int(round(xc[-1]))
        held = (float(stim.clamp(np.array([command(t, xc, u[0])[4]]))[0]) if pulses[k]
                else xc[4])
        line = np.concatenate([[held], xc[5:5 + d]])
        return [line[d]]

    ctrl_sys = ct.nlsys(ctrl_update, ctrl_output, inputs=["q"], outputs=["u"],
                        states=6 + d, dt=dt, name="rise")
    loop = ct.interconnect([plant_sys, ctrl_sys], inplist=[], outlist=["knee.q"],
                           connections=[["knee.u", "rise.u"], ["rise.q", "knee.q"]])
    # initial controller state: the encoder's first reading and e2(0)
    s = sensor.init(1, x0[None, :1])
    y, s = sensor.read(s, x0[None, :1], x0[None, 1:2], np.full((1, 1), np.nan), None, dt)
    c = ctrl.init(1, 0.0, y, refs[0])
    xc0 = np.zeros(6 + d)
    xc0[0], xc0[1], xc0[3] = s.q_prev[0, 0], s.dq_f[0, 0], c.e2_0[0, 0]
    tt = np.arange(T) * dt
    resp = ct.input_output_response(loop, tt, 0.0, X0=np.concatenate([x0, xc0]))
    return np.asarray(resp.outputs).reshape(-1)


def reference_q(duration_s):
    """Our trajectory q(t_k) (true angle) for the baseline checks."""
    res = built_trial(duration_s).simulate()
    return res.q[0, :, 0]


def bench_baselines(duration_s, our_rtf):
    out = {}
    q_ref = reference_q(duration_s)
    # the trajectories compared must move: the range of q over the baseline trial
    out["baseline_q_range_deg"] = float(np.ptp(q_ref) * 180 / np.pi)
    t0 = time.perf_counter()
    q = solve_ivp_trial(duration_s)
    wall = time.perf_counter() - t0
    err = float(np.max(np.abs(q - q_ref)) * 180 / np.pi)
    out.update(solve_ivp_rtf=duration_s / wall, vs_solve_ivp=our_rtf / (duration_s / wall),
               solve_ivp_max_dev_deg=err, solve_ivp_same=err < 0.05)
    t0 = time.perf_counter()
    q = python_control_trial(duration_s)
    wall = time.perf_counter() - t0
    err = float(np.max(np.abs(q - q_ref)) * 180 / np.pi)
    out.update(python_control_rtf=duration_s / wall,
               vs_python_control=our_rtf / (duration_s / wall),
               python_control_max_dev_deg=err, python_control_same=err < 1e-6)
    return out


def bench_controller_step(n=20000):
    from nmes.controllers.nn_rise import NNRise

    built = built_trial(1.0)
    rise = built.controller
    nnr = NNRise(ks=rise.ks, beta=rise.beta, alpha1=rise.alpha1, alpha2=rise.alpha2, dt=rise.dt)
    refs = built.reference.sample_many(np.arange(n) * rise.dt)
    rng = np.random.default_rng(0)
    from nmes.controllers.base import Measurement

    out = {}
    for name, c in (("rise", rise), ("nn_rise", nnr)):
        y = Measurement(np.array([[0.4]]), np.array([[0.1]]), np.array([[np.nan]]))
        s = c.init(1, 0.0, y, refs[0])
        times = np.empty(n)
        qs = 0.4 + 0.01 * rng.standard_normal(n)
        for k in range(n):
            y = Measurement(np.array([[qs[k]]]), np.array([[0.1]]), np.array([[np.nan]]))
            t0 = time.perf_counter_ns()
            _, s = c.step(s, k * c.dt, c.dt, y, refs[k])
            times[k] = time.perf_counter_ns() - t0
        out[f"{name}_step_median_us"] = float(np.median(times) / 1e3)
        out[f"{name}_step_p99_us"] = float(np.percentile(times, 99) / 1e3)
    return out


def _second_round(r: dict, quick: bool) -> None:
    """Measure the single trial, every scenario, ``nmes run`` and the cohort again and
    keep the better round of each (both under ``r["rounds"]``)."""
    first = {k: r[k] for k in ("single_trial_ms", "scenario_rtf", "nmes_run_wall_s",
                               "cohort_wall_s", "cohort_subject_seconds_per_s")}
    single, _ = bench_single()
    scen = bench_scenarios(1 if quick else 3)
    run_s = bench_nmes_run()["nmes_run_wall_s"]
    coh = bench_cohort(1000 if quick else 10000)
    r["rounds"] = {"first": first,
                   "second": {"single_trial_ms": single["single_trial_ms"],
                              "scenario_rtf": scen, "nmes_run_wall_s": run_s,
                              "cohort_wall_s": coh["cohort_wall_s"],
                              "cohort_subject_seconds_per_s":
                                  coh["cohort_subject_seconds_per_s"]}}
    if single["single_trial_ms"] < r["single_trial_ms"]:
        r["single_trial_ms"], r["single_trial_rtf"] = (single["single_trial_ms"],
                                                       single["single_trial_rtf"])
    r["scenario_rtf"] = {k: max(v, scen[k]) for k, v in r["scenario_rtf"].items()}
    r["scenario_rtf_min"] = min(r["scenario_rtf"].values())
    r["nmes_run_wall_s"] = min(r["nmes_run_wall_s"], run_s)
    if coh["cohort_wall_s"] < r["cohort_wall_s"]:
        for k in ("cohort_wall_s", "cohort_subject_seconds_per_s"):
            r[k] = coh[k]
    r["cohort_peak_rss_mb"] = max(r["cohort_peak_rss_mb"], coh["cohort_peak_rss_mb"])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="1,000-subject cohort, 2 s baselines")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = p.parse_args(argv)
    r = {"quick": args.quick, "cpus": os.cpu_count(),
         "load_average_before": list(os.getloadavg()), "probe_ns_before": bench_probe()}
    single, _ = bench_single()
    r.update(single)
    r["scenario_rtf"] = bench_scenarios(1 if args.quick else 3)
    r["scenario_rtf_min"] = min(r["scenario_rtf"].values())
    r.update(bench_nmes_run())
    if not args.quick:
        r.update(bench_compile_all())
    r.update(bench_cohort(1000 if args.quick else 10000))
    r.update(bench_baselines(2.0 if args.quick else 3.0, r["single_trial_rtf"]))
    r.update(bench_controller_step(5000 if args.quick else 20000))
    _second_round(r, args.quick)
    r["load_average_after"] = list(os.getloadavg())
    r["probe_ns_after"] = bench_probe()
    rows = [
        ("single_trial_rtf", r["single_trial_rtf"], "x real time",
         f"30 s trial in {r['single_trial_ms']:.1f} ms"),
        ("compile_s", r["compile_s"], "s", "first simulate() in this process"),
        ("nmes_run_wall_s", r["nmes_run_wall_s"], "s", "process start to exit, warm cache"),
        ("scenario_rtf_min", r["scenario_rtf_min"], "x real time",
         "slowest built-in scenario (table below)"),
        ("cohort_subject_seconds_per_s", r["cohort_subject_seconds_per_s"], "subj-s/s",
         f"{r['cohort_trials']} trials x 30 s in {r['cohort_wall_s']:.1f} s (compile/load "
         f"{r['cohort_compile_s']:.1f} s before)"),
        ("cohort_peak_rss_mb", r["cohort_peak_rss_mb"], "MB",
         f"{r['cohort_rss_before_mb']:.0f} MB before"),
        ("vs_solve_ivp", r["vs_solve_ivp"], "x", f"solve_ivp rtf {r['solve_ivp_rtf']:.2f}, "
         f"max |dq| {r['solve_ivp_max_dev_deg']:.2g} deg (tol 0.05)"),
        ("vs_python_control", r["vs_python_control"], "x",
         f"python-control rtf {r['python_control_rtf']:.2f}, max |dq| "
         f"{r['python_control_max_dev_deg']:.2g} deg (tol 1e-6)"),
        ("rise_step_median_us", r["rise_step_median_us"], "us",
         f"p99 {r['rise_step_p99_us']:.1f} us"),
        ("nn_rise_step_median_us", r["nn_rise_step_median_us"], "us",
         f"p99 {r['nn_rise_step_p99_us']:.1f} us"),
    ]
    la0, la1 = r["load_average_before"], r["load_average_after"]
    print(f"{r['cpus']} CPUs; load average (1, 5, 15 min) before "
          f"{la0[0]:.2f} {la0[1]:.2f} {la0[2]:.2f}, after {la1[0]:.2f} {la1[1]:.2f} {la1[2]:.2f}")
    print(f"speed probe (64 legs, one core): {r['probe_ns_before']:.0f} ns per leg and tick "
          f"before, {r['probe_ns_after']:.0f} after")
    print(f"{'measure':<30} {'value':>12} {'unit':<12} {'target':>8}  notes")
    for name, v, unit, note in rows:
        tgt = TARGETS.get(name)
        ok = ""
        if tgt is not None:
            better = v <= tgt if name in LOWER_IS_BETTER else v >= tgt
            ok = "met" if better else "MISSED"
        ts = f"{tgt:,}" if tgt is not None else ""
        print(f"{name:<30} {v:>12,.2f} {unit:<12} {ts:>8}  {ok:<6} {note}")
    if "compile_all_s" in r:
        how = {"compile_all_s": "nmes compile --jobs 2, empty cache",
               "load_all_s": "nmes compile --jobs 2, from that cache",
               "compile_all_serial_s": "one process, each scenario's first simulate()"}
        for name, text in how.items():
            tgt = TARGETS.get(name)
            note = ("met" if r[name] <= tgt else "MISSED") if tgt else ""
            print(f"{name:<30} {r[name]:>12,.2f} {'s':<12} {tgt or '':>8}  {note:<6} every "
                  f"built-in scenario's kernels: {text}")
    print(f"\n{'scenario':<28} {'simulate() x real time':>24}")
    for name, v in r["scenario_rtf"].items():
        print(f"{name:<28} {v:>24,.0f}")
    ok_base = r["solve_ivp_same"] and r["python_control_same"]
    print(f"baselines reproduce our trajectory: {'yes' if ok_base else 'NO'} (over a range of "
          f"{r['baseline_q_range_deg']:.1f} deg of knee motion)")
    r["targets"] = TARGETS
    print(json.dumps(r, indent=1, default=float))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(r, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
