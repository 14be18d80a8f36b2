"""The view's web server (the ``view`` extra: starlette + uvicorn), in a process of its own.

    python -m nmes.hardware.view.server --log TRIAL_LOG [--port N] [--live] [--speed X]

Serves, on 127.0.0.1 only:

- ``GET /``: the page (static/index.html, static/view.js: no CDN, nothing fetched
  from elsewhere);
- ``GET /events``: server-sent events, one JSON batch (logreader.py) every 100 ms, each
  client reading the log from its start (so a page opened late, or reloaded, shows the
  whole trial);
- ``POST /stop``: live only, writes ``stop`` to this process's stdout, which the trial's
  process (launcher.py) reads and hands to the supervisor (``request_operator_stop``).

The first line on stdout is ``view: http://127.0.0.1:PORT/`` (port 0 asks the system for
a free one). A client that reads slowly or not at all only stalls its own stream: each
has its own reader of the file, and nothing is ever sent back to the trial but Stop.
With ``--live`` the server exits when its stdin closes (the trial's process is gone).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import sys
import threading
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response, StreamingResponse
from starlette.routing import Route

from .logreader import LogTail

POLL_S = 0.1
_closing = threading.Event()  # set when the server is asked to exit: live streams end
KEEPALIVE_S = 1.0  # an empty batch at least this often, so the page sees the link is up
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")


def _static(name: str) -> bytes:
    return resources.files("nmes.hardware.view").joinpath("static", name).read_bytes()


def _local(request: Request) -> bool:
    """Loopback Host header only (a page elsewhere that rebinds a name to 127.0.0.1
    must not read the trial or press Stop)."""
    host = request.headers.get("host", "")
    name = host.rsplit(":", 1)[0] if not host.startswith("[") else host.split("]")[0] + "]"
    return name in LOOPBACK_HOSTS


def make_app(log_path: str | Path, *, live: bool, speed: float = 0.0,
             on_stop: Callable[[], None] | None = None) -> Starlette:
    """The page, the event stream and (live) the Stop request, for one trial log.

    ``speed`` (replay only): trial seconds shown per second, 0 = everything at once.
    """
    page, script = _static("index.html"), _static("view.js")
    mode = "live" if live else "replay"
    # Opened once, now: the trial's folder is renamed when it ends, and a page opened
    # or reloaded after that must still read the whole log.
    fd = os.open(log_path, os.O_RDONLY)

    async def index(request: Request) -> Response:
        if not _local(request):
            return Response("loopback only", status_code=403)
        return Response(page, media_type="text/html; charset=utf-8",
                        headers={"Cache-Control": "no-store"})

    async def js(request: Request) -> Response:
        return Response(script, media_type="application/javascript",
                        headers={"Cache-Control": "no-store"})

    async def events(request: Request) -> Response:
        if not _local(request):
            return Response("loopback only", status_code=403)
        gen = _live_stream(fd) if live else _replay_stream(fd, speed)
        return StreamingResponse(_sse(gen, mode), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store"})

    async def ping(request: Request) -> Response:
        # the page's link check (and the tests'): this process's receipt time
        if not _local(request):
            return JSONResponse({"error": "loopback only"}, status_code=403)
        return JSONResponse({"t_server": time.monotonic()}, headers={"Cache-Control": "no-store"})

    async def stop(request: Request) -> Response:
        if not _local(request):
            return JSONResponse({"error": "loopback only"}, status_code=403)
        if not live or on_stop is None:
            return JSONResponse({"error": "replay of a finished trial: nothing to stop"},
                                status_code=409)
        on_stop()
        return JSONResponse({"requested": "operator stop"}, status_code=202)

    return Starlette(routes=[
        Route("/", index),
        Route("/view.js", js),
        Route("/events", events),
        Route("/ping", ping),
        Route("/stop", stop, methods=["POST"]),
    ])


async def _sse(batches, mode: str):
    async for b in batches:
        b["mode"] = mode
        yield f"data: {json.dumps(b, separators=(',', ':'))}\n\n"


async def _live_stream(fd: int):
    tail = LogTail(fd)
    last_sent = 0.0
    try:
        while True:
            b = tail.poll()
            now = time.monotonic()
            if b["samples"] or b["cmds"] or b["events"] or now - last_sent >= KEEPALIVE_S:
                last_sent = now
                yield b
            if tail.end is not None or _closing.is_set():
                return
            await asyncio.sleep(POLL_S)
    finally:
        tail.close()


async def _replay_stream(fd: int, speed: float):
    tail = LogTail(fd)
    try:
        records = []
        while True:  # the log is finished: read it whole
            more = tail.read_lines()
            if not more:
                break
            records += more
        if speed <= 0:
            b = tail.batch(records)
            b["end"] = b["end"] or "log ends here"
            yield b
            return
        t_run = next((r["t"] for r in records if r.get("k") == "state"
                      and r.get("new") == "running"), None)
        t_first = records[0]["t"] if records else 0.0
        base = t_run if t_run is not None else t_first
        start = time.monotonic() - max(0.0, (base - t_first)) / speed
        i = 0
        while i < len(records):
            horizon = t_first + (time.monotonic() - start) * speed
            j = i
            while j < len(records) and records[j].get("t", horizon) <= horizon:
                j += 1
            b = tail.batch(records[i:j])
            i = j
            if i == len(records):
                b["end"] = b["end"] or "log ends here"
            yield b
            if i < len(records):
                if _closing.is_set():
                    return
                await asyncio.sleep(POLL_S)
    finally:
        tail.close()


def bind_loopback(port: int) -> socket.socket:
    """A listening socket on 127.0.0.1:port (0: a free port). OSError if taken."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(("127.0.0.1", port))
        sock.listen(16)
    except OSError:
        sock.close()
        raise
    return sock


