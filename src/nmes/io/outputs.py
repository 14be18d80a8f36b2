"""Writing a run's results: complete or not at all.

The output folder is claimed atomically before any work (:class:`OutputClaim`), files
are written into a hidden sibling folder and moved into place with one ``os.rename``
when everything is written, so an interrupted run never leaves a folder that looks
complete. An existing non-empty folder is never overwritten.
"""

from __future__ import annotations

import errno
import json
import os
import platform
import secrets
import shutil
import socket
import stat
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path

import numpy as np

from nmes.errors import ConfigError, warn
from nmes.units import DEG_PER_RAD

DEPENDENCIES = ("numpy", "scipy", "pandas", "pyarrow", "matplotlib", "pydantic", "numba", "tqdm")


def versions() -> dict:
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("nmes", *DEPENDENCIES):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


# Names we add next to an output folder: ".<name>.nmes-lock", ".<name>.partial-<8 hex>".
_EXTRA_NAME_BYTES = 24


def check_out_dir(out: Path) -> Path:
    """Refuse an output directory that exists and is not empty, or cannot be created."""
    out = Path(out)
    if not out.name or out.name in (".", ".."):
        raise ConfigError("--out", f"{str(out)!r} does not name a folder")
    parent = out.parent if str(out.parent) else Path(".")
    anc = parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    try:
        name_max = os.pathconf(anc, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    n = len(os.fsencode(out.name))
    if n + _EXTRA_NAME_BYTES > name_max:
        raise ConfigError("--out", f"the folder name is {n} bytes long; at most "
                                   f"{name_max - _EXTRA_NAME_BYTES} are allowed here")
    try:
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise ConfigError("--out", f"{out} exists and is not an empty directory; "
                                       "give a new one")
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", f"cannot create {out} ({exc.strerror})") from None
    if not parent.is_dir():
        raise ConfigError("--out", f"{parent} is not a directory")
    if not os.access(parent, os.W_OK):
        raise ConfigError("--out", f"{parent} is not writable")
    return out


class OutputClaim:
    """An output folder claimed for one process, and the hidden folder its files go to.

    The claim is a lock file created with ``O_EXCL`` next to the folder, so of two
    processes given the same folder exactly one wins, before either has done any work;
    the other gets a one-line error (exit 2). Files are written into ``tmp``; ``commit``
    renames it onto ``out`` in one step, ``abandon`` removes it. Folders are created
    with the user's umask (an existing empty folder keeps its mode).
    """

    def __init__(self, out: Path, *, unique: bool = False):
        out = _follow_link(Path(out))
        for k in range(1, 1000 if unique else 2):
            cand = out if k == 1 else out.with_name(f"{out.name}-{k}")
            try:
                self._claim(cand)
                return
            except _Taken as exc:
                if not unique:
                    raise ConfigError("--out", str(exc)) from None
        raise ConfigError("--out", f"no free folder name like {out}")  # pragma: no cover

    def _claim(self, out: Path) -> None:
        try:
            check_out_dir(out)
        except ConfigError as exc:
            if "not an empty directory" in exc.message:
                raise _Taken(exc.message) from None
            raise
        parent = out.parent
        lock = parent / f".{out.name}.nmes-lock"
        for _ in range(2):
            try:
                fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
                break
            except FileExistsError:
                if not _stale(lock):
                    raise _Taken(f"{out} is being written by another nmes process "
                                 f"(lock {lock})") from None
                lock.unlink(missing_ok=True)
            except OSError as exc:
                raise ConfigError("--out", f"cannot write in {parent} ({exc.strerror})") from None
        else:  # pragma: no cover
            raise _Taken(f"{out} is being written by another nmes process (lock {lock})")
        with os.fdopen(fd, "w") as f:
            f.write(f"{socket.gethostname()} {os.getpid()}\n")
        self.out, self.lock = out, lock
        try:
            # claimed: now (and only now) the folder may be taken by a late non-empty check
            if out.exists() and (not out.is_dir() or any(out.iterdir())):
                raise _Taken(f"{out} exists and is not an empty directory; give a new one")
            self.tmp = _mkdir_hidden(parent, f".{out.name}.partial-")
            if out.is_dir():
                os.chmod(self.tmp, stat.S_IMODE(out.stat().st_mode))
        except BaseException:
            lock.unlink(missing_ok=True)
            raise

    def commit(self) -> Path:
        """Move the written files into place (one rename); returns the final folder."""
        try:
            os.rename(self.tmp, self.out)
        except OSError as exc:
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
                raise
            # Something else filled ``out`` meanwhile: keep the result under a new name.
            for k in range(2, 1000):  # pragma: no branch
                alt = self.out.with_name(f"{self.out.name}-{k}")
                if not alt.exists():
                    os.rename(self.tmp, alt)
                    warn(f"{self.out} was filled by another program; results are in {alt}")
                    self.out = alt
                    break
        finally:
            self.lock.unlink(missing_ok=True)
        return self.out

    def abandon(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.lock.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def destination(self, exc: OSError):
        """The file ``exc`` names, a file of the staging folder by its place in the
        results folder. A write through an open file names none: for a full disk, the
        results folder where its file system is full (not numba's cache, say)."""
        name = exc.filename
        if not name:
            return str(self.out) if exc.errno == errno.ENOSPC and _full(self.tmp) else None
        try:
            return str(self.out / Path(os.fsdecode(name)).relative_to(self.tmp))
        except (TypeError, ValueError):
            return name

    def __exit__(self, typ, exc, tb):
        if typ is None:
            self.commit()
        else:
            if isinstance(exc, OSError):  # named by where it was to be, not the staging
                exc.filename = self.destination(exc)  # (while the disk is as it failed)
            self.abandon()
        return False


class _Taken(Exception):
    pass


def _full(folder: Path) -> bool:
    """Less than 1 MiB left to write in ``folder``'s file system."""
    try:
        st = os.statvfs(folder)
    except OSError:
        return False
    return st.f_bavail * st.f_frsize < 1 << 20


def _follow_link(out: Path) -> Path:
    """The folder a link given as ``--out`` names (its files are written beside the
    target, so the final rename stays on one file system). A rename onto the link itself
    failed, and the results went to ``<out>-2`` with a warning that another program had
    filled the folder."""
    if not os.path.islink(out):  # False, not an error, for a name too long (checked later)
        return out
    target = out.resolve()
    if not target.exists():
        raise ConfigError("--out", f"{out} is a link to {target}, which does not exist")
    return target


def _stale(lock: Path) -> bool:
    """A lock left by a process of this host that no longer exists."""
    try:
        host, pid = lock.read_text().split()
        pid = int(pid)
    except (OSError, ValueError):
        return False  # being written just now, or not ours: not stale
    if host != socket.gethostname():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _mkdir_hidden(parent: Path, prefix: str) -> Path:
    # os.mkdir applies the umask (tempfile.mkdtemp would force 0700)
    for _ in range(100):
        p = parent / f"{prefix}{secrets.token_hex(4)}"
        try:
            os.mkdir(p, 0o777)
            return p
        except FileExistsError:
            continue
    raise OSError(errno.EEXIST, "no free temporary name", str(parent))  # pragma: no cover


@contextmanager
def atomic_dir(out: Path):
    """Claim ``out`` and yield a hidden folder; on success it becomes ``out``, on any
    failure (an error, Ctrl-C, SIGTERM) it is removed."""
    with OutputClaim(Path(out)) as claim:
        yield claim.tmp


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path: Path, data) -> None:
    def clean(v):
        if isinstance(v, float) and not np.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    Path(path).write_text(json.dumps(clean(data), indent=2, default=_json_default) + "\n")


def timeseries_frame(res, subject: int = 0) -> dict:
    """One subject's trial as columns (name -> array); units are in the column names.
    (A dict, not a DataFrame: ``nmes run`` need not import pandas to write it.)"""
    deg = DEG_PER_RAD
    n = res.q.shape[2]
    unit = res.input_unit
    cols = {"time_s": res.t}
    for j in range(n):
        sfx = "" if n == 1 else f"_j{j + 1}"
        cols[f"q_des{sfx}_deg"] = res.q_des[:, 0, j] * deg
        cols[f"q{sfx}_deg"] = res.q[subject, :, j] * deg
        cols[f"q_meas{sfx}_deg"] = res.q_meas[subject, :, j] * deg
        cols[f"error{sfx}_deg"] = (res.q_des[:, 0, j] - res.q[subject, :, j]) * deg
    for i in range(res.u_cmd.shape[2]):
        sfx = "" if res.u_cmd.shape[2] == 1 else f"_{i + 1}"
        cols[f"u_cmd{sfx}_{unit}"] = res.u_cmd[subject, :, i]
        cols[f"u_applied{sfx}_{unit}"] = res.u_applied[subject, :, i]
    for i, name in enumerate(res.state_names):
        cols[f"x_{name}"] = res.x[subject, :, i]
    return cols


def _arrow_column(pa, v):
    """A float64 column straight from its buffer (``pa.array`` on numpy input imports
    pandas, half a second of ``nmes run``); other dtypes through ``pa.array``."""
    a = np.asarray(v)
    if a.dtype == np.float64 and a.ndim == 1:
        a = np.ascontiguousarray(a)
        return pa.Array.from_buffers(pa.float64(), len(a), [None, pa.py_buffer(a)])
    return pa.array(a)


def write_parquet(path: Path, frame, metadata_: dict | None = None) -> None:
    """Write a DataFrame or a dict of equal-length columns as Parquet, with metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if isinstance(frame, dict):
        table = pa.Table.from_arrays([_arrow_column(pa, v) for v in frame.values()],
                                     names=list(frame))
    else:
        table = pa.Table.from_pandas(frame, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    for k, v in (metadata_ or {}).items():
        meta[k.encode()] = json.dumps(v, default=_json_default).encode()
    # an open file, not a path: pyarrow reads a path as a URI and cannot encode a name
    # that is not UTF-8 (a folder named with other bytes was an internal error)
    with open(path, "wb") as f:
        pq.write_table(table.replace_schema_metadata(meta), f)


def command_line() -> str:
    """The current command line (see :mod:`nmes.io.provenance`)."""
    from nmes.io.provenance import command_line as current

    return current()
