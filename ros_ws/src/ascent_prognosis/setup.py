import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))   # ros_ws/src/package_setup.py
from package_setup import setup_package  # noqa: E402

setup_package(__file__, console_scripts=('prognosis_node=ascent_prognosis.prognosis_node:main',))
