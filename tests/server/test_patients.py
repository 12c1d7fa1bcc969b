"""Patients: create, list, search, change, archive; bad input is a 4xx and changes nothing."""

from __future__ import annotations

import json

from conftest import PATIENT, World
from sqlalchemy import select

from server.models import AuditLog, Patient

API = "/api/v1"


def _dump(world: World) -> list[tuple]:
    """Every patient row and audit row: what 'database unchanged' compares."""
    with world.db() as db:
        patients = [
            (p.id, p.code, p.arm_weight_n, p.upper_arm_length_m, p.notes, p.archived)
            for p in db.scalars(select(Patient).order_by(Patient.id))
        ]
        audits = [(a.id, a.action) for a in db.scalars(select(AuditLog).order_by(AuditLog.id))]
    return patients + audits


def test_create_read_update_archive(world: World) -> None:
    h = world.h("a")
    r = world.client.post(f"{API}/patients", json=PATIENT, headers=h)
    assert r.status_code == 201
    p = r.json()
    assert {k: p[k] for k in PATIENT} == PATIENT
    assert p["archived"] is False and p["session_count"] == 0 and p["last_session_at"] is None
    r = world.client.patch(f"{API}/patients/{p['id']}", json={"arm_weight_n": 40.5}, headers=h)
    assert r.status_code == 200 and r.json()["arm_weight_n"] == 40.5
    assert r.json()["updated_at"] >= p["updated_at"]
    r = world.client.post(f"{API}/patients/{p['id']}/archive", headers=h)
    assert r.json()["archived"] is True
    # archived patients leave the default list but are never deleted
    assert world.client.get(f"{API}/patients", headers=h).json()["total"] == 0
    listed = world.client.get(f"{API}/patients?archived=true", headers=h).json()
    assert [x["id"] for x in listed["items"]] == [p["id"]]
    assert world.client.get(f"{API}/patients/{p['id']}", headers=h).status_code == 200
    # no session can be planned for an archived patient
    body = {"patient_id": p["id"], "task": {"kind": "zero_force"}}
    assert world.client.post(f"{API}/sessions", json=body, headers=h).status_code == 409


def test_list_search_and_paging(world: World) -> None:
    h = world.h("a")
    for i in range(7):
        body = {**PATIENT, "code": f"P-{i:03d}", "notes": "tremor" if i % 2 else ""}
        assert world.client.post(f"{API}/patients", json=body, headers=h).status_code == 201
    page = world.client.get(f"{API}/patients?offset=2&limit=3", headers=h).json()
    assert page["total"] == 7
    assert [x["code"] for x in page["items"]] == ["P-004", "P-003", "P-002"]
    found = world.client.get(f"{API}/patients?q=tremor", headers=h).json()
    assert sorted(x["code"] for x in found["items"]) == ["P-001", "P-003", "P-005"]
    assert world.client.get(f"{API}/patients?q=P-006", headers=h).json()["total"] == 1
    # LIKE wildcards in q are literal
    assert world.client.get(f"{API}/patients?q=%25", headers=h).json()["total"] == 0


def test_code_unique_per_clinic_only(world: World) -> None:
    assert (
        world.client.post(f"{API}/patients", json=PATIENT, headers=world.h("a")).status_code == 201
    )
    r = world.client.post(f"{API}/patients", json=PATIENT, headers=world.h("a"))
    assert r.status_code == 409 and "P-001" in r.json()["detail"]
    # the same code in another clinic is a different patient
    assert (
        world.client.post(f"{API}/patients", json=PATIENT, headers=world.h("b")).status_code == 201
    )


