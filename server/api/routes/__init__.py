"""Routers by resource, in the order they appear in the OpenAPI document."""

from server.api.routes import (
    alarms,
    auth,
    health,
    patients,
    runtime,
    sessions,
    users,
    valves,
)

__all__ = ["ROUTERS"]

ROUTERS = [
    health.router,
    auth.router,
    users.router,
    patients.router,
    sessions.router,
    valves.router,
    alarms.router,
    runtime.router,
]
