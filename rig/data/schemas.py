"""JSON schemas of every MCAP topic a campaign records (jsonschema draft 2020-12).

Camera frames, the tracked capsule drawn on them and logs use Foxglove's well-known schemas
so Foxglove opens the file with no set-up; every other topic is a :mod:`rig.data.records`
class and has its schema, named ``capsule_rig.<Name>``.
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

_POINT2 = {
    "title": "foxglove.Point2",
    "type": "object",
    "properties": {"x": {"type": "number", "description": "x coordinate [px]"},
                   "y": {"type": "number", "description": "y coordinate [px]"}},
    "required": ["x", "y"],
}

_COLOR = {
    "title": "foxglove.Color",
    "type": "object",
    "properties": {c: {"type": "number", "minimum": 0, "maximum": 1} for c in "rgba"},
    "required": ["r", "g", "b", "a"],
}

FOXGLOVE_IMAGE_ANNOTATIONS = {
    "title": "foxglove.ImageAnnotations",
    "description": "Array of annotations for a 2D image",
    "type": "object",
    "properties": {
        "circles": {"type": "array", "description": "Circle annotations", "items": {
            "title": "foxglove.CircleAnnotation",
            "type": "object",
            "properties": {
                "timestamp": {**_TIME, "description": "Timestamp of circle"},
                "position": {**_POINT2, "description": "Center of the circle in image coordinates [px], origin at the "
                                                        "top-left corner of the top-left pixel"},
                "diameter": {"type": "number", "description": "Circle diameter [px]"},
                "thickness": {"type": "number", "description": "Line thickness [px]"},
                "fill_color": {**_COLOR, "description": "Fill color"},
                "outline_color": {**_COLOR, "description": "Outline color"},
            },
            "required": ["timestamp", "position", "diameter", "thickness", "fill_color", "outline_color"],
        }},
        "points": {"type": "array", "description": "Points annotations", "items": {
            "title": "foxglove.PointsAnnotation",
            "type": "object",
            "properties": {
                "timestamp": {**_TIME, "description": "Timestamp of annotation"},
                "type": {"title": "foxglove.PointsAnnotationType", "oneOf": [
                    {"title": "UNKNOWN", "const": 0}, {"title": "POINTS", "const": 1}, {"title": "LINE_LOOP", "const": 2},
                    {"title": "LINE_STRIP", "const": 3}, {"title": "LINE_LIST", "const": 4}]},
                "points": {"type": "array", "items": _POINT2, "description": "Points in image coordinates [px]"},
                "outline_color": {**_COLOR, "description": "Outline color"},
                "outline_colors": {"type": "array", "items": _COLOR, "description": "Per-point colors"},
                "fill_color": {**_COLOR, "description": "Fill color"},
                "thickness": {"type": "number", "description": "Stroke thickness [px]"},
            },
            "required": ["timestamp", "type", "points", "outline_color", "outline_colors", "fill_color", "thickness"],
        }},
        "texts": {"type": "array", "description": "Text annotations", "items": {
            "title": "foxglove.TextAnnotation",
            "type": "object",
            "properties": {
                "timestamp": {**_TIME, "description": "Timestamp of annotation"},
                "position": {**_POINT2, "description": "Bottom-left origin of the text in image coordinates [px]"},
                "text": {"type": "string", "description": "Text to display"},
                "font_size": {"type": "number", "description": "Font size [px]"},
                "text_color": {**_COLOR, "description": "Text color"},
                "background_color": {**_COLOR, "description": "Background fill color"},
            },
            "required": ["timestamp", "position", "text", "font_size", "text_color", "background_color"],
        }},
    },
    "required": ["circles", "points", "texts"],
}

TOPICS: dict[str, dict] = {
    **{record.TOPIC: json_schema(record) for record in RECORDS},
    "/camera/image": FOXGLOVE_COMPRESSED_IMAGE,
    "/camera/annotations": FOXGLOVE_IMAGE_ANNOTATIONS,
    "/log": FOXGLOVE_LOG,
}

REQUIRED_TOPICS = tuple(t for t in TOPICS if not t.startswith(("/twin/", "/control/")))
