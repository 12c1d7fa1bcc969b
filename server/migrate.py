"""Run the Alembic migrations of ``migrations/`` from code (CLI, tests, start-up)."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Engine

from server.db import make_engine

__all__ = ["ALEMBIC_INI", "alembic_config", "current_revision", "downgrade", "upgrade"]

#: The Alembic configuration file; its script_location points at ../migrations.
ALEMBIC_INI = Path(__file__).resolve().with_name("alembic.ini")


def alembic_config(database_url: str) -> Config:
    """An Alembic config for ``database_url`` that works from any working directory."""
    cfg = Config(str(ALEMBIC_INI))
    cfg.set_main_option("script_location", str(ALEMBIC_INI.parent.parent / "migrations"))
    # ConfigParser interpolation: a literal % in a password must be doubled.
    cfg.set_main_option("sqlalchemy.url", database_url.replace("%", "%%"))
    cfg.attributes["configure_logger"] = False
    return cfg


def upgrade(database_url: str, revision: str = "head") -> None:
    """Migrate the database up to ``revision``."""
    command.upgrade(alembic_config(database_url), revision)


def downgrade(database_url: str, revision: str) -> None:
    """Migrate the database down to ``revision`` (``base`` empties it)."""
    command.downgrade(alembic_config(database_url), revision)


def current_revision(database_url: str | Engine) -> str | None:
    """The revision the database is at, or None for an unmigrated database."""
    engine = make_engine(database_url) if isinstance(database_url, str) else database_url
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    finally:
        if isinstance(database_url, str):
            engine.dispose()
