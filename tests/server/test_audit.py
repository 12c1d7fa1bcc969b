"""The audit trail: every change is logged in its transaction; entries never change."""

from __future__ import annotations

import pytest
from conftest import PATIENT, World
from sqlalchemy import delete, select, update

from server import audit
from server.audit import AuditImmutableError
from server.models import AuditLog

API = "/api/v1"


def _entries(world: World) -> list[AuditLog]:
    with world.db() as db:
        return list(db.scalars(select(AuditLog).order_by(AuditLog.id)))


def test_every_change_is_audited(world: World) -> None:
    h = world.h("a")
    pid = world.client.post(f"{API}/patients", json=PATIENT, headers=h).json()["id"]
    world.client.patch(f"{API}/patients/{pid}", json={"arm_weight_n": 41.0}, headers=h)
    world.client.post(f"{API}/patients/{pid}/archive", headers=h)
    body = {"email": "n@example.org", "password": "long-enough-pw", "role": "admin"}
    uid = world.client.post(f"{API}/users", json=body, headers=world.h("admin")).json()["id"]
    vc = {
        "rig": "sim",
        "raw_points": [[6.0, 1e5, 2e5, 0.001]],
        "constants": {"c": 1.0},
        "residual": 0.1,
    }
    vid = world.client.post(f"{API}/valve-characterizations", json=vc, headers=h).json()["id"]
    world.client.post(f"{API}/auth/logout", headers=h)
    got = [
        (e.action, e.table_name, e.record_id, e.user_id)
        for e in _entries(world)
        if e.action not in ("login",)
    ]
    a, admin = world.ids["a"], world.ids["admin"]
    assert got[:5] == [
        ("create", "patient", pid, a),
        ("update", "patient", pid, a),
        ("archive", "patient", pid, a),
        ("create", "user_account", uid, admin),
        ("create", "valve_characterization", vid, a),
    ]
    assert got[5][0] == "logout" and got[5][3] == a
    change = next(e.change for e in _entries(world) if e.action == "update")
    assert change == {"arm_weight_n": [35.0, 41.0]}
    created = next(e.change for e in _entries(world) if e.action == "create")
    assert created["code"] == "P-001" and created["arm_weight_n"] == 35.0
    # passwords never reach the audit trail
    assert all("long-enough-pw" not in str(e.change) for e in _entries(world))


def test_refused_changes_leave_no_entry(world: World) -> None:
    n = len(_entries(world))
    world.client.post(f"{API}/patients", json={**PATIENT, "arm_weight_n": -1}, headers=world.h("a"))
    world.client.post(
        f"{API}/users", json={"email": "x@y.z", "password": "p" * 12}, headers=world.h("a")
    )
    assert len(_entries(world)) == n


def test_entries_cannot_be_updated_or_deleted(world: World) -> None:
    entry_id = _entries(world)[0].id
    with world.db() as db:
        e = db.get(AuditLog, entry_id)
        e.action = "forged"
        with pytest.raises(AuditImmutableError):
            db.commit()
        db.rollback()
        e = db.get(AuditLog, entry_id)
        db.delete(e)
        with pytest.raises(AuditImmutableError):
            db.commit()
        db.rollback()
        with pytest.raises(AuditImmutableError):
            db.execute(update(AuditLog).values(action="forged"))
        with pytest.raises(AuditImmutableError):
            db.execute(delete(AuditLog))
        db.rollback()
    assert _entries(world)[0].action == "login"


def test_record_is_part_of_the_callers_transaction(world: World) -> None:
    n = len(_entries(world))
    with world.db() as db:
        audit.record(db, user_id=None, action="probe")
        db.rollback()
    assert len(_entries(world)) == n
