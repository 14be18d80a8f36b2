"""``nmes hw``: run a scenario's controller on a (real or emulated) RehaStim2.

    nmes hw run SCENARIO --device emulator|rehastim2:PORT [--duration S]
                [--inject FAULT@T ...] [--out DIR] [--config FILE] [--encoder MOD:FUNC]
                [--view [PORT]]
    nmes hw view RUN_DIR|LOG [--port N] [--speed X]
    nmes hw faults

``--view`` serves the live trial view on 127.0.0.1 (view/, the ``view`` extra) from a
process of its own; its Stop button is an operator stop through the supervisor
(status "stopped: operator", exit 3). ``hw view`` replays a finished trial's log on
the same page.

Exit status: 0 trial completed, 3 trial ended safely by a fault or a signal, 2 bad input
(one line naming what was wrong and what is allowed). The output directory is written
under a temporary name and renamed into place at the end, so an interrupted run never
looks complete. SIGINT/SIGTERM raise inside the loop, whose ``finally`` sends Stop (R11);
nothing relies on ``atexit``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from nmes.argtypes import nonneg_int
from nmes.errors import ConfigError, NmesError
from nmes.interrupts import OnceSignals
from nmes.io.outputs import OutputClaim
from nmes.io.provenance import provenance

if TYPE_CHECKING:
    from .config import HardwareConfig

# The device modules are imported by the commands, not here: every ``nmes`` command
# builds this parser, and importing them took 0.7 s of each start.

EXIT_OK, EXIT_BAD_INPUT, EXIT_SAFE_FAULT = 0, 2, 3
DEFAULT_SCENARIO = "rise-dual-period"


def register(subparsers) -> None:
    hw = subparsers.add_parser("hw", help="run on a stimulator (real or emulated)")
    sub = hw.add_subparsers(dest="hw_command", metavar="{run,view,faults}")
    sub.required = True
    r = sub.add_parser("run", help="run a scenario's controller in real time")
    r.add_argument("scenario", help=f"scenario name or file (e.g. {DEFAULT_SCENARIO})")
    r.add_argument("--device", required=True, help="emulator | rehastim2:PORT")
    r.add_argument("--duration", type=float, help="trial length in s (default: the scenario's)")
    r.add_argument("--inject", action="append", default=[], metavar="FAULT@T",
                   help="inject a fault at T s (repeatable); see 'nmes hw faults'")
    r.add_argument("--out", help="output directory (default runs/hw-<scenario>-<time>)")
    r.add_argument("--config", help="hardware configuration (TOML): limits, calibration")
    r.add_argument("--encoder", help="MODULE:CALLABLE returning an AngleSensor (real device)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    r.add_argument("--seed", type=nonneg_int, default=0, help="random seed (default 0)")
    r.add_argument("--view", nargs="?", const=0, type=_port, metavar="PORT",
                   help="serve the live view on 127.0.0.1:PORT (no PORT: a free one, printed)")
    r.set_defaults(func=cmd_run)
    v = sub.add_parser("view", help="replay a finished trial's log in the browser")
    v.add_argument("log", help="a trial's output directory or its trial.log.jsonl")
    v.add_argument("--port", type=_port, default=0, help="port on 127.0.0.1 (default: a free one)")
    v.add_argument("--speed", type=_speed, default=0.0,
                   help="trial seconds per second (default 0: the whole trial at once)")
    v.set_defaults(func=cmd_view)
    f = sub.add_parser("faults", help="list the injectable faults")
    f.set_defaults(func=cmd_faults)


def _port(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = -1
    if not 0 <= n <= 65535:
        raise argparse.ArgumentTypeError(f"a port in [0, 65535], 0 for a free one (got {text!r})")
    return n


def _speed(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and 0.0 <= x <= 100.0):
        raise argparse.ArgumentTypeError(f"a replay speed in [0, 100] (got {text!r})")
    return x


def cmd_view(args) -> int:
    """Replay a finished trial log on the live view's page until Ctrl-C."""
    from .view.launcher import view_available

    path = Path(args.log)
    if path.is_dir():
        path = path / "trial.log.jsonl"
    if not path.is_file():
        raise ConfigError("log", f"no trial log at {path} (a run directory of 'nmes hw run' "
                                 "or its trial.log.jsonl)")
    hint = view_available()
    if hint:
        raise ConfigError("view", hint)
    from .view.server import bind_loopback, make_app, serve

    try:
        sock = bind_loopback(args.port)
    except OSError as e:
        raise ConfigError("--port", f"cannot listen on 127.0.0.1:{args.port}: "
                                    f"{e.strerror or e}") from None
    print(f"view: http://127.0.0.1:{sock.getsockname()[1]}/ (replay of {path}; Ctrl-C ends)",
          flush=True)
    serve(sock, make_app(path, live=False, speed=args.speed))
    return EXIT_OK


