"""A recorded campaign compared with the model: what the report, the REST API and
``capsule-rig runs compare`` share. The calibration is the one recorded with the campaign
(its model parameters and the uncertainties the calibration file stated), or another file."""

from __future__ import annotations

from pathlib import Path

from calibration import CalibrationFile
from rig.data.agreement import DRAWS, Agreement, Calibration, compare_with_model
from rig.data.recording import first_message
from rig.data.store import RunStore
from sim_bench.params import ModelParams


def recorded_calibration(mcap_path: str | Path) -> Calibration:
    """The model parameters and the stated uncertainties and spreads the campaign ran with."""
    config = first_message(mcap_path, "/rig/config") or {}
    params = ModelParams(**config["model_params"]) if config.get("model_params") else ModelParams()
    rows = (config.get("calibration") or {}).get("values") or []
    fields = ModelParams.model_fields
    return Calibration(
        params,
        {row["name"]: float(row["uncertainty"]) for row in rows if row["name"] in fields and row.get("uncertainty")},
        {row["name"]: float(row["spread"]) for row in rows if row["name"] in fields and row.get("spread")},
    )


def file_calibration(path: str | Path) -> Calibration:
    """The model parameters, uncertainties and spreads of a calibration file."""
    calibration = CalibrationFile.load(path)
    rows = calibration.rows()
    fields = ModelParams.model_fields
    return Calibration(
        calibration.model_params(),
        {row["name"]: float(row["uncertainty"]) for row in rows if row["name"] in fields and row.get("uncertainty")},
        {row["name"]: float(row["spread"]) for row in rows if row["name"] in fields and row.get("spread")},
    )


def compare_campaign(store: RunStore, campaign_id: str, calibration: str | Path | None = None, draws: int = DRAWS) -> Agreement:
    """The campaign's recorded trials against the model (``calibration``: another
    calibration file; its coil values do not change the recorded delivered forces)."""
    row = store.campaign(campaign_id)
    if calibration is None and not Path(row.mcap_path).is_file():
        raise ValueError(f"campaign {campaign_id} has no recording to take its calibration from; "
                         "name the calibration to compare with (--calibration FILE)")
    chosen = file_calibration(calibration) if calibration is not None else recorded_calibration(row.mcap_path)
    return compare_with_model(store.trials(campaign_id), chosen, draws)
