"""``pneuwrex user create EMAIL --clinic NAME [--admin] [--database-url URL]``.

The password is read from standard input (one line), so it never appears in the shell
history or the process list: ``printf '%s\\n' "$PW" | pneuwrex user create ...``.
"""

from __future__ import annotations

import argparse
import getpass
import sys

from server.cli_db import database_url

__all__ = ["add_arguments", "main", "read_password"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``user`` subcommands."""
    sub = parser.add_subparsers(dest="user_command", metavar="ACTION", required=True)
    create = sub.add_parser("create", help="create a user (password from standard input)")
    create.add_argument("email")
    create.add_argument("--clinic", required=True, help="clinic name (created if new)")
    create.add_argument("--admin", action="store_true", help="admin role (default clinician)")
    create.add_argument("--database-url", help="SQLAlchemy URL (default: $PNEUWREX_DATABASE_URL)")


def read_password(stream=None) -> str:
    """One line from ``stream`` (standard input), prompting when it is a terminal."""
    stream = sys.stdin if stream is None else stream
    if stream.isatty():
        return getpass.getpass("password: ")
    return stream.readline().rstrip("\r\n")


def main(args: argparse.Namespace) -> int:
    """Create the user; returns 0, or 2 when the input is refused, 1 on other errors."""
    from server.bootstrap import create_user
    from server.db import make_engine, make_session_factory
    from server.security import MIN_PASSWORD_LENGTH

    password = read_password()
    if len(password) < MIN_PASSWORD_LENGTH:
        print(
            f"pneuwrex user create: refused: the password (standard input) must have at least "
            f"{MIN_PASSWORD_LENGTH} characters",
            file=sys.stderr,
        )
        return 2
    engine = make_engine(database_url(args))
    try:
        with make_session_factory(engine)() as db:
            user = create_user(db, args.email, password, args.clinic, admin=args.admin)
            db.commit()
            print(f"created {user.role} {user.email} (id {user.id}) in clinic {args.clinic!r}")
    except ValueError as exc:
        print(f"pneuwrex user create: refused: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # e.g. an unmigrated database
        print(f"pneuwrex user create: {exc}", file=sys.stderr)
        return 1
    finally:
        engine.dispose()
    return 0
