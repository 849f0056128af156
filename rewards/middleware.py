"""The reward server's HTTP edge: the bearer token, the body limit and the request metrics (``Guard``, an ASGI
middleware), and the error answers, every one ``{"error": kind, "field": ..., "detail": ...}``.

``Guard`` reads a POST body itself, up to the limit, before the app sees it: a body declared or found past
``max_body`` bytes gets 413 unread, and one without the token 401 before a byte of it is read.
"""

from __future__ import annotations

import hmac
import time

from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from rewards.metrics import ServerMetrics
from rewards.pool import ScoringFailed, ServiceUnavailable
from rewards.protocol import JSON, MSGPACK, ProtocolError, field_path

ENDPOINTS = ("/v1/rewards", "/get_reward", "/v1/scenes", "/health", "/metrics", "/docs", "/openapi.json", "/redoc")
OPEN_PATHS = ("/health",)  # the only endpoint that needs no token


def error_response(status: int, kind: str, field: str, detail: str, headers: dict | None = None) -> JSONResponse:
    return JSONResponse({"error": kind, "field": field, "detail": detail}, status_code=status, headers=headers)


def refusal(e: ProtocolError | ServiceUnavailable | ScoringFailed, metrics: ServerMetrics) -> JSONResponse:
    """The answer to a request the scoring path refused, counted in ``metrics`` by kind."""
    if isinstance(e, ProtocolError):
        status, kind, field, detail, headers = e.status, e.kind, e.field, e.detail, None
    elif isinstance(e, ServiceUnavailable):
        status, kind, field, detail = 503, e.kind, "service", e.detail
        headers = {"Retry-After": f"{max(1, round(e.retry_after))}"}
    else:
        status, kind, field, detail, headers = 500, "internal", "service", str(e), None
    metrics.errors.inc(kind=kind)
    return error_response(status, kind, field, detail, headers)


REFUSED = (ProtocolError, ServiceUnavailable, ScoringFailed)  # what the scoring path raises for :func:`refusal`


def add_error_handlers(app: FastAPI, metrics: ServerMetrics) -> None:
    """Every refusal as ``{"error", "field", "detail"}``, counted in ``metrics`` by kind."""

    def counted(status: int, kind: str, field: str, detail: str, headers: dict | None = None) -> JSONResponse:
        metrics.errors.inc(kind=kind)
        return error_response(status, kind, field, detail, headers)

    async def refused(request, e):  # async: Starlette runs a plain function's handler in its thread pool
        return refusal(e, metrics)

    for kind in REFUSED:
        app.add_exception_handler(kind, refused)

    @app.exception_handler(RequestValidationError)
    async def validationerror_response(request, e: RequestValidationError):
        first = e.errors()[0]
        loc = tuple(first.get("loc", ()))
        loc = loc[1:] if loc and loc[0] in ("body", "query", "path", "header") and len(loc) > 1 else loc
        return counted(422, "invalid", field_path(loc), str(first.get("msg", "invalid")))

    @app.exception_handler(StarletteHTTPException)
    async def httperror_response(request, e: StarletteHTTPException):
        if e.status_code == 400:  # FastAPI's "error parsing the body": a malformed field like any other
            return counted(422, "invalid", "body", str(e.detail))
        kind = {404: "not_found", 405: "method_not_allowed"}.get(e.status_code, "http")
        return counted(
            e.status_code, kind, "path" if e.status_code == 404 else "method", str(e.detail), getattr(e, "headers", None)
        )


