"""The firmware under the real MicroPython: protocol and timing checks in the WebAssembly
port (run by node), and ``mpy-cross`` compiling every firmware file.

Both are required when the environment variable CI is set (``.ci/run`` installs them);
elsewhere a missing tool skips the test with the reason.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = REPO_ROOT / "firmware"
HERE = Path(__file__).resolve().parent
WASM_PACKAGE = "@micropython/micropython-webassembly-pyscript"
DEFAULT_WASM = REPO_ROOT / ".ci" / "node_modules" / WASM_PACKAGE / "micropython.mjs"


def require(available: bool, reason: str) -> None:
    if available:
        return
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (required when CI is set; .ci/run installs it)")
    pytest.skip(reason)


def test_protocol_and_timing_checks_pass_under_webassembly_micropython(capsys):
    node = shutil.which("node")
    wasm = Path(os.environ.get("MICROPYTHON_WASM", DEFAULT_WASM))
    require(node is not None, "node is not installed")
    require(wasm.is_file(), f"{WASM_PACKAGE} is not installed at {wasm} (npm ci --prefix .ci)")
    result = subprocess.run([node, str(HERE / "micropython_runner.mjs"), str(wasm), str(FIRMWARE),
                             str(HERE / "micropython_checks.py"), str(HERE / "manual_clock.py"),
                             str(HERE / "micropython_hw.py"), str(HERE / "retune_scenario.py")],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert lines[-1] == "ALL OK 12 micropython", result.stdout
    with capsys.disabled():
        print("\n" + next(line for line in lines if line.startswith("worst period error")) + " (MicroPython)")


def test_mpy_cross_compiles_every_firmware_file(tmp_path):
    try:
        import mpy_cross  # noqa: F401
    except ImportError:
        require(False, "mpy-cross is not installed (pip install mpy-cross)")
    sources = sorted(FIRMWARE.glob("*.py"))
    assert {"main.py", "pulse_pio.py", "controller.py", "protocol.py", "timing.py"} <= {p.name for p in sources}
    for source in sources:
        target = tmp_path / (source.stem + ".mpy")
        result = subprocess.run([sys.executable, "-m", "mpy_cross", "-march=armv6m", "-o", str(target), str(source)],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, f"{source.name}: {result.stderr}"
        assert target.stat().st_size > 0
