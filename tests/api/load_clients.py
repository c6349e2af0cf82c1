"""Load for the API: N clients polling a campaign's status and the rig, one following /events,
one that opens /events and never reads, one that keeps connecting to /events and hanging up.

Run as ``python load_clients.py URL CAMPAIGN_ID CLIENTS INTERVAL_S``. Each client keeps
one HTTP/1.1 connection and asks for the campaign's status and the rig's state in
turn, waiting INTERVAL_S between replies. Plain asyncio streams keep the clients' own
cost small, so the latencies measured are the server's. Polls until stdin closes (at
most MAX_SECONDS), then prints one JSON line: request count, errors, latency
percentiles [s] and the number of events read.
"""

from __future__ import annotations

import asyncio
import json
import socket
import sys
import time
from urllib.parse import urlsplit

MAX_SECONDS = 120.0


async def _request(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, host: str, path: str) -> int:
    writer.write(f"GET {path} HTTP/1.1\r\nHost: {host}\r\nAccept: application/json\r\n\r\n".encode())
    await writer.drain()
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    length = 0
    for line in head.split(b"\r\n")[1:]:
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            length = int(value)
    await reader.readexactly(length)
    return status


async def _poll(host: str, port: int, paths: list[str], interval_s: float, stop: asyncio.Event,
                latencies: list[float], errors: list[str]) -> None:
    reader, writer = await asyncio.open_connection(host, port)
    turn = 0
    try:
        while not stop.is_set():
            path = paths[turn % len(paths)]
            turn += 1
            started = time.perf_counter()
            try:
                status = await _request(reader, writer, host, path)
            except (OSError, asyncio.IncompleteReadError, ValueError) as error:
                errors.append(f"{path}: {type(error).__name__}")
                return
            latencies.append(time.perf_counter() - started)
            if status != 200:
                errors.append(f"{path}: {status}")
            if interval_s:
                await asyncio.sleep(interval_s)
    finally:
        writer.close()


async def _follow(host: str, port: int, stop: asyncio.Event, counter: list[int]) -> None:
    reader, writer = await asyncio.open_connection(host, port)
    writer.write(f"GET /events HTTP/1.1\r\nHost: {host}\r\nAccept: text/event-stream\r\n\r\n".encode())
    await writer.drain()
    try:
        while not stop.is_set():
            line = await reader.readline()
            if not line:
                return
            if line.startswith(b"event:"):
                counter[0] += 1
    finally:
        writer.close()


async def _stall(host: str, port: int, stop: asyncio.Event) -> None:
    """Ask for the event stream and never read it: the server's buffers for it fill up."""
    reader, writer = await asyncio.open_connection(host, port, limit=1024)
    writer.transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    writer.write(f"GET /events HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
    await writer.drain()
    writer.transport.pause_reading()
    await stop.wait()
    writer.close()


async def _hang_up(host: str, port: int, stop: asyncio.Event, counter: list[int]) -> None:
    """Open the event stream, read its first line, drop the connection; again and again."""
    while not stop.is_set():
        reader, writer = await asyncio.open_connection(host, port)
        writer.write(f"GET /events HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
        await writer.drain()
        await reader.readline()
        writer.transport.abort()
        counter[0] += 1
        await asyncio.sleep(0.05)


async def _stdin_closed(stop: asyncio.Event) -> None:
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)
    stop.set()


async def main(url: str, campaign_id: str, clients: int, interval_s: float) -> dict:
    parts = urlsplit(url)
    host, port = parts.hostname, parts.port
    stop = asyncio.Event()
    latencies: list[float] = []
    errors: list[str] = []
    events = [0]
    paths = [f"/campaigns/{campaign_id}", "/rig"]
    hang_ups = [0]
    follower = asyncio.create_task(_follow(host, port, stop, events))
    misbehaving = [asyncio.create_task(_stall(host, port, stop)), asyncio.create_task(_hang_up(host, port, stop, hang_ups))]
    pollers = [asyncio.create_task(_poll(host, port, paths, interval_s, stop, latencies, errors)) for _ in range(clients)]
    started = time.perf_counter()
    await asyncio.wait([asyncio.create_task(_stdin_closed(stop))], timeout=MAX_SECONDS)
    stop.set()
    await asyncio.gather(*pollers, *misbehaving)
    follower.cancel()
    elapsed = time.perf_counter() - started
    ordered = sorted(latencies)

    def percentile(p: float) -> float:
        return ordered[min(len(ordered) - 1, int(p * len(ordered)))] if ordered else float("nan")

    return {
        "requests": len(latencies),
        "errors": errors[:20],
        "error_count": len(errors),
        "elapsed_s": elapsed,
        "p50_s": percentile(0.50),
        "p99_s": percentile(0.99),
        "max_s": ordered[-1] if ordered else float("nan"),
        "events": events[0],
        "hang_ups": hang_ups[0],
    }


if __name__ == "__main__":
    url, campaign_id, clients, interval_s = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    print(json.dumps(asyncio.run(main(url, campaign_id, clients, interval_s))), flush=True)
