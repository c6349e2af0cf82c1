
import threading

import pytest

from rig.data.recording import CampaignRecorder, read_recording, repair_recording, stamp
from rig.data.schemas import TOPICS
from rig.data.store import RunStore, UnknownCampaign, new_campaign_id, validate_campaign_id
from tests.recording_checks import assert_messages_match_their_schemas

DEAD_PID = 2**22 + 12345


def result(trial, status="ok"):
    return {
        "trial": trial, "setting": trial, "repeat": 0, "period_ms": 30.0, "duty": 0.8, "force_mN": 6.8,
        "actual_period_ms": 30.0, "actual_duty": 0.8, "voltage_V": 5.0, "velocity_mm_s": 4.0 + trial,
        "velocity_uncertainty_mm_s": 0.1, "model_velocity_mm_s": 5.0, "model_max_force_mN": 12.0,
        "model_impacting": False, "frames": 60, "frames_lost": 0, "window_start_s": 0.5, "window_end_s": 2.0, "status": status,
        "message": "", "started_s": 0.0, "finished_s": 2.0,
    }


def test_messages_round_trip_and_validate(tmp_path):
    path = tmp_path / "c.mcap"
    recorder = CampaignRecorder(path)
    recorder.metadata("software", {"capsule-rig": "0.1.0"})
    recorder.write("/trial/result", result(0), 10)
    recorder.write_image(b"\xff\xd8jpeg", 11)
    recorder.log(20, "hello", t_ns=12)
    recorder.close()
    recording = read_recording(path)
    assert recording.complete
    assert recording.topics == set(TOPICS)
    assert [m.topic for m in recording.messages] == ["/trial/result", "/camera/image", "/log"]
    assert_messages_match_their_schemas(recording)
    assert recording.metadata["software"] == {"capsule-rig": "0.1.0"}
    assert recording.on("/log")[0]["timestamp"] == stamp(12)


def test_truncated_file_keeps_every_flushed_trial(tmp_path):
    path = tmp_path / "c.mcap"
    recorder = CampaignRecorder(path, chunk_size=4096)
    for trial in range(3):
        recorder.write("/trial/result", result(trial), trial)
        recorder.flush()
    flushed = path.stat().st_size
    for i in range(200):
        recorder.log(20, "in progress " * 10, t_ns=100 + i)
    recorder._writer.flush()
    data = path.read_bytes()
    path.write_bytes(data[: flushed + (len(data) - flushed) // 2])
    recording = read_recording(path)
    assert not recording.complete
    assert [r["trial"] for r in recording.on("/trial/result")] == [0, 1, 2]
    repaired = repair_recording(path)
    assert repaired.complete and len(repaired.on("/trial/result")) == 3
    assert (tmp_path / "c.mcap.truncated").exists()


def test_store_index_and_reconcile_after_dead_runner(tmp_path):
    store = RunStore(tmp_path)
    cid = new_campaign_id("Fig 15a short!")
    assert validate_campaign_id(cid) == cid
    row = store.create_campaign(cid, "Fig 15a short!", "sim", {"name": "x"}, 3)
    assert row.state == "queued" and row.mcap_path.endswith("campaign.mcap")
    store.set_state(cid, "running")
    recorder = CampaignRecorder(row.mcap_path)
    for trial in range(2):
        recorder.write("/trial/result", result(trial), trial)
        recorder.flush()
        store.record_trial(cid, result(trial))
    recorder.write("/trial/result", result(2), 3)  # never flushed: lost with the crash
    with store._db() as db:
        db.execute("UPDATE campaigns SET pid = ? WHERE id = ?", (2**22 + 12345, cid))
    assert store.reconcile() == [cid]
    row = store.campaign(cid)
    assert row.state == "failed" and "2 completed trial(s) recovered" in row.message
    assert [t["trial"] for t in store.trials(cid)] == [0, 1]
    csv_text = store.export_csv(cid)
    assert csv_text.splitlines()[0].startswith("trial,setting,repeat,period_ms")
    assert len(csv_text.splitlines()) == 3


def test_ids_are_validated(tmp_path):
    store = RunStore(tmp_path)
    for bad in ["../etc", "x", "20261213T120000Z-a-zzzzzz"]:
        with pytest.raises(ValueError):
            store.campaign(bad)
    with pytest.raises(UnknownCampaign):
        store.campaign("20261213T120000Z-a-abcdef")


def killed_campaign(root):
    """A campaign whose runner was killed (-9) after two flushed trials, only one of them indexed."""
    store = RunStore(root)
    campaign_id = new_campaign_id("killed")
    row = store.create_campaign(campaign_id, "killed", "sim", {"name": "killed"}, 3)
    store.set_state(campaign_id, "running")
    recorder = CampaignRecorder(row.mcap_path)
    for trial in range(2):
        recorder.write("/trial/result", result(trial), trial)
        recorder.flush()
    store.record_trial(campaign_id, result(0))
    with store._db() as db:
        db.execute("UPDATE campaigns SET pid = ? WHERE id = ?", (DEAD_PID, campaign_id))
    return campaign_id


@pytest.mark.parametrize("read", [
    lambda store, cid: store.campaign(cid).state,
    lambda store, cid: store.campaigns()[0].state,
    lambda store, cid: len(store.trials(cid)),
])
def test_every_read_reconciles_a_dead_runner_first(tmp_path, read):
    campaign_id = killed_campaign(tmp_path)
    store = RunStore(tmp_path, create=False)
    assert read(store, campaign_id) in ("failed", 2)
    assert store.campaign(campaign_id).state == "failed" and [t["trial"] for t in store.trials(campaign_id)] == [0, 1]


def test_concurrent_readers_recover_a_dead_campaign_once(tmp_path):
    campaign_id = killed_campaign(tmp_path)
    seen, errors = [], []

    def reader():
        try:
            seen.append(RunStore(tmp_path, create=False).campaign(campaign_id).message)
        except Exception as error:  # noqa: BLE001 - any failure of a reader fails the test
            errors.append(error)

    threads = [threading.Thread(target=reader) for _ in range(6)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30)
    assert errors == [] and len(seen) == 6
    assert all("2 completed trial(s) recovered" in message for message in seen)
    folder = tmp_path / campaign_id
    assert sorted(p.name for p in folder.iterdir()) == ["campaign.mcap", "campaign.mcap.truncated"]


def test_an_index_written_before_the_delivered_force_columns_opens_and_records_them(tmp_path):
    import sqlite3

    from rig.data.store import RunStore

    folder = tmp_path / "old"
    RunStore(folder)
    with sqlite3.connect(folder / "index.sqlite") as db:
        for name in ("delivered_force_mN", "delivered_force_uncertainty_mN", "coil_time_constant_ms",
                     "model_steady_state_mm_s", "impacting_measured", "impacting_confidence"):
            db.execute(f"ALTER TABLE trials DROP COLUMN {name}")
    store = RunStore(folder)
    row = store.create_campaign("20261216T120000Z-old-abcdef", "old", "sim", {}, 1)
    store.record_trial(row.id, {"trial": 0, "setting": 0, "repeat": 0, "period_ms": 30.0, "duty": 0.8, "force_mN": 6.8,
                                "status": "ok", "delivered_force_mN": 7.1, "model_steady_state_mm_s": 4.9})
    [trial] = RunStore(folder, create=False).trials(row.id)
    assert trial["delivered_force_mN"] == 7.1 and trial["model_steady_state_mm_s"] == 4.9
    assert trial["coil_time_constant_ms"] is None
