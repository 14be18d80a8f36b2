"""The ``hw`` fixture: one real-time trial against the emulated RehaStim2."""

from __future__ import annotations

import pytest
from hw_helpers import check_device_side, run_hw


@pytest.fixture
def hw(tmp_path):
    def _run(*args, duration=2.5, defaults=False, host_stalls=False):
        tr = run_hw(tmp_path, *args, duration=duration, defaults=defaults,
                    host_stalls=host_stalls)
        check_device_side(tr)
        return tr

    return _run
