"""A full disk during a stimulator trial: stimulation stops as for any fault, the log of
what was stimulated is kept where it was asked for, and the error is one line."""

from __future__ import annotations

import errno
import os
import pathlib
import time

import pytest
from hw_helpers import read_csv_record

from nmes.cli import main
from nmes.hardware import triallog

STOP_BOUND_S = 0.150  # R5, as in test_fault_matrix


class _FullDisk:
    """``os`` for the trial log: its writes fail with ENOSPC past ``limit`` bytes."""

    def __init__(self, limit: int):
        self.limit, self.used, self.failed_at = limit, 0, None

    def __getattr__(self, name):
        return getattr(os, name)

    def write(self, fd, data):
        if self.used + len(data) > self.limit:
            if self.failed_at is None:
                self.failed_at = time.monotonic()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.used += len(data)
        return os.write(fd, data)


@pytest.mark.parametrize("marker_fits", [True, False])
def test_a_full_disk_mid_trial_stops_and_keeps_the_log(marker_fits, tmp_path, monkeypatch,
                                                       capsys):
    disk = _FullDisk(150_000)  # about a second into the trial at 1 kHz
    monkeypatch.setattr(triallog, "os", disk)
    if not marker_fits:  # the disk is as full for the INCOMPLETE marker
        write_text = pathlib.Path.write_text

        def full(path, *a, **kw):
            if path.name == "INCOMPLETE":
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return write_text(path, *a, **kw)

        monkeypatch.setattr(pathlib.Path, "write_text", full)
    out = tmp_path / "o"
    rc = main(["hw", "run", "rise-dual-period", "--device", "emulator", "--duration", "4",
                   "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert err == [f"nmes: the trial log is in {out}/ (incomplete)",
                   f"nmes: error: cannot write or read {out / 'trial.log.jsonl'}: "
                   f"{os.strerror(errno.ENOSPC)}"]
    # moved into place as incomplete (was: left in a hidden folder with its lock)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]
    assert (out / "INCOMPLETE").exists() == marker_fits and not (out / "metrics.json").exists()
    assert (out / "trial.log.jsonl").stat().st_size > 0
    record = read_csv_record(str(out / "device.csv"))
    last = record.last_nonzero_t()
    assert disk.failed_at is not None and last is not None, "the trial never stimulated"
    assert last - disk.failed_at <= STOP_BOUND_S, f"{1e3 * (last - disk.failed_at):.0f} ms"
    assert record.event_times("stopped"), "the device was not stopped"
