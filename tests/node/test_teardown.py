"""A node whose clean-up hangs after its results are written (a DDS teardown that does not
return): it dumps its stacks to its log and exits before the launcher's SIGINT wait runs
out, so the launcher sees an orderly stop, not one ended by SIGKILL."""
from __future__ import annotations

import time

from ivhm_cli.flight import processes
from ivhm_common import node_support

HANGING_NODE = '''
import time
from ivhm_common.node_support import CountingNode, run_node

class HangingNode(CountingNode):
    def __init__(self):
        super().__init__('hanging_teardown')
        print('ready', flush=True)

    def destroy_node(self):
        super().destroy_node()
        time.sleep(600)   # a teardown that never returns

run_node(HangingNode)
'''


def test_the_teardown_limit_is_inside_the_launchers_sigint_wait():
    assert node_support.TEARDOWN_LIMIT_S < processes.STOP_TIMEOUT_S


def test_a_hanging_teardown_ends_with_its_stacks_in_the_log(tmp_path):
    script = tmp_path / 'hanging_node.py'
    script.write_text(HANGING_NODE)
    counts = tmp_path / 'counts.json'
    with processes.allocate_domain() as lease:
        node = processes.start_node(str(script), domain_id=lease.domain_id, log_dir=tmp_path,
                                    name='hanging', params={'counts_file': str(counts)})
        deadline = time.monotonic() + 60.0
        while 'ready' not in node.log_tail() and time.monotonic() < deadline:
            assert node.returncode is None, node.log_tail()
            time.sleep(0.05)
        start = time.monotonic()
        stopped_by = node.stop()
        took_s = time.monotonic() - start
    log = node.log_path.read_text()
    assert stopped_by == 'SIGINT', log
    assert node_support.TEARDOWN_LIMIT_S <= took_s < processes.STOP_TIMEOUT_S, took_s
    assert node.returncode == 1
    assert 'Timeout' in log and 'in destroy_node' in log, log
    assert '"node": "hanging_teardown"' in counts.read_text()
