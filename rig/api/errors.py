"""Errors as JSON: what went wrong, with the field, the value and the allowed range."""

from __future__ import annotations

import math
from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ValidationError, field_validator
from starlette.exceptions import HTTPException as StarletteHTTPException

from rig.engine.plan import shown_value

_BOUNDS = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}
_KINDS = {"float": "a number", "int": "an integer", "bool": "true or false", "string": "a string", "dict": "an object", "list": "an array"}
_LOCATIONS = {"body", "query", "path", "header", "cookie", "form", "file"}


def error_value(value: Any) -> Any:
    """An input value as an error may carry it: finite numbers, short strings, booleans and
    null as they are; anything else (NaN, infinities, bytes, nested or huge values) as a short text."""
    if value is None or isinstance(value, bool) or (isinstance(value, int) and abs(value) < 2**53):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, str) and len(value) <= 200:
        return value
    if isinstance(value, (list, tuple)) and len(value) <= 10 and all(
            item is None or isinstance(item, (bool, int, str)) or (isinstance(item, float) and math.isfinite(item)) for item in value):
        return [error_value(item) for item in value]
    if isinstance(value, bytes):
        return shown_value(value.decode("utf-8", "replace"))
    return shown_value(value)


class FieldError(BaseModel):
    """One rejected input; ``value`` is kept JSON-safe (see :func:`error_value`)."""

    field: str
    value: Any = None
    allowed: str | None = None
    message: str
    location: str | None = None

    @field_validator("value", mode="before")
    @classmethod
    def _json_safe(cls, value: Any) -> Any:
        return error_value(value)


class ErrorBody(BaseModel):
    """The body of every error response."""

    error: str
    message: str
    errors: list[FieldError] = []
    running_campaign_id: str | None = None
    running_campaign_url: str | None = None


class ApiError(Exception):
    """An error the API reports with a status code and a machine-readable ``error`` code."""

    def __init__(self, status_code: int, error: str, message: str, **extra: Any) -> None:
        super().__init__(message)
        self.status_code = status_code
        self.error = error
        self.message = message
        self.extra = extra


class NotFound(ApiError):
    """404 naming what was looked for and its id."""

    def __init__(self, what: str, ident: object) -> None:
        super().__init__(status.HTTP_404_NOT_FOUND, "not_found", f"no {what} with id {ident!r}")


class Conflict(ApiError):
    """409: the request clashes with the rig's state (not connected, a campaign running)."""

    def __init__(self, error: str, message: str, **extra: Any) -> None:
        super().__init__(status.HTTP_409_CONFLICT, error, message, **extra)


class InvalidInput(ApiError):
    """422 with a list of field errors, for checks done past pydantic (plans, CSV files)."""

    def __init__(self, message: str, errors: list[FieldError]) -> None:
        super().__init__(status.HTTP_422_UNPROCESSABLE_CONTENT, "invalid_input", message, errors=errors)


def allowed_range(error_type: str, ctx: dict[str, Any] | None) -> str | None:
    """A readable statement of what the input may be, from a pydantic error's context."""
    ctx = ctx or {}
    if isinstance(ctx.get("allowed"), str):
        return ctx["allowed"]
    bounds = [f"{_BOUNDS[key]} {ctx[key]}" for key in ("gt", "ge", "lt", "le") if key in ctx]
    if bounds:
        return " and ".join(bounds)
    if "pattern" in ctx:
        return f"matches {ctx['pattern']}"
    if "expected" in ctx:
        return f"one of {ctx['expected']}"
    if "max_length" in ctx:
        return f"at most {_length(ctx['max_length'], error_type)}"
    if "min_length" in ctx:
        return f"at least {_length(ctx['min_length'], error_type)}"
    if error_type == "missing":
        return "required"
    if error_type.endswith("_parsing") or error_type.endswith("_type"):
        kind = error_type.split("_")[0]
        return _KINDS.get(kind, kind)
    if error_type == "extra_forbidden":
        return "no such field"
    return None


def _length(count: int, error_type: str) -> str:
    """``count`` items of a list (pydantic's too_long and too_short), else characters of a string."""
    if error_type in ("too_long", "too_short"):
        return f"{count} item" if count == 1 else f"{count} items"
    return f"{count} characters"


def _described(metadata: list) -> str | None:
    """The numeric bounds in a field's annotated metadata, as text (None when unbounded)."""
    constraints = {}
    for item in metadata:
        constraints.update({key: getattr(item, key) for key in _BOUNDS if hasattr(item, key)})
    return allowed_range("", constraints) if constraints else None