BAD_BODIES = [
    ({**PATIENT, "arm_weight_n": -3.0}, "arm_weight_n"),
    ({**PATIENT, "arm_weight_n": 151.0}, "arm_weight_n"),
    ({**PATIENT, "arm_weight_n": 4.9}, "arm_weight_n"),
    ({**PATIENT, "upper_arm_length_m": 0.14}, "upper_arm_length_m"),
    ({**PATIENT, "upper_arm_length_m": 0.46}, "upper_arm_length_m"),
    ({**PATIENT, "shoulder_offset_m": -0.01}, "shoulder_offset_m"),
    ({**PATIENT, "shoulder_offset_m": 0.31}, "shoulder_offset_m"),
    ({**PATIENT, "arm_weight_n": "35"}, "arm_weight_n"),
    ({**PATIENT, "arm_weight_n": None}, "arm_weight_n"),
    ({**PATIENT, "affected_side": "both"}, "affected_side"),
    ({**PATIENT, "code": ""}, "code"),
    ({**PATIENT, "code": "x" * 65}, "code"),
    ({**PATIENT, "code": 42}, "code"),
    ({**PATIENT, "name": "Jane Doe"}, "name"),
    ({k: v for k, v in PATIENT.items() if k != "affected_side"}, "affected_side"),
    ([PATIENT], "body"),
]


def test_bad_patient_bodies_are_refused(world: World) -> None:
    before = _dump(world)
    for body, field in BAD_BODIES:
        r = world.client.post(f"{API}/patients", json=body, headers=world.h("a"))
        assert r.status_code == 422, (body, r.text)
        assert field in r.json()["detail"], (field, r.json())
    assert _dump(world) == before
    assert world.app.state.unexpected_errors == 0


def test_malformed_non_finite_and_oversized(world: World) -> None:
    h = {**world.h("a"), "Content-Type": "application/json"}
    before = _dump(world)
    r = world.client.post(f"{API}/patients", content=b'{"code": "P-1", ', headers=h)
    assert r.status_code == 422 and r.json()["detail"]
    nan = json.dumps({**PATIENT, "arm_weight_n": float("nan")})
    assert world.client.post(f"{API}/patients", content=nan, headers=h).status_code == 422
    inf = json.dumps({**PATIENT, "arm_weight_n": float("inf")})
    assert world.client.post(f"{API}/patients", content=inf, headers=h).status_code == 422
    huge = json.dumps({**PATIENT, "notes": "x" * (1 << 20)})
    r = world.client.post(f"{API}/patients", content=huge, headers=h)
    assert r.status_code == 413 and "larger" in r.json()["detail"]
    assert _dump(world) == before
    assert world.app.state.unexpected_errors == 0


def test_bad_updates_change_nothing(world: World) -> None:
    h = world.h("a")
    pid = world.client.post(f"{API}/patients", json=PATIENT, headers=h).json()["id"]
    other = world.client.post(f"{API}/patients", json={**PATIENT, "code": "P-2"}, headers=h)
    assert other.status_code == 201
    before = _dump(world)
    for body, code in (
        ({"arm_weight_n": 0.0}, 422),
        ({"arm_weight_n": None}, 422),
        ({"id": 99}, 422),
        ({"code": "P-2"}, 409),
        ({"archived": False}, 422),
    ):
        r = world.client.patch(f"{API}/patients/{pid}", json=body, headers=h)
        assert r.status_code == code, (body, r.text)
    for url in (f"{API}/patients/999999", f"{API}/patients/abc", f"{API}/patients/-1"):
        assert world.client.get(url, headers=h).status_code in (404, 422)
    assert world.client.get(f"{API}/patients?limit=0", headers=h).status_code == 422
    assert world.client.get(f"{API}/patients?offset=-1", headers=h).status_code == 422
    assert _dump(world) == before
    assert world.app.state.unexpected_errors == 0


def test_unexpected_errors_become_a_generic_logged_500(world: World, caplog) -> None:
    from fastapi.testclient import TestClient

    def boom() -> None:
        raise ZeroDivisionError("secret internals")

    world.app.add_api_route(f"{API}/boom", boom)
    client = TestClient(world.app, raise_server_exceptions=False)
    r = client.get(f"{API}/boom")
    assert r.status_code == 500 and r.json() == {"detail": "internal server error"}
    assert "secret" not in r.text
    assert world.app.state.unexpected_errors == 1
    assert any("unexpected error" in rec.message for rec in caplog.records)
