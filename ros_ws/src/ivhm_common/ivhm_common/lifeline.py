"""A node's lifeline to its launcher (ROS-free): end-of-file on an inherited pipe means the
launcher is gone, however it went; the node then stops in its turn, as a SIGINT would stop
it, with a SIGALRM backstop. Why, and why a pipe: docs/data_path.md, "When a process dies".
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time

LAUNCHER_FD_VARIABLE = 'IVHM_LAUNCHER_FD'
STOP_DELAY_VARIABLE = 'IVHM_STOP_DELAY_S'
#: How long an orderly stop may take before the kernel ends the node (s), unless
#: STOP_GRACE_VARIABLE says otherwise.
STOP_GRACE_S = 2.0
STOP_GRACE_VARIABLE = 'IVHM_STOP_GRACE_S'


def outlive_launcher(environ: dict[str, str] | os._Environ = os.environ) -> threading.Thread | None:
    """Watch the launcher's pipe named by ``environ`` (nothing without one: a node started
    by hand or by ``ivhm.py node``); returns the watching thread."""
    fd = environ.get(LAUNCHER_FD_VARIABLE)
    if not fd:
        return None
    delay_s = float(environ.get(STOP_DELAY_VARIABLE, '0'))
    grace_s = float(environ.get(STOP_GRACE_VARIABLE, STOP_GRACE_S))
    thread = threading.Thread(target=_watch, args=(int(fd), delay_s, grace_s), daemon=True,
                              name='launcher-lifeline')
    thread.start()
    return thread


def _watch(fd: int, delay_s: float, grace_s: float) -> None:
    try:
        while os.read(fd, 1):
            pass   # the launcher never writes; anything read is ignored
    except OSError:
        pass       # a closed descriptor: the same as end-of-file
    time.sleep(delay_s)
    print(f'[lifeline] the launcher is gone: stopping (pid {os.getpid()})',
          file=sys.stderr, flush=True)
    signal.setitimer(signal.ITIMER_REAL, grace_s)   # SIGALRM: not handled by any node
    os.kill(os.getpid(), signal.SIGINT)
