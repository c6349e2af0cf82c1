"""An append-only bench CSV: notes, one header row, rows written and flushed as they are measured.

The file reads like any bench file (``# `` note lines, a unit-suffixed header,
:mod:`calibration.table`). One note line ``# plan: {...}`` holds the acquisition's
settings as JSON, so that ``--resume`` continues with the same plan. Every row is
flushed to the disk before the next reading, so an interruption loses nothing.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any

PLAN_PREFIX = "# plan: "


class DataLogError(Exception):
    """The file cannot be started or resumed; the message names the file and why."""


class DataLog:
    """The CSV at ``path`` opened for appending rows under ``header``; a context manager."""

    def __init__(self, path: Path, header: list[str], rows: list[dict[str, str]], plan: dict[str, Any]):
        self.path = path
        self.header = header
        self.rows = rows
        self.plan = plan
        self._stream = path.open("a", newline="", encoding="utf-8")

    @classmethod
    def create(cls, path: str | Path, header: list[str], plan: dict[str, Any], notes: list[str]) -> "DataLog":
        """A new file with ``notes``, the ``plan`` and ``header``; refuses to overwrite one."""
        path = Path(path)
        if path.exists():
            raise DataLogError(f"{path} exists: continue it with --resume {path}, or name a new file")
        lines = [f"# {note}" for note in notes] + [PLAN_PREFIX + json.dumps(plan, sort_keys=True)]
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(header)
        with path.open("x", encoding="utf-8") as stream:
            stream.write("\n".join(lines) + "\n" + buffer.getvalue())
            stream.flush()
            os.fsync(stream.fileno())
        return cls(path, header, [], plan)

    @classmethod
    def resume(cls, path: str | Path, header: list[str]) -> "DataLog":
        """The file at ``path`` written by :meth:`create` with this ``header``, its rows and plan."""
        path = Path(path)
        text = _read(path)
        plan = read_plan(path)
        data = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
        found = next(csv.reader(data[:1]), [])
        if found != header:
            raise DataLogError(f"{path}: cannot resume: header {','.join(found)!r} is not {','.join(header)!r}")
        if not text.endswith("\n"):
            raise DataLogError(f"{path}: cannot resume: the last row is incomplete (the file does not end with a "
                               f"new line); remove it and resume again")
        rows = [dict(zip(header, cells)) for cells in csv.reader(data[1:])]
        return cls(path, header, rows, plan)

    def append(self, row: dict[str, Any]) -> None:
        """Write one row (cells by header name) and flush it to the disk."""
        self.extend([row])

    def extend(self, rows: list[dict[str, Any]]) -> None:
        """Write ``rows`` (cells by header name; floats to 10 significant digits), then flush
        them to the disk once."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        for row in rows:
            cells = [f"{row[name]:.10g}" if isinstance(row[name], float) else str(row[name]) for name in self.header]
            writer.writerow(cells)
            self.rows.append(dict(zip(self.header, cells)))
        self._stream.write(buffer.getvalue())
        self._stream.flush()
        os.fsync(self._stream.fileno())

    def note(self, text: str) -> None:
        """Append a ``# `` note line (skipped by the fits)."""
        self._stream.write(f"# {text}\n")
        self._stream.flush()

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> "DataLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataLogError(f"{path}: cannot resume: {exc.strerror or exc}") from exc


def read_plan(path: str | Path) -> dict[str, Any]:
    """The plan stored in the ``# plan:`` line of the file at ``path``."""
    path = Path(path)
    lines = [line for line in _read(path).splitlines() if line.startswith(PLAN_PREFIX)]
    if not lines:
        raise DataLogError(f"{path}: cannot resume: no '{PLAN_PREFIX.strip()}' line (not written by --acquire)")
    try:
        return json.loads(lines[0][len(PLAN_PREFIX):])
    except json.JSONDecodeError as exc:
        raise DataLogError(f"{path}: cannot resume: the plan line is not JSON ({exc})") from exc