class Guard:
    """ASGI middleware: the bearer token (401), the body limit (413, read before the app sees it) and the metrics."""

    def __init__(self, app, token: str | None, max_body: int, metrics: ServerMetrics):
        self.app, self.token, self.max_body, self.metrics = app, token, max_body, metrics
        self.expected = f"Bearer {token}".encode() if token else b""

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        start = time.perf_counter()
        endpoint = scope["path"] if scope["path"] in ENDPOINTS else "other"  # bounded label values
        status = [500]

        async def counting_send(message):
            if message["type"] == "http.response.start":
                status[0] = message["status"]
            await send(message)

        try:
            refusal, receive = await self._admit(scope, receive)
            if refusal is not None:
                await refusal(scope, receive, counting_send)
            else:
                await self.app(scope, receive, counting_send)
        finally:
            self.metrics.requests.inc(endpoint=endpoint, status=str(status[0]))
            self.metrics.latency.observe(time.perf_counter() - start, endpoint=endpoint)

    async def _admit(self, scope, receive):
        headers = dict(scope["headers"])
        if self.token and scope["path"] not in OPEN_PATHS:
            if not hmac.compare_digest(headers.get(b"authorization", b""), self.expected):
                self.metrics.errors.inc(kind="unauthorized")
                detail = "expected 'Authorization: Bearer TOKEN' (the server's --token)"
                return error_response(401, "unauthorized", "Authorization", detail, {"WWW-Authenticate": "Bearer"}), receive
        declared = headers.get(b"content-length", b"0")
        if declared.isdigit() and int(declared) > self.max_body:
            return self._too_large(int(declared)), receive
        if scope["method"] not in ("POST", "PUT", "PATCH"):
            return None, receive
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return Response(status_code=400), receive
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > self.max_body:
                return self._too_large(size), receive
            if not message.get("more_body", False):
                break
        return None, _replay(b"".join(chunks), receive)

    def _too_large(self, size: int) -> JSONResponse:
        self.metrics.errors.inc(kind="too_large")
        return error_response(413, "too_large", "body", f"at most {self.max_body} bytes (--max-body-mb), got {size}")


class FastPath:
    """ASGI middleware: ``POST path`` with a body of one of ``media_types`` goes straight to ``answer(body, media
    type, accept header) -> (bytes, media type)``, past FastAPI's routing, dependency and response machinery
    (over half of the front end's CPU for a G = 3 request). Anything else, and the OpenAPI description of the
    endpoint, stays with the app; both paths call the same ``answer``, and refusals get :func:`refusal`."""

    def __init__(self, app, path: str, media_types: tuple[str, ...], answer, metrics: ServerMetrics):
        self.app, self.path, self.media_types, self.answer, self.metrics = app, path, media_types, answer, metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] != "POST" or scope["path"] != self.path:
            return await self.app(scope, receive, send)
        kind = media_type(_first_header(scope, b"content-type"))
        if kind not in self.media_types:
            return await self.app(scope, receive, send)
        chunks, more = [], True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunks.append(message.get("body", b""))
            more = message.get("more_body", False)
        try:
            accept = (_first_header(scope, b"accept") or b"").decode("latin-1")
            body, answer_type = await self.answer(b"".join(chunks), kind, accept)
        except REFUSED as e:
            return await refusal(e, self.metrics)(scope, receive, send)
        await send({"type": "http.response.start", "status": 200,
                    "headers": [(b"content-length", str(len(body)).encode()), (b"content-type", answer_type.encode())]})
        await send({"type": "http.response.body", "body": body})


def _first_header(scope, name: bytes) -> bytes | None:
    """The first value of header ``name`` (lower case), as Starlette's ``request.headers.get`` reads it."""
    return next((v for k, v in scope["headers"] if k == name), None)


def media_type(value: bytes | str | None) -> str:
    """The media type of a Content-Type header (JSON where there is none; msgpack's aliases as ``MSGPACK``)."""
    if value is None:
        return JSON
    kind = (value.decode("latin-1") if isinstance(value, bytes) else value).split(";", 1)[0].strip().lower()
    return {"application/x-msgpack": MSGPACK, "application/vnd.msgpack": MSGPACK}.get(kind, kind)


def _replay(body: bytes, receive):
    sent = False

    async def replay():
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay


__all__ = ["ENDPOINTS", "OPEN_PATHS", "FastPath", "Guard", "add_error_handlers", "error_response", "media_type", "refusal"]
