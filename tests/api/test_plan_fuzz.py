"""Hostile plans through the CLI and the API: NaN, infinities, huge and tiny numbers, wrong
types, deep nesting and huge expansions. Each gets a clean answer (exit code 0 or 2 with a
one-line error; HTTP 200 or 4xx in the documented shape), fast, in bounded memory."""

from __future__ import annotations

import json
import math
import resource
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rig.api.service import RigService
from rig.cli import main
from tests.api.conftest import TOKEN, serve

CPU_S_PER_PLAN = 2.0
MEMORY_GROWTH_KB = 300_000

wild_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e308, -1e308, 1e-9, 0.999999, 1.0, 1.5, 30.0, 0.8, 6.8]),
    st.integers(min_value=-(2**70), max_value=2**70),
)
wild_scalars = st.one_of(wild_numbers, st.booleans(), st.none(), st.text(max_size=12), st.just("0.8"))
range_axes = st.fixed_dictionaries(
    {"start": wild_numbers, "stop": wild_numbers, "step": st.one_of(wild_numbers, st.sampled_from([1e-6, 0.001, 0.01]))}
)
axes = st.one_of(range_axes, st.lists(wild_scalars, max_size=4), wild_scalars)
FIELDS = ("period_ms", "duty", "force_mN", "cycles", "duration_s", "settle_s", "repeats", "rest_s", "label", "order", "seed")
settings_dicts = st.dictionaries(st.sampled_from(FIELDS), wild_scalars, max_size=6)


def _nested(depth: int) -> object:
    value: object = 1.0
    for _ in range(depth):
        value = [value]
    return value


plans = st.fixed_dictionaries(
    {"name": st.one_of(st.just("fuzz"), st.text(max_size=8), wild_scalars)},
    optional={
        "defaults": settings_dicts,
        "grid": st.dictionaries(st.sampled_from(("period_ms", "duty", "force_mN")), axes, max_size=3),
        "trials": st.lists(settings_dicts, max_size=3),
        "order": wild_scalars,
        "description": st.one_of(st.text(max_size=10), st.integers(0, 3).map(lambda k: _nested(10 ** k))),
    },
)
VALID_BASE = {"name": "fuzz", "defaults": {"period_ms": 30.0, "duty": 0.8, "force_mN": 6.8, "cycles": 20}}
near_valid = st.builds(lambda extra: {**VALID_BASE, **extra}, st.fixed_dictionaries({}, optional={
    "grid": st.dictionaries(st.sampled_from(("period_ms", "duty", "force_mN")), axes, min_size=1, max_size=2),
    "trials": st.lists(settings_dicts, max_size=2),
}))
HUGE = [
    {**VALID_BASE, "grid": {"period_ms": {"start": 20.0, "stop": 50.0, "step": 0.01}}},
    {**VALID_BASE, "grid": {"period_ms": {"start": 20.0, "stop": 50.0, "step": 0.01}, "duty": {"start": 0.1, "stop": 0.9, "step": 0.001}}},
    {**VALID_BASE, "grid": {"period_ms": {"start": 20.0, "stop": 50.0, "step": 0.1}}, "defaults": {**VALID_BASE["defaults"], "repeats": 100}},
    {**VALID_BASE, "defaults": {**VALID_BASE["defaults"], "duration_s": 1e308, "cycles": None}},
]
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _plan_text(plan: dict) -> str:
    return json.dumps(plan, allow_nan=True, default=str)


class Budget:
    """CPU time of one answer, and the process's peak memory growth over the whole test."""

    def __init__(self) -> None:
        self.peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    def __call__(self, answer):
        started = time.process_time()
        result = answer()
        spent = time.process_time() - started
        assert spent < CPU_S_PER_PLAN, f"{spent:.2f} s of CPU for one plan"
        grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - self.peak_kb
        assert grown < MEMORY_GROWTH_KB, f"memory grew by {grown} kB"
        return result


@pytest.fixture(scope="module")
def budget(tmp_path_factory, plain_server):
    """The budget, measured once the CLI and the API have each answered one valid plan
    (first-use imports and compiled kernels are not what the budget is about)."""
    path = tmp_path_factory.mktemp("warm") / "plan.json"
    valid = {**VALID_BASE, "trials": [{}]}
    path.write_text(_plan_text(valid), encoding="utf-8")
    assert main(["run", str(path), "--rig", "sim", "--check"]) == 0
    with plain_server.client(token=TOKEN) as client:
        assert client.post("/campaigns/check", json=valid).status_code == 200
    return Budget()


def _cli_answers_cleanly(tmp_path, capsys, budget, text: str, suffix: str = ".json") -> None:
    path = tmp_path / f"plan{suffix}"
    path.write_text(text, encoding="utf-8") if isinstance(text, str) else path.write_bytes(text)
    capsys.readouterr()
    code = budget(lambda: main(["run", str(path), "--rig", "sim", "--check"]))
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert code in (0, 2), (code, err)
    if code == 2:
        assert err.startswith("capsule-rig: error: "), err
        assert len(err) < 20_000
    else:
        assert "nothing was started" in out


