"""One MCAP file per campaign: JSON messages with jsonschema schemas, read back tolerantly.

The writer keeps chunks small and :meth:`CampaignRecorder.flush` (called at every trial
boundary) closes the chunk in progress and pushes it to disk, so a crash or ``kill -9``
loses at most the trial in progress. :func:`read_recording` opens a finished file through
its index, reading only the chunks that hold the topics asked for, and a truncated one by
streaming its records up to the first damaged one. The plan and the calibration travel
with the file as MCAP attachments (:data:`PLAN_ATTACHMENT`, :data:`CALIBRATION_ATTACHMENT`).
"""

from __future__ import annotations

import base64
import json
import logging
import math
import os
import struct
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable, Iterator

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream
from mcap.writer import MCAP0_MAGIC as MAGIC
from mcap.writer import CompressionType, Writer

from rig.data.schemas import TOPICS

if TYPE_CHECKING:
    from rig.data.records import CampaignStart
    from rig.ports.analysis import TrackedTrial

LOG_LEVELS = {logging.DEBUG: 1, logging.INFO: 2, logging.WARNING: 3, logging.ERROR: 4, logging.CRITICAL: 5}
CHUNK_SIZE = 256 * 1024
IMAGE_TOPIC = "/camera/image"
ANNOTATIONS_TOPIC = "/camera/annotations"
SPEC_TOPIC = "/trial/spec"
Span = tuple[int, int | None]
"""Log times [ns] from (inclusive) and to (exclusive; None: the end of the file)."""
PLAN_ATTACHMENT = "plan.json"
"""The campaign's plan as it ran (JSON)."""
CALIBRATION_ATTACHMENT = "calibration.json"
"""The calibration in force: the coil as used and the calibration file's values (JSON)."""
CALIBRATION_FILE_PREFIX = "calibration-file/"
"""Prefix of the calibration file itself, attached verbatim under its own name when the rig names one."""
REPORT_SUMMARY_ATTACHMENT = "report/summary.json"
"""The report's summary.json, attached once the report is made (:func:`rig.data.amend.attach_to_finished`)."""
MARKER_COLOR = {"r": 0.1, "g": 0.9, "b": 0.2, "a": 1.0}
LOST_COLOR = {"r": 1.0, "g": 0.2, "b": 0.2, "a": 1.0}
_CLEAR = {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}
FOOTER_BYTES = 1 + 8 + 8 + 8 + 4
"""A footer record: opcode, length, summary start, summary offset start, summary CRC."""


