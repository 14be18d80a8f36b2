"""The run figure, drawn by a second process that starts with the command.

``nmes run`` spends most of its time in two imports that do not depend on each other:
numba's (with its first-use set-up before a cached kernel loads, about 0.75 s) and
matplotlib's (about 0.42 s), plus 0.22 s drawing. On two cores the drawing process
imports matplotlib while the command imports numba and simulates; it then receives the
trace and draws :func:`nmes.report.figures.trial_figure` (the one figure source) while
the command writes the Parquet file (docs/scale.md: median 1.77 s against 1.94 s from
start to exit, 8 alternating runs each).

The drawing process reads one pickled job from its standard input and exits; it dies
with Ctrl-C (SIGINT back at its default, so no traceback), ends at once on end-of-file
when the command goes away before sending (it reads from its start, in a thread), and is
killed by :meth:`FigureProcess.close`, which the command runs in a ``finally``.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import threading
from types import SimpleNamespace

RESULT_FIELDS = ("t", "q", "q_des", "u_cmd", "u_applied", "end_index", "input_unit")
EXIT_OS_ERROR = 3  # the worker could not write the file; its last line is "errno\tstrerror"
EXIT_NMES_ERROR = 4  # matplotlib refused to start; its last line is the message


class FigureProcess:
    """A started drawing process: :meth:`submit` one figure, :meth:`wait` for it."""

    def __init__(self):
        self.proc = subprocess.Popen([sys.executable, "-m", "nmes.report.figure_worker"],
                                     stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE)

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def submit(self, res, path, **kw) -> None:
        """Send the trace of ``res`` (a :class:`~nmes.sim.results.Result`) and the
        arguments of :func:`~nmes.report.figures.trial_figure`."""
        self.path = str(path)
        job = {"res": {k: getattr(res, k) for k in RESULT_FIELDS}, "path": str(path), "kw": kw}
        try:
            pickle.dump(job, self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self.proc.stdin.flush()  # (wait() closes it: the job is one pickle, no EOF needed)
        except BrokenPipeError:  # it died early: wait() says why
            pass

    def wait(self, timeout: float = 300.0) -> None:
        """Until the figure is written. The file could not be written (a full disk):
        OSError, as a figure drawn in this process would raise; another failure is one
        line (RuntimeError)."""
        try:
            _, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"the figure was not drawn within {timeout:g} s") from None
        lines = [ln for ln in err.decode(errors="replace").splitlines() if ln.strip()]
        if self.proc.returncode == EXIT_OS_ERROR and lines:
            code, _, why = lines[-1].partition("\t")
            raise OSError(int(code) if code.isdigit() else None, why,
                          getattr(self, "path", None))
        if self.proc.returncode == EXIT_NMES_ERROR and lines:
            from nmes.errors import NmesError

            raise NmesError(lines[-1])
        if self.proc.returncode != 0:
            why = lines[-1] if lines else f"exit status {self.proc.returncode}"
            raise RuntimeError(f"the figure process failed: {why}")

    def close(self) -> None:
        """Kill the process if it still runs (a stop or an error before :meth:`wait`)."""
        if self.proc.poll() is None:
            self.proc.kill()
        for stream in (self.proc.stdin, self.proc.stderr):
            try:
                stream.close()
            except (OSError, ValueError):
                pass
        self.proc.wait()


def _warm_up(figures) -> None:
    """Draw a throwaway run figure into memory while the command still simulates.

    The first figure a process draws loads fonts and fills matplotlib's text and glyph
    caches; done here, that time is off the command's path to exit (measured: ``nmes run
    rise-dual-period``, 7 alternating runs in one slow period of the 2-core machine,
    median 2.37 s against 2.59 s without).
    """
    import io

    import numpy as np

    t = np.linspace(0.0, 1.0, 50)
    q = 0.5 + 0.1 * np.sin(6.0 * t)
    res = SimpleNamespace(t=t, q=q.reshape(1, -1, 1), q_des=np.zeros((t.size, 5, 1)),
                          u_cmd=np.zeros((1, t.size, 1)), u_applied=np.zeros((1, t.size, 1)),
                          end_index=np.array([t.size]), input_unit="V")
    figures.trial_figure(res, io.BytesIO(), title="warm-up\nwarm-up", settle_s=0.5,
                         metrics={"rms_error_deg": 0.0, "max_steady_state_error_deg": 0.0})


def _read_job(box: list) -> None:
    """Read the one job from standard input into ``box``. End of file before it (the
    command went away, however it ended) ends this process at once, whatever it is doing:
    a stop while the command started it (before it could be killed) left it running
    until its warm-up was over."""
    try:
        box.append(pickle.load(sys.stdin.buffer))
    except (EOFError, pickle.UnpicklingError):
        os._exit(0)


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C reaches the whole group
    box: list = []
    reader = threading.Thread(target=_read_job, args=(box,), daemon=True)
    reader.start()
    from nmes.errors import NmesError
    from nmes.report import figures

    try:
        figures._plt()  # pyplot imported before the job arrives
    except NmesError as exc:  # the command says it as its own
        sys.stderr.write(f"{exc}\n")
        return EXIT_NMES_ERROR
    _warm_up(figures)

    reader.join()
    job = box[0]
    try:
        figures.trial_figure(SimpleNamespace(**job["res"]), job["path"], **job["kw"])
    except OSError as exc:  # a full disk: the command reports it as its own
        sys.stderr.write(f"{exc.errno or ''}\t{exc.strerror or exc}\n")
        return EXIT_OS_ERROR
    return 0


def _exit(code: int) -> None:
    """Leave without the interpreter's shutdown: the reader thread may still be blocked
    on standard input (matplotlib refused to start), and the shutdown then aborts on the
    input's lock ("Fatal Python error: could not acquire lock ... at interpreter
    shutdown")."""
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    try:
        status = main()
    except BaseException:  # noqa: BLE001 - said as Python would, then the same exit
        import traceback

        traceback.print_exc()
        status = 1
    _exit(status)
