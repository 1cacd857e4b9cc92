"""Per-subscriber loss accounting (summary.json ``topics`` and ``lost``) on made-up counts."""
from __future__ import annotations

from ivhm_common import bus
from ivhm_cli.results import traffic


def node_counts(n: int) -> dict[str, dict | None]:
    """Counts of a flight of n samples in which every node got everything."""
    published = {t.name: n for t in bus.BUS_TOPICS}
    counts = {'ascent_sim': {'published': published, 'received': {}}}
    for node in ('propulsion_hm', 'gnc_hm', 'gimbal_hm', 'central_ivhm', 'ascent_prognosis'):
        counts[node] = {
            'published': {t: n for t, producer in bus.PRODUCERS.items() if producer == node},
            'received': {t: n for t, consumers in bus.CONSUMERS.items() if node in consumers}}
    return counts


def recorder_counts(n: int) -> dict:
    return {t.name: {'received': n, 'recorded': n} for t in bus.ALL_TOPICS}


def test_a_complete_flight_loses_nothing():
    topics = traffic.topic_counts(node_counts(100), recorder_counts(100), 'ascent_sim')
    assert traffic.lost(topics) == 0
    assert topics[bus.GIMBAL_SERVO.name] == {
        'published': 100, 'received': {'gnc_hm': 100, 'gimbal_hm': 100}, 'recorded': 100,
        'foreign': {'recorder': 0}}
    assert topics[bus.DIAGNOSTICS.name] == {'recorded': 100, 'foreign': {'recorder': 0}}


def test_samples_of_another_run_are_named_per_node_and_not_lost():
    counts = node_counts(100)
    counts['gnc_hm']['foreign'] = {bus.VEHICLE_STATE.name: 40, bus.GIMBAL_SERVO.name: 40}
    counts['propulsion_hm']['foreign'] = {bus.VEHICLE_STATE.name: 40}
    recorded = recorder_counts(100)
    recorded[bus.VEHICLE_STATE.name]['foreign'] = 40
    topics = traffic.topic_counts(counts, recorded, 'ascent_sim')
    assert topics[bus.VEHICLE_STATE.name]['foreign'] == {
        'gnc_hm': 40, 'propulsion_hm': 40, 'recorder': 40}
    assert topics[bus.GIMBAL_SERVO.name]['foreign'] == {'gnc_hm': 40, 'recorder': 0}
    assert traffic.lost(topics) == 0 and traffic.drained(topics)


def test_losses_add_up_over_subscribers_and_the_recorder():
    counts = node_counts(100)
    counts['gnc_hm']['received'][bus.VEHICLE_STATE.name] = 97      # 3 lost at the GN&C node
    counts['central_ivhm']['received'][bus.GIMBAL_RESIDUAL.name] = 99  # 1 lost at central
    recorded = recorder_counts(100)
    recorded[bus.VEHICLE_STATE.name]['recorded'] = 95              # 5 lost at the recorder
    topics = traffic.topic_counts(counts, recorded, 'ascent_sim')
    assert traffic.lost(topics) == 3 + 1 + 5


def test_a_node_without_counts_is_named_not_guessed():
    counts = node_counts(100)
    counts['gimbal_hm'] = None   # SIGKILLed: it wrote nothing
    topics = traffic.topic_counts(counts, recorder_counts(100), 'ascent_sim')
    assert topics[bus.GIMBAL_SERVO.name]['received']['gimbal_hm'] is None
    assert topics[bus.GIMBAL_RESIDUAL.name]['published'] is None
    assert traffic.lost(topics) == 0
    assert traffic.unaccounted(counts) == ['gimbal_hm']


def test_a_replay_counts_the_bus_from_its_player():
    counts = node_counts(100)
    counts['replay'] = counts.pop('ascent_sim')
    topics = traffic.topic_counts(counts, recorder_counts(100), 'replay')
    assert topics[bus.VEHICLE_STATE.name]['published'] == 100
    assert traffic.lost(topics) == 0


def test_drained_only_when_every_subscriber_and_the_recorder_caught_up():
    counts, recorded = node_counts(100), recorder_counts(100)
    assert traffic.drained(traffic.topic_counts(counts, recorded, 'ascent_sim'))
    counts['central_ivhm']['received'][bus.GNC_SIGNATURE.name] = 99
    assert not traffic.drained(traffic.topic_counts(counts, recorded, 'ascent_sim'))
    counts['central_ivhm']['received'][bus.GNC_SIGNATURE.name] = 100
    recorded[bus.FAULT_SIGMA.name]['recorded'] = 99
    assert not traffic.drained(traffic.topic_counts(counts, recorded, 'ascent_sim'))
    assert not traffic.drained(traffic.topic_counts(counts, None, 'ascent_sim'))


def test_the_loss_warning_states_the_summarys_figure_and_where():
    counts = node_counts(100)
    counts['gnc_hm']['received'][bus.VEHICLE_STATE.name] = 97
    recorded = recorder_counts(100)
    recorded[bus.GIMBAL_SERVO.name]['recorded'] = 98
    topics = traffic.topic_counts(counts, recorded, 'ascent_sim')
    assert traffic.lost(topics) == 5
    assert traffic.loss_line(topics) == (
        f'5 samples lost: {bus.VEHICLE_STATE.name} -> gnc_hm 3, '
        f'{bus.GIMBAL_SERVO.name} -> recorder 2')
    assert traffic.loss_line(traffic.topic_counts(node_counts(100), recorder_counts(100),
                                                  'ascent_sim')) is None