def cmd_faults(args) -> int:
    from .faults import describe_faults

    print(describe_faults())
    return EXIT_OK


# --------------------------------------------------------------------------------------


def _signals() -> OnceSignals:
    """SIGINT/SIGTERM -> Interrupted raised once in the main thread (then ignored)."""
    from .rtloop import Interrupted

    return OnceSignals(lambda s: Interrupted(signal.Signals(s).name))


def _parse_device(text: str) -> tuple[str, str]:
    if text == "emulator":
        return "emulator", ""
    kind, sep, port = text.partition(":")
    if kind == "rehastim2" and sep and port:
        return "rehastim2", port
    raise ConfigError("--device", f"must be 'emulator' or 'rehastim2:PORT' (got {text!r})")


def _load_encoder(spec: str | None):
    if not spec:
        raise ConfigError(
            "--encoder", "a real device needs MODULE:CALLABLE returning an AngleSensor"
        )
    mod, sep, fn = spec.partition(":")
    if not sep:
        raise ConfigError("--encoder", f"expected MODULE:CALLABLE (got {spec!r})")
    try:
        factory = getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError, ValueError, TypeError) as e:
        raise ConfigError("--encoder", f"cannot load {spec!r}: {e}") from None
    try:
        sensor = factory()
    except Exception as e:  # noqa: BLE001 - user code: report it in one line
        raise ConfigError("--encoder", f"{spec} raised {type(e).__name__}: "
                                       f"{' '.join(str(e).split())[:200]}") from None
    if not callable(getattr(sensor, "read", None)):
        raise ConfigError("--encoder", f"{spec} returned {type(sensor).__name__}, not an "
                                       "AngleSensor")
    return sensor


