"""The plan, the calibration and the report summary travel with the MCAP file as attachments,
read back with mcap's own readers."""

import json
import struct
import zlib

from mcap.reader import NonSeekingReader, make_reader
from mcap.opcode import Opcode
from mcap.records import Footer

from rig.data.amend import attach_to_finished
from rig.data.recording import (CALIBRATION_ATTACHMENT, PLAN_ATTACHMENT, REPORT_SUMMARY_ATTACHMENT, CampaignRecorder,
                                read_recording, repair_recording)
from rig.data.records import CampaignStart
from rig.data.store import RunStore
from rig.engine.plan import parse_plan
from rig.engine.runner import CampaignEngine
from tests.rig.engine_fakes import FakeBench
from tests.rig.test_recording_store import result


def start_record(calibration_file=None) -> CampaignStart:
    return CampaignStart(
        campaign="c1", plan_name="p", rig="sim", instruments={}, limits={}, model_params={}, trials=1,
        calibration={"coil": {"resistance_ohm": 4.0}, "file": None if calibration_file is None else str(calibration_file),
                     "values": [{"name": "k", "value": 62.2, "uncertainty": 0.4}]},
        plan={"name": "p", "grid": {"period_ms": [30.0, 40.0]}},
    )


def attachments(path) -> dict[str, tuple[str, bytes]]:
    """name -> (media type, data), through the file's attachment index."""
    with open(path, "rb") as f:
        return {a.name: (a.media_type, a.data) for a in make_reader(f).iter_attachments()}


def recorded(path, calibration_file=None):
    recorder = CampaignRecorder(path, chunk_size=4096)
    recorder.attach_campaign(start_record(calibration_file))
    for trial in range(3):
        recorder.write("/trial/result", result(trial), 1000 + trial)
        recorder.write_image(bytes(range(256)) * 40, 1500 + trial)
        recorder.flush()
    recorder.close()
    return path


def test_the_plan_and_the_calibration_are_attached_at_the_start(tmp_path):
    calibration_file = tmp_path / "bench-cal.json"
    calibration_file.write_text('{"version": 3, "values": {}}')
    path = recorded(tmp_path / "c.mcap", calibration_file)
    found = attachments(path)
    assert json.loads(found[PLAN_ATTACHMENT][1]) == {"name": "p", "grid": {"period_ms": [30.0, 40.0]}}
    assert json.loads(found[CALIBRATION_ATTACHMENT][1])["values"][0] == {"name": "k", "value": 62.2, "uncertainty": 0.4}
    assert found["calibration-file/bench-cal.json"] == ("application/json", calibration_file.read_bytes())
    assert read_recording(path).attachment(PLAN_ATTACHMENT) == found[PLAN_ATTACHMENT][1]


def test_without_a_calibration_file_only_the_calibration_in_force_is_attached(tmp_path):
    found = attachments(recorded(tmp_path / "c.mcap"))
    assert set(found) == {PLAN_ATTACHMENT, CALIBRATION_ATTACHMENT}


def _summary_crc_holds(path) -> bool:
    """The footer's summary CRC against the file's bytes, as the MCAP specification defines it:
    every byte from the summary's start up to the footer's summary offset start field."""
    data = path.read_bytes()
    footer_at = len(data) - 8 - 29
    start, offsets_start, crc = struct.unpack("<QQI", data[footer_at + 9:footer_at + 29])
    return crc == zlib.crc32(data[start:footer_at + 25])


def _offset_groups(path) -> list[tuple[int, int]]:
    """(the opcode each summary offset names, the opcode found where it points)."""
    data = path.read_bytes()
    footer = Footer(*struct.unpack("<QQI", data[len(data) - 8 - 20:len(data) - 8]))
    groups, at = [], footer.summary_offset_start
    while at < len(data) - 8 - 29:
        _, length = struct.unpack("<BQ", data[at:at + 9])
        group_opcode, group_start, _ = struct.unpack("<BQQ", data[at + 9:at + 9 + length])
        groups.append((group_opcode, data[group_start]))
        at += 9 + length
    return groups


def test_an_attachment_added_to_a_finished_file_reads_back_with_the_index_and_streamed(tmp_path):
    path = recorded(tmp_path / "c.mcap")
    before = read_recording(path)
    assert _summary_crc_holds(path)
    attach_to_finished(path, REPORT_SUMMARY_ATTACHMENT, b'{"trials_ok": 3}', t_ns=5000)
    found = attachments(path)
    assert found[REPORT_SUMMARY_ATTACHMENT] == ("application/json", b'{"trials_ok": 3}')
    assert set(found) == {PLAN_ATTACHMENT, CALIBRATION_ATTACHMENT, REPORT_SUMMARY_ATTACHMENT}
    with open(path, "rb") as f:
        streamed = {a.name: a.data for a in NonSeekingReader(f, validate_crcs=True).iter_attachments()}
    assert streamed[REPORT_SUMMARY_ATTACHMENT] == b'{"trials_ok": 3}'
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.attachment_count == 3
    assert _summary_crc_holds(path)
    groups = _offset_groups(path)
    assert all(named == found for named, found in groups)
    assert {named for named, _ in groups} == {Opcode.SCHEMA, Opcode.CHANNEL, Opcode.STATISTICS, Opcode.CHUNK_INDEX,
                                             Opcode.ATTACHMENT_INDEX}
    after = read_recording(path)
    assert after.complete and [m.data for m in after.messages] == [m.data for m in before.messages]
    assert after.attachment(REPORT_SUMMARY_ATTACHMENT) == b'{"trials_ok": 3}'


def test_a_crash_while_amending_keeps_the_messages_and_the_written_attachment(tmp_path):
    path = recorded(tmp_path / "c.mcap")
    messages = [m.data for m in read_recording(path).messages]
    attach_to_finished(path, REPORT_SUMMARY_ATTACHMENT, b'{"trials_ok": 3}')
    with open(path, "rb") as f:
        index = [a for a in make_reader(f).get_summary().attachment_indexes if a.name == REPORT_SUMMARY_ATTACHMENT][0]
    path.write_bytes(path.read_bytes()[:index.offset + index.length + 5])
    torn = read_recording(path)
    assert not torn.complete and [m.data for m in torn.messages] == messages
    repaired = repair_recording(path)
    assert repaired.complete and repaired.attachment(REPORT_SUMMARY_ATTACHMENT) == b'{"trials_ok": 3}'
    assert set(attachments(path)) == {PLAN_ATTACHMENT, CALIBRATION_ATTACHMENT, REPORT_SUMMARY_ATTACHMENT}


def test_a_campaign_attaches_its_plan_and_calibration(tmp_path):
    bench = FakeBench(lambda period, duty: 4e-3)
    engine = CampaignEngine(bench.rig, RunStore(tmp_path / "data"), bench.tracker, bench.predictor)
    plan = parse_plan({"name": "attached", "defaults": {"duty": 0.8, "force_mN": 6.8, "duration_s": 0.1, "settle_s": 0.02,
                                                        "rest_s": 0.0}, "grid": {"period_ms": [30.0]}})
    status = engine.run(plan)
    found = attachments(status.mcap_path)
    assert json.loads(found[PLAN_ATTACHMENT][1]) == plan.model_dump(mode="json")
    assert json.loads(found[CALIBRATION_ATTACHMENT][1]) == bench.rig.description.get("calibration", {})