def _declared_bounds(request: Request) -> dict[tuple[str, str], str]:
    """The full declared range of every query and path parameter of the matched route, and
    of every field of its JSON body model."""
    route = request.scope.get("route")
    dependant = getattr(route, "dependant", None)
    if dependant is None:
        return {}
    bounds: dict[tuple[str, str], str] = {}
    stack = [dependant]
    while stack:
        current = stack.pop()
        stack.extend(current.dependencies)
        for location, params in (("query", current.query_params), ("path", current.path_params)):
            for param in params:
                annotation = param.field_info.annotation
                if isinstance(annotation, type) and issubclass(annotation, BaseModel):
                    for name, info in annotation.model_fields.items():
                        described = _described(info.metadata)
                        if described:
                            bounds[(location, name)] = described
                    continue
                described = _described(param.field_info.metadata)
                if described:
                    bounds[(location, param.alias)] = described
        for param in current.body_params:
            annotation = param.field_info.annotation
            if isinstance(annotation, type) and issubclass(annotation, BaseModel):
                for name, info in annotation.model_fields.items():
                    described = _described(info.metadata)
                    if described:
                        bounds[("body", info.alias or name)] = described
    return bounds


def _field_info(model: type[BaseModel], path: list[str]):
    """The FieldInfo at a dotted error path through nested models (list indices skipped)."""
    info = None
    current: object = model
    for part in path:
        if part.isdigit():
            continue
        info = next((m.model_fields[part] for m in _models_in(current) if part in m.model_fields), None)
        if info is None:
            return None
        current = info.annotation
    return info


def _models_in(annotation: object) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in getattr(annotation, "__args__", ()) for m in _models_in(arg)]


def model_bounds(model: type[BaseModel], errors: list[dict[str, Any]]) -> dict[tuple[str, str], str]:
    """The declared range of every field of ``model`` named in ``errors``, keyed like :func:`field_errors`."""
    bounds: dict[tuple[str, str], str] = {}
    for err in errors:
        path = [str(part) for part in err.get("loc", ())]
        info = _field_info(model, path)
        described = None if info is None else _described(info.metadata)
        if described:
            bounds[("", ".".join(path))] = described
    return bounds


def _allowed(err: dict[str, Any], declared: str | None) -> str | None:
    """The declared range for a broken bound, the expected kind and range for a parse error."""
    ctx = err.get("ctx") or {}
    own = allowed_range(err.get("type", ""), ctx)
    if declared is None or own is None:
        return own or declared
    if any(key in ctx for key in _BOUNDS):
        return declared
    return f"{own}, {declared}"


def field_errors(errors: list[dict[str, Any]], declared: dict[tuple[str, str], str] | None = None) -> list[FieldError]:
    """Pydantic's error list as FieldErrors, location split from the field's dotted path.

    ``declared`` gives the full range of parameters whose error context names only the
    bound that was broken.
    """
    declared = declared or {}
    result = []
    for err in errors:
        loc = [str(part) for part in err.get("loc", ())]
        location = loc[0] if loc and loc[0] in _LOCATIONS else None
        path = loc[1:] if location else loc
        result.append(
            FieldError(
                field=".".join(path) or (location or ""),
                value=err.get("input"),
                allowed=_allowed(err, declared.get((location or "", ".".join(path)))),
                message=str(err.get("msg", "")),
                location=location,
            )
        )
    return result


def _response(status_code: int, body: ErrorBody, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(body.model_dump(exclude_none=True), status_code=status_code, headers=headers)


def _summary(errors: list[FieldError]) -> str:
    return "; ".join(
        f"{e.field}: {e.message}" + (f" (allowed: {e.allowed})" if e.allowed else "") for e in errors[:5]
    )


async def _validation_handler(request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = field_errors(list(exc.errors()), _declared_bounds(request))
    body = ErrorBody(error="invalid_input", message=_summary(errors), errors=errors)
    return _response(status.HTTP_422_UNPROCESSABLE_CONTENT, body)


async def _pydantic_handler(request: Request, exc: ValidationError) -> JSONResponse:
    errors = field_errors(exc.errors())
    body = ErrorBody(error="invalid_input", message=_summary(errors), errors=errors)
    return _response(status.HTTP_422_UNPROCESSABLE_CONTENT, body)


async def _api_error_handler(request: Request, exc: ApiError) -> JSONResponse:
    body = ErrorBody(error=exc.error, message=exc.message, **exc.extra)
    return _response(exc.status_code, body)


async def _http_handler(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    codes = {401: "unauthorized", 403: "forbidden", 404: "not_found", 405: "method_not_allowed"}
    body = ErrorBody(error=codes.get(exc.status_code, "http_error"), message=str(exc.detail))
    return _response(exc.status_code, body, headers=getattr(exc, "headers", None))


def install_error_handlers(app: FastAPI) -> None:
    """Make every error a JSON ErrorBody."""
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(ValidationError, _pydantic_handler)
    app.add_exception_handler(ApiError, _api_error_handler)
    app.add_exception_handler(StarletteHTTPException, _http_handler)
