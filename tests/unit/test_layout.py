"""The package graph the architecture promises, read from the imports of the source: the
health monitors carry their own models and read only the bus (no simulator), the vehicle
model and the offline pipeline are ROS-free, and the central node knows no physics."""
from __future__ import annotations

import runpy
import subprocess
import sys
from xml.etree import ElementTree

import pytest

from helpers import ROOT
from ivhm_common import monitors

# The graph docs/architecture.md draws, from the script that draws it (a tool, not a module).
_GRAPH = runpy.run_path(str(ROOT / 'scripts' / 'docs_architecture.py'))
PACKAGES, SRC = _GRAPH['PACKAGES'], _GRAPH['SRC']
imported_modules, imported_top_levels = _GRAPH['imported_modules'], _GRAPH['imported_top_levels']

ROS_MODULES = ('rclpy', 'sensor_msgs', 'diagnostic_msgs', 'rosgraph_msgs', 'builtin_interfaces')
#: The health monitors' packages, from their records.
MONITOR_PACKAGES = sorted({m.package for m in monitors.SHIPPED})


def declared_dependencies(package: str) -> set[str]:
    tree = ElementTree.parse(SRC / package / 'package.xml')
    return {e.text for e in tree.getroot() if e.tag.endswith('depend')}


def test_the_workspace_has_the_design_cards_packages_and_the_shared_ones():
    assert set(PACKAGES) == {'ascent_sim', *MONITOR_PACKAGES, 'central_ivhm', 'ivhm_common',
                             'ascent_model', 'ivhm_bag', 'ascent_prognosis', 'ivhm_offline',
                             'ivhm_cli'}


@pytest.mark.parametrize('package', [*MONITOR_PACKAGES, 'central_ivhm'])
def test_no_health_monitor_imports_the_simulator(package):
    assert 'ascent_sim' not in imported_top_levels(package)


@pytest.mark.parametrize('package', MONITOR_PACKAGES)
def test_a_health_monitor_reads_only_the_vehicle_model_and_the_bus(package):
    # The paper's knowledge partitioning: its own model, nothing of another monitor.
    assert imported_top_levels(package) & set(PACKAGES) - {package} \
        == {'ascent_model', 'ivhm_common'}


@pytest.mark.parametrize('record', monitors.SHIPPED, ids=lambda m: m.name)
def test_a_monitor_record_names_its_package_node_and_offline_core(record):
    # The node and the offline core are modules of the record's own package.
    for module in (record.node, record.offline.split(':')[0]):
        assert module.split('.')[0] == record.package
        assert (SRC / record.package / (module.replace('.', '/') + '.py')).is_file(), module
    assert callable(record.offline_core())


def test_the_central_node_knows_no_physics():
    assert 'ascent_model' not in imported_top_levels('central_ivhm')


def test_the_prognosis_knows_the_vehicle_and_its_guidance_not_the_diagnosis():
    # Mission management flies the vehicle model under the guidance law; the estimates
    # reach it over the bus only, and it does not run the simulator.
    imports = imported_modules('ascent_prognosis')
    top_levels = {name.split('.')[0] for name in imports}
    assert top_levels & set(PACKAGES) - {'ascent_prognosis'} \
        == {'ascent_model', 'ascent_sim', 'ivhm_common'}
    assert {name for name in imports if name.startswith('ascent_sim.')} \
        == {'ascent_sim.flight_control'}


def test_the_vehicle_model_is_ros_free_in_its_imports_and_its_manifest():
    imports = imported_top_levels('ascent_model')
    assert imports & {*ROS_MODULES, *PACKAGES} == set()
    assert declared_dependencies('ascent_model') & {*ROS_MODULES, *PACKAGES} == set()


@pytest.mark.parametrize('package', PACKAGES)
def test_every_imported_workspace_package_is_declared(package):
    used = imported_top_levels(package) & (set(PACKAGES) - {package})
    assert used <= declared_dependencies(package)


def test_the_offline_pipeline_is_ros_free_in_its_imports_and_when_run():
    assert imported_top_levels('ivhm_offline') & set(ROS_MODULES) == set()
    # What it imports of the other packages (their cores) pulls in no ROS module either.
    probe = ('import sys, ivhm_offline.flight, ivhm_offline.calibration, '
             'ivhm_offline.mode_comparison; '
             f'print(sorted(m for m in sys.modules if m.split(".")[0] in {ROS_MODULES!r}))')
    done = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == '[]'


def test_nothing_but_the_command_line_imports_it():
    assert [p for p in PACKAGES if 'ivhm_cli' in imported_top_levels(p)] == ['ivhm_cli']
    assert [p for p in PACKAGES if 'ivhm_offline' in imported_top_levels(p)] \
        == ['ivhm_cli', 'ivhm_offline']
