"""The setup() of every ament_python package of the workspace, from its package.xml: name,
version, description, maintainer and license are read there (one source, so the two never
disagree), its subpackages and data files (anything in the module folder that is not
Python, subfolders too) ship with it, and each package's setup.py adds only its console
scripts. Each setup.py loads this file by its path (runpy), not from an import path."""
from __future__ import annotations

import os
from pathlib import Path
from xml.etree import ElementTree

from setuptools import find_packages, setup


def setup_package(setup_file: str, console_scripts: tuple[str, ...] = ()) -> None:
    root = Path(setup_file).resolve().parent
    manifest = ElementTree.parse(root / 'package.xml').getroot()
    name = manifest.findtext('name')
    maintainer = manifest.find('maintainer')
    module = root / name
    # Subfolders too, through links (the command line's scenarios/ is the repository's).
    data = sorted(str(Path(folder, file).relative_to(module))
                  for folder, _, files in os.walk(module, followlinks=True)
                  if '__pycache__' not in Path(folder).parts
                  for file in files if not file.endswith(('.py', '.pyc')))
    setup(
        name=name,
        version=manifest.findtext('version'),
        description=manifest.findtext('description'),
        maintainer=maintainer.text,
        maintainer_email=maintainer.get('email'),
        license=manifest.findtext('license'),
        packages=[name, *(f'{name}.{sub}' for sub in find_packages(module))],
        package_data={name: data},
        data_files=[('share/ament_index/resource_index/packages', [f'resource/{name}']),
                    (f'share/{name}', ['package.xml'])],
        install_requires=['setuptools'],
        zip_safe=False,
        entry_points={'console_scripts': list(console_scripts)},
    )
