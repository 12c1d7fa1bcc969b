"""``pneuwrex serve``: the main job: runtime thread, API, console pages and 3D view."""

from __future__ import annotations

import argparse
import logging
import os
import secrets
import signal
import sys
from pathlib import Path

__all__ = ["FIRST_ADMIN_FILE", "add_arguments", "main"]

log = logging.getLogger("pneuwrex.serve")
#: How long the controller may take to compile and run its first tick, s.
STARTUP_TIMEOUT_S = 600.0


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
    # SIGTERM (a service manager, `kill`) must stop the rig as Ctrl+C does. Its default
    # action ends the process on the spot, and uvicorn, after its own graceful shutdown,
    # restores the handler it found and raises the signal again: with the default one
    # the `finally` below never ran (the loop process and its shared memory were left
    # to the resource tracker, which warned of a leak).
    signal.signal(signal.SIGTERM, _exit_on_signal)
    services = build_services(settings, with_scene=not args.no_scene)
    try:
        print("==> starting the controller (the first run compiles it: a minute or two)")
        services.runtime.start()
        if not _wait(lambda: services.runtime.snapshot().tick > 0, STARTUP_TIMEOUT_S):
            print("pneuwrex serve: the controller did not tick within "
                  f"{STARTUP_TIMEOUT_S:.0f} s", file=sys.stderr)
            return 1
        services.start()  # the runtime runs already: this starts the 3D scene
        viewer = f" and the 3D view on http://{settings.host}:{services.scene.port}" \
            if services.scene is not None else ""
        where = "in a process of its own" if settings.loop_process else "in this process"
        print(f"==> rig: {settings.rig}; controller running at 1 kHz {where}")
        print(f"==> console on http://{settings.host}:{settings.api_port}{viewer}")
        uvicorn.run(services.app, host=settings.host, port=settings.api_port,
                    log_level="warning")
    finally:
        services.stop()
        print("==> stopped: the controller is closed and the rig vented", flush=True)
    return 0


def _exit_on_signal(signum: int, _frame: object) -> None:
    """Turn a termination signal into ``SystemExit`` so that every ``finally`` runs.

    The exit status is the shell's for a signal, 128 + its number (143 for SIGTERM).
    """
    raise SystemExit(128 + signum)


def _wait(predicate, timeout_s: float) -> bool:
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def _ensure_sqlite_folder(url: str) -> None:
    if url.startswith("sqlite:///") and not url.startswith("sqlite:///:memory:"):
        Path(url[len("sqlite:///") :]).expanduser().resolve().parent.mkdir(
            parents=True, exist_ok=True
        )


def _redact(url: str) -> str:
    if "@" in url and "://" in url:
        scheme, rest = url.split("://", 1)
        return f"{scheme}://***@{rest.split('@', 1)[1]}"
    return url


#: Where ``--demo`` also writes the first administrator's credentials (mode 600), so a
#: lost terminal does not lose them.
FIRST_ADMIN_FILE = Path("data") / "first-admin.txt"


def _first_run(settings) -> None:
    """Create an admin and a demo patient if the database has no user yet."""
    from server.bootstrap import create_first_admin

    email = "admin@pneuwrex.local"
    password = secrets.token_urlsafe(12)
    created = create_first_admin(settings.database_url, email, password,
                                 clinic="Demo clinic", demo_patient=True)
    if created:
        where = _write_first_admin(FIRST_ADMIN_FILE, email, password, settings)
        print("==> first run: created the administrator")
        print(f"        email:    {email}")
        print(f"        password: {password}")
        print(f"    (also written to {where}, readable by you only: delete it once you have")
        print("     signed in and changed the password)")
        print("    and a demo patient DEMO-01 (the simulated patient plays the game)")
    else:
        print("==> users exist already: sign in with your account")


def _write_first_admin(path: Path, email: str, password: str, settings) -> Path:
    """Write the credentials to ``path`` with mode 600 (created or replaced)."""
    path = path.resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    # Created with 600 from the start (never world-readable, not even for a moment).
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.fchmod(fd, 0o600)  # an existing file keeps its old mode through O_CREAT
    with os.fdopen(fd, "w") as f:
        f.write(
            "pneuwrex first-run administrator\n"
            f"console:  http://{settings.host}:{settings.api_port}\n"
            f"email:    {email}\n"
            f"password: {password}\n"
        )
    return path
