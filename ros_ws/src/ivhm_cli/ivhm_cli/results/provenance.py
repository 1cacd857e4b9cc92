"""What a recording says about itself: the MCAP records every bag of ``run`` and ``replay``
carries (scenario as flown, estimator settings, version, command line) and the scenario a
bag flew, found from them or from the summary.json beside it (docs/command_line.md). ROS-free."""
from __future__ import annotations

import json
import shlex
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import yaml

from ascent_sim.scenario import Scenario, ScenarioError, load_scenario, parse_scenario
from central_ivhm.modes import estimator_parameters
from ivhm_bag.bag import Bag
from ivhm_bag.playback import original_summary

SCENARIO_RECORD = 'ivhm.scenario'
ESTIMATOR_RECORD = 'ivhm.estimator'
RUN_RECORD = 'ivhm.run'
SCENARIO_ATTACHMENT = 'scenario.yaml'
YAML_MEDIA_TYPE = 'application/yaml'


def project_version() -> str:
    """The git commit of the checkout this code runs from (``-dirty`` with uncommitted
    changes to tracked files), or 'unknown' outside a git checkout."""
    def git(*args: str) -> str:
        return subprocess.run(['git', '-C', str(Path(__file__).resolve().parent), *args],
                              capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
    try:
        commit = git('rev-parse', 'HEAD')
        dirty = git('status', '--porcelain', '--untracked-files=no')
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return commit + ('-dirty' if dirty else '')


def estimator_settings(options: Mapping[str, object] | None = None) -> dict[str, object]:
    """The estimator settings of a run: every central-node estimator parameter, at its
    default or as ``--estimator`` set it."""
    return {**estimator_parameters(), **(options or {})}


def bag_records(command: str, scenario_name: str, scenario_yaml: str, scenario_source: str,
                estimator: Mapping[str, object], **run_facts: object) -> dict:
    """The recorder's ``metadata_file`` document for one run; ``run_facts`` go to
    ``ivhm.run`` (as JSON where they are not text)."""
    run = {'command': command,
           'command_line': json.dumps([Path(sys.argv[0]).name, *sys.argv[1:]]),
           'version': project_version(),
           'started_utc': datetime.now(timezone.utc).isoformat(timespec='seconds')}
    run.update({k: v if isinstance(v, str) else json.dumps(v) for k, v in run_facts.items()})
    return {
        'metadata': {
            SCENARIO_RECORD: {'name': scenario_name, 'source': scenario_source,
                              'yaml': scenario_yaml},
            ESTIMATOR_RECORD: {k: json.dumps(v) for k, v in estimator.items()},
            RUN_RECORD: run,
        },
        'attachments': [{'name': SCENARIO_ATTACHMENT, 'media_type': YAML_MEDIA_TYPE,
                         'text': scenario_yaml}],
    }


def recorded_scenario(bag: Bag) -> Scenario | None:
    """The scenario a bag says it flew (its ``ivhm.scenario`` record), or None when the
    bag has none or it does not parse."""
    record = bag.metadata.get(SCENARIO_RECORD)
    if not record or 'yaml' not in record:
        return None
    try:
        return parse_scenario(yaml.safe_load(record['yaml']), record.get('source') or 'scenario')
    except (yaml.YAMLError, ScenarioError):
        return None


@dataclass(frozen=True)
class FlownScenario:
    """The scenario a recording flew, and where it was found."""

    scenario: Scenario
    #: The YAML as flown, and the file it was read from ('' where not known).
    yaml: str
    source: str
    #: 'recorded in the bag' or 'summary.json'.
    origin: str


def flown_scenario(bag: Bag, bag_path: Path) -> FlownScenario | None:
    """The scenario the bag at ``bag_path`` flew: its own record (:func:`recorded_scenario`),
    else the ``scenario_file`` of the summary.json beside it if that still loads under the
    name the summary gives; None when neither (``replay`` and ``report``)."""
    scenario = recorded_scenario(bag)
    if scenario is not None:
        record = bag.metadata[SCENARIO_RECORD]
        return FlownScenario(scenario, record['yaml'], record.get('source', ''),
                             'recorded in the bag')
    original = original_summary(Path(bag_path))
    source = original.get('scenario_file')
    if not source:
        return None
    try:
        scenario = load_scenario(source)
    except ScenarioError:
        return None
    if scenario.name != original.get('scenario'):
        return None
    return FlownScenario(scenario, Path(source).read_text(encoding='utf-8'), source,
                         'summary.json')


def command_line(bag: Bag) -> str | None:
    """The command line that recorded a bag, as one shell line, or None."""
    text = bag.metadata.get(RUN_RECORD, {}).get('command_line')
    try:
        return shlex.join(json.loads(text)) if text else None
    except ValueError:
        return None
