"""Liveness of the service, its database and the runtime (no token needed)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from sqlalchemy import text

from server.api.deps import DbDep
from server.schemas import Health
from server.version import software_version

__all__ = ["router"]

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
def health(request: Request, db: DbDep) -> dict[str, Any]:
    """``status`` is ``ok`` when the database answers; ``runtime`` is its mode or ``none``."""
    try:
        db.execute(text("SELECT 1"))
        database = "ok"
    except Exception:
        database = "unreachable"
    runtime = request.app.state.runtime
    mode = "none"
    if runtime is not None:
        try:
            mode = runtime.snapshot().mode.value
        except Exception:
            mode = "unreachable"
    return {
        "status": "ok" if database == "ok" else "degraded",
        "database": database,
        "runtime": mode,
        "version": software_version(),
    }
