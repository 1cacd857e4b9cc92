"""The code is found through the installed environment alone: no file of the repository
edits ``sys.path`` or sets PYTHONPATH, and pytest adds only the test helpers' folder."""
from __future__ import annotations

import configparser
import re

import pytest

from helpers import ROOT

#: What puts a folder on the import path: an edit of sys.path, or PYTHONPATH set (shell
#: assignment, environment mapping, setenv).
PATH_EDITS = re.compile(r'sys\.path\s*(\.\s*(insert|append|extend)\b|\+=|\[[^\]]*\]\s*=[^=])'
                        r'|\bPYTHONPATH\s*=|[\'"]PYTHONPATH[\'"]\s*[:\],]')
#: Not the repository's own files: the environment, caches, run outputs.
SKIPPED = {'.git', '.venv', 'runs', '__pycache__', '.pytest_cache'}


def repository_files():
    for path in sorted(ROOT.rglob('*')):
        parts = set(path.relative_to(ROOT).parts)
        if path.is_file() and not parts & SKIPPED and not any(
                p.endswith('.egg-info') for p in parts):
            yield path


def test_the_pattern_finds_each_kind_of_edit():
    # Spelled with placeholders, so that this file holds no edit itself.
    edits = ('{S}.insert(0, "scripts")', '{S}.append(here)', '{S} += [x]', '{S}[:0] = [x]',
             '{V}=scripts dask worker', "env = {{'{V}': 'scripts'}}", 'os.environ["{V}"] = x',
             "monkeypatch.setenv('{V}', x)")
    for line in (e.format(S='sys.path', V='PYTHON' + 'PATH') for e in edits):
        assert PATH_EDITS.search(line), line
    for line in ('print(sys.path)', 'sys.path[0] == here', 'sys.executable'):
        assert not PATH_EDITS.search(line), line


def test_no_file_of_the_repository_edits_the_import_path():
    found = []
    for path in repository_files():
        try:
            text = path.read_text(encoding='utf-8')
        except UnicodeDecodeError:
            continue   # binary: figures, bags
        found += [f'{path.relative_to(ROOT)}:{n}: {line.strip()}'
                  for n, line in enumerate(text.splitlines(), 1) if PATH_EDITS.search(line)]
    assert found == []


def test_pytest_puts_only_the_test_helpers_on_the_path():
    config = configparser.ConfigParser()
    config.read(ROOT / 'pytest.ini')
    assert config['pytest']['pythonpath'].split() == ['tests']


@pytest.mark.parametrize('package', ['ivhm_cli', 'ivhm_offline'])
def test_the_command_line_is_imported_from_its_installed_package(package):
    module = __import__(package)
    assert module.__file__.startswith(str(ROOT / 'ros_ws' / 'src' / package / package))
