"""Run one benchmark by name: ``python -m sim_bench.benchmarks NAME [ARGS]``."""

import importlib
import sys

from sim_bench.benchmarks import available


def main(argv: list[str]) -> int:
    names = available()
    if not argv or argv[0] not in names:
        listing = "\n".join(f"  {name:12s} {doc}" for name, doc in sorted(names.items()))
        print(f"usage: python -m sim_bench.benchmarks NAME [ARGS]\nbenchmarks:\n{listing}", file=sys.stderr)
        return 2
    return int(importlib.import_module(f"sim_bench.benchmarks.{argv[0]}").main(argv[1:]) or 0)


sys.exit(main(sys.argv[1:]))