def stamp(t_ns: int) -> dict:
    """A Foxglove ``time`` from nanoseconds since the epoch."""
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def marker_annotation(t_ns: int, x_px: float | None, y_px: float | None, diameter_px: float) -> dict:
    """The tracked capsule on the frame taken at ``t_ns`` [ns] as ``foxglove.ImageAnnotations``:
    a circle of ``diameter_px`` [px] around the marker's centre (``x_px``, ``y_px`` [px]), or,
    when the frame has no position, the word "lost" in its top-left corner."""
    when = stamp(t_ns)
    if x_px is None or y_px is None:
        return {"circles": [], "points": [], "texts": [
            {"timestamp": when, "position": {"x": 8.0, "y": 24.0}, "text": "lost", "font_size": 18.0,
             "text_color": LOST_COLOR, "background_color": _CLEAR}]}
    centre = {"x": float(x_px), "y": float(y_px)}
    return {"circles": [
        {"timestamp": when, "position": centre, "diameter": float(diameter_px), "thickness": 2.0, "fill_color": _CLEAR,
         "outline_color": MARKER_COLOR},
        {"timestamp": when, "position": centre, "diameter": 4.0, "thickness": 1.0, "fill_color": MARKER_COLOR,
         "outline_color": MARKER_COLOR}], "points": [], "texts": []}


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
        self._add(topic, json.dumps(message, separators=(",", ":"), allow_nan=False).encode(), t_ns)

    def _add(self, topic: str, data: bytes, t_ns: int) -> None:
        with self._lock:
            if self._closed:
                raise RuntimeError(f"recording {self.path} is closed")
            self._writer.add_message(self._channels[topic], log_time=t_ns, data=data, publish_time=t_ns)

    def write_image(self, jpeg: bytes, t_ns: int, frame_id: str = "camera") -> None:
        """Record one JPEG camera frame as ``foxglove.CompressedImage``. The base64 text needs
        no JSON escaping, so it is joined to the encoded fields as bytes (a frame's hundred
        kilobytes are neither decoded nor scanned by the encoder)."""
        t_ns = int(t_ns)
        head = json.dumps({"timestamp": stamp(t_ns), "frame_id": frame_id, "format": "jpeg"}, separators=(",", ":"))
        self._add(IMAGE_TOPIC, b"".join((head[:-1].encode(), b',"data":"', base64.b64encode(jpeg), b'"}')), t_ns)

    def write_markers(self, tracked: "TrackedTrial", wall_ns: Callable[[float], int], marker_mm: float) -> None:
        """The trial's tracked positions on ``/camera/annotations``, one message per frame at
        that frame's log time (``wall_ns`` of its host time [s]), the circle as wide as the
        marker (``marker_mm`` [mm]); nothing when the tracker gave no image positions."""
        if tracked.x_px is None or tracked.y_px is None:
            return
        diameter = marker_mm / tracked.mm_per_px if tracked.mm_per_px > 0 else 0.0
        for k in range(tracked.frames):
            t_ns = wall_ns(tracked.t0_host + float(tracked.t[k]))
            x, y = float(tracked.x_px[k]), float(tracked.y_px[k])
            seen = not bool(tracked.lost[k]) and math.isfinite(x) and math.isfinite(y)
            self.write(ANNOTATIONS_TOPIC, marker_annotation(t_ns, x if seen else None, y if seen else None, diameter), t_ns)

    def attach(self, name: str, data: bytes, media_type: str = "application/json", t_ns: int | None = None) -> None:
        """An MCAP attachment (``name`` as a path, e.g. ``plan.json``), written at once."""
        t_ns = time.time_ns() if t_ns is None else int(t_ns)
        with self._lock:
            if self._closed:
                raise RuntimeError(f"recording {self.path} is closed")
            self._writer.add_attachment(create_time=t_ns, log_time=t_ns, name=name, media_type=media_type, data=data)

    def attach_campaign(self, start: "CampaignStart") -> None:
        """The plan and the calibration of the campaign as attachments: :data:`PLAN_ATTACHMENT`,
        :data:`CALIBRATION_ATTACHMENT` and, when the calibration names a readable file, that
        file verbatim under :data:`CALIBRATION_FILE_PREFIX`."""
        self.attach(PLAN_ATTACHMENT, json.dumps(start.plan, indent=2).encode())
        self.attach(CALIBRATION_ATTACHMENT, json.dumps(start.calibration, indent=2).encode())
        source = start.calibration.get("file")
        if source and Path(source).is_file():
            media = "application/json" if Path(source).suffix == ".json" else "application/octet-stream"
            self.attach(CALIBRATION_FILE_PREFIX + Path(source).name, Path(source).read_bytes(), media)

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
class RecordedAttachment:
    """One attachment read back: its name, media type, bytes and log time [ns]."""

    name: str
    media_type: str
    data: bytes
    log_time: int


@dataclass
class Recording:
    """A campaign's MCAP file read back; ``complete`` is False for a recovered truncated file.
    ``messages`` holds the topics that were asked for (every topic unless told), ``topics``
    every topic the file has a channel for."""

    path: Path
    messages: list[RecordedMessage]
    metadata: dict[str, dict[str, str]]
    schemas: dict[str, dict]
    complete: bool
    topics: set[str] = field(default_factory=set)
    attachments: list[RecordedAttachment] = field(default_factory=list)

    def on(self, topic: str) -> list[dict]:
        """The decoded messages of one topic in log-time order."""
        return [m.data for m in self.messages if m.topic == topic]

    def attachment(self, name: str) -> bytes | None:
        """The data of the last attachment called ``name``; None when there is none."""
        found = [a.data for a in self.attachments if a.name == name]
        return found[-1] if found else None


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