def serve(sock: socket.socket, app: Starlette, *, exit_when_stdin_closes: bool = False) -> None:
    """Run uvicorn on an already bound socket until interrupted (or stdin closes)."""
    import uvicorn

    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off",
                            timeout_graceful_shutdown=1)
    server = uvicorn.Server(config)
    if exit_when_stdin_closes:
        def watch() -> None:
            try:
                while sys.stdin.buffer.read(4096):
                    pass
            except (OSError, ValueError):
                pass
            _closing.set()  # the streams end within POLL_S, then uvicorn exits cleanly
            time.sleep(2 * POLL_S)
            server.should_exit = True
            time.sleep(2.0)
            os._exit(0)  # streams that do not end within the grace time

        threading.Thread(target=watch, name="nmes-view-parent", daemon=True).start()
    server.run(sockets=[sock])


def _stop_to_stdout() -> None:
    # with this process's receipt time (monotonic, the trial's clock): the log shows
    # where the time between the click and the stop went
    os.write(sys.stdout.fileno(), f"stop {time.monotonic()!r}\n".encode())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nmes.hardware.view.server")
    ap.add_argument("--log", required=True, help="trial.log.jsonl to show")
    ap.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (0: a free one)")
    ap.add_argument("--live", action="store_true",
                    help="a trial in progress: Stop requests are written to stdout")
    ap.add_argument("--speed", type=float, default=0.0, help="replay speed (0: at once)")
    args = ap.parse_args(argv)
    try:
        sock = bind_loopback(args.port)
    except OSError as e:
        sys.stderr.write(f"nmes: error: --view: cannot listen on 127.0.0.1:{args.port}: "
                         f"{e.strerror or e}\n")
        return 2
    app = make_app(args.log, live=args.live, speed=args.speed,
                   on_stop=_stop_to_stdout if args.live else None)
    if args.live:
        # A Stop must get through a loaded machine: a larger share of the CPU than the
        # other normal processes, where permitted. This cannot delay a tick: where
        # raising it is permitted the loop runs at a real-time priority (rtloop.py).
        try:
            os.setpriority(os.PRIO_PROCESS, 0, -10)
        except (OSError, AttributeError):
            pass
    print(f"view: http://127.0.0.1:{sock.getsockname()[1]}/", flush=True)
    serve(sock, app, exit_when_stdin_closes=args.live)
    return 0


if __name__ == "__main__":
    sys.exit(main())
