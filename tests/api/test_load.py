"""Under 50 clients polling status and one following events (beside one that never reads
and one that keeps hanging up), trial timing is unaffected.

The sync output's timing is checked edge by edge on the simulated board, for a trial run
without load and the same trial run under load, against the same tolerance; the p99
latency of the status requests is printed.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.api.conftest import FINAL_STATES as FINAL, twin_devices, wait_for_state, wait_until

CLIENTS = 50
POLL_INTERVAL_S = 0.1
EDGE_TOLERANCE_S = 1e-9
TRIAL = {"name": "api-timing", "defaults": {"duty": 0.8, "force_mN": 6.8, "cycles": 60, "settle_s": 0.3}, "trials": [{"period_ms": 30.0}]}


def _run_trial(client) -> tuple[str, dict]:
    reply = client.post("/campaigns", json=TRIAL)
    assert reply.status_code == 202, reply.text
    return reply.json()["id"], reply.json()


def _timing_error(run, period_s: float, duty: float, cycles: int) -> float:
    """Largest deviation [s] of the run's edges from the ideal pulse train."""
    assert run.cycles_done == cycles and run.reason == "done"
    rises = [rise for rise, _ in run.pulses]
    worst = abs(run.t_stop_s - (rises[0] + cycles * period_s))
    for k, (rise, fall) in enumerate(run.pulses):
        worst = max(worst, abs(rise - (rises[0] + k * period_s)), abs(fall - rise - duty * period_s))
    return worst


def _finished_trial(client, board, campaign_id: str):
    final = wait_for_state(client, campaign_id, FINAL)
    assert final["state"] == "completed", final
    result = final["trials"][0]["result"]
    run = board.output_runs()[-1]
    error = _timing_error(run, result["actual_period_ms"] * 1e-3, result["actual_duty"], 60)
    return result, error


def test_fifty_pollers_and_an_event_reader_leave_trial_timing_unaffected(twin_server):
    board, _ = twin_devices(twin_server.service)
    with twin_server.client() as client:
        campaign_id, _ = _run_trial(client)
        quiet, quiet_error = _finished_trial(client, board, campaign_id)

        load = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("load_clients.py")), twin_server.url, campaign_id, str(CLIENTS), str(POLL_INTERVAL_S)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )
        try:
            wait_until(lambda: twin_server.service.hub.subscriber_count >= 2, 20)
            loaded_id, _ = _run_trial(client)
            loaded, loaded_error = _finished_trial(client, board, loaded_id)
        finally:
            out, _ = load.communicate("", timeout=60)
    stats = json.loads(out.strip().splitlines()[-1])
    print(
        f"\nAPI load: {CLIENTS} clients polling every {POLL_INTERVAL_S:g} s, {stats['requests']} status requests in {stats['elapsed_s']:.1f} s, "
        f"p50 {stats['p50_s'] * 1e3:.1f} ms, p99 {stats['p99_s'] * 1e3:.1f} ms, max {stats['max_s'] * 1e3:.1f} ms, "
        f"{stats['events']} events read, {stats['hang_ups']} hang-ups; sync edge error quiet {quiet_error:.2e} s, loaded {loaded_error:.2e} s"
    )
    assert stats["error_count"] == 0, stats["errors"]
    assert stats["requests"] > CLIENTS and stats["events"] > 0 and stats["hang_ups"] > 0
    assert quiet_error <= EDGE_TOLERANCE_S and loaded_error <= EDGE_TOLERANCE_S
    assert loaded["actual_period_ms"] == quiet["actual_period_ms"] and loaded["actual_duty"] == quiet["actual_duty"]
    assert loaded["status"] == quiet["status"] == "ok"
