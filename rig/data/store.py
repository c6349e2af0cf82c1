"""The run index: a SQLite database of campaigns and their trials beside the MCAP files.

Layout of a data folder::

    DATA/index.sqlite
    DATA/<campaign id>/campaign.mcap
    DATA/<campaign id>/report/index.html, *.png, results.csv

Every write is its own transaction (WAL journal), so the index stays consistent when the
process is killed. :meth:`RunStore.reconcile` closes campaigns whose process died: their
MCAP file is repaired and the index is rebuilt from the trials it holds. Every read
reconciles first (one query when no runner has died), so no reader sees a dead
campaign as running. A store opened with ``create=False`` (the reading commands) needs
an existing data folder and creates nothing in it.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import os
import re
import secrets
import sqlite3
import time
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator

from rig.data.records import TrialResult, sql_columns

DATA_ENV = "CAPSULE_RIG_DATA"
RECONCILE_LOCK = ".reconcile.lock"
CAMPAIGN_ID = re.compile(r"^[0-9]{8}T[0-9]{6}Z-[a-z0-9][a-z0-9-]{0,40}-[0-9a-f]{6}$")
STATES = ("queued", "running", "paused", "completed", "failed", "aborted")
FINAL_STATES = ("completed", "failed", "aborted")
OPEN_STATES = tuple(state for state in STATES if state not in FINAL_STATES)

TRIAL_COLUMNS = sql_columns(TrialResult)
RESULT_COLUMNS = tuple(TRIAL_COLUMNS)
BOOLEAN_COLUMNS = tuple(name for name, field in TrialResult.model_fields.items() if field.annotation in (bool, bool | None))

_TRIAL_COLUMNS_SQL = ",\n    ".join(f"{name} {kind}" for name, kind in TRIAL_COLUMNS.items())
_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS campaigns (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    rig TEXT NOT NULL,
    state TEXT NOT NULL,
    message TEXT NOT NULL DEFAULT '',
    plan_json TEXT NOT NULL,
    trials_planned INTEGER NOT NULL,
    created_at REAL NOT NULL,
    finished_at REAL,
    pid INTEGER,
    mcap_path TEXT NOT NULL,
    report_path TEXT,
    outcome_json TEXT
);
CREATE TABLE IF NOT EXISTS trials (
    campaign_id TEXT NOT NULL REFERENCES campaigns(id),
    {_TRIAL_COLUMNS_SQL},
    PRIMARY KEY (campaign_id, trial)
);
"""


def default_data_dir() -> Path:
    """The data folder: ``$CAPSULE_RIG_DATA``, else ``./runs``."""
    return Path(os.environ.get(DATA_ENV, "runs"))


class UnknownCampaign(KeyError):
    """No campaign with that id in the index."""

    def __str__(self) -> str:
        return f"no campaign {self.args[0]!r} in the run index"


class NoDataFolder(FileNotFoundError):
    """A data folder opened for reading that does not exist."""

    def __init__(self, root: Path) -> None:
        super().__init__(f"no data folder at {root} (nothing was recorded there; a campaign run creates it)")
        self.root = root


def new_campaign_id(name: str, now: float | None = None) -> str:
    """A sortable, path-safe id: UTC time, the plan's name as a slug, 6 random hex digits."""
    when = datetime.fromtimestamp(time.time() if now is None else now, tz=timezone.utc)
    slug = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")[:40].rstrip("-") or "campaign"
    return f"{when:%Y%m%dT%H%M%SZ}-{slug}-{secrets.token_hex(3)}"


def validate_campaign_id(campaign_id: str) -> str:
    """The id itself when well formed; ``ValueError`` otherwise (ids are never joined into paths unchecked)."""
    if not isinstance(campaign_id, str) or not CAMPAIGN_ID.match(campaign_id):
        raise ValueError(f"campaign id {campaign_id!r} is not of the form YYYYMMDDTHHMMSSZ-name-xxxxxx")
    return campaign_id


