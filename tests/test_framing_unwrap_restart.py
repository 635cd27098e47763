"""The unwrapper across a reconnection: roll-overs from the host's elapsed time, and a unit
whose clock restarted (it rebooted) timed by the host instead of a roll-over."""

from __future__ import annotations

import numpy as np
import pytest

from shimmerlive.device.framing import Unwrapper

HZ = 32768
MOD = 1 << 24  # 3-byte timestamps: 512 s
DIV = 640  # 51.2 Hz


def _after(last_s: float, hint_s: float, first_raw: int) -> tuple[int, int, Unwrapper]:
    u = Unwrapper()
    last = round(last_s * HZ) % MOD
    u.unwrap(np.array([last - DIV, last], dtype=np.int64), MOD, DIV)
    before = u.last_ticks
    u.new_segment(round(hint_s * HZ))
    ticks, lost = u.unwrap(np.array([first_raw, (first_raw + DIV) % MOD], dtype=np.int64), MOD, DIV)
    return int(ticks[0]) - before, int(lost[0]), u


@pytest.mark.parametrize(("last_s", "gap_s"), [(15.0, 5.0), (300.0, 5.0), (500.0, 600.0)])
def test_a_clock_that_ran_on_through_the_gap_is_unwrapped_by_it(last_s, gap_s):
    first = round((last_s + gap_s) * HZ) % MOD
    d, lost, u = _after(last_s, gap_s + 0.3, first)  # the host's figure is a little longer
    assert d == round(gap_s * HZ) and lost == round(gap_s * HZ / DIV) - 1
    assert u.clock_restarts == 0


def test_a_clock_that_restarted_is_timed_by_the_host(caplog):
    # 15 s in, the unit reboots and streams again 5 s later from timestamp 0.2 s: read as a
    # roll-over that would be a 497 s gap
    d, lost, u = _after(15.0, 5.0, round(0.2 * HZ))
    assert d == 5 * HZ and lost == round(5 * HZ / DIV) - 1
    assert u.clock_restarts == 1 and "clock restarted" in caplog.text
    # the next packet links to the one before as usual
    ticks, lost2 = u.unwrap(np.array([round(0.2 * HZ) + 2 * DIV], dtype=np.int64), MOD, DIV)
    assert int(lost2[0]) == 0 and int(ticks[0]) == u.last_ticks
