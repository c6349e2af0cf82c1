"""Benchmarks: ``python -m sim_bench.benchmarks NAME``.

Each benchmark is one module of this package with ``main(argv) -> int`` and a
docstring whose first line describes it; it prints ratios against a baseline
measured in the same run.
"""

from __future__ import annotations

import importlib
import pkgutil


def available() -> dict[str, str]:
    """Benchmark names and their one-line descriptions."""
    found = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        if callable(getattr(module, "main", None)):
            found[info.name] = (module.__doc__ or "").strip().splitlines()[0]
    return found