@dataclass(frozen=True)
class CampaignRow:
    """One campaign as the index holds it; ``created_at`` and ``finished_at`` in seconds since the epoch."""

    id: str
    name: str
    rig: str
    state: str
    message: str
    plan: dict
    trials_planned: int
    created_at: float
    finished_at: float | None
    pid: int | None
    mcap_path: str
    report_path: str | None
    outcome: dict
    """What an adaptive plan concluded (``optimum`` or ``boundary``); empty for a grid."""

    def to_json(self) -> dict:
        """Every field, as a JSON-ready mapping."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _pid_alive(pid: int | None) -> bool:
    """True when a process with that id exists (one owned by another user counts)."""
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


class RunStore:
    """The data folder: campaign directories and the SQLite index. Safe to share between threads.

    ``create`` False opens an existing folder (:class:`NoDataFolder` otherwise) without
    creating anything in it: a folder without an index reads as holding no campaigns, and
    no campaign can be registered.
    """

    def __init__(self, root: str | Path, create: bool = True):
        self.root = Path(root)
        self.index_path = self.root / "index.sqlite"
        self.create = create
        if not create:
            if not self.root.is_dir():
                raise NoDataFolder(self.root)
            return
        self.root.mkdir(parents=True, exist_ok=True)
        with self._db() as db:
            db.executescript(_SCHEMA)
            if "outcome_json" not in {row[1] for row in db.execute("PRAGMA table_info(campaigns)")}:
                db.execute("ALTER TABLE campaigns ADD COLUMN outcome_json TEXT")
            present = {row[1] for row in db.execute("PRAGMA table_info(trials)")}
            for name, kind in TRIAL_COLUMNS.items():
                if name not in present:
                    db.execute(f"ALTER TABLE trials ADD COLUMN {name} {kind}")

    def _connect(self) -> sqlite3.Connection:
        if self.create:
            return sqlite3.connect(self.index_path, timeout=30)
        if not self.index_path.exists():
            db = sqlite3.connect(":memory:")
            db.executescript(_SCHEMA)
            return db
        return sqlite3.connect(f"{self.index_path.resolve().as_uri()}?mode=rw", uri=True, timeout=30)

    @contextmanager
    def _db(self) -> Iterator[sqlite3.Connection]:
        db = self._connect()
        db.row_factory = sqlite3.Row
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")
        try:
            with db:
                yield db
        finally:
            db.close()

    def campaign_dir(self, campaign_id: str) -> Path:
        """The folder of a campaign (its id validated first)."""
        return self.root / validate_campaign_id(campaign_id)

    def create_campaign(self, campaign_id: str, name: str, rig: str, plan: dict, trials_planned: int) -> CampaignRow:
        """Register a new campaign in state ``queued``."""
        if not self.create:
            raise PermissionError(f"the data folder {self.root} is open for reading; campaigns are registered by a store that may create")
        folder = self.campaign_dir(campaign_id)
        folder.mkdir(parents=True, exist_ok=False)
        with self._db() as db:
            db.execute(
                "INSERT INTO campaigns (id, name, rig, state, plan_json, trials_planned, created_at, pid, mcap_path)"
                " VALUES (?, ?, ?, 'queued', ?, ?, ?, ?, ?)",
                (campaign_id, name, rig, json.dumps(plan), trials_planned, time.time(), os.getpid(),
                 str(folder / "campaign.mcap")),
            )
        return self.campaign(campaign_id)

    def set_state(self, campaign_id: str, state: str, message: str = "") -> None:
        """Move a campaign to ``state``; final states stamp the finish time."""
        if state not in STATES:
            raise ValueError(f"state {state!r} is not one of {', '.join(STATES)}")
        finished = time.time() if state in FINAL_STATES else None
        with self._db() as db:
            db.execute(
                "UPDATE campaigns SET state = ?, message = ?, finished_at = ? WHERE id = ?",
                (state, message, finished, campaign_id),
            )

    def set_report(self, campaign_id: str, report_path: str | Path) -> None:
        """Record where the campaign's comparison report was written."""
        with self._db() as db:
            db.execute("UPDATE campaigns SET report_path = ? WHERE id = ?", (str(report_path), campaign_id))

    def set_outcome(self, campaign_id: str, outcome: dict) -> None:
        """Record what the campaign's plan concluded (``optimum`` or ``boundary``)."""
        with self._db() as db:
            db.execute("UPDATE campaigns SET outcome_json = ? WHERE id = ?", (json.dumps(outcome), campaign_id))

    def record_trial(self, campaign_id: str, result: TrialResult | dict) -> None:
        """Insert or replace one trial's result row (a ``/trial/result`` record or its fields)."""
        record = result if isinstance(result, TrialResult) else TrialResult.model_validate(result)
        row = record.model_dump()
        names = ", ".join(RESULT_COLUMNS)
        marks = ", ".join("?" for _ in RESULT_COLUMNS)
        with self._db() as db:
            db.execute(
                f"INSERT OR REPLACE INTO trials (campaign_id, {names}) VALUES (?, {marks})",
                (campaign_id, *(row[n] for n in RESULT_COLUMNS)),
            )

    def campaign(self, campaign_id: str) -> CampaignRow:
        """One campaign; :class:`UnknownCampaign` when absent."""
        validate_campaign_id(campaign_id)
        self.reconcile()
        with self._db() as db:
            row = db.execute("SELECT * FROM campaigns WHERE id = ?", (campaign_id,)).fetchone()
        if row is None:
            raise UnknownCampaign(campaign_id)
        return self._row(row)

    def campaigns(self, limit: int = 100) -> list[CampaignRow]:
        """The most recent campaigns first."""
        self.reconcile()
        with self._db() as db:
            rows = db.execute("SELECT * FROM campaigns ORDER BY created_at DESC LIMIT ?", (limit,)).fetchall()
        return [self._row(r) for r in rows]

    def trials(self, campaign_id: str) -> list[dict]:
        """A campaign's recorded trials in run order, as ``/trial/result``-shaped dicts."""
        validate_campaign_id(campaign_id)
        self.reconcile()
        with self._db() as db:
            rows = db.execute(
                "SELECT * FROM trials WHERE campaign_id = ? ORDER BY trial", (campaign_id,)
            ).fetchall()
        out = []
        for r in rows:
            item = {name: r[name] for name in RESULT_COLUMNS}
            for name in BOOLEAN_COLUMNS:
                item[name] = None if item[name] is None else bool(item[name])
            out.append(item)
        return out

    def export_csv(self, campaign_id: str) -> str:
        """The trials of a campaign as CSV text (header row with units in the names)."""
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=RESULT_COLUMNS, lineterminator="\n")
        writer.writeheader()
        for trial in self.trials(campaign_id):
            writer.writerow(trial)
        return buffer.getvalue()

    def reconcile(self) -> list[str]:
        """Close every campaign left open by a process that no longer runs.

        Its MCAP file is repaired (whole messages kept), the trials index is rebuilt from
        the ``/trial/result`` messages the file holds, and the campaign is marked failed.
        Readers in other threads and processes reconcile one at a time. Returns the ids
        that were closed.
        """
        if not self._dead_campaigns():
            return []
        with self._reconcile_lock():
            return [self._close_dead(row) for row in self._dead_campaigns()]

    def _dead_campaigns(self) -> list[CampaignRow]:
        """Open campaigns whose runner process has ended."""
        marks = ", ".join("?" for _ in OPEN_STATES)
        with self._db() as db:
            rows = db.execute(f"SELECT * FROM campaigns WHERE state IN ({marks})", OPEN_STATES).fetchall()
        return [row for row in map(self._row, rows) if row.pid != os.getpid() and not _pid_alive(row.pid)]

    @contextmanager
    def _reconcile_lock(self) -> Iterator[None]:
        with open(self.root / RECONCILE_LOCK, "a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            yield

    def _close_dead(self, row: CampaignRow) -> str:
        from rig.data.recording import repair_recording

        path = Path(row.mcap_path)
        kept = 0
        if path.exists() and path.stat().st_size > 0:
            results = repair_recording(path).on("/trial/result")
            for result in results:
                self.record_trial(row.id, result)
            kept = len(results)
        self.set_state(
            row.id, "failed",
            f"interrupted: the runner (pid {row.pid}) ended without closing the campaign; "
            f"{kept} completed trial(s) recovered",
        )
        return row.id

    @staticmethod
    def _row(row: sqlite3.Row) -> CampaignRow:
        return CampaignRow(
            id=row["id"], name=row["name"], rig=row["rig"], state=row["state"], message=row["message"],
            plan=json.loads(row["plan_json"]), trials_planned=row["trials_planned"], created_at=row["created_at"],
            finished_at=row["finished_at"], pid=row["pid"], mcap_path=row["mcap_path"], report_path=row["report_path"],
            outcome=json.loads(row["outcome_json"]) if "outcome_json" in row.keys() and row["outcome_json"] else {},
        )
