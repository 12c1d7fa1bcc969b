"""``pneuwrex db upgrade [REV] | downgrade REV | current [--database-url URL]``."""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["add_arguments", "database_url", "main"]

DEFAULT_DATABASE_URL = "sqlite:///./data/pneuwrex.db"


def database_url(args: argparse.Namespace) -> str:
    """``--database-url``, else ``PNEUWREX_DATABASE_URL``, else the default SQLite file."""
    return (
        getattr(args, "database_url", None)
        or os.environ.get("PNEUWREX_DATABASE_URL")
        or DEFAULT_DATABASE_URL
    )


def _add_url(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--database-url",
        default=argparse.SUPPRESS,
        help="SQLAlchemy URL (default: $PNEUWREX_DATABASE_URL, else ./data/pneuwrex.db)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``db`` subcommands."""
    _add_url(parser)
    sub = parser.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = sub.add_parser("upgrade", help="migrate up (default: to the newest revision)")
    up.add_argument("revision", nargs="?", default="head")
    _add_url(up)
    down = sub.add_parser("downgrade", help="migrate down to REV ('base' empties the database)")
    down.add_argument("revision")
    _add_url(down)
    cur = sub.add_parser("current", help="print the revision the database is at")
    _add_url(cur)


def main(args: argparse.Namespace) -> int:
    """Run one migration command; returns the exit code."""
    from server.migrate import current_revision, downgrade, upgrade

    url = database_url(args)
    try:
        if args.db_command == "upgrade":
            upgrade(url, args.revision)
        elif args.db_command == "downgrade":
            downgrade(url, args.revision)
        print(current_revision(url) or "base (empty)")
    except Exception as exc:  # a CLI reports the failure and exits non-zero
        print(f"pneuwrex db {args.db_command}: {exc}", file=sys.stderr)
        return 1
    return 0
