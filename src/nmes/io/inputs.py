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
