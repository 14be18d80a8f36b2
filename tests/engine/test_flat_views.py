"""jit.lone_column and jit.flat_view: a lone subject's (rows, 1) array, and any C-contiguous
2-D array, as a unit-stride 1-D view, in Python and compiled (where they replace a checked
call into numba's reshape helper)."""

import numba as nb
import numpy as np
import pytest

from nmes.engine.jit import flat_view, lone_column


def test_python_form_is_a_view_of_the_column():
    a = np.arange(5.0).reshape(5, 1)
    v = lone_column(a)
    assert v.shape == (5,) and np.shares_memory(v, a)
    v[2] = -1.0
    assert a[2, 0] == -1.0


@pytest.mark.parametrize("a", [np.zeros((4, 2)), np.zeros(4), np.zeros((8, 1))[::2]],
                         ids=["two columns", "1-D", "strided"])
def test_python_form_refuses_other_arrays(a):
    with pytest.raises(ValueError, match=r"\(rows, 1\)"):
        lone_column(a)


def test_compiled_form_reads_and_writes_the_column():
    @nb.njit
    def bump(a):
        v = lone_column(a)
        s = 0.0
        for i in range(v.shape[0]):
            s += v[i] * (i + 1)
            v[i] = v[i] + 10.0
        return s

    a = np.arange(6.0).reshape(6, 1)
    expect = float(np.sum(a[:, 0] * np.arange(1, 7)))
    assert bump(a) == expect
    np.testing.assert_array_equal(a[:, 0], np.arange(6.0) + 10.0)


def test_flat_view_is_the_items_row_after_row():
    a = np.arange(12.0).reshape(3, 4)
    v = flat_view(a)
    assert v.shape == (12,) and np.shares_memory(v, a)
    with pytest.raises(ValueError, match="C-contiguous 2-D"):
        flat_view(a[:, ::2])

    @nb.njit
    def tail(a, k):
        v = flat_view(a)
        w = v[k:]
        for i in range(w.shape[0]):
            w[i] = -w[i]
        return v.shape[0]

    b = np.arange(12.0).reshape(3, 4)
    assert tail(b, 5) == 12
    np.testing.assert_array_equal(b.reshape(-1), np.r_[np.arange(5.0), -np.arange(5.0, 12.0)])
