"""Routes that serve the clinician console: plain HTML pages and their static files.

The pages are static files under ``web/static``; every script, style sheet and font is
served from there, nothing is fetched from the internet. The pages talk to the JSON API
under ``/api/v1`` with a bearer token they keep in ``sessionStorage``.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

__all__ = ["PAGES", "STATIC_DIR", "mount_pages"]

#: Directory of the console's HTML, JavaScript and CSS.
STATIC_DIR: Path = Path(__file__).resolve().parent / "static"

#: Route -> HTML file in ``STATIC_DIR``. Path parameters are read by the page's script
#: from ``location.pathname``, so one file serves every patient or session.
PAGES: dict[str, str] = {
    "/login": "login.html",
    "/patients": "patients.html",
    "/patients/{patient_id}": "patient.html",
    "/sessions/{session_id}": "session.html",
    "/sessions/{session_id}/review": "review.html",
}

# Pages are small and change with the software: the browser must ask again each time
# so a clinician never runs yesterday's script against today's API.
_NO_CACHE = {"Cache-Control": "no-cache"}


def _page_endpoint(filename: str):
    path = STATIC_DIR / filename

    async def endpoint() -> FileResponse:
        return FileResponse(path, media_type="text/html", headers=_NO_CACHE)

    endpoint.__name__ = f"page_{filename.removesuffix('.html')}"
    return endpoint


def mount_pages(
    app: FastAPI,
    *,
    viewer_port: int = 8080,
    api_base: str = "/api/v1",
) -> None:
    """Add the console's page routes, its static files and its small config endpoint.

    Parameters
    ----------
    app : FastAPI
        The application that also serves the JSON API.
    viewer_port : int
        Port of the viser scene (``web.scene.ArmScene``); the session page embeds
        ``http://<host>:<viewer_port>/`` in an iframe.
    api_base : str
        Prefix of the JSON API the pages call.

    Notes
    -----
    Routes: ``/`` (redirects to ``/patients``), ``/login``, ``/patients``,
    ``/patients/{id}``, ``/sessions/{id}``, ``/sessions/{id}/review``, ``/static/...``
    and ``/console/config.json`` (``{"api_base", "viewer_port"}``).
    """

    async def root() -> RedirectResponse:
        return RedirectResponse("/patients", status_code=307)

    async def config() -> JSONResponse:
        return JSONResponse(
            {"api_base": api_base, "viewer_port": int(viewer_port)}, headers=_NO_CACHE
        )

    app.add_api_route("/", root, methods=["GET"], include_in_schema=False)
    app.add_api_route("/console/config.json", config, methods=["GET"], include_in_schema=False)
    for route, filename in PAGES.items():
        app.add_api_route(route, _page_endpoint(filename), methods=["GET"], include_in_schema=False)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
