"""A campaign plan as the API receives it: a JSON body or a TOML/JSON file upload, read
with a size cap while it arrives, then parsed and validated off the event loop."""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import Request
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from rig.api.errors import ApiError, FieldError, InvalidInput, field_errors, model_bounds
from rig.engine.plan import MAX_PLAN_BYTES, Plan, PlanError, parse_plan_text


@dataclass(frozen=True)
class PlanUpload:
    """The raw plan as received: its bytes, the name it came under, and where (``body``, ``file``)."""

    raw: bytes
    filename: str
    location: str


def _too_large(what: str) -> ApiError:
    return ApiError(413, "too_large", f"{what}: a plan may be at most {MAX_PLAN_BYTES} bytes")


async def _read_body(request: Request) -> bytes:
    """The request body, refused with 413 as soon as it passes the cap."""
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > MAX_PLAN_BYTES:
        raise _too_large("body")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > MAX_PLAN_BYTES:
            raise _too_large("body")
        chunks.append(chunk)
    return b"".join(chunks)


async def receive_plan(request: Request) -> PlanUpload:
    """The plan of a submission as bytes: a JSON body, or the form field ``file``."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type == "application/json":
        return PlanUpload(await _read_body(request), "body.json", "body")
    if content_type == "multipart/form-data":
        try:
            form = await request.form(max_files=1, max_fields=4, max_part_size=MAX_PLAN_BYTES + 1)
        except StarletteHTTPException as error:
            raise InvalidInput(f"the upload cannot be read: {error.detail}", [FieldError(field="file", allowed="one form field 'file' with the plan", message=str(error.detail), location="form")]) from None
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise InvalidInput("upload the plan file as the form field 'file'", [FieldError(field="file", allowed="a .toml or .json file", message="missing", location="form")])
        raw = await upload.read(MAX_PLAN_BYTES + 1)
        if len(raw) > MAX_PLAN_BYTES:
            raise _too_large("file")
        return PlanUpload(raw, upload.filename or "plan", "file")
    raise ApiError(415, "unsupported_media_type", "send the plan as application/json, or as multipart/form-data with the field 'file'")


def validate_plan(upload: PlanUpload) -> Plan:
    """The validated plan; 422 naming each bad field, its value and the allowed range."""
    name = upload.filename.lower()
    as_json = name.endswith(".json") or (not name.endswith(".toml") and upload.raw.lstrip().startswith(b"{"))
    kind = "JSON" if as_json else "TOML"
    try:
        text = upload.raw.decode("utf-8")
    except UnicodeDecodeError as error:
        message = f"the plan is not UTF-8 text (byte {error.start})"
        raise InvalidInput(message, [FieldError(field=upload.location, allowed=f"UTF-8 {kind}", message=message, location=upload.location)]) from None
    try:
        data = parse_plan_text(text, as_json, upload.filename)
    except PlanError as error:
        raise InvalidInput(str(error), [FieldError(field=upload.location, value=upload.filename, allowed=f"a {kind} plan", message=str(error), location=upload.location)]) from None
    try:
        return Plan.model_validate(data)
    except RecursionError:
        raise InvalidInput("the plan is nested too deeply", [FieldError(field="plan", allowed="a plan object", message="nested too deeply", location=upload.location)]) from None
    except ValidationError as error:
        items = error.errors(include_url=False)
        errors = field_errors(items, model_bounds(Plan, items))
        for item in errors:
            item.location = upload.location
            item.field = item.field or "plan"
        raise InvalidInput("; ".join(f"{e.field}: {e.message}" for e in errors[:5]), errors) from None


async def read_plan(request: Request) -> Plan:
    """The plan of a submission, received with a size cap and validated in a worker thread."""
    return await run_in_threadpool(validate_plan, await receive_plan(request))
