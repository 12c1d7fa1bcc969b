"""The app factory: routes, error handling, body limit, lifespan with the recorder."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from control.runtime.api import RuntimeFacade
from server import audit
from server.config import Settings
from server.db import make_engine, make_session_factory
from server.live import LiveState
from server.models import TherapySession, utcnow
from server.version import software_version

__all__ = ["API_PREFIX", "BodyLimitMiddleware", "create_app", "mark_interrupted_sessions"]

API_PREFIX = "/api/v1"
log = logging.getLogger("pneuwrex.server")


class BodyLimitMiddleware:
    """Answer 413 to request bodies larger than ``max_bytes`` (declared or streamed)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        too_large = JSONResponse(
            {"detail": f"request body larger than {self.max_bytes} bytes"}, status_code=413
        )
        if declared is not None and (not declared.isdigit() or int(declared) > self.max_bytes):
            await too_large(scope, receive, send)
            return
        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise _BodyTooLargeError
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except _BodyTooLargeError:
            if not started:
                await too_large(scope, receive, send)


class _BodyTooLargeError(Exception):
    pass


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "body"
        parts.append(f"{loc}: {err.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


def mark_interrupted_sessions(app: FastAPI) -> list[int]:
    """Sessions left ``running`` (a crash) become ``interrupted``; their data stays."""
    with app.state.session_factory() as db:
        running = db.scalars(select(TherapySession).where(TherapySession.status == "running"))
        ids = []
        for s in running:
            s.status = "interrupted"
            s.ended_at = s.ended_at or utcnow()
            audit.record(
                db,
                user_id=None,
                action="session_interrupted",
                table_name="therapy_session",
                record_id=s.id,
                change={"status": ["running", "interrupted"]},
            )
            ids.append(s.id)
        db.commit()
    if ids:
        log.warning("sessions %s were left running and are now marked interrupted", ids)
    return ids


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    mark_interrupted_sessions(app)
    recorder = None
    if app.state.runtime is not None:
        from server.recorder import Recorder

        recorder = Recorder(
            app.state.runtime,
            app.state.session_factory,
            app.state.live,
            app.state.settings,
        )
        recorder.start()
    app.state.recorder = recorder
    try:
        yield
    finally:
        if recorder is not None:
            recorder.stop()
        app.state.engine.dispose()


def create_app(settings: Settings, runtime: RuntimeFacade | None = None) -> FastAPI:
    """Build the service app.

    Parameters
    ----------
    settings
        The service settings (database URL, secret, token lifetime, limits).
    runtime
        The runtime facade for live control; None runs the service without a rig
        (``/runtime`` routes answer 503 and no recorder runs).
    """
    from server.api.routes import ROUTERS

    app = FastAPI(
        title="pneuwrex therapy service",
        version=software_version(),
        description="Patients, sessions, trials, impairment maps, telemetry and live control.",
        lifespan=_lifespan,
    )
    engine = make_engine(settings.database_url)
    app.state.settings = settings
    app.state.engine = engine
    app.state.session_factory = make_session_factory(engine)
    app.state.runtime = runtime
    app.state.live = LiveState()
    app.state.recorder = None
    app.state.unexpected_errors = 0

    for router in ROUTERS:
        app.include_router(router, prefix=API_PREFIX)

    @app.exception_handler(RequestValidationError)
    async def _on_validation(_req: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _validation_message(exc)}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _on_http(_req: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return JSONResponse(
            {"detail": detail}, status_code=exc.status_code, headers=exc.headers or None
        )

    @app.exception_handler(IntegrityError)
    async def _on_integrity(_req: Request, exc: IntegrityError) -> JSONResponse:
        log.info("integrity error: %s", exc.orig)
        return JSONResponse(
            {"detail": "the change conflicts with existing data (duplicate or bad reference)"},
            status_code=409,
        )

    @app.exception_handler(Exception)
    async def _on_unexpected(req: Request, exc: Exception) -> JSONResponse:
        app.state.unexpected_errors += 1
        log.exception("unexpected error on %s %s", req.method, req.url.path, exc_info=exc)
        return JSONResponse({"detail": "internal server error"}, status_code=500)

    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    return app
