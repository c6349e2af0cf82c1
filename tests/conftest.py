import os
from pathlib import Path
from types import SimpleNamespace

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session", autouse=True)
def _subprocess_pythonpath():
    """Subprocesses started by tests import this checkout, installed or not."""
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = str(REPO_ROOT) + (os.pathsep + old if old else "")
    yield
    if old is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = old


def _compile_kernels() -> None:
    """Compile the model's, the window's and the twin world's numba kernels (from a cold
    cache this takes about a minute; numba caches them on disk)."""
    from rig.ports.prediction import ModelPredictor
    from sim_bench.coil import CoilDrive
    from sim_bench.params import ModelParams
    from sim_bench.world import SquareWaveDrive, World, WorldConfig

    ModelPredictor(ModelParams()).warm_up()
    World(WorldConfig(), CoilDrive(), SquareWaveDrive(0.03, 0.8, 3.0), 0.0).warm_up()


def pytest_sessionstart(session):
    """With ``-n`` workers, fill numba's cache before they start (``sim_bench.kernels.compile_all``,
    two compile processes at a time), so that each loads the kernels rather than compiling
    them at the same time."""
    if getattr(session.config.option, "numprocesses", None) and not hasattr(session.config, "workerinput"):
        from sim_bench.kernels import compile_all

        compile_all()


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels():
    """The kernels compiled (or loaded) once per test process, before any test waits on a timeout."""
    _compile_kernels()


@pytest.fixture
def cli_in_process(monkeypatch, capsys):
    """``capsule-rig ARGS`` run in this process (``rig.cli.main``, what the console script
    calls), in the folder ``cwd`` when given: its exit code as ``returncode``, ``stdout``,
    ``stderr``. The end-to-end tests run the command as a process."""
    from rig.cli import main

    def run(*args, cwd=None):
        if cwd is not None:
            monkeypatch.chdir(cwd)
        capsys.readouterr()
        try:
            code = main([str(a) for a in args])
        except SystemExit as exit_:
            code = exit_.code
        captured = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=captured.out, stderr=captured.err)

    return run
