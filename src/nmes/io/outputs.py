"""Writing a run's results: complete or not at all.

Files are written into a temporary sibling directory and moved into place with one
``os.rename`` when everything is written, so an interrupted run never leaves a
directory that looks complete. An existing non-empty directory is never overwritten.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import sys
import tempfile
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path

import numpy as np

from nmes.errors import ConfigError

DEPENDENCIES = ("numpy", "scipy", "pandas", "pyarrow", "matplotlib", "pydantic", "numba", "tqdm")


def versions() -> dict:
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("nmes", *DEPENDENCIES):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def check_out_dir(out: Path) -> Path:
    """Refuse an output directory that exists and is not empty, or cannot be created."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError("--out", f"{out} exists and is not an empty directory; give a new one")
    parent = out.parent if str(out.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", f"cannot create {parent} ({exc.strerror})") from None
    if not os.access(parent, os.W_OK):
        raise ConfigError("--out", f"{parent} is not writable")
    return out


@contextmanager
def atomic_dir(out: Path):
    """Yield a temporary directory; on success it becomes ``out``, on failure it is removed."""
    out = check_out_dir(Path(out))
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent or "."))
    try:
        yield tmp
        if out.exists():
            out.rmdir()  # empty, checked above
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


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


def timeseries_frame(res, subject: int = 0):
    """One subject's trial as a pandas DataFrame; units are in the column names."""
    import pandas as pd

    deg = 180.0 / np.pi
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
    return pd.DataFrame(cols)


def write_parquet(path: Path, frame, metadata_: dict | None = None) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(frame, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    for k, v in (metadata_ or {}).items():
        meta[k.encode()] = json.dumps(v, default=_json_default).encode()
    pq.write_table(table.replace_schema_metadata(meta), path)


def command_line() -> str:
    return " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])
