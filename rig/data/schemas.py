"""JSON schemas of every MCAP topic a campaign records (jsonschema draft 2020-12).

Camera frames and logs use Foxglove's well-known schemas so Foxglove opens the file with
no set-up; every other topic is a :mod:`rig.data.records` class and has its schema, named
``capsule_rig.<Name>``.
"""

from __future__ import annotations

from rig.data.records import RECORDS, json_schema

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
    "required": ["sec", "nsec"],
}

FOXGLOVE_COMPRESSED_IMAGE = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of image"},
        "frame_id": {"type": "string", "description": "Frame of reference for the image."},
        "data": {"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
        "format": {"type": "string", "description": "Image format: jpeg, png, webp or avif"},
    },
    "required": ["timestamp", "frame_id", "data", "format"],
}

FOXGLOVE_LOG = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of log message"},
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}

TOPICS: dict[str, dict] = {
    **{record.TOPIC: json_schema(record) for record in RECORDS},
    "/camera/image": FOXGLOVE_COMPRESSED_IMAGE,
    "/log": FOXGLOVE_LOG,
}

REQUIRED_TOPICS = tuple(t for t in TOPICS if not t.startswith(("/twin/", "/control/")))
