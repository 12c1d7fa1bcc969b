"""``pneuwrex db`` and ``pneuwrex user create``, run in-process."""

from __future__ import annotations

import argparse
import io

import pytest
from sqlalchemy import select

from server import cli_db, cli_user
from server.db import make_engine, make_session_factory
from server.migrate import current_revision
from server.models import AuditLog, User
from server.security import verify_password


def main(argv: list[str]) -> int:
    """``pneuwrex <argv>`` for the db and user subcommands, as control.cli wires them."""
    parser = argparse.ArgumentParser(prog="pneuwrex")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, module in (("db", cli_db), ("user", cli_user)):
        p = sub.add_parser(name)
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    args = parser.parse_args(argv)
    return args._main(args)


def _users(url: str) -> list[User]:
    engine = make_engine(url)
    try:
        with make_session_factory(engine)() as db:
            return list(db.scalars(select(User).order_by(User.id)))
    finally:
        engine.dispose()


def test_db_and_user_commands(
    empty_db_url: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["db", "current", "--database-url", empty_db_url]) == 0
    assert "base" in capsys.readouterr().out
    monkeypatch.setenv("PNEUWREX_DATABASE_URL", empty_db_url)  # the URL from the environment
    assert main(["db", "upgrade"]) == 0
    assert current_revision(empty_db_url) == "0001"
    monkeypatch.setattr("sys.stdin", io.StringIO("a-long-password\n"))
    assert main(["user", "create", "Kim@Example.org", "--clinic", "North", "--admin"]) == 0
    monkeypatch.delenv("PNEUWREX_DATABASE_URL")
    monkeypatch.setattr("sys.stdin", io.StringIO("another-password\n"))
    args = [
        "user",
        "create",
        "lee@example.org",
        "--clinic",
        "North",
        "--database-url",
        empty_db_url,
    ]
    assert main(args) == 0
    users = _users(empty_db_url)
    assert [(u.email, u.role, u.clinic.name) for u in users] == [
        ("kim@example.org", "admin", "North"),
        ("lee@example.org", "clinician", "North"),
    ]
    assert verify_password(users[0].password_hash, "a-long-password")
    engine = make_engine(empty_db_url)
    with make_session_factory(engine)() as db:
        actions = [(a.action, a.table_name) for a in db.scalars(select(AuditLog))]
    engine.dispose()
    assert actions.count(("create", "user_account")) == 2 and ("create", "clinic") in actions
    # refused: empty, short, duplicate
    for stdin in ("\n", "short\n", "a-long-password\n"):
        monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
        email = "kim@example.org" if stdin.startswith("a-long") else "new@example.org"
        cmd = ["user", "create", email, "--clinic", "North", "--database-url", empty_db_url]
        assert main(cmd) == 2
        assert "refused" in capsys.readouterr().err
    assert len(_users(empty_db_url)) == 2
    assert main(["db", "downgrade", "base", "--database-url", empty_db_url]) == 0
    assert current_revision(empty_db_url) is None
