"""Scenario files (README, "Scenario files"): validation errors name the field in one
line; the shipped scenarios carry the contract's values."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helpers import SCENARIOS
from ascent_sim.scenario import FaultProfile, ScenarioError, load_scenario
from ivhm_common.bus import FAULTS


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / 'scenario.yaml'
    path.write_text(text)
    return path


BAD = {
    'malformed YAML': ('name: paper\nfaults: {thrust_loss: 1.0\n', ['malformed YAML', 'line']),
    'malformed YAML (tab indent)': ('faults:\n\tthrust_loss: 1.0\n', ['malformed YAML']),
    'unknown fault': ('faults:\n  thrust_los: 1.0\n', ['faults', 'thrust_los']),
    'non-numeric value': ('faults:\n  drag_increase: lots\n', ['faults.drag_increase', 'number']),
    'boolean value': ('faults:\n  drag_increase: true\n', ['faults.drag_increase']),
    'non-numeric onset': ('faults:\n  drag_increase: {value: 3.0, onset: soon}\n',
                          ['faults.drag_increase.onset']),
    'negative value': ('faults:\n  thrust_loss: -1.0\n', ['faults.thrust_loss', '-1']),
    'negative ramp': ('faults:\n  gimbal_sluggishness: {value: 25.0, ramp: -5.0}\n',
                      ['faults.gimbal_sluggishness.ramp']),
    'infinite value': ('faults:\n  thrust_loss: .inf\n', ['faults.thrust_loss']),
    'missing value': ('faults:\n  thrust_loss: {onset: 10.0}\n', ['faults.thrust_loss.value']),
    'unknown profile key': ('faults:\n  thrust_loss: {value: 1.0, start: 10.0}\n',
                            ['faults.thrust_loss', 'start']),
    'onset beyond duration': ('duration: 100.0\nfaults:\n  gimbal_sluggishness: {value: 25.0, onset: 150.0}\n',
                              ['faults.gimbal_sluggishness.onset', 'duration']),
    'thrust loss over 100 %': ('faults:\n  thrust_loss: 150.0\n',
                               ['faults.thrust_loss', '<= 100', '150']),
    'sluggishness past zero servo bandwidth': (
        'faults:\n  gimbal_sluggishness: {value: 300.0, onset: 10.0}\n',
        ['faults.gimbal_sluggishness', '300']),
    'noise without a seed': ('noise: {}\n', ['noise.seed', 'missing']),
    'noise scale without a seed': ('noise: {scale: 2.0}\n', ['noise.seed', 'missing']),
    'unknown top-level key': ('name: x\ndurration: 370.0\n', ['durration']),
    'non-numeric duration': ('duration: long\n', ['duration']),
    'zero duration': ('duration: 0\n', ['duration']),
    'negative noise seed': ('noise: {seed: -1}\n', ['noise.seed']),
    'fractional noise seed': ('noise: {seed: 1.5}\n', ['noise.seed']),
    'text noise seed': ('noise: {seed: abc}\n', ['noise.seed']),
    'boolean noise seed': ('noise: {seed: true}\n', ['noise.seed']),
    'unknown noise key': ('noise: {seed: 1, sigma: 2}\n', ['noise', 'sigma']),
    'unknown noise grade': ('noise: {seed: 1, grade: consumer}\n',
                            ['noise.grade', 'navigation', 'tactical', 'consumer']),
    'noise grade not text': ('noise: {seed: 1, grade: [1]}\n', ['noise.grade']),
    'negative noise scale': ('noise: {seed: 1, scale: -1}\n', ['noise.scale']),
    'faults not a mapping': ('faults: [thrust_loss]\n', ['faults']),
    'document not a mapping': ('- paper\n', ['mapping']),
    'name not text': ('name: [1, 2]\n', ['name']),
}


@pytest.mark.parametrize('text, needles', BAD.values(), ids=BAD.keys())
def test_bad_scenario_raises_one_line_error_naming_the_field(tmp_path, text, needles):
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert '\n' not in message and message.strip() == message and message
    assert str(path) in message
    for needle in needles:
        assert needle in message, f'{needle!r} not in {message!r}'


@pytest.mark.parametrize('name, why', [('absent.yaml', 'No such file or directory'),
                                       ('.', 'Is a directory')])
def test_unreadable_file_is_a_scenario_error_naming_it(tmp_path, name, why):
    path = tmp_path / name
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value) == f'{path}: cannot read scenario file ({why})'


def test_valid_profiles_and_noise_load(tmp_path):
    scenario = load_scenario(write(tmp_path, (
        'name: mine\nduration: 160.0\n'
        'faults:\n  drag_increase: {value: 3.0, onset: 60.0}\n'
        '  gimbal_sluggishness: {value: 25.0, onset: 40.0, ramp: 20.0}\n'
        'noise: {seed: 7, scale: 2.0}\n')))
    assert scenario.name == 'mine' and scenario.duration_s == 160.0
    assert scenario.faults['drag_increase'] == FaultProfile(3.0, 60.0, 0.0)
    assert scenario.faults['gimbal_sluggishness'] == FaultProfile(25.0, 40.0, 20.0)
    assert scenario.noise_seed == 7 and scenario.noise_scale == 2.0
    assert scenario.noise_grade == 'navigation'     # the old {seed, scale}: navigation grade
    tactical = load_scenario(write(tmp_path, 'noise: {seed: 3, grade: tactical, scale: 0.5}\n'))
    assert (tactical.noise_seed, tactical.noise_grade, tactical.noise_scale) == (3, 'tactical', 0.5)
    np.testing.assert_array_equal(scenario.fault_vector(50.0), [0.0, 0.0, 12.5, 0.0])


def test_shipped_paper_scenario():
    scenario = load_scenario(SCENARIOS / 'paper.yaml')
    assert scenario.name == 'paper'
    assert FAULTS == ('thrust_loss', 'drag_increase', 'gimbal_sluggishness', 'pitch_sensor_gain')
    expected = {'thrust_loss': 1.0, 'drag_increase': 4.0, 'gimbal_sluggishness': 25.0,
                'pitch_sensor_gain': 0.5}
    assert set(scenario.faults) == set(expected)
    for name, value in expected.items():
        assert scenario.faults[name] == FaultProfile(value, 0.0, 0.0)     # constant from lift-off
    for t in (0.0, 0.1, 153.54, 370.0):
        np.testing.assert_array_equal(scenario.fault_vector(t), [1.0, 4.0, 25.0, 0.5])
    assert scenario.noise_seed is None                                      # noise-free


def test_shipped_nominal_scenario():
    scenario = load_scenario(SCENARIOS / 'nominal.yaml')
    assert scenario.name == 'nominal'
    assert scenario.faults == {}
    np.testing.assert_array_equal(scenario.fault_vector(100.0), np.zeros(4))
    assert scenario.noise_seed is None


@pytest.mark.parametrize('name, noise_free_twin', [('paper_noisy', 'paper'),
                                                   ('nominal_noisy', 'nominal')])
def test_shipped_noisy_scenarios_are_navigation_grade_twins(name, noise_free_twin):
    scenario = load_scenario(SCENARIOS / f'{name}.yaml')
    twin = load_scenario(SCENARIOS / f'{noise_free_twin}.yaml')
    assert scenario.name == name and scenario.faults == twin.faults
    assert (scenario.noise_grade, scenario.noise_scale) == ('navigation', 1.0)
    assert scenario.noise_seed is not None


def test_shipped_step_ramp_scenario_is_the_contract_example():
    scenario = load_scenario(SCENARIOS / 'step_ramp.yaml')
    assert scenario.faults['thrust_loss'] == FaultProfile(1.0)
    assert scenario.faults['drag_increase'] == FaultProfile(3.0, 60.0)
    assert scenario.faults['gimbal_sluggishness'] == FaultProfile(25.0, 40.0, 20.0)
    assert scenario.faults['pitch_sensor_gain'] == FaultProfile(0.5)
    np.testing.assert_array_equal(scenario.fault_vector(59.0), [1.0, 0.0, 23.75, 0.5])