@SETTINGS
@given(plan=st.one_of(plans, near_valid, st.sampled_from(HUGE)))
def test_cli_answers_every_plan_with_a_clean_error_or_a_check(tmp_path, capsys, budget, plan):
    _cli_answers_cleanly(tmp_path, capsys, budget, _plan_text(plan))


@pytest.mark.parametrize("text, suffix", [
    (b"name = \"x\"\n\xff\xfe", ".toml"),
    ("a = " + "[" * 100_000, ".toml"),
    ("[" * 100_000, ".json"),
    ('{"name": "x", "description": ' + "[" * 20_000 + "]" * 20_000 + "}", ".json"),
    ("name = 'x'\n[defaults]\nduty = 0.8\nforce_mN = 6.8\ncycles = true\nperiod_ms = 30.0\n[[trials]]\nduty = '0.8'\n", ".toml"),
    ("name = 'x'\n[defaults]\nduty = 0.8\nforce_mN = 6.8\nduration_s = inf\nperiod_ms = 30.0\n[[trials]]\n", ".toml"),
    ("name = 'x'\n[defaults]\nforce_mN = 6.8\ncycles = 10\nperiod_ms = 30.0\n[grid]\nduty = [0.0]\n", ".toml"),
    ("name = 'x'\n[defaults]\nforce_mN = 6.8\ncycles = 10\nduty = 0.8\n[grid]\nperiod_ms = [0.0]\n", ".toml"),
    ("name = 'x'\n[defaults]\nforce_mN = 6.8\ncycles = 10\nduty = 0.8\n[grid]\nperiod_ms = {start = nan, stop = 50.0, step = 1.0}\n", ".toml"),
])
def test_cli_answers_malformed_files_cleanly(tmp_path, capsys, budget, text, suffix):
    _cli_answers_cleanly(tmp_path, capsys, budget, text, suffix)


@pytest.fixture(scope="module")
def plain_server(tmp_path_factory):
    live = serve(RigService("sim", tmp_path_factory.mktemp("fuzz-data")))
    yield live
    live.stop()


def _documented_error(reply) -> None:
    body = reply.json()
    assert set(body) >= {"error", "message", "errors"}, body
    for item in body["errors"]:
        assert {"field", "message"} <= set(item), item
        value = item.get("value")
        assert not (isinstance(value, float) and not math.isfinite(value))
    if reply.status_code == 422:
        assert body["errors"], body


@SETTINGS
@given(plan=st.one_of(plans, near_valid, st.sampled_from(HUGE)))
def test_api_answers_every_plan_with_a_documented_error_or_a_check(plain_server, budget, plan):
    text = _plan_text(plan)
    with plain_server.client(token=TOKEN, timeout=10) as client:
        reply = budget(lambda: client.post("/campaigns/check", content=text.encode(), headers={"content-type": "application/json"}))
        assert reply.status_code in (200, 413, 422), (reply.status_code, reply.text[:500])
        if reply.status_code == 200:
            assert reply.json()["trials"] >= 1
        else:
            _documented_error(reply)
        upload = budget(lambda: client.post("/campaigns", files={"file": ("plan.json", text.encode(), "application/json")}))
    assert upload.status_code in (409, 413, 422), (upload.status_code, upload.text[:500])
    _documented_error(upload)


def test_api_model_sweep_refuses_nan_with_the_documented_shape(plain_server):
    with plain_server.client(token=None) as client:
        reply = client.get("/model/sweep", params={"parameter": "period_ms", "start": "nan", "stop": 50, "duty": 0.8, "force_mN": 6.8})
    assert reply.status_code == 422
    _documented_error(reply)
    assert reply.json()["errors"][0]["field"] == "start"


def test_a_huge_expansion_is_refused_by_name_before_it_is_expanded(plain_server, budget):
    plan = HUGE[1]
    with plain_server.client(token=TOKEN) as client:
        reply = budget(lambda: client.post("/campaigns/check", json=plan))
    assert reply.status_code == 422
    error = reply.json()["errors"][0]
    assert error["allowed"] == "at most 2000 trials" and "2403801 trials" in error["message"]


@pytest.mark.parametrize("declared", [False, True], ids=["chunked", "content-length"])
def test_a_json_body_over_the_cap_is_refused_while_it_arrives(plain_server, declared):
    """The server answers 413 once the cap is passed, without waiting for the rest of a
    50 MB body that the client has not even sent."""
    import socket

    length = f"Content-Length: {50_000_000}\r\n" if declared else "Transfer-Encoding: chunked\r\n"
    head = (f"POST /campaigns HTTP/1.1\r\nHost: 127.0.0.1:{plain_server.port}\r\nAuthorization: Bearer {TOKEN}\r\n"
            f"Content-Type: application/json\r\n{length}\r\n").encode()
    piece = b" " * 100_000
    with socket.create_connection(("127.0.0.1", plain_server.port), timeout=10) as sock:
        sock.sendall(head)
        for _ in range(12):
            sock.sendall(piece if declared else b"%x\r\n" % len(piece) + piece + b"\r\n")
        sock.settimeout(5)
        answer = ""
        while "too_large" not in answer and (data := sock.recv(65536)):
            answer += data.decode("latin-1")
    assert answer.startswith("HTTP/1.1 413"), answer[:200]
    assert '"too_large"' in answer
