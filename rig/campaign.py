"""Everything a campaign needs, put together: rig, store, tracker, model, report, engine.

Shared by the command line and the REST API so both run campaigns the same way.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from rig.assemble import build_rig
from rig.data.amend import NotFinished, attach_to_finished
from rig.data.compare import build_report
from rig.data.recording import REPORT_SUMMARY_ATTACHMENT
from rig.config import RigConfig
from rig.ports.prediction import ModelPredictor
from rig.ports.rig import Rig
from rig.engine.runner import CampaignEngine
from rig.data.store import RunStore, default_data_dir
from rig.ports.tracker import VideoTracker

log = logging.getLogger(__name__)


@dataclass
class Session:
    """A connected rig with its engine; close it to release the instruments."""

    rig: Rig
    store: RunStore
    engine: CampaignEngine
    predictor: ModelPredictor

    def close(self) -> None:
        self.rig.close()

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def report_and_attach(store: RunStore, campaign_id: str, predictor: ModelPredictor) -> str:
    """Make the campaign's report and attach its ``summary.json`` to the finished recording
    (:data:`rig.data.recording.REPORT_SUMMARY_ATTACHMENT`); returns the report's index.html."""
    index = build_report(store, campaign_id, predictor)
    mcap_path = Path(store.campaign(campaign_id).mcap_path)
    if mcap_path.is_file():
        try:
            attach_to_finished(mcap_path, REPORT_SUMMARY_ATTACHMENT, (index.parent / "summary.json").read_bytes())
        except NotFinished as error:
            log.warning("the report summary was not attached to the recording: %s", error)
    return str(index)


def open_session(kind: str, config: RigConfig, data_dir: str | Path | None = None) -> Session:
    """Connect the rig (``sim`` or ``bench``) and build its engine over the data folder
    (default :func:`rig.data.store.default_data_dir`)."""
    store = RunStore(default_data_dir() if data_dir is None else data_dir)
    store.reconcile()
    rig = build_rig(kind, config)
    try:
        predictor = ModelPredictor(rig.model_params)
        tracker = VideoTracker(marker_mm=float(rig.description.get("marker_mm", 10.0)))
        engine = CampaignEngine(rig, store, tracker, predictor,
                                report=lambda campaign_id: report_and_attach(store, campaign_id, predictor))
    except BaseException:
        rig.close()
        raise
    return Session(rig, store, engine, predictor)
