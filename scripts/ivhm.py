#!/usr/bin/env python3
"""The ``ivhm`` command line from a checkout: ``.venv/bin/python scripts/ivhm.py COMMAND``
is ``.venv/bin/ivhm COMMAND`` (:mod:`ivhm_cli.main`)."""
import sys

from ivhm_cli.main import main

if __name__ == '__main__':
    sys.exit(main())
