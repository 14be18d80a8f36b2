"""Packed layouts: controller states and gains as ``(rows, B)`` arrays, and back.

A controller's state is a (possibly nested) NamedTuple of arrays with the batch axis
first. Its packed form stacks every leaf, flattened per subject in C order, in field
order: the law of the controller reads its state from those rows (each controller
module names the row offsets it uses). Packing is a pure function: new arrays are made.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from nmes.errors import ConfigError


def leaves(state) -> list:
    """The arrays of a nested tuple state, in field order."""
    if isinstance(state, tuple):
        out = []
        for s in state:
            out.extend(leaves(s))
        return out
    return [state]


def _per_subject(a, batch: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim and a.shape[0] == batch:
        return a.reshape(batch, -1)
    return np.broadcast_to(a, (batch,) + a.shape[1:]).reshape(batch, -1)


def flatten(state, batch: int) -> np.ndarray:
    """``(rows, B)`` float64 C-contiguous rows of every leaf of ``state``."""
    parts = [_per_subject(a, batch) for a in leaves(state)]
    if not parts:
        return np.zeros((0, batch))
    if len(parts) == 1:  # always a copy: the law updates these rows in place
        return np.array(parts[0].T, order="C")
    return np.ascontiguousarray(np.concatenate(parts, axis=1).T)


def unflatten(rows: np.ndarray, template):
    """The state of the same structure as ``template`` holding ``rows`` ((rows, B))."""
    pos = [0]

    def build(node):
        if isinstance(node, tuple):
            items = [build(s) for s in node]
            return type(node)(*items) if hasattr(node, "_fields") else tuple(items)
        a = np.asarray(node)
        B = rows.shape[1]
        shape = (B,) + a.shape[1:]
        size = math.prod(a.shape[1:])
        out = np.ascontiguousarray(rows[pos[0]: pos[0] + size].T).reshape(shape)
        pos[0] += size
        return out

    return build(template)


def rows(value, batch: int, n: int, name: str) -> np.ndarray:
    """A gain as ``(n, B)`` rows: a float, per channel ``(n,)``, per member ``(B,)``,
    ``(B, 1)`` or ``(B, n)``."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 1 and a.shape[0] == batch and batch != n:
        a = a[:, None]
    try:
        return np.ascontiguousarray(np.broadcast_to(a, (batch, n)).T)
    except ValueError:
        raise ConfigError(name, f"must be a number, one per channel ({n}) or one per "
                                f"subject ({batch}), got shape {a.shape}") from None


def stack_rows(*parts) -> np.ndarray:
    """Concatenate ``(r_i, B)`` row blocks into one C-contiguous ``(sum r_i, B)`` array."""
    return np.ascontiguousarray(np.concatenate(parts, axis=0))


_GAINS: OrderedDict = OrderedDict()
_GAINS_MAX = 16


def cached_gains(ctrl, batch: int) -> np.ndarray:
    """``ctrl.gains(batch)``, remembered for the few controllers stepped most recently
    (a frozen controller's gains do not change; the real-time loop steps one controller
    a thousand times a second)."""
    key = (id(ctrl), batch)
    hit = _GAINS.get(key)
    if hit is not None and hit[0] is ctrl:
        _GAINS.move_to_end(key)
        return hit[1]
    G = np.ascontiguousarray(ctrl.gains(batch), dtype=float)
    G.flags.writeable = False
    _GAINS[key] = (ctrl, G)
    while len(_GAINS) > _GAINS_MAX:
        _GAINS.popitem(last=False)
    return G
