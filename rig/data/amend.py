"""Attachments added to a finished MCAP file in place, as ``mcap add attachment`` does.

The attachment is written over the file's data-end record, then a new data end, the
summary again (its schemas, channels, statistics, chunk and metadata indexes, the attachment
indexes with the new one) with its offsets, and the footer. The data before the old data
end is not touched. A crash part-way leaves a file without its footer, which
:func:`rig.data.recording.read_recording` streams and :func:`rig.data.recording.repair_recording`
closes again, the attachment included once it was written whole.
"""

from __future__ import annotations

import os
import struct
import time
import zlib
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, AttachmentIndex, DataEnd, Footer, Statistics, SummaryOffset
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC

DATA_END_BYTES = 1 + 8 + 4
"""A data-end record: opcode, length, data-section CRC."""
FOOTER_BYTES = 1 + 8 + 8 + 8 + 4


class NotFinished(ValueError):
    """The file has no summary to amend: it was never closed (repair it first)."""


def attach_to_finished(path: str | Path, name: str, data: bytes, media_type: str = "application/json",
                       t_ns: int | None = None) -> None:
    """Add the attachment ``name`` (``data``, ``media_type``; created and logged at ``t_ns`` [ns
    since the epoch], now when omitted) to the finished MCAP file ``path``, in place."""
    t_ns = time.time_ns() if t_ns is None else int(t_ns)
    with open(path, "r+b") as stream:
        footer = _footer(stream)
        summary = SeekingReader(stream).get_summary()
        if summary is None or footer.summary_start == 0:
            raise NotFinished(f"{path} has no summary section")
        data_end_at = footer.summary_start - DATA_END_BYTES
        stream.seek(data_end_at)
        head = stream.read(DATA_END_BYTES)
        if head[0] != Opcode.DATA_END:
            raise NotFinished(f"{path}: no data-end record before its summary")
        (data_crc,) = struct.unpack("<I", head[9:13])

        added = RecordBuilder()
        Attachment(create_time=t_ns, log_time=t_ns, name=name, media_type=media_type, data=data).write(added)
        summary.attachment_indexes.append(AttachmentIndex(
            offset=data_end_at, length=added.count, create_time=t_ns, log_time=t_ns, data_size=len(data), name=name,
            media_type=media_type))
        extension = added.end()
        if summary.statistics is not None:
            summary.statistics.attachment_count += 1
        ending = RecordBuilder()
        DataEnd(zlib.crc32(extension, data_crc) if data_crc else 0).write(ending)
        extension += ending.end()

        stream.seek(data_end_at)
        stream.write(extension)
        stream.write(_summary_section(summary, data_end_at + len(extension), footer.summary_crc != 0))
        stream.truncate()
        stream.flush()
        os.fsync(stream.fileno())


def _footer(stream) -> Footer:
    """The file's footer; leaves the stream at its start."""
    stream.seek(-(FOOTER_BYTES + len(MCAP0_MAGIC)), os.SEEK_END)
    tail = stream.read(FOOTER_BYTES + len(MCAP0_MAGIC))
    stream.seek(0)
    if tail[0] != Opcode.FOOTER or tail[FOOTER_BYTES:] != MCAP0_MAGIC:
        raise NotFinished("the file does not end with a footer and the closing magic")
    start, offsets_start, crc = struct.unpack("<QQI", tail[9:FOOTER_BYTES])
    return Footer(summary_start=start, summary_offset_start=offsets_start, summary_crc=crc)


def _summary_section(summary: Summary, start: int, with_crc: bool) -> bytes:
    """The summary section, its summary offsets, the footer and the closing magic, for a
    summary beginning at file offset ``start``."""
    builder = RecordBuilder()
    offsets = []
    groups = (
        (Opcode.SCHEMA, list(summary.schemas.values())),
        (Opcode.CHANNEL, list(summary.channels.values())),
        (Opcode.STATISTICS, [summary.statistics] if isinstance(summary.statistics, Statistics) else []),
        (Opcode.CHUNK_INDEX, summary.chunk_indexes),
        (Opcode.ATTACHMENT_INDEX, summary.attachment_indexes),
        (Opcode.METADATA_INDEX, summary.metadata_indexes),
    )
    for opcode, records in groups:
        if not records:
            continue
        group_start = builder.count
        for record in records:
            record.write(builder)
        offsets.append(SummaryOffset(group_opcode=opcode, group_start=start + group_start,
                                     group_length=builder.count - group_start))
    offsets_start = start + builder.count
    for offset in offsets:
        offset.write(builder)
    section = builder.end()
    crc = 0
    if with_crc:
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, start, offsets_start), zlib.crc32(section))
    closing = RecordBuilder()
    Footer(summary_start=start, summary_offset_start=offsets_start, summary_crc=crc).write(closing)
    return section + closing.end() + MCAP0_MAGIC
