"""Fault-matrix row ``device-busy-then-newer`` (issue 13, finding 1), in real time.

The emulated device answers one update "busy", but only after the host's next (newer)
update has arrived. The safe behaviour: the older update is never sent again, so every
pulse after the newer update carries the newer current; the trial goes on. Checked on
the device's own record of the updates it received, against the host's log.
"""

from __future__ import annotations

from nmes.hardware import sciencemode as sm

T_INJ = 1.5  # s: the current is ramping by then, so consecutive updates differ


def test_busy_then_newer_is_never_answered_with_the_older_update(hw):
    tr = hw("--inject", f"device-busy-then-newer@{T_INJ}")
    assert tr.rc == 0 and tr.metrics["status"] == "completed", tr.metrics
    ups = tr.record.updates
    busy = [k for k, u in enumerate(ups) if u.result == sm.Result.BUSY]
    assert len(busy) == 1, [(u.currents_ma, u.result) for u in ups]
    k = busy[0]
    assert ups[k].t >= tr.injected_t("device-busy-then-newer")
    # every update the device received is one the host logged, in order, none twice: the
    # start's 0 mA, then one per logged command (the busy one included, never re-sent)
    cmds = [r["ma"] for r in tr.log if r["k"] == "cmd"]
    assert [u.currents_ma[0] for u in ups] == [0, *cmds]
    assert all(u.result == 0 for j, u in enumerate(ups) if j != k)
    # the pulses after the newer update carry the newer current, never the busy one
    newer = ups[k + 1]
    after = [p for p in tr.record.pulses if newer.t < p.t < ups[k + 2].t]
    assert after and all(p.currents_ma == newer.currents_ma for p in after)
