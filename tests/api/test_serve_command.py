"""``capsule-rig serve`` as a process: token file, loopback binding, clean shutdown, one-line errors."""

from __future__ import annotations

import os
import signal
import socket
import stat
import subprocess
import sys

import httpx

from tests.api.conftest import wait_until


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _environment() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "CAPSULE_RIG_TOKEN"}


def test_serve_makes_an_owner_only_token_connects_the_twin_and_stops_cleanly(tmp_path):
    port = _free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "serve", "--rig", "sim", "--port", str(port), "--data", str(tmp_path / "data")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_environment(),
    )
    try:
        lines = []
        while not any("console http://" in line for line in lines):
            line = process.stdout.readline()
            assert line, "".join(lines)
            lines.append(line)
        token_line = next(line for line in lines if "bearer token in" in line)
        token_path = tmp_path / "data" / "api-token"
        assert str(token_path.resolve()) in token_line
        assert stat.S_IMODE(token_path.stat().st_mode) == 0o600
        token = token_path.read_text().strip()
        url = f"http://127.0.0.1:{port}"
        wait_until(lambda: _get(url + "/rig") == "idle", 60, 0.2)
        refused = httpx.post(url + "/rig/disconnect", headers={"Authorization": "Bearer nope"})
        assert refused.status_code == 403
        accepted = httpx.post(url + "/rig/disconnect", headers={"Authorization": f"Bearer {token}"})
        assert accepted.status_code == 200 and accepted.json()["state"] == "disconnected"
        process.send_signal(signal.SIGTERM)
        assert process.wait(30) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def _get(url: str) -> str | None:
    try:
        return httpx.get(url, timeout=5).json()["state"]
    except httpx.HTTPError:
        return None


def test_serve_errors_are_one_line_with_exit_code_2(tmp_path, cli_in_process, monkeypatch):
    data = tmp_path / "data"
    data.mkdir()
    (data / "api-token").write_text("secret\n")
    (data / "api-token").chmod(0o644)
    monkeypatch.delenv("CAPSULE_RIG_TOKEN", raising=False)
    unsafe = cli_in_process("serve", "--data", data)
    assert unsafe.returncode == 2
    assert unsafe.stderr.count("\n") == 1 and "owner only" in unsafe.stderr
    bench = cli_in_process("serve", "--rig", "bench", "--data", tmp_path / "other")
    assert bench.returncode == 2 and bench.stderr.count("\n") == 1 and "[pwm]" in bench.stderr
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        taken = subprocess.run([sys.executable, "-m", "rig.cli", "serve", "--no-connect", "--port", str(port), "--data", str(tmp_path / "third")],
                               capture_output=True, text=True, env=_environment())
    assert taken.returncode == 2 and taken.stderr.count("\n") == 1 and "cannot listen" in taken.stderr


EXPLODING_PLAN = (
    '{"name":"x","defaults":{"force_mN":6.8,"cycles":10},'
    '"grid":{"period_ms":{"start":20,"stop":119.99,"step":0.01},"duty":{"start":0.1,"stop":0.9,"step":0.00009}}}'
)


def _rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS:"))


def test_an_exploding_plan_is_refused_at_once_and_the_server_still_obeys_sigterm(tmp_path):
    port = _free_port()
    env = {**_environment(), "CAPSULE_RIG_TOKEN": "fuzz-token"}
    process = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "serve", "--rig", "sim", "--no-connect", "--port", str(port), "--data", str(tmp_path / "data")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
    )
    try:
        while "console http://" not in (line := process.stdout.readline()):
            assert line
        url = f"http://127.0.0.1:{port}"
        wait_until(lambda: _get(url + "/rig") is not None, 60, 0.2)
        before = _rss_kb(process.pid)
        headers = {"Authorization": "Bearer fuzz-token", "content-type": "application/json"}
        for path in ("/campaigns/check", "/campaigns"):
            reply = httpx.post(url + path, content=EXPLODING_PLAN.encode(), headers=headers, timeout=10)
            assert reply.status_code == 422, reply.text
            assert "at most 2000 trials" in reply.json()["errors"][0]["allowed"]
        assert _rss_kb(process.pid) - before < 50_000
        assert _get(url + "/rig") is not None
        process.send_signal(signal.SIGTERM)
        assert process.wait(30) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
