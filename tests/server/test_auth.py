"""Authorization: tokens, expiry, logout, roles, clinic isolation."""

from __future__ import annotations

import datetime as dt

import pytest
from conftest import PASSWORD, PATIENT, World, make_world
from sqlalchemy import select, update

from server.models import AuditLog, AuthToken

API = "/api/v1"


def test_every_route_but_health_and_login_needs_a_token(world: World) -> None:
    open_paths = {f"{API}/health", f"{API}/auth/login"}
    checked = 0
    for path, ops in world.app.openapi()["paths"].items():
        if path in open_paths:
            continue
        url = path.replace("{", "").replace("}", "")  # ids become names: still 401 first
        url = url.replace("patient_id", "1").replace("session_id", "1").replace("trial_id", "1")
        url = url.replace("alarm_id", "1").replace("char_id", "1")
        for method in ops:
            r = world.client.request(method.upper(), url)
            assert r.status_code == 401, (method, url, r.status_code)
            assert r.json()["detail"]
            checked += 1
    assert checked >= 25
    assert world.client.get(f"{API}/health").status_code == 200


def test_login_me_logout(world: World) -> None:
    me = world.client.get(f"{API}/auth/me", headers=world.h("a")).json()
    assert me == {
        "id": world.ids["a"],
        "email": "a@example.org",
        "role": "clinician",
        "clinic": {"id": world.ids["clinic_a"], "name": "Clinic A"},
    }
    assert world.client.post(f"{API}/auth/logout", headers=world.h("a")).status_code == 204
    assert world.client.get(f"{API}/auth/me", headers=world.h("a")).status_code == 401
    # the other users' tokens still work
    assert world.client.get(f"{API}/auth/me", headers=world.h("b")).status_code == 200
    with world.db() as db:
        actions = [e.action for e in db.scalars(select(AuditLog).order_by(AuditLog.id))]
    assert actions.count("login") == 3 and actions.count("logout") == 1


def test_wrong_password_and_unknown_user(world: World) -> None:
    for email, pw in (("a@example.org", "nope-nope-nope"), ("ghost@example.org", PASSWORD)):
        r = world.client.post(f"{API}/auth/login", json={"email": email, "password": pw})
        assert r.status_code == 401 and "wrong" in r.json()["detail"]
    with world.db() as db:
        failed = db.scalars(select(AuditLog).where(AuditLog.action == "login_failed")).all()
    assert len(failed) == 2


def test_tokens_are_stored_hashed_and_expire(world: World) -> None:
    with world.db() as db:
        hashes = db.scalars(select(AuthToken.token_hash)).all()
    assert world.tokens["a"] not in hashes and len(hashes) == 3
    with world.db() as db:
        db.execute(
            update(AuthToken).values(expires_at=dt.datetime.now(dt.UTC) - dt.timedelta(seconds=1))
        )
        db.commit()
    r = world.client.get(f"{API}/auth/me", headers=world.h("a"))
    assert r.status_code == 401 and "expired" in r.json()["detail"]


def test_token_lifetime_setting(db_url: str) -> None:
    w = make_world(db_url, token_lifetime_s=60.0)
    try:
        r = w.client.post(
            f"{API}/auth/login", json={"email": "a@example.org", "password": PASSWORD}
        )
        expires = dt.datetime.fromisoformat(r.json()["expires_at"])
        left = (expires - dt.datetime.now(dt.UTC)).total_seconds()
        assert 0 < left <= 60.0
    finally:
        w.client.__exit__(None, None, None)


@pytest.mark.parametrize("header", ["Bearer", "Basic abc", "Bearer not-a-token", "token"])
def test_bad_authorization_headers(world: World, header: str) -> None:
    r = world.client.get(f"{API}/patients", headers={"Authorization": header})
    assert r.status_code == 401


def test_admin_only_routes(world: World) -> None:
    assert world.client.get(f"{API}/users", headers=world.h("a")).status_code == 403
    body = {"email": "new@example.org", "password": "long-enough-pw", "role": "clinician"}
    assert world.client.post(f"{API}/users", json=body, headers=world.h("a")).status_code == 403
    r = world.client.post(f"{API}/users", json=body, headers=world.h("admin"))
    assert r.status_code == 201 and r.json()["clinic_id"] == world.ids["clinic_a"]
    emails = [u["email"] for u in world.client.get(f"{API}/users", headers=world.h("admin")).json()]
    assert sorted(emails) == ["a@example.org", "admin@example.org", "new@example.org"]
    # the new user can log in; a duplicate is a conflict
    r = world.client.post(
        f"{API}/auth/login", json={"email": "new@example.org", "password": "long-enough-pw"}
    )
    assert r.status_code == 200
    assert world.client.post(f"{API}/users", json=body, headers=world.h("admin")).status_code == 409
    short = {**body, "email": "x@example.org", "password": "short"}
    assert (
        world.client.post(f"{API}/users", json=short, headers=world.h("admin")).status_code == 422
    )


def test_other_clinic_is_invisible(world: World) -> None:
    pid = world.client.post(f"{API}/patients", json=PATIENT, headers=world.h("a")).json()["id"]
    sid = world.client.post(
        f"{API}/sessions",
        json={"patient_id": pid, "task": {"kind": "zero_force", "options": {}}},
        headers=world.h("a"),
    ).json()["id"]
    b = world.h("b")
    for method, url, body in (
        ("GET", f"{API}/patients/{pid}", None),
        ("PATCH", f"{API}/patients/{pid}", {"notes": "x"}),
        ("POST", f"{API}/patients/{pid}/archive", None),
        ("GET", f"{API}/patients/{pid}/sessions", None),
        ("GET", f"{API}/patients/{pid}/progress", None),
        ("GET", f"{API}/patients/{pid}/impairment-map", None),
        ("GET", f"{API}/sessions/{sid}", None),
        ("GET", f"{API}/sessions/{sid}/export.csv", None),
        ("GET", f"{API}/sessions/{sid}/telemetry", None),
        ("GET", f"{API}/sessions/{sid}/impairment-map", None),
        ("POST", f"{API}/sessions", {"patient_id": pid, "task": {"kind": "zero_force"}}),
    ):
        r = world.client.request(method, url, json=body, headers=b)
        assert r.status_code == 404, (method, url, r.status_code)
    assert world.client.get(f"{API}/patients", headers=b).json() == {"items": [], "total": 0}
    assert world.client.get(f"{API}/sessions", headers=b).json() == []
    # and the patient is untouched
    assert world.client.get(f"{API}/patients/{pid}", headers=world.h("a")).json()["notes"] == ""
