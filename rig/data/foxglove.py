"""The Foxglove layout shipped with capsule-rig (``foxglove_layout.json``, Foxglove's layout
export format): the camera with the tracked capsule drawn from ``/camera/annotations``, plots
of ``/tracking/capsule`` x and ``/supply/readback``, and the campaign log.

In Foxglove: Layouts → Import from file… with this file, then open a campaign's ``.mcap``.
``capsule-rig runs layout FILE`` writes it out.
"""

from __future__ import annotations

import json
from importlib import resources

LAYOUT_RESOURCE = "foxglove_layout.json"


def layout_text() -> str:
    """The layout file's text (JSON)."""
    return resources.files("rig.data").joinpath(LAYOUT_RESOURCE).read_text(encoding="utf-8")


def layout() -> dict:
    """The layout: ``configById`` (panel id ``Type!name`` -> its settings), ``layout`` (the
    mosaic tree of panel ids), ``globalVariables``, ``userNodes``, ``playbackConfig``."""
    return json.loads(layout_text())


def panel_ids(node) -> list[str]:
    """The panel ids of a mosaic tree (a panel id, or ``first``/``second`` subtrees), left to right."""
    if isinstance(node, str):
        return [node]
    return panel_ids(node["first"]) + panel_ids(node["second"])


def referenced_topics(data: dict) -> dict[str, set[str]]:
    """Every topic the layout's panels read, with the message fields its plots take from it."""
    topics: dict[str, set[str]] = {}
    for panel_id, config in data["configById"].items():
        kind = panel_id.split("!", 1)[0]
        if kind == "Image":
            image = config["imageMode"]
            for topic in [image["imageTopic"], *image.get("annotations", {})]:
                topics.setdefault(topic, set())
        elif kind == "Plot":
            for path in config["paths"]:
                topic, _, field = path["value"].partition(".")
                topics.setdefault(topic, set()).add(field)
        elif kind == "RosOut":
            topics.setdefault(config["topicToRender"], set())
    return topics
