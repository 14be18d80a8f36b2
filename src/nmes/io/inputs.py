"""Files a user names as input, refused in one line unless they are regular files.

A named pipe blocks its reader until something writes to it (``nmes run x.toml`` waited
for ever), and a ``.toml`` link to ``/dev/zero`` is read until the memory runs out. A
scenario, configuration or subject file is a few kB, so :func:`read_small` also stops
at :data:`TEXT_MAX_BYTES`; recordings (CSV, C3D, logs) may be large and are only
checked to be regular files (:func:`check_regular`) before their reader opens them.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from nmes.errors import ConfigError

TEXT_MAX_BYTES = 16 * 2**20


def check_regular(path, what: str, note: str = "") -> Path:
    """``path`` as a Path if it names a regular file (after links), else a ConfigError
    for ``what`` (``note`` is appended to the message, e.g. which file named it)."""
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        raise ConfigError(what, f"file not found: {p}{note}") from None
    except OSError as exc:
        raise ConfigError(what, f"cannot read {p} ({exc.strerror or exc}){note}") from None
    if stat.S_ISDIR(mode):
        raise ConfigError(what, f"{p} is a directory, not a file{note}")
    if not stat.S_ISREG(mode):
        raise ConfigError(what, f"{p} is not a regular file (a pipe, device or socket){note}")
    return p


def read_small(path, what: str, note: str = "", max_bytes: int = TEXT_MAX_BYTES) -> bytes:
    """The bytes of a small regular file (a scenario, configuration or subject file)."""
    p = check_regular(path, what, note)
    try:
        with open(p, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise ConfigError(what, f"cannot read {p} ({exc.strerror or exc}){note}") from None
    if len(data) > max_bytes:
        raise ConfigError(what, f"{p} is larger than {max_bytes // 2**20} MiB; such a file "
                                f"is a few kB{note}")
    return data


def read_json_object(path, what: str) -> dict:
    """A JSON object read from a file of a result folder (manifest.json, metrics.json)."""
    import json

    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(what, f"cannot read {p} ({exc.strerror or exc})") from None
    except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
        raise ConfigError(what, f"{p} is not valid JSON ({' '.join(str(exc).split())[:80]})") \
            from None
    if not isinstance(data, dict):
        raise ConfigError(what, f"{p} is not a JSON object")
    return data


def read_parquet_frame(path, what: str):
    """A pandas frame read from a Parquet file, through an open file (pyarrow reads a path
    as a URI and cannot encode a name that is not UTF-8)."""
    import pandas as pd

    p = Path(path)
    try:
        with open(p, "rb") as f:
            return pd.read_parquet(f)
    except OSError as exc:
        raise ConfigError(what, f"cannot read {p} ({exc.strerror or exc})") from None
    except ValueError as exc:  # pyarrow's ArrowInvalid: not Parquet, cut short
        raise ConfigError(what, f"{p} is not a readable Parquet file "
                                f"({' '.join(str(exc).split())[:80]})") from None


def read_manifest(path, what: str) -> dict:
    """``manifest.json`` of an ``nmes run`` folder (written by nmes.experiments.run), with
    the fields its readers use checked: ``scenario`` an object with a ``name``, its
    ``stimulation`` absent or an object with numbers ``lower`` and ``upper``, ``seed`` a
    whole number. A hand-edited manifest is one line, not an internal error."""
    m = read_json_object(path, what)
    sc = m.get("scenario")
    stim = sc.get("stimulation") if isinstance(sc, dict) else None
    bad = None
    if not isinstance(sc, dict) or not isinstance(sc.get("name"), str):
        bad = "scenario is not an object with a name"
    elif stim is not None and not (isinstance(stim, dict) and all(
            isinstance(stim.get(k), int | float) and not isinstance(stim.get(k), bool)
            for k in ("lower", "upper"))):
        bad = "scenario.stimulation has no numbers lower and upper"
    elif isinstance(m.get("seed"), bool) or not isinstance(m.get("seed", 0), int):
        bad = "seed is not a whole number"
    if bad:
        raise ConfigError(what, f"{path}: {bad} (was it edited by hand?)")
    return m
