#!/usr/bin/env python3
"""The package graph of the workspace, read from the imports of the source: prints which
package imports which (with line counts) and draws docs/figures/packages.png for
docs/architecture.md. Run by ``make docs``."""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from ivhm_common import monitors  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / 'ros_ws' / 'src'
#: Where each package is drawn (x, y): the nodes in the middle row, the flight on the left,
#: its recording on the right, the diagnosis between; what they share in the bottom row,
#: with the prognosis (mission management) beside the vehicle model it flies; above them
#: the command line and the offline pipeline it flies the nodes' cores with.
_MIDDLE = ('ascent_sim', *dict.fromkeys(m.package for m in monitors.SHIPPED), 'central_ivhm',
           'ivhm_bag')
PLACES = {**{name: (1.15 * (k - (len(_MIDDLE) - 1) / 2), 0.0) for k, name in enumerate(_MIDDLE)},
          'ascent_model': (-1.0, -1.6), 'ivhm_common': (1.0, -1.6),
          'ascent_prognosis': (-2.6, -1.6),
          'ivhm_cli': (0.6, 2.3), 'ivhm_offline': (-1.2, 1.3)}


PACKAGES = tuple(sorted(p.parent.name for p in SRC.glob('*/setup.py')))


def imported_modules(package: str) -> set[str]:
    """The modules (dotted names) the modules of a workspace package import."""
    used = set()
    for path in (SRC / package / package).rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                used |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                used.add(node.module)
                used |= {f'{node.module}.{a.name}' for a in node.names}
    return used


def imported_top_levels(package: str) -> set[str]:
    """The top-level modules the modules of a workspace package import."""
    return {name.split('.')[0] for name in imported_modules(package)}


def package_graph() -> dict[str, set[str]]:
    """Workspace package -> the workspace packages its modules import."""
    return {p: imported_top_levels(p) & set(PACKAGES) - {p} for p in PACKAGES}


def lines_of(package: str) -> int:
    return sum(len(p.read_text().splitlines()) for p in (SRC / package / package).rglob('*.py'))


def draw(graph: dict[str, set[str]], path: Path) -> None:
    where = PLACES
    figure, axes = plt.subplots(figsize=(10, 6))
    for package, used in graph.items():
        for target in used:
            (x0, y0), (x1, y1) = where[package], where[target]
            axes.annotate('', xy=(x1, y1 + 0.12), xytext=(x0, y0 - 0.12),
                          arrowprops=dict(arrowstyle='->', color='0.45', lw=1.0,
                                          connectionstyle='arc3,rad=0.08'))
    for package, (x, y) in where.items():
        axes.text(x, y, f'{package}\n{lines_of(package)} lines', ha='center', va='center',
                  fontsize=9, bbox=dict(boxstyle='round', fc='#e8f0fb', ec='#3465a4'))
    axes.set_xlim(-3.5, 3.5)
    axes.set_ylim(-2.0, 2.6)
    axes.axis('off')
    axes.set_title('Workspace packages: an arrow is an import (read from the source)')
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)


def main() -> int:
    graph = package_graph()
    missing = set(graph) - set(PLACES)
    if missing:
        print(f'packages not placed in PLACES: {sorted(missing)}', file=sys.stderr)
        return 1
    for package in sorted(graph):
        print(f'{package:14} {lines_of(package):5} lines  imports {", ".join(sorted(graph[package])) or "-"}')
    draw(graph, ROOT / 'docs' / 'figures' / 'packages.png')
    print('docs/figures/packages.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
