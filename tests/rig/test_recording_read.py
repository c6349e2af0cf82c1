"""Reading a recording by topic and trial through its index: the chunks holding nothing asked
for are not read, and the answer is the one a whole read gives."""

import pytest
from mcap.reader import make_reader

from rig.data.recording import CampaignRecorder, read_recording

IMAGE = bytes(range(256)) * 64


def spec(trial: int) -> dict:
    return {"trial": trial, "setting": trial, "repeat": 0, "period_ms": 30.0, "duty": 0.8, "force_mN": 6.8, "cycles": 10,
            "duration_s": 1.0, "settle_s": 0.2, "rest_s": 0.0, "label": "", "voltage_V": 3.0, "current_limit_A": 1.0,
            "heat_J": 0.5}


def track(trial: int, k: int) -> dict:
    return {"trial": trial, "t_s": k / 30, "x_mm": 0.1 * k, "y_mm": 0.0, "confidence": 1.0, "uncertainty_mm": 0.01,
            "lost": False}


def campaign_file(path, trials: int = 3, frames: int = 40):
    """Each trial: its spec, camera frames (in chunks of their own), then its tracked frames."""
    recorder = CampaignRecorder(path, chunk_size=8192)
    t = 1_000_000_000
    for trial in range(trials):
        recorder.write("/trial/spec", spec(trial), t)
        for k in range(frames):
            recorder.write_image(IMAGE, t + 1000 + k)
        recorder.flush()
        for k in range(frames):
            recorder.write("/tracking/capsule", track(trial, k), t + 1000 + k)
        recorder.flush()
        t += 1_000_000
    recorder.close()
    return path


def camera_only_chunk(path) -> int:
    """The file offset of a chunk that holds camera frames and nothing else."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    image = next(i for i, c in summary.channels.items() if c.topic == "/camera/image")
    return next(c.chunk_start_offset for c in summary.chunk_indexes if set(c.message_index_offsets) == {image})


def damage(path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset + 200:offset + 260] = bytes(60)
    path.write_bytes(bytes(data))


def test_a_topic_read_gives_what_a_whole_read_gives_for_that_topic(tmp_path):
    path = campaign_file(tmp_path / "c.mcap")
    whole = read_recording(path)
    tracks = read_recording(path, ["/tracking/capsule"])
    assert tracks.complete and tracks.topics == whole.topics
    assert [m.data for m in tracks.messages] == whole.on("/tracking/capsule")
    assert [m.log_time for m in tracks.messages] == [m.log_time for m in whole.messages if m.topic == "/tracking/capsule"]
    assert tracks.schemas == whole.schemas


def test_chunks_of_camera_frames_are_not_read_when_no_frame_is_asked_for(tmp_path):
    path = campaign_file(tmp_path / "c.mcap")
    expected = read_recording(path, ["/tracking/capsule"]).messages
    damage(path, camera_only_chunk(path))
    tracks = read_recording(path, ["/tracking/capsule"])
    assert tracks.complete and [m.data for m in tracks.messages] == [m.data for m in expected]
    assert not read_recording(path).complete


def test_a_trial_read_keeps_the_messages_logged_from_its_spec_to_the_next(tmp_path):
    path = campaign_file(tmp_path / "c.mcap")
    whole = read_recording(path)
    some = read_recording(path, ["/tracking/capsule", "/trial/spec"], trials=[0, 2])
    assert [m.data for m in some.messages] == [m.data for m in whole.messages
                                               if m.topic in ("/tracking/capsule", "/trial/spec") and m.data["trial"] in (0, 2)]
    assert read_recording(path, ["/tracking/capsule"], trials=[7]).messages == []


def test_a_truncated_file_answers_a_topic_and_trial_read_alike(tmp_path):
    path = campaign_file(tmp_path / "c.mcap")
    finished = read_recording(path, ["/tracking/capsule"], trials=[1])
    data = path.read_bytes()
    path.write_bytes(data[:len(data) - 200])
    truncated = read_recording(path, ["/tracking/capsule"], trials=[1])
    assert not truncated.complete
    assert [m.data for m in truncated.messages] == [m.data for m in finished.messages]
    assert {m.data["trial"] for m in truncated.messages} == {1}


def test_a_thinned_read_keeps_the_first_message_of_each_topic_in_each_interval(tmp_path):
    path = campaign_file(tmp_path / "c.mcap", trials=2, frames=40)
    whole = read_recording(path, ["/tracking/capsule", "/trial/spec"])
    thinned = read_recording(path, ["/tracking/capsule", "/trial/spec"], thin_s=10e-9)
    expected, seen = [], set()
    for m in whole.messages:
        if (m.topic, m.log_time // 10) not in seen:
            seen.add((m.topic, m.log_time // 10))
            expected.append(m)
    assert len(expected) < len(whole.messages) // 2
    assert [(m.topic, m.log_time, m.data) for m in thinned.messages] == [(m.topic, m.log_time, m.data) for m in expected]
    data = path.read_bytes()
    path.write_bytes(data[:len(data) - 200])
    truncated = read_recording(path, ["/tracking/capsule", "/trial/spec"], trials=[1], thin_s=10e-9)
    assert [m.data for m in truncated.messages] == [m.data for m in expected if m.data["trial"] == 1]


def test_a_thinning_interval_must_be_positive(tmp_path):
    path = campaign_file(tmp_path / "c.mcap", trials=1, frames=2)
    for bad in (0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match=f"thin_s={bad}: allowed a finite number > 0 s"):
            read_recording(path, thin_s=bad)


def test_a_thinned_read_of_a_file_with_a_damaged_chunk_keeps_what_the_stream_holds(tmp_path):
    path = campaign_file(tmp_path / "c.mcap")
    whole = read_recording(path, ["/tracking/capsule"])
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    tracking = next(i for i, c in summary.channels.items() if c.topic == "/tracking/capsule")
    damage(path, [c.chunk_start_offset for c in summary.chunk_indexes if tracking in c.message_index_offsets][1])
    streamed = read_recording(path, ["/tracking/capsule"])
    thinned = read_recording(path, ["/tracking/capsule"], thin_s=1e-9)
    assert not thinned.complete and 0 < len(streamed.messages) < len(whole.messages)
    assert [m.data for m in thinned.messages] == [m.data for m in streamed.messages]
