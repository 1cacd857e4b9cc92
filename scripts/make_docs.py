#!/usr/bin/env python3
"""Regenerate the figures of README.md and docs/ (``make docs``): fly the default scenario
and its noisy twin through the distributed nodes (in runs/docs/) and copy their reports
into docs/figures, so that no figure in the docs shows a flight the code no longer flies.
Then the figure scripts of the docs pages (``scripts/docs_*.py``) run, each writing its own
figures."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ROOT / 'docs' / 'figures'
#: (scenario, suffix of its figures in docs/figures)
FLIGHTS = (('paper', ''), ('paper_noisy', '_noisy'), ('thrust_loss_noisy', '_thrust_loss'))


def main() -> int:
    FIGURES.mkdir(parents=True, exist_ok=True)
    # From the repository root, so that figure titles show the bag's path relative to it.
    for scenario, suffix in FLIGHTS:
        run = ROOT / 'runs' / 'docs' / scenario
        subprocess.run([sys.executable, str(ROOT / 'scripts' / 'ivhm.py'), 'run', '--scenario',
                        str(ROOT / 'scenarios' / f'{scenario}.yaml'), '--out', str(run)],
                       check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
        for png in sorted((run / 'figures').glob('*.png')):
            target = FIGURES / f'{png.stem}{suffix}.png'
            shutil.copy2(png, target)
            print(target.relative_to(ROOT))
    for script in sorted((ROOT / 'scripts').glob('docs_*.py')):
        print(f'{script.name}:', flush=True)
        subprocess.run([sys.executable, str(script)], check=True, cwd=ROOT)
    return 0


if __name__ == '__main__':
    sys.exit(main())
