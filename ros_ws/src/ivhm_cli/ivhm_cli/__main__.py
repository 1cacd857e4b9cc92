"""``python -m ivhm_cli``: the same as the ``ivhm`` console script."""
import sys

from ivhm_cli.main import main

sys.exit(main())
