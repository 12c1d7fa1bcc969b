"""Database fixtures: every server test runs on SQLite and on PostgreSQL.

PostgreSQL is the server at 127.0.0.1:5432 (trust auth, user postgres or root, database
``test``). Each xdist worker creates its own databases from ``test`` and drops them at
the end; the PostgreSQL variants are skipped, with the reason, when the server is
unreachable.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from argon2 import PasswordHasher
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, func, select, text

import server.security
from server.config import Settings
from server.db import make_engine
from server.main import create_app
from server.models import Base, Clinic, User

PG_HOST = "127.0.0.1:5432"
_pg_cache: dict[str, str | None] = {}


def _pg_base_url() -> str | None:
    """``postgresql+psycopg://<user>@host/`` for the first user that can connect, else None."""
    if "url" not in _pg_cache:
        _pg_cache["url"] = None
        for user in ("postgres", "root"):
            url = f"postgresql+psycopg://{user}@{PG_HOST}/"
            engine = create_engine(url + "test", connect_args={"connect_timeout": 3})
            try:
                with engine.connect() as conn:
                    conn.execute(text("SELECT 1"))
                _pg_cache["url"] = url
                break
            except Exception:  # any failure means "not reachable as this user"
                continue
            finally:
                engine.dispose()
    return _pg_cache["url"]


def _pg_admin(sql: str) -> None:
    base = _pg_base_url()
    assert base is not None
    engine = create_engine(base + "test", isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as conn:
            conn.execute(text(sql))
    finally:
        engine.dispose()


def create_pg_database(name: str) -> str:
    """Create an empty database ``name`` (dropping a leftover one); returns its URL."""
    _pg_admin(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
    _pg_admin(f'CREATE DATABASE "{name}"')
    return f"{_pg_base_url()}{name}"


def drop_pg_database(name: str) -> None:
    """Drop database ``name``, closing any connection still open to it."""
    _pg_admin(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _skip_without_pg() -> None:
    if _pg_base_url() is None:
        pytest.skip(f"PostgreSQL not reachable at {PG_HOST} as postgres or root (database test)")


@pytest.fixture(scope="session")
def pg_worker_url(worker_id: str) -> Iterator[str]:
    """This worker's PostgreSQL database with the schema created from the models."""
    _skip_without_pg()
    name = f"pneuwrex_test_{worker_id}"
    url = create_pg_database(name)
    engine = make_engine(url)
    Base.metadata.create_all(engine)
    engine.dispose()
    yield url
    drop_pg_database(name)


@pytest.fixture(params=["sqlite", "postgres"])
def db_url(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> str:
    """A database with the current schema and no rows, on SQLite or PostgreSQL."""
    if request.param == "sqlite":
        path = tmp_path_factory.mktemp("db") / "pneuwrex.db"
        url = f"sqlite:///{path}"
        engine = make_engine(url)
        Base.metadata.create_all(engine)
        engine.dispose()
        return url
    url = request.getfixturevalue("pg_worker_url")
    engine = make_engine(url)
    names = ", ".join(f'"{t.name}"' for t in Base.metadata.sorted_tables)
    with engine.begin() as conn:
        conn.execute(text(f"TRUNCATE {names} RESTART IDENTITY CASCADE"))
    engine.dispose()
    return url


@pytest.fixture(params=["sqlite", "postgres"])
def empty_db_url(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory, worker_id: str
) -> Iterator[str]:
    """A database with no tables at all (for migrations), on SQLite or PostgreSQL."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path_factory.mktemp('mig') / 'empty.db'}"
        return
    _skip_without_pg()
    name = f"pneuwrex_mig_{worker_id}_{uuid.uuid4().hex[:8]}"
    url = create_pg_database(name)
    yield url
    drop_pg_database(name)


# --- app, users and clients ---------------------------------------------------------------


PASSWORD = "correct-horse-battery"


@pytest.fixture(autouse=True)
def _fast_argon2(monkeypatch: pytest.MonkeyPatch) -> None:
    """Cheap argon2 parameters in tests (production keeps argon2-cffi's defaults)."""
    monkeypatch.setattr(
        server.security, "_hasher", PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1)
    )


@dataclass
class World:
    """An app with two clinics: clinician ``a`` and admin ``admin`` in A, clinician ``b`` in B."""

    app: object
    client: TestClient
    tokens: dict[str, str]
    ids: dict[str, int]

    def h(self, who: str) -> dict[str, str]:
        """Authorization header of user ``who``."""
        return {"Authorization": f"Bearer {self.tokens[who]}"}

    def db(self):
        return self.app.state.session_factory()

    def count(self, model: type) -> int:
        with self.db() as db:
            return int(db.scalar(select(func.count()).select_from(model)) or 0)


def seed_users(app) -> dict[str, int]:
    """Clinics A and B with users a (clinician), admin (admin) in A and b (clinician) in B."""
    ids: dict[str, int] = {}
    with app.state.session_factory() as db:
        ca, cb = Clinic(name="Clinic A"), Clinic(name="Clinic B")
        db.add_all([ca, cb])
        db.flush()
        for key, clinic, role in (
            ("a", ca, "clinician"),
            ("admin", ca, "admin"),
            ("b", cb, "clinician"),
        ):
            u = User(
                clinic_id=clinic.id,
                email=f"{key}@example.org",
                password_hash=server.security.hash_password(PASSWORD),
                role=role,
            )
            db.add(u)
            db.flush()
            ids[key] = u.id
        ids["clinic_a"], ids["clinic_b"] = ca.id, cb.id
        db.commit()
    return ids


def make_world(db_url: str, runtime=None, **settings) -> World:
    app = create_app(Settings(database_url=db_url, **settings), runtime)
    client = TestClient(app)
    client.__enter__()
    ids = seed_users(app)
    tokens = {}
    for key in ("a", "admin", "b"):
        r = client.post(
            "/api/v1/auth/login", json={"email": f"{key}@example.org", "password": PASSWORD}
        )
        assert r.status_code == 200, r.text
        tokens[key] = r.json()["access_token"]
    return World(app, client, tokens, ids)


@pytest.fixture
def world(db_url: str) -> Iterator[World]:
    """The two-clinic app without a runtime."""
    w = make_world(db_url)
    yield w
    w.client.__exit__(None, None, None)


PATIENT = {
    "code": "P-001",
    "affected_side": "left",
    "upper_arm_length_m": 0.30,
    "shoulder_offset_m": 0.12,
    "arm_weight_n": 35.0,
    "notes": "",
}
