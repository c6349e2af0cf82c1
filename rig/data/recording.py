"""One MCAP file per campaign: JSON messages with jsonschema schemas, read back tolerantly.

The writer keeps chunks small and :meth:`CampaignRecorder.flush` (called at every trial
boundary) closes the chunk in progress and pushes it to disk, so a crash or ``kill -9``
loses at most the trial in progress. :func:`read_recording` opens a finished file through
its index and a truncated one by streaming its records up to the first damaged one.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from rig.data.schemas import TOPICS

LOG_LEVELS = {logging.DEBUG: 1, logging.INFO: 2, logging.WARNING: 3, logging.ERROR: 4, logging.CRITICAL: 5}
CHUNK_SIZE = 256 * 1024


def stamp(t_ns: int) -> dict:
    """A Foxglove ``time`` from nanoseconds since the epoch."""
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


class CampaignRecorder:
    """Writes one campaign's MCAP file. Thread-safe; every method may be called from any thread."""

    def __init__(self, path: str | Path, chunk_size: int = CHUNK_SIZE):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.path, "wb")
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="capsule-rig")
        self._lock = threading.Lock()
        self._channels: dict[str, int] = {}
        self._closed = False
        for topic, schema in TOPICS.items():
            schema_id = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
        self.flush()

    def write(self, topic: str, message: dict, t_ns: int | None = None) -> None:
        """Record ``message`` on ``topic`` at log time ``t_ns`` (now when omitted)."""
        t_ns = time.time_ns() if t_ns is None else int(t_ns)
        data = json.dumps(message, separators=(",", ":"), allow_nan=False).encode()
        with self._lock:
            if self._closed:
                raise RuntimeError(f"recording {self.path} is closed")
            self._writer.add_message(self._channels[topic], log_time=t_ns, data=data, publish_time=t_ns)

    def write_image(self, jpeg: bytes, t_ns: int, frame_id: str = "camera") -> None:
        """Record one JPEG camera frame as ``foxglove.CompressedImage``."""
        self.write(
            "/camera/image",
            {"timestamp": stamp(t_ns), "frame_id": frame_id, "format": "jpeg", "data": base64.b64encode(jpeg).decode()},
            t_ns,
        )

    def log(self, level: int, message: str, name: str = "capsule-rig", t_ns: int | None = None, file: str = "",
            line: int = 0) -> None:
        """Record a ``foxglove.Log`` line (``level`` as in :mod:`logging`; ``file`` and ``line``
        where it was logged, when it comes from Python logging)."""
        t_ns = time.time_ns() if t_ns is None else t_ns
        self.write(
            "/log",
            {"timestamp": stamp(t_ns), "level": LOG_LEVELS.get(level, 0), "message": message, "name": name, "file": file,
             "line": line},
            t_ns,
        )


    def metadata(self, name: str, values: dict[str, str]) -> None:
        """An MCAP metadata record (software, firmware, calibration)."""
        with self._lock:
            self._writer.add_metadata(name, {k: str(v) for k, v in values.items()})

    def flush(self) -> None:
        """Close the chunk in progress and push everything to disk (trial boundaries)."""
        with self._lock:
            if self._closed:
                return
            self._writer.flush()
            os.fsync(self._stream.fileno())

    def close(self) -> None:
        """Write the summary and index and close the file; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
            self._stream.close()


class RecordingLogHandler(logging.Handler):
    """Python logging into a campaign's ``/log`` topic, with the logger's name and the file
    and line that logged (driver warnings, retries, errors)."""

    def __init__(self, recorder: CampaignRecorder, level: int = logging.WARNING):
        super().__init__(level)
        self.recorder = recorder

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.recorder.log(record.levelno, record.getMessage(), name=record.name, t_ns=int(record.created * 1e9),
                              file=record.pathname, line=record.lineno)
        except Exception:
            self.handleError(record)


@dataclass
class RecordedMessage:
    """One message read back: topic, schema name, decoded JSON and log time [ns]."""

    topic: str
    schema_name: str
    schema: dict
    data: dict
    log_time: int


@dataclass
class Recording:
    """A campaign's MCAP file read back; ``complete`` is False for a recovered truncated file."""

    path: Path
    messages: list[RecordedMessage]
    metadata: dict[str, dict[str, str]]
    schemas: dict[str, dict]
    complete: bool
    topics: set[str] = field(default_factory=set)

    def on(self, topic: str) -> list[dict]:
        """The decoded messages of one topic in log-time order."""
        return [m.data for m in self.messages if m.topic == topic]


def _records(path: Path) -> Iterator[object]:
    """The file's records in order, chunks unpacked; stops quietly at the first damaged byte."""
    with open(path, "rb") as stream:
        reader = StreamReader(stream, skip_magic=False, emit_chunks=True)
        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    yield from breakup_chunk(record, validate_crc=True)
                else:
                    yield record
        except (McapError, EOFError, ValueError, struct.error, zstandard.ZstdError):
            return


def first_message(path: str | Path, topic: str) -> dict | None:
    """The first message on ``topic`` (decoded), reading no further than it; None when absent."""
    channels: set[int] = set()
    for record in _records(Path(path)):
        if isinstance(record, Channel) and record.topic == topic:
            channels.add(record.id)
        elif isinstance(record, Message) and record.channel_id in channels:
            return json.loads(record.data)
    return None


def read_recording(path: str | Path) -> Recording:
    """Read every whole message of a campaign file, finished or truncated by a crash."""
    path = Path(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[RecordedMessage] = []
    metadata: dict[str, dict[str, str]] = {}
    complete = False
    for record in _records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message) and record.channel_id in channels:
            channel = channels[record.channel_id]
            schema = schemas.get(channel.schema_id)
            messages.append(
                RecordedMessage(
                    channel.topic,
                    schema.name if schema else "",
                    json.loads(schema.data) if schema else {},
                    json.loads(record.data),
                    record.log_time,
                )
            )
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Footer):
            complete = True
    messages.sort(key=lambda m: m.log_time)
    return Recording(
        path=path,
        messages=messages,
        metadata=metadata,
        schemas={s.name: json.loads(s.data) for s in schemas.values()},
        complete=complete,
        topics={c.topic for c in channels.values()},
    )


def repair_recording(path: str | Path) -> Recording:
    """Rewrite a truncated campaign file as a finished one holding every whole message.

    The damaged original is kept beside it as ``<name>.truncated``. A finished file is
    left untouched.
    """
    path = Path(path)
    recording = read_recording(path)
    if recording.complete:
        return recording
    repaired = path.with_name(path.name + ".repairing")
    recorder = CampaignRecorder(repaired)
    for name, values in recording.metadata.items():
        recorder.metadata(name, values)
    for message in recording.messages:
        recorder.write(message.topic, message.data, message.log_time)
    recorder.close()
    os.replace(path, path.with_name(path.name + ".truncated"))
    os.replace(repaired, path)
    return read_recording(path)
