"""First use: every numba kernel compiled from an empty cache, in one process against ``compile_all``'s workers.

Each run starts a fresh interpreter with its own empty ``NUMBA_CACHE_DIR``: the baseline
compiles the jobs of ``sim_bench.kernels.STAGES`` one after the other in that process
(as a first campaign or test session did), the other runs ``compile_all`` with two
workers. Prints each run's wall and CPU time [s] and each job's, and the critical path
of the two-worker run (per stage its slowest job's CPU time): what the wall clock shows
on two otherwise idle cores. Then the time a fresh process takes to load every kernel
from the filled cache.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

_RUN = "import json; from sim_bench.kernels import compile_all; print(json.dumps(compile_all({workers})))"
_LOAD = "from sim_bench.kernels import STAGES; [job() for stage in STAGES for job in stage]"


def _run(code: str, cache: str) -> tuple[float, float, str]:
    """Wall and CPU time [s] (with every process it started) of ``python -c code`` over ``cache``, and its output."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    with tempfile.TemporaryFile("w+") as out:
        start = time.perf_counter()
        process = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=out)
        _, status, usage = os.wait4(process.pid, 0)
        wall = time.perf_counter() - start
        process.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        text = out.read()
    if process.returncode != 0:
        raise RuntimeError(f"{code!r} failed with exit {process.returncode}")
    return wall, usage.ru_utime + usage.ru_stime, text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks kernels", description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    from sim_bench.kernels import STAGES

    results = {}
    for label, workers in (("one process", 1), ("compile_all, 2 workers", 2)):
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
            wall, cpu, text = _run(_RUN.format(workers=workers), cache)
            jobs = json.loads(text.strip().splitlines()[-1])
            load_wall, load_cpu, _ = _run(_LOAD, cache)
        results[label] = (wall, cpu, jobs)
        print(f"{label:24s} {wall:6.1f} s wall, {cpu:6.1f} s CPU; " +
              ", ".join(f"{name} {job_cpu:.1f} s" for name, (_, job_cpu) in jobs.items()))
        print(f"{'':24s} then loading every kernel from the cache: {load_wall:.2f} s wall, {load_cpu:.2f} s CPU")
    base_wall, base_cpu, _ = results["one process"]
    wall, cpu, jobs = results["compile_all, 2 workers"]
    critical = sum(max(jobs[job.__name__][1] for job in stage) for stage in STAGES)
    print(f"two workers: {wall / base_wall:.2f} x the baseline's wall clock, {cpu / base_cpu:.2f} x its CPU time; "
          f"critical path {critical:.1f} s CPU ({critical / base_cpu:.2f} x the baseline's CPU time, goal < 30 s)")
    return 0
