"""numba's on-disk cache across modules: :func:`drop_stale_cache` removes a module's cache
index when a module its compiled functions call into is newer, since numba keys the cache
by the module's own source file alone. docs/vehicle_model.md, "Compiled kernels".
"""
from __future__ import annotations

from pathlib import Path
from types import ModuleType


def drop_stale_cache(module_file: str, *dependencies: ModuleType) -> None:
    source = Path(module_file)
    newest = max(Path(d.__file__).stat().st_mtime for d in dependencies)
    for index in (source.parent / '__pycache__').glob(f'{source.stem}.*.nbi'):
        if index.stat().st_mtime < newest:
            index.unlink(missing_ok=True)