def cmd_run(args) -> int:
    from .config import load_config
    from .faults import parse_inject

    # The program leaves without the interpreter's teardown once the trial is written:
    # it took 0.7-0.9 s after a trial and broke R11's 1 s exit after a signal.
    args.exit_now = True

    from nmes.engine.jit import require_compiler

    require_compiler()  # before the emulated device starts: it runs the sensor's law
    cfg = load_config(Path(args.config)) if args.config else load_config(None)
    device, port = _parse_device(args.device)
    injects = [parse_inject(s) for s in args.inject]
    from nmes.experiments.registry import build, get_scenario

    sc = get_scenario(args.scenario, args.set or None)
    built = build(sc, batch=1, seed=args.seed)
    ctrl = built.controller
    if getattr(ctrl, "unit", "") != "V" or getattr(ctrl, "n_out", 0) != 1:
        raise ConfigError("controller", "the hardware path drives one channel from volts ('V')")
    if abs(cfg.loop.rate_hz * built.dt - 1.0) > 1e-6:
        raise ConfigError(
            "loop.rate_hz",
            f"must equal the controller's rate 1/dt = {1 / built.dt:g} Hz (got {cfg.loop.rate_hz})",
        )
    duration = built.duration_s if args.duration is None else args.duration
    if not (math.isfinite(duration) and 0 < duration <= cfg.limits.session_max_s):
        raise ConfigError(
            "--duration", f"must be in (0, {cfg.limits.session_max_s}] s (got {duration})"
        )
    for name, t in injects:
        if t > duration:
            raise ConfigError("--inject", f"{name}@{t}: after the end of the trial ({duration} s)")
    if device == "emulator" and args.encoder:
        raise ConfigError("--encoder", "is for a real device; the emulator has its own encoder")
    out = Path(args.out or f"runs/hw-{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    # Claimed before the device is touched: a second trial given the same folder is
    # refused (exit 2) instead of running and leaving its log hidden.
    claim = OutputClaim(out, unique=not args.out)
    try:
        sensor = None if device == "emulator" else _load_encoder(args.encoder)
        return _run_trial(args, cfg, built, device, port, sensor, injects, duration,
                          claim.out, claim.tmp, claim)
    except BaseException as exc:
        if claim.tmp.exists() and any(claim.tmp.iterdir()) and \
                (claim.tmp / "trial.log.jsonl").exists() and _log_has_trial(claim.tmp):
            # A trial was started: its log is a record of stimulation, never hidden or
            # deleted. It is moved into place without metrics.json (so not "complete"),
            # also when the disk is full: the marker is the one file that may be missing.
            try:
                (claim.tmp / "INCOMPLETE").write_text("the trial did not finish; see "
                                                      "trial.log.jsonl\n")
            except OSError:
                pass
            if isinstance(exc, OSError):
                exc.filename = claim.destination(exc)
            final = claim.commit()
            sys.stderr.write(f"nmes: the trial log is in {final}/ (incomplete)\n")
        elif claim.tmp.exists():
            if isinstance(exc, OSError):
                exc.filename = claim.destination(exc)
            claim.abandon()
        raise


def _log_has_trial(tmp: Path) -> bool:
    """More than the 'meta' line: the device was opened."""
    try:
        with open(tmp / "trial.log.jsonl") as f:
            return sum(1 for _ in f) > 1
    except OSError:
        return False


def _run_trial(args, cfg, built, device, port, sensor, injects, duration, out, tmp,
               claim) -> int:
    from .config import dose
    from .triallog import TrialLog

    log = TrialLog(tmp / "trial.log.jsonl")
    t_launch = time.monotonic()
    log.event("meta", t_launch, scenario=built.scenario.name, device=args.device,
              duration_s=duration, inject=args.inject, pulse_rate_hz=cfg.pulse_rate_hz,
              current_limit_ma=cfg.current_limit_ma, dose=dose(cfg))
    view = None
    if args.view is not None:
        from .view.launcher import ViewProcess

        try:
            view = ViewProcess(tmp / "trial.log.jsonl", args.view,
                               realtime_priority=cfg.loop.realtime_priority)
        except BaseException:
            log.close()
            raise
        print(f"view: {view.url}", flush=True)
    rc = None
    try:
        rc = _run_with_view(args, cfg, built, device, port, sensor, injects, duration,
                            out, tmp, claim, log, view)
        return rc
    finally:
        if view is not None:
            # the page reads the last batch (the end) first; after a signal, no waiting
            view.close(linger_s=0.3, hurry=rc is None or view.interrupted)


def _run_with_view(args, cfg, built, device, port, sensor, injects, duration, out, tmp,
                   claim, log, view) -> int:
    from .faults import make_injectors
    from .interfaces import DeviceError
    from .rehastim2 import Rehastim2
    from .rtloop import Interrupted, RealTimeLoop
    from .supervisor import Supervisor

    emu = None
    driver = None
    record = None
    status = "fault"
    res = None
    sup = None
    try:
        with _signals() as sigs:
            try:
                if device == "emulator":
                    from .emulator import EmulatedRehastim2, SubjectModel

                    subject = SubjectModel(
                        calibration=cfg.calibration_map(),
                        plant=built.plant,
                        x0=built.x0,
                        input_delay_s=built.input_delay_s,
                        integration_step_s=built.integration_step_s,
                        sensor=built.sensor,
                    )
                    emu = EmulatedRehastim2(subject, csv_path=str(tmp / "device.csv"))
                    port, sensor = emu.port, emu.encoder
                injectors = make_injectors(injects, emu)
                for inj in injectors:
                    sensor = inj.wrap_sensor(sensor)
                ctrl = built.controller
                for inj in injectors:
                    ctrl = inj.wrap_controller(ctrl)
                driver = Rehastim2(port, cfg, log=log)
                sup = Supervisor(driver, cfg, log=log)
                if view is not None:
                    # the view's Stop only sets the supervisor's flag (never waits on it)
                    def on_stop(t, t_server, sup=sup):
                        sup.request_operator_stop("view", t)
                        log.event("view-stop", t, t_server=t_server)

                    view.on_stop = on_stop
                    if view.stop_requests:  # pressed before the supervisor existed
                        on_stop(*view.stop_requests[0])
                stim = built.stimulation

                def prepare(v: float) -> float:
                    # the scenario's stimulation limits, as in simulation (finite only)
                    return float(stim.clamp(np.array([v]))[0]) if stim is not None else v

                loop = RealTimeLoop(
                    controller=ctrl, supervisor=sup, sensor=sensor, reference=built.reference,
                    duration_s=duration, log=log, prepare=prepare, injectors=injectors,
                )
                try:
                    res = loop.run()
                finally:
                    for inj in injectors:
                        inj.restore()
                status = res.status
                if status == "interrupted":
                    _hurry(cfg)
            except Interrupted as e:
                _hurry(cfg)
                status = "interrupted"
                log.event("interrupt", time.monotonic(), signal=e.signame)
                if sup is not None:
                    sup.stop(why="interrupted")
            except DeviceError as e:
                raise ConfigError("--device", f"{args.device}: {e}") from None
            finally:
                # R11: Stop and silence on every exit path, before anything else.
                if driver is not None:
                    try:
                        if sup is None:
                            driver.stop()
                    finally:
                        driver.close()
                if emu is not None:
                    record = emu.close()
            if sigs.fired and status != "interrupted":
                status = "interrupted"
            if view is not None and status == "interrupted":
                view.interrupted = True
        metrics = _metrics(cfg, built, sup, res, record, status, duration)
        metrics["provenance"] = provenance(seeds={"seed": args.seed})
        log.event("end", time.monotonic(), status=metrics["status"])
        log.close()
        (tmp / "metrics.json").write_text(
            json.dumps(_finite(metrics), indent=2, default=_json_default, allow_nan=False)
        )
        out = claim.commit()  # atomic: the directory appears complete or not at all
    except BaseException:
        log.close()
        raise
    print(f"{metrics['status']}: {out}" + (
        f" (first fault {metrics['first_fault']['kind']} at "
        f"{metrics['first_fault']['t_s']:.3f} s)" if metrics.get("first_fault") else ""
    ))
    return EXIT_OK if metrics["status"] == "completed" else EXIT_SAFE_FAULT


def _hurry(cfg: HardwareConfig) -> None:
    """After SIGINT/SIGTERM the process must be gone within 1 s (R11, issue acceptance).

    Stop has been sent by then; what remains (closing the device, metrics, files, the
    interpreter's exit) is bounded work, but at normal priority the whole exit once took
    1.15 s on a 2-core machine at a load average of 9. It runs at the loop's real-time
    priority (where permitted)."""
    from .rtloop import set_realtime_priority

    set_realtime_priority(cfg.loop.realtime_priority)


def _finite(x):
    """Strict JSON: non-finite floats become null."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    return x


def _json_default(o):
    if isinstance(o, float | np.floating):
        return None if not math.isfinite(o) else float(o)
    if isinstance(o, np.integer):
        return int(o)
    return str(o)


def _metrics(cfg: HardwareConfig, built, sup, res, record, status, duration) -> dict:
    m: dict = {"status": status, "scenario": built.scenario.name, "duration_s": duration}
    t0 = res.t0 if res is not None else math.nan
    fault = sup.fault if sup is not None else None
    if fault is not None:
        m["status"] = "fault" if status == "completed" else status
        if fault.kind == "operator":
            m["status"] = "stopped: operator"  # the view's Stop (or another operator stop)
        m["first_fault"] = {"kind": fault.kind, "t_s": fault.t - t0, "message": fault.message}
    m["faults"] = [{"kind": f.kind, "t_s": f.t - t0} for f in (sup.faults if sup else [])]
    # Was the Stop acknowledged: the one sent at the first fault, else the final one.
    # (After a long hang the device's own watchdog has reset it, so a later Stop is
    # answered "wrong mode"; the Stop that mattered is the one sent at the fault.)
    if sup is not None and sup.fault is not None:
        m["stop_confirmed"] = sup.fault_stop_confirmed
    else:
        m["stop_confirmed"] = sup.stop_confirmed if sup is not None else None
    if res is not None:
        m["loop"] = res.timing()
        m["injected"] = {k: v - t0 for k, v in res.injected.items()}
        n = res.t.size
        if n > 10:
            from nmes.analysis.metrics import compute_metrics

            tm = compute_metrics(res.t, res.q_des, res.q, res.u, settle_s=built.settle_s)
            m["tracking"] = tm
            m["rms_current_ma"] = float(np.sqrt(np.mean(res.ma**2)))
    if record is not None:
        nz = record.nonzero()
        last = nz[-1].t if nz else None
        m["device"] = {
            "pulses": len(record.pulses),
            "nonzero_pulses": len(nz),
            "max_current_ma": max((max(p.currents_ma) for p in record.pulses), default=0),
            "first_nonzero_s": (nz[0].t - t0) if nz else None,
            "last_nonzero_s": (last - t0) if last is not None else None,
            "violations": [w for _, w in record.violations],
            "rx_errors": record.rx_errors,
            "skipped_updates": record.skipped_updates,
            "watchdog_fired": bool(record.event_times("watchdog")),
            "interval_ms": record.interval_ms,
        }
        ref_t = fault.t if fault is not None else None
        if ref_t is not None:
            m["stim_off_latency_ms"] = 0.0 if last is None else max(0.0, (last - ref_t) * 1e3)
        t_req = sup.operator_stop_t if sup is not None else None
        if t_req is not None:
            # from the request's arrival in this process to the device's last pulse
            m["operator_stop"] = {
                "requested_s": t_req - t0,
                "stim_off_after_request_ms": 0.0 if last is None or last <= t_req
                else (last - t_req) * 1e3,
            }
        for name, t_inj in (res.injected.items() if res is not None else []):
            lat = 0.0 if last is None else max(0.0, (last - t_inj) * 1e3)
            m.setdefault("stim_off_after_injection_ms", {})[name] = lat
    return m


def main(argv: list[str] | None = None) -> int:
    """``python -m nmes.hardware.cli hw ...`` (the same as ``nmes hw ...``)."""
    p = argparse.ArgumentParser(prog="nmes")
    sub = p.add_subparsers(dest="command", required=True)
    register(sub)
    args = p.parse_args(argv)
    try:
        code = int(args.func(args))
    except NmesError as e:
        sys.stderr.write(f"nmes: error: {e}\n")
        code = EXIT_BAD_INPUT
    if argv is None and getattr(args, "exit_now", False):
        from nmes.io.processes import exit_now

        exit_now(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
