"""The lifeline between a launcher and its node processes (ivhm_common.lifeline,
processes.LauncherLink): a child stops when the launcher's end of the pipe closes, the
kernel ends one that ignores the stop, and the domain stays locked while any child lives."""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys

import pytest

from ivhm_cli.flight import processes
from ivhm_common import lifeline

CHILD = '''
import signal, sys, time
from ivhm_common import lifeline
if sys.argv[1] == 'ignore':
    signal.signal(signal.SIGINT, signal.SIG_IGN)
lifeline.outlive_launcher()
print('ready', flush=True)
time.sleep(60)
'''


def start_child(link: processes.LauncherLink, mode: str, grace_s: float) -> subprocess.Popen:
    env = {**os.environ, lifeline.LAUNCHER_FD_VARIABLE: str(link.read_fd),
           lifeline.STOP_DELAY_VARIABLE: '0.1', lifeline.STOP_GRACE_VARIABLE: repr(grace_s)}
    child = subprocess.Popen([sys.executable, '-c', CHILD, mode], env=env, pass_fds=link.fds,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert child.stdout.readline() == 'ready\n'
    return child


def lock_free(domain_id: int) -> bool:
    fd = os.open(processes.DOMAIN_LOCK_DIR / f'{domain_id}.lock', os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


def test_a_child_stops_as_by_sigint_when_the_launcher_is_gone():
    with processes.allocate_domain() as lease:
        link = processes.LauncherLink(lease)
        # A grace far above the stop's tenth of a second: on a loaded machine the default
        # 2 s once ended the child by SIGALRM before its orderly stop.
        child = start_child(link, 'stop', grace_s=20.0)
        link.close()   # what the launcher's death does to the pipe
        _, err = child.communicate(timeout=30)
    assert child.returncode == -signal.SIGINT and 'KeyboardInterrupt' in err
    assert 'the launcher is gone: stopping' in err


def test_a_child_that_ignores_the_stop_is_ended_by_the_kernel():
    with processes.allocate_domain() as lease:
        link = processes.LauncherLink(lease)
        child = start_child(link, 'ignore', grace_s=lifeline.STOP_GRACE_S)
        link.close()
        child.communicate(timeout=30)
    assert child.returncode == -signal.SIGALRM


def test_the_domain_stays_locked_while_a_child_lives():
    lease = processes.allocate_domain()
    link = processes.LauncherLink(lease)
    child = start_child(link, 'ignore', grace_s=lifeline.STOP_GRACE_S)
    link.close()
    lease.release()
    assert not lock_free(lease.domain_id)
    child.communicate(timeout=30)
    assert lock_free(lease.domain_id)


def test_a_node_started_by_hand_has_no_lifeline():
    assert lifeline.outlive_launcher({}) is None


def test_a_held_domain_is_waited_for_then_locked():
    with processes.allocate_domain() as first:
        with pytest.raises(processes.ProcessError, match=f'domain {first.domain_id} still held'):
            processes.hold_domain(first.domain_id, timeout_s=0.3)
        domain_id = first.domain_id
    with processes.hold_domain(domain_id, timeout_s=5.0) as held:
        assert held.domain_id == domain_id and not lock_free(domain_id)
        with processes.allocate_domain() as other:   # the others skip it
            assert other.domain_id != domain_id
    assert lock_free(domain_id)
