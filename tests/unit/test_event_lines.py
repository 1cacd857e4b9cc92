"""The console's lines of a run's events (summary.event_lines): deaths, restarts and
STALE spells of the central node's inputs."""
from __future__ import annotations

from ivhm_cli.results.summary import event_lines


def test_deaths_restarts_and_stale_spells_each_get_a_line():
    events = [
        {'event': 'died', 'node': 'gnc_hm', 'exit_status': -9, 'wall_s': 14.2, 'received': {}},
        {'event': 'restarted', 'node': 'gnc_hm', 'wall_s': 14.3},
        {'event': 'input stale', 'topic': '/gnc/residual', 't': 28.6, 'last_stamp': 28.0},
        {'event': 'input stale', 'topic': '/gimbal/residual', 't': 50.0, 'last_stamp': None},
        {'event': 'input resumed', 'topic': '/gnc/residual', 't': 43.1, 'last_stamp': 43.1},
    ]
    assert event_lines(events) == [
        'event: gnc_hm died (exit status -9) at 14.2 s wall time',
        'event: gnc_hm restarted at 14.3 s wall time',
        'event: input /gnc/residual STALE from t = 28.0 s to 43.1 s',
        'event: input /gimbal/residual STALE from t = 50.0 s to the end',
    ]
    assert event_lines([]) == []
