"""A campaign plan as the API receives it: a JSON body or a TOML/JSON file upload, validated."""

from __future__ import annotations

import json
import tomllib

from fastapi import Request
from pydantic import ValidationError
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from rig.api.errors import ApiError, FieldError, InvalidInput, field_errors, model_bounds
from rig.plan import Plan

MAX_PLAN_BYTES = 1_000_000


def _parse_plan_text(text: str, filename: str) -> dict:
    """The plan mapping from TOML or JSON text (JSON when the name says so, or the text starts with ``{``)."""
    as_json = filename.lower().endswith(".json") or (not filename.lower().endswith(".toml") and text.lstrip().startswith("{"))
    try:
        data = json.loads(text) if as_json else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as error:
        kind = "JSON" if as_json else "TOML"
        raise InvalidInput(f"{filename}: not valid {kind}: {error}", [FieldError(field="file", value=filename, allowed=f"a {kind} plan", message=str(error))]) from None
    if not isinstance(data, dict):
        raise InvalidInput("a plan must be an object at the top level", [FieldError(field="plan", allowed="an object", message="not an object")])
    return data


async def read_plan(request: Request) -> Plan:
    """The plan of a submission: a JSON body, or a TOML/JSON file in the form field ``file``."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type == "application/json":
        body = await request.body()
        if len(body) > MAX_PLAN_BYTES:
            raise ApiError(413, "too_large", f"body: a plan may be at most {MAX_PLAN_BYTES} bytes")
        try:
            data = _parse_plan_text(body.decode("utf-8"), "body.json")
        except UnicodeDecodeError:
            raise InvalidInput("the plan is not UTF-8 text", [FieldError(field="body", allowed="UTF-8 JSON", message="not UTF-8")]) from None
        location = "body"
    elif content_type == "multipart/form-data":
        try:
            form = await request.form(max_files=1, max_fields=4)
        except StarletteHTTPException as error:
            raise InvalidInput(f"the upload cannot be read: {error.detail}", [FieldError(field="file", allowed="one form field 'file' with the plan", message=str(error.detail), location="form")]) from None
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise InvalidInput("upload the plan file as the form field 'file'", [FieldError(field="file", allowed="a .toml or .json file", message="missing", location="form")])
        raw = await upload.read(MAX_PLAN_BYTES + 1)
        if len(raw) > MAX_PLAN_BYTES:
            raise ApiError(413, "too_large", f"file: a plan file may be at most {MAX_PLAN_BYTES} bytes")
        try:
            data = _parse_plan_text(raw.decode("utf-8"), upload.filename or "plan")
        except UnicodeDecodeError:
            raise InvalidInput("the plan file is not UTF-8 text", [FieldError(field="file", allowed="UTF-8 TOML or JSON", message="not UTF-8", location="form")]) from None
        location = "file"
    else:
        raise ApiError(415, "unsupported_media_type", "send the plan as application/json, or as multipart/form-data with the field 'file'")
    try:
        return Plan.model_validate(data)
    except ValidationError as error:
        errors = field_errors(error.errors(), model_bounds(Plan, error.errors()))
        for item in errors:
            item.location = location
            item.field = item.field or "plan"
        raise InvalidInput("; ".join(f"{e.field}: {e.message}" for e in errors[:5]), errors) from None