def read_recording(path: str | Path, topics: Iterable[str] | None = None, trials: Iterable[int] | None = None,
                   thin_s: float | None = None) -> Recording:
    """Read the whole messages of a campaign file, finished or truncated by a crash.

    ``topics``: decode only these (None: every topic). ``trials``: only the messages logged
    while these trials ran, from each one's ``/trial/spec`` to the next trial's (None: the
    whole file). ``thin_s`` [s]: of each topic, only the first message in each interval of
    that much log time (a figure of a long run; None: every message). A finished file is
    read through its summary and chunk index, so chunks holding none of the messages asked
    for (the camera's, mostly) are neither read nor decompressed, and thinned messages are
    not decoded; a truncated one is streamed, decoding every message of the topics asked
    for, then thinned.
    """
    path = Path(path)
    wanted = None if topics is None else set(topics)
    chosen = None if trials is None else set(trials)
    indexed = _read_indexed(path, wanted, chosen, _thinning(thin_s))
    return indexed if indexed is not None else _read_streamed(path, wanted, chosen, _thinning(thin_s))


def _thinning(thin_s: float | None) -> Callable[[str, int], bool]:
    """Whether to keep a message of topic and log time [ns]: the first of its topic in
    each ``thin_s`` [s] of log time (every one when None), in whatever order they come."""
    if thin_s is None:
        return lambda topic, log_time: True
    if not 0 < thin_s < math.inf:
        raise ValueError(f"thin_s={thin_s}: allowed a finite number > 0 s")
    step, seen = max(1, round(thin_s * 1e9)), set()

    def keep(topic: str, log_time: int) -> bool:
        slot = (topic, log_time // step)
        if slot in seen:
            return False
        seen.add(slot)
        return True

    return keep


def spans_by_trial(specs: Iterable[tuple[int, int]]) -> dict[int, list[Span]]:
    """Each trial's log-time span from the ``(log time [ns], trial)`` of every ``/trial/spec``:
    from its spec to the next spec (the last: to the end of the file)."""
    ordered = sorted(specs)
    spans: dict[int, list[Span]] = {}
    for k, (t, trial) in enumerate(ordered):
        spans.setdefault(trial, []).append((t, ordered[k + 1][0] if k + 1 < len(ordered) else None))
    return spans


def trial_spans(specs: Iterable[tuple[int, int]], trials: set[int]) -> list[Span]:
    """The log-time spans of ``trials`` (:func:`spans_by_trial`)."""
    return [span for trial, spans in spans_by_trial(specs).items() if trial in trials for span in spans]


def iter_messages(path: str | Path, topics: Iterable[str], spans: list[Span] | None = None) -> Iterator[RecordedMessage]:
    """The messages of ``topics`` logged within ``spans`` (None: all), decoded one at a time
    in file order, holding no others: through the index for a finished file (raising
    :class:`McapError` at a damaged chunk), streamed for a truncated one."""
    for channel, schema, message in _raw_messages(Path(path), set(topics), spans):
        yield RecordedMessage(channel.topic, *schema, json.loads(message.data), message.log_time)


def log_times(path: str | Path, topics: Iterable[str], spans: list[Span] | None = None) -> list[int]:
    """The log times [ns] of the messages :func:`iter_messages` gives, in file order, none decoded."""
    return [message.log_time for _, _, message in _raw_messages(Path(path), set(topics), spans)]


def _raw_messages(path: Path, wanted: set[str], spans: list[Span] | None) -> Iterator[tuple[Channel, tuple[str, dict], Message]]:
    """(channel, (schema name, schema), message) of each message of ``wanted`` within ``spans``, in file order."""
    with open(path, "rb") as stream:
        summary = _summary(stream)
        if summary is not None:
            schemas = {s.id: (s.name, json.loads(s.data)) for s in summary.schemas.values()}
            ids = {i for i, c in summary.channels.items() if c.topic in wanted}
            for m in _chunk_messages(stream, summary, ids, spans) if ids else ():
                channel = summary.channels[m.channel_id]
                yield channel, schemas.get(channel.schema_id) or ("", {}), m
            return
    schemas, channels = {}, {}
    for record in _records(path):
        if isinstance(record, Schema):
            schemas[record.id] = (record.name, json.loads(record.data))
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif (isinstance(record, Message) and record.channel_id in channels
              and channels[record.channel_id].topic in wanted and _within(record.log_time, spans)):
            channel = channels[record.channel_id]
            yield channel, schemas.get(channel.schema_id) or ("", {}), record


def _summary(stream):
    """The file's summary when it is finished and indexed, else None; leaves the stream at its start."""
    if not _ends_finished(stream):
        return None
    try:
        summary = SeekingReader(stream).get_summary()
    except (McapError, EOFError, ValueError, struct.error):
        return None
    return summary if summary is not None and summary.chunk_indexes else None


def _within(t_ns: int, spans: list[Span] | None) -> bool:
    return spans is None or any(a <= t_ns and (b is None or t_ns < b) for a, b in spans)


def _chunk_messages(stream, summary, channels: set[int], spans: list[Span] | None) -> Iterator[Message]:
    """The messages of ``channels`` within ``spans``, in file order. Only the chunks whose
    index lists one of ``channels`` over ``spans`` are read, and of those only the messages
    their message indexes place there are parsed."""
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if spans is not None and not any(index.message_end_time >= a and (b is None or index.message_start_time < b)
                                         for a, b in spans):
            continue
        if not index.message_index_offsets:
            stream.seek(index.chunk_start_offset + 1 + 8)
            for record in breakup_chunk(Chunk.read(ReadDataStream(stream)), validate_crc=True):
                if isinstance(record, Message) and record.channel_id in channels and _within(record.log_time, spans):
                    yield record
            continue
        offsets = sorted(offset for channel in channels.intersection(index.message_index_offsets)
                         for t, offset in _message_index(stream, index.message_index_offsets[channel]) if _within(t, spans))
        if not offsets:
            continue
        stream.seek(index.chunk_start_offset + 1 + 8)
        data = _chunk_data(Chunk.read(ReadDataStream(stream)))
        for offset in offsets:
            opcode, length, channel, sequence, log_time, publish_time = MESSAGE_HEAD.unpack_from(data, offset)
            if opcode != Opcode.MESSAGE:
                raise McapError(f"no message at offset {offset} of the chunk at {index.chunk_start_offset}")
            yield Message(channel_id=channel, sequence=sequence, log_time=log_time, publish_time=publish_time,
                          data=data[offset + MESSAGE_HEAD.size:offset + 9 + length])


MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""A message record up to its data: opcode, length, channel id, sequence, log time, publish time."""


def _message_index(stream, at: int) -> list[tuple[int, int]]:
    """The (log time [ns], offset in the uncompressed chunk) pairs of the message index record at ``at``."""
    stream.seek(at)
    opcode, length = struct.unpack("<BQ", stream.read(9))
    body = stream.read(length)
    if opcode != Opcode.MESSAGE_INDEX or len(body) != length:
        raise McapError(f"no message index at offset {at}")
    (size,) = struct.unpack_from("<I", body, 2)
    return list(struct.iter_unpack("<QQ", body[6:6 + size]))


def _chunk_data(chunk: Chunk) -> bytes:
    """The chunk's records, uncompressed and checked against its CRC."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "":
        data = chunk.data
    else:
        stream, size = get_chunk_data_stream(chunk)
        data = stream.read(size)
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError(f"chunk CRC mismatch ({len(data)} bytes)")
    return data


def _read_indexed(path: Path, wanted: set[str] | None, trials: set[int] | None, keep) -> Recording | None:
    """The file read through its summary; None when it has none (a truncated file) or a
    chunk it needs is damaged."""
    with open(path, "rb") as stream:
        summary = _summary(stream)
        if summary is None:
            return None
        reader = SeekingReader(stream)
        try:
            channels = summary.channels
            spans = None
            if trials is not None:
                specs = {i for i, c in channels.items() if c.topic == SPEC_TOPIC}
                spans = trial_spans(((m.log_time, int(json.loads(m.data)["trial"]))
                                     for m in _chunk_messages(stream, summary, specs, None)), trials)
            ids = {i for i, c in channels.items() if wanted is None or c.topic in wanted}
            schemas = {s.id: (s.name, json.loads(s.data)) for s in summary.schemas.values()}
            messages = [
                RecordedMessage(channels[m.channel_id].topic, *(schemas.get(channels[m.channel_id].schema_id) or ("", {})),
                                json.loads(m.data), m.log_time)
                for m in (_chunk_messages(stream, summary, ids, spans) if ids and spans != [] else ())
                if keep(channels[m.channel_id].topic, m.log_time)
            ]
            messages.sort(key=lambda m: m.log_time)
            return Recording(
                path=path,
                messages=messages,
                metadata={m.name: dict(m.metadata) for m in reader.iter_metadata()},
                schemas=dict(schemas.values()),
                complete=True,
                topics={c.topic for c in channels.values()},
                attachments=[RecordedAttachment(a.name, a.media_type, a.data, a.log_time)
                             for a in reader.iter_attachments()],
            )
        except (McapError, EOFError, ValueError, KeyError, struct.error, zstandard.ZstdError):
            return None


def _ends_finished(stream) -> bool:
    """True when the file ends with a footer record and the closing magic, as a finished one
    does; leaves the stream at its start."""
    stream.seek(0, os.SEEK_END)
    size = stream.tell()
    stream.seek(max(0, size - FOOTER_BYTES - len(MAGIC)))
    tail = stream.read(FOOTER_BYTES + len(MAGIC))
    stream.seek(0)
    return size >= 2 * len(MAGIC) + FOOTER_BYTES and tail[0] == Opcode.FOOTER and tail[-len(MAGIC):] == MAGIC


def _read_streamed(path: Path, wanted: set[str] | None, trials: set[int] | None, keep) -> Recording:
    """Every whole record of the file in order, up to the first damaged one."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoded: dict[int, tuple[str, dict]] = {}
    messages: list[RecordedMessage] = []
    specs: list[tuple[int, int]] = []
    metadata: dict[str, dict[str, str]] = {}
    attachments: list[RecordedAttachment] = []
    complete = False
    for record in _records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message) and record.channel_id in channels:
            channel = channels[record.channel_id]
            if trials is not None and channel.topic == SPEC_TOPIC:
                specs.append((record.log_time, int(json.loads(record.data)["trial"])))
            if wanted is not None and channel.topic not in wanted:
                continue
            if channel.schema_id not in decoded:
                schema = schemas.get(channel.schema_id)
                decoded[channel.schema_id] = (schema.name, json.loads(schema.data)) if schema else ("", {})
            messages.append(RecordedMessage(channel.topic, *decoded[channel.schema_id], json.loads(record.data),
                                            record.log_time))
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            attachments.append(RecordedAttachment(record.name, record.media_type, record.data, record.log_time))
        elif isinstance(record, Footer):
            complete = True
    if trials is not None:
        spans = trial_spans(specs, trials)
        messages = [m for m in messages if _within(m.log_time, spans)]
    messages = [m for m in messages if keep(m.topic, m.log_time)]
    messages.sort(key=lambda m: m.log_time)
    return Recording(
        path=path,
        messages=messages,
        metadata=metadata,
        schemas={s.name: json.loads(s.data) for s in schemas.values()},
        complete=complete,
        topics={c.topic for c in channels.values()},
        attachments=attachments,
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
    for attachment in recording.attachments:
        recorder.attach(attachment.name, attachment.data, attachment.media_type, attachment.log_time)
    for message in recording.messages:
        recorder.write(message.topic, message.data, message.log_time)
    recorder.close()
    os.replace(path, path.with_name(path.name + ".truncated"))
    os.replace(repaired, path)
    return read_recording(path)
