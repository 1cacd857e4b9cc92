import runpy
from pathlib import Path

setup_package = runpy.run_path(str(Path(__file__).resolve().parent.parent / 'package_setup.py'))[
    'setup_package']

setup_package(__file__, console_scripts=('central_node=central_ivhm.central_node:main',))
