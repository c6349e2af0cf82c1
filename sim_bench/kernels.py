"""Every numba kernel the rig runs, compiled into numba's on-disk cache ahead of use, in parallel.

numba compiles a kernel on its first call, tens of seconds for the model's from a cold
cache, and keeps it on disk (``cache=True``); a later process loads it in a fraction of a
second. :func:`compile_all` fills the cache in worker processes, one job per core, in two
stages: first the event-driven period kernel (through :func:`sim_bench.model.simulate`)
beside the twin world's integrator and the linear algebra, then, each loading those from
the cache, the steady-state kernels beside the window and period-map kernels. The calling process
compiles nothing and stays free meanwhile (a server answers, instruments connect); it
loads the kernels afterwards (:func:`sim_bench.model.warm_up`).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

_PERIOD = 0.03
_DUTY = 0.8
_FORCE = 6.8e-3
_TIME_CONSTANT = 1e-3


def _excitations():
    from sim_bench.params import Excitation

    return (Excitation(period=_PERIOD, duty=_DUTY, force=_FORCE),
            Excitation(period=_PERIOD, duty=_DUTY, force=_FORCE, time_constant=_TIME_CONSTANT))


def period_kernel() -> None:
    """The period kernel and the sampling of its segments (simulations with and without a sample rate)."""
    from sim_bench.model import simulate
    from sim_bench.params import ModelParams

    excitation = _excitations()[0]
    simulate(ModelParams(), excitation, 2 * _PERIOD, sample_rate=1e3)
    simulate(ModelParams(), excitation, 2 * _PERIOD)


def world_kernel() -> None:
    """The twin world's integrator."""
    from sim_bench.coil import CoilDrive
    from sim_bench.world import SquareWaveDrive, World, WorldConfig

    World(WorldConfig(), CoilDrive(), SquareWaveDrive(_PERIOD, _DUTY, 3.0), 0.0).warm_up()


def linear_algebra_kernels() -> None:
    """The determinant, solve and eigenvalues behind the steady state's Newton steps and stability."""
    import numpy as np

    from sim_bench.model import lapack
    from sim_bench.model.stroboscopic import _spectral_radius

    a = np.eye(3)
    lapack.det(a)
    lapack.solve(a, np.zeros(3))
    _spectral_radius(a)


def steady_kernels() -> None:
    """The stroboscopic map, its Newton acceleration and the orbit measures."""
    from sim_bench.model import steady_state
    from sim_bench.params import ModelParams

    steady_state(ModelParams(), _excitations()[0], max_periods=2)


def window_and_map_kernels() -> None:
    """The trial window's displacements and the n-period map with and without sensitivities."""
    import numpy as np

    from sim_bench.continuation.shooting import ShootingMap
    from sim_bench.model import period_map
    from sim_bench.model.window import window_velocity
    from sim_bench.params import ModelParams

    params = ModelParams()
    window_velocity(params, _excitations()[1], (_PERIOD, 2 * _PERIOD))
    z = np.array([0.0, 0.0, 0.0])
    period_map(params, _excitations()[0], z)
    ShootingMap(params).evaluate(z, np.array([_PERIOD, _DUTY, _FORCE]))


def _kernels_of(job) -> tuple:
    """The cached dispatchers ``job`` compiles (to tell whether numba's cache holds them already)."""
    from sim_bench import world
    from sim_bench.continuation import variational
    from sim_bench.model import lapack, stepper, stroboscopic, window
    from sim_bench.model.simulate import sample_segments

    return {
        "period_kernel": (stepper.advance_period, sample_segments),
        "world_kernel": (world._integrate,),
        "linear_algebra_kernels": (lapack.det, lapack.solve, lapack.eigvals, stroboscopic._spectral_radius),
        "steady_kernels": (stroboscopic.find_orbit,),
        "window_and_map_kernels": (window._positions, stroboscopic.run_periods, variational.run_map),
    }[job.__name__]


def cached(job) -> bool:
    """Whether numba's cache holds every kernel ``job`` compiles, compiled from their
    current source (a cache from another CPU would still be compiled again at first use)."""
    try:
        return all(kernel._cache._cache_file._load_index() for kernel in _kernels_of(job))
    except (AttributeError, OSError):
        return False


def loaded() -> bool:
    """Whether this process has the model's kernels loaded (compiled or read from the cache)."""
    from sim_bench.model import stepper, stroboscopic, window
    from sim_bench.model.simulate import sample_segments

    return all(kernel.signatures for kernel in (stroboscopic.find_orbit, stepper.advance_period, sample_segments,
                                                 window._positions))


STAGES = ((period_kernel, world_kernel, linear_algebra_kernels), (steady_kernels, window_and_map_kernels))
"""Jobs in order of need: each stage's jobs run side by side, the next stage loads what they cached."""


class CompileError(RuntimeError):
    """A compile job failed; the message ends with what its process printed."""


def compile_all(workers: int | None = None) -> dict[str, tuple[float, float]]:
    """Fill numba's cache with every kernel of :data:`STAGES`, each job in a fresh
    ``python -m sim_bench.kernels JOB`` process, up to ``workers`` at a time (default: one
    per core, at most two); a job whose kernels are all cached already is left out. With
    one worker the jobs run one after the other in this process (cached kernels are only
    loaded). Returns the wall and CPU time [s] of each job run."""
    workers = workers or min(2, os.cpu_count() or 1)
    times: dict[str, tuple[float, float]] = {}
    for stage in STAGES:
        if workers <= 1:
            for job in stage:
                wall, cpu = time.perf_counter(), time.process_time()
                job()
                times[job.__name__] = (time.perf_counter() - wall, time.process_time() - cpu)
            continue
        _run_stage(stage, workers, times)
    return times


def _run_stage(stage, workers: int, times: dict[str, tuple[float, float]]) -> None:
    """The jobs of one stage that the cache lacks, in worker processes, a new one started
    as soon as one ends."""
    pending, running, failures = [job for job in stage if not cached(job)], [], []
    while pending or running:
        while pending and len(running) < workers:
            job = pending.pop(0)
            err = tempfile.TemporaryFile("w+")
            process = subprocess.Popen([sys.executable, "-m", "sim_bench.kernels", job.__name__], stdout=subprocess.DEVNULL,
                                       stderr=err)
            running.append((job, time.perf_counter(), err, process))
        for entry in list(running):
            job, started, err, process = entry
            pid, status, usage = os.wait4(process.pid, os.WNOHANG)
            if pid == 0:
                continue
            running.remove(entry)
            process.returncode = os.waitstatus_to_exitcode(status)
            times[job.__name__] = (time.perf_counter() - started, usage.ru_utime + usage.ru_stime)
            with err:
                if process.returncode != 0:
                    err.seek(0)
                    failures.append(f"{job.__name__} (exit {process.returncode}): {err.read().strip()[-2000:]}")
        time.sleep(0.02)
    if failures:
        raise CompileError("compiling failed: " + "; ".join(failures))


def main(argv: list[str]) -> int:
    """``python -m sim_bench.kernels [JOB ...]``: run the named jobs here, or :func:`compile_all`."""
    jobs = {job.__name__: job for stage in STAGES for job in stage}
    unknown = [name for name in argv if name not in jobs]
    if unknown:
        print(f"unknown job(s) {', '.join(unknown)}; jobs: {', '.join(jobs)}", file=sys.stderr)
        return 2
    for name in argv:
        jobs[name]()
    if not argv:
        compile_all()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
