"""``pneuwrex serve``: the main job: runtime thread, API, console pages and 3D view."""

from __future__ import annotations

import argparse
import logging
import secrets
import sys

__all__ = ["add_arguments", "main"]

log = logging.getLogger("pneuwrex.serve")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="API and console port (default 8000)")
    parser.add_argument("--viewer-port", type=int, help="viser 3D scene port (default 8080)")
    parser.add_argument("--rig", help="'sim' (default) or udp://host:port")
    parser.add_argument("--database-url", help="SQLAlchemy URL (default: SQLite in ./data)")
    parser.add_argument("--no-scene", action="store_true", help="do not start the 3D scene")
    parser.add_argument(
        "--demo",
        action="store_true",
        help="first run on this machine: create an admin (printed) and a demo patient",
    )


def main(args: argparse.Namespace) -> int:
    import uvicorn

    from server.compose import build_services
    from server.config import get_settings
    from server.migrate import upgrade

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    overrides = {
        k: v
        for k, v in {
            "host": args.host,
            "api_port": args.port,
            "viewer_port": args.viewer_port,
            "rig": args.rig,
            "database_url": args.database_url,
        }.items()
        if v is not None
    }
    try:
        settings = get_settings(**overrides)
    except ValueError as exc:
        print(f"pneuwrex serve: {exc}", file=sys.stderr)
        return 2
    _ensure_sqlite_folder(settings.database_url)
    print(f"==> migrating the database ({_redact(settings.database_url)})")
    upgrade(settings.database_url)
    if args.demo:
        _first_run(settings)
    services = build_services(settings, with_scene=not args.no_scene)
    services.start()
    viewer = f" and the 3D view on http://{settings.host}:{services.scene.port}" \
        if services.scene is not None else ""
    print(f"==> rig: {settings.rig}; controller thread running at 1 kHz")
    print(f"==> console on http://{settings.host}:{settings.api_port}{viewer}")
    try:
        uvicorn.run(services.app, host=settings.host, port=settings.api_port, log_level="warning")
    finally:
        services.stop()
    return 0


def _ensure_sqlite_folder(url: str) -> None:
    if url.startswith("sqlite:///") and not url.startswith("sqlite:///:memory:"):
        from pathlib import Path

        Path(url[len("sqlite:///") :]).expanduser().resolve().parent.mkdir(
            parents=True, exist_ok=True
        )


def _redact(url: str) -> str:
    if "@" in url and "://" in url:
        scheme, rest = url.split("://", 1)
        return f"{scheme}://***@{rest.split('@', 1)[1]}"
    return url


def _first_run(settings) -> None:
    """Create an admin and a demo patient if the database has no user yet."""
    from server.bootstrap import create_first_admin

    password = secrets.token_urlsafe(12)
    created = create_first_admin(settings.database_url, "admin@pneuwrex.local", password,
                                 clinic="Demo clinic", demo_patient=True)
    if created:
        print("==> first run: created the administrator")
        print("        email:    admin@pneuwrex.local")
        print(f"        password: {password}")
        print("    and a demo patient DEMO-01 (the simulated patient plays the game)")
    else:
        print("==> users exist already: sign in with your account")
