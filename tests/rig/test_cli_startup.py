"""The command answers at once: ``capsule-rig --help`` imports none of the heavy libraries,
``track`` and ``calibrate`` run without the web stack, and the commands listed without
their modules read the same as with them."""

import json
import subprocess
import sys

import pytest

from rig.cli import build_parser

HEAVY = ("fastapi", "starlette", "uvicorn", "scipy", "matplotlib", "cv2", "numba", "numpy", "pydantic")
WEB = ("fastapi", "starlette", "uvicorn")


def imported_after(argv: list[str], cwd) -> tuple[int, set[str]]:
    """Exit code of ``capsule-rig ARGV`` run in a fresh interpreter, and which of HEAVY it imported."""
    code = (
        "import contextlib, io, json, sys\n"
        "from rig.cli import main\n"
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):\n"
        "    try:\n"
        f"        status = main({argv!r})\n"
        "    except SystemExit as exit_:\n"
        "        status = exit_.code\n"
        f"print(json.dumps([status, sorted({{m.split('.')[0] for m in sys.modules}} & set({list(HEAVY)!r}))]))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=cwd)
    assert done.returncode == 0, done.stderr
    status, modules = json.loads(done.stdout.strip().splitlines()[-1])
    return status, set(modules)


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["modle"]])
def test_help_and_version_import_none_of_the_heavy_libraries(argv, tmp_path):
    status, modules = imported_after(argv, tmp_path)
    assert status in (0, 2) and modules == set()


def test_track_and_calibrate_run_without_the_web_stack(tmp_path):
    status, modules = imported_after(["track", str(tmp_path / "missing.avi"), "--out", str(tmp_path / "t.csv")], tmp_path)
    assert status == 2 and "cv2" in modules and not modules & set(WEB)
    status, modules = imported_after(["calibrate", "show", "--json"], tmp_path)
    assert status == 0 and not modules & set(WEB)


def test_commands_listed_without_their_modules_read_as_with_them():
    def listing(parser):
        commands = next(a for a in parser._actions if a.dest == "command")
        return {action.dest: action.help for action in commands._choices_actions}

    everything = listing(build_parser())
    assert listing(build_parser(["--help"])) == everything
    assert set(everything) >= {"model", "sim", "track", "run", "demo", "runs", "calibrate", "serve", "identify"}
    for command in everything:
        assert listing(build_parser([command])) == everything


def test_model_point_loads_lapack_without_the_scipy_linalg_package(tmp_path):
    code = (
        "import contextlib, io, json, sys\n"
        "from rig.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    status = main(['model', 'point', '--period-ms', '26.839', '--duty', '0.8', '--force-mN', '6.8'])\n"
        "alone = 'scipy.linalg' not in sys.modules and 'numpy.f2py' not in sys.modules\n"
        "lapack = sys.modules['scipy.linalg.cython_lapack']\n"
        "import numpy as np, scipy.linalg\n"
        "from scipy.linalg import cython_lapack\n"
        "x = scipy.linalg.solve(np.array([[2.0, 1.0], [1.0, 3.0]]), np.array([3.0, 5.0]))\n"
        "print(json.dumps([status, alone, cython_lapack is lapack, x.tolist()]))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    status, alone, shared, x = json.loads(done.stdout.strip().splitlines()[-1])
    assert status == 0 and alone and shared
    assert x == pytest.approx([0.8, 1.4])
