"""The orderly-stop scope: the first SIGINT / SIGTERM is recorded (exit status 130 / 143),
the second raises StopNow, and the previous handlers come back."""
from __future__ import annotations

import os
import signal

import pytest

from ivhm_cli.interrupts import Interrupted, OrderlyStop, StopNow


@pytest.mark.parametrize('signum, status', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_first_signal_is_a_request_second_stops_at_once(signum, status):
    before = signal.getsignal(signum)
    with OrderlyStop() as stop:
        assert not stop.requested and stop.exit_status == 0 and not stop.sleep(0.01)
        os.kill(os.getpid(), signum)
        assert stop.sleep(60.0)   # returns at once: the request came
        assert stop.requested and stop.exit_status == status
        with pytest.raises(Interrupted) as interrupted:
            stop.check()
        assert interrupted.value.exit_status == status
        with pytest.raises(StopNow) as now:
            os.kill(os.getpid(), signum)
            stop.sleep(60.0)
        assert now.value.exit_status == status
    assert signal.getsignal(signum) is before
