"""The shipped Foxglove layout: the structure of Foxglove's layout export, panels it knows,
and only topics and fields a campaign recording writes."""

import json
import re

from mcap.reader import make_reader

from rig.data.foxglove import layout, layout_text, panel_ids, referenced_topics
from rig.data.recording import CampaignRecorder

PANEL_ID = re.compile(r"^(Image|Plot|RosOut)![A-Za-z0-9]+$")
TIMESTAMP_METHODS = {"receiveTime", "headerStamp"}


def recorded_channels(tmp_path) -> dict[str, tuple[str, dict]]:
    """topic -> (schema name, schema) of the channels a campaign recording registers."""
    path = tmp_path / "c.mcap"
    CampaignRecorder(path).close()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {c.topic: (summary.schemas[c.schema_id].name, json.loads(summary.schemas[c.schema_id].data))
            for c in summary.channels.values()}


def mosaic_nodes(node):
    if isinstance(node, dict):
        yield node
        yield from mosaic_nodes(node["first"])
        yield from mosaic_nodes(node["second"])


def test_the_layout_has_the_structure_of_a_foxglove_layout_export():
    data = layout()
    assert {"configById", "layout", "globalVariables", "userNodes"} <= set(data)
    assert isinstance(data["globalVariables"], dict) and isinstance(data["userNodes"], dict)
    assert all(PANEL_ID.match(panel) for panel in data["configById"]), list(data["configById"])
    assert sorted(panel_ids(data["layout"])) == sorted(data["configById"])
    for node in mosaic_nodes(data["layout"]):
        assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    kinds = sorted(panel.split("!")[0] for panel in data["configById"])
    assert kinds == ["Image", "Plot", "Plot", "RosOut"]
    for panel, config in data["configById"].items():
        if panel.startswith("Plot!"):
            assert config["xAxisVal"] == "timestamp" and config["paths"]
            assert all(p["enabled"] and p["timestampMethod"] in TIMESTAMP_METHODS for p in config["paths"])


def test_every_topic_and_field_it_shows_is_one_the_recording_writes(tmp_path):
    channels = recorded_channels(tmp_path)
    data = layout()
    topics = referenced_topics(data)
    assert set(topics) == {"/camera/image", "/camera/annotations", "/tracking/capsule", "/supply/readback", "/log"}
    for topic, fields in topics.items():
        assert topic in channels, topic
        properties = channels[topic][1]["properties"]
        for field in fields:
            kinds = properties[field]["type"]
            assert {"number", "integer"} & set([kinds] if isinstance(kinds, str) else kinds), (topic, field)
    image = next(c["imageMode"] for p, c in data["configById"].items() if p.startswith("Image!"))
    assert channels[image["imageTopic"]][0] == "foxglove.CompressedImage"
    assert [channels[t][0] for t in image["annotations"]] == ["foxglove.ImageAnnotations"]
    assert all(setting["visible"] for setting in image["annotations"].values())
    log = next(c for p, c in data["configById"].items() if p.startswith("RosOut!"))
    assert channels[log["topicToRender"]][0] == "foxglove.Log"
    plotted = {f"{t}.{f}" for t, fs in topics.items() for f in fs}
    assert {"/tracking/capsule.x_mm", "/supply/readback.voltage_V", "/supply/readback.current_A"} == plotted


def test_runs_layout_writes_the_shipped_file(tmp_path, cli_in_process):
    run = cli_in_process("runs", "layout", tmp_path / "capsule-rig.json")
    assert run.returncode == 0, run.stderr
    assert "Import from file" in run.stdout
    assert json.loads((tmp_path / "capsule-rig.json").read_text()) == layout()
    printed = cli_in_process("runs", "layout")
    assert printed.returncode == 0 and printed.stdout == layout_text()
