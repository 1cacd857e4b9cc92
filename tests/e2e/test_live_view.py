"""``run --live PORT``: a headless Foxglove WebSocket client (the ``websockets`` package,
subprotocol ``foxglove.sdk.v1``) that joins mid-flight decodes every estimate update of
the flight, the bands and the alert changes, and bus samples; the layout shipped for
Foxglove is the one the live module builds."""
from __future__ import annotations

import json
import socket
import struct

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from helpers import ROOT, WAIT_LIMIT_S, CliProcess, wait_for_stdout
from ivhm_bag import live
from ivhm_common import bus
from ivhm_cli.results.html_report import alert_changes

#: An estimate update of 35 s or later on the progress lines (the progress may skip some).
MID_FLIGHT = r'estimate t=(3[5-9]|[4-9][0-9])\.'
FLIGHT_S = 60
RATE = 6
SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 0x01
WANTED = (bus.FAULT_ESTIMATE.name, live.FAULT_BAND_TOPIC, live.ALERT_TOPIC,
          bus.VEHICLE_STATE.name)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]



def watch(port: int) -> dict[str, list[tuple[int, bytes]]]:
    """Subscribe to WANTED as soon as they are advertised; (log time, payload) per topic
    until the server goes away at the end of the flight."""
    received: dict[str, list[tuple[int, bytes]]] = {topic: [] for topic in WANTED}
    by_subscription: dict[int, str] = {}
    with connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL],
                 max_size=None, open_timeout=WAIT_LIMIT_S) as client:
        assert client.subprotocol == SUBPROTOCOL
        try:
            while True:
                frame = client.recv(timeout=4 * WAIT_LIMIT_S)
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message['op'] == 'advertise':
                        subscriptions = [
                            {'id': len(by_subscription) + k, 'channelId': c['id']}
                            for k, c in enumerate(
                                c for c in message['channels'] if c['topic'] in WANTED)]
                        for s, c in zip(subscriptions, (c for c in message['channels']
                                                         if c['topic'] in WANTED)):
                            by_subscription[s['id']] = c['topic']
                        client.send(json.dumps({'op': 'subscribe',
                                                'subscriptions': subscriptions}))
                elif frame[0] == MESSAGE_DATA:
                    subscription, log_time = struct.unpack_from('<IQ', frame, 1)
                    received[by_subscription[subscription]].append((log_time, frame[13:]))
        except ConnectionClosed:
            pass
    return received


@pytest.fixture(scope='module')
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp('live')
    port = free_port()
    cli = CliProcess('run', '--duration', str(FLIGHT_S), '--rate', str(RATE),
                     '--live', str(port), '--out', str(out))
    wait_for_stdout(cli, MID_FLIGHT)   # mid-flight: the client joins late
    received = watch(port)
    done = cli.wait()
    assert done.returncode == 0, done.stderr
    assert f'live view on ws://127.0.0.1:{port}' in done.stdout
    return json.loads((out / 'summary.json').read_text()), received


def test_late_client_decodes_every_estimate_update(flight):
    summary, received = flight
    estimates = [json.loads(payload) for _, payload in received[bus.FAULT_ESTIMATE.name]]
    # The filling window's alarm at 5.0 s, then the scheduled updates.
    assert [u['kind'] for u in summary['updates']] == ['alarm'] + ['scheduled'] * (
        (FLIGHT_S - 25) // 10 + 1)
    assert [e['t'] for e in estimates] == [u['t'] for u in summary['updates']]
    assert [{f: e[f] for f in bus.FAULTS} for e in estimates] == [
        u['estimate'] for u in summary['updates']]
    assert [t for t, _ in received[bus.FAULT_ESTIMATE.name]] == [
        round(u['t'] * 1e9) for u in summary['updates']]


def test_bands_are_estimate_plus_minus_sigma(flight):
    summary, received = flight
    bands = [json.loads(payload) for _, payload in received[live.FAULT_BAND_TOPIC]]
    assert len(bands) == len(summary['updates'])
    for band, update in zip(bands, summary['updates']):
        for fault in bus.FAULTS:
            estimate, sigma = update['estimate'][fault], update['sigma'][fault]
            assert band[fault]['estimate'] == estimate and band[fault]['sigma'] == sigma
            assert band[fault]['lower'] == estimate - sigma
            assert band[fault]['upper'] == estimate + sigma


def test_alert_changes_are_log_messages(flight):
    summary, received = flight
    changes = alert_changes(summary['updates'])
    assert changes, 'the paper scenario raises alerts'
    assert [t for t, _ in received[live.ALERT_TOPIC]] == [round(t * 1e9) for t, *_ in changes]
    for (_, payload), (t, fault, _, level) in zip(received[live.ALERT_TOPIC], changes):
        assert fault.encode() in payload and level.encode() in payload   # protobuf strings


def test_bus_samples_come_as_named_channels(flight):
    summary, received = flight
    states = [json.loads(payload) for _, payload in received[bus.VEHICLE_STATE.name]]
    assert states, 'no /vehicle/state frames'
    assert all(set(s) == {'t', *bus.STATE_CHANNELS} for s in states)
    stamps = [s['t'] for s in states]
    assert stamps == sorted(stamps) and stamps[-1] <= summary['duration_s']
    assert summary['lost'] == 0


def test_shipped_layout_is_the_live_modules():
    shipped = json.loads((ROOT / 'foxglove' / 'ivhm_live_layout.json').read_text())
    assert shipped == json.loads(live.layout().to_json())
    text = json.dumps(shipped)
    for fault in bus.FAULTS:
        assert f'{live.FAULT_BAND_TOPIC}.{fault}.estimate' in text
    assert live.ALERT_TOPIC in text
