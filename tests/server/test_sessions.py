"""Sessions, trials, telemetry, impairment maps, valve characterizations and alarms."""

from __future__ import annotations

import csv
import datetime as dt
import io

import numpy as np
from conftest import PATIENT, World
from sqlalchemy import select

from server.crud import new_map
from server.impairment import grid_spec
from server.models import Alarm, AuditLog, SafetyEvent, TherapySession, Trial
from server.telemetry import encode_chunk

API = "/api/v1"
LEARNED = {"version": 1, "a_hat": [0.0] * 360, "leak_hat_kg_s": [1e-4] * 8, "delta_v": [0.0] * 4}


def _patient_and_session(world: World, kind: str = "reach_game") -> tuple[int, int]:
    h = world.h("a")
    pid = world.client.post(f"{API}/patients", json=PATIENT, headers=h).json()["id"]
    r = world.client.post(
        f"{API}/sessions",
        json={"patient_id": pid, "task": {"kind": kind, "options": {"n_targets": 3}}},
        headers=h,
    )
    assert r.status_code == 201, r.text
    return pid, r.json()["id"]


def test_plan_and_read_a_session(world: World) -> None:
    pid, sid = _patient_and_session(world)
    s = world.client.get(f"{API}/sessions/{sid}", headers=world.h("a")).json()
    assert s["status"] == "planned" and s["patient_id"] == pid
    assert s["clinician_id"] == world.ids["a"]
    assert s["task"] == {"kind": "reach_game", "options": {"n_targets": 3}}
    assert s["trials"] == [] and s["metrics"]["trials"] == 0 and s["software_version"]
    listed = world.client.get(f"{API}/patients/{pid}/sessions", headers=world.h("a")).json()
    assert [x["id"] for x in listed] == [sid]
    p = world.client.get(f"{API}/patients/{pid}", headers=world.h("a")).json()
    assert p["session_count"] == 1 and p["last_session_at"] is not None
    for bad in (
        {"patient_id": pid, "task": {"kind": "juggle"}},
        {"patient_id": pid, "task": {"kind": "zero_force", "speed": 1}},
        {"patient_id": 999999, "task": {"kind": "zero_force"}},
        {"patient_id": "1", "task": {"kind": "zero_force"}},
        {"task": {"kind": "zero_force"}},
    ):
        r = world.client.post(f"{API}/sessions", json=bad, headers=world.h("a"))
        assert r.status_code in (404, 422), (bad, r.status_code)
    with world.db() as db:
        assert len(db.scalars(select(TherapySession)).all()) == 1
    assert world.app.state.unexpected_errors == 0


def _trial(sid: int, index: int, **metrics: float) -> Trial:
    return Trial(
        session_id=sid,
        index=index,
        target_m=[0.1, 0.4, 0.0],
        start_m=[0.0, 0.4, 0.0],
        shown_at_s=10.0 * index,
        end_s=10.0 * index + 2.0,
        reached=index % 2 == 0,
        **metrics,
    )


def test_metrics_progress_and_csv(world: World) -> None:
    pid, sid = _patient_and_session(world)
    with world.db() as db:
        db.add_all(
            [
                _trial(sid, 0, movement_time_s=1.0, sparc=-1.5, peak_speed_m_s=0.3),
                _trial(sid, 1, movement_time_s=2.0, sparc=-2.5, peak_speed_m_s=0.5),
            ]
        )
        db.commit()
    s = world.client.get(f"{API}/sessions/{sid}", headers=world.h("a")).json()
    assert [t["index"] for t in s["trials"]] == [0, 1]
    m = s["metrics"]
    assert m["trials"] == 2 and m["success_rate"] == 0.5
    assert m["mean_movement_time_s"] == 1.5 and m["mean_sparc"] == -2.0 and m["mean_ldlj"] is None
    prog = world.client.get(f"{API}/patients/{pid}/progress", headers=world.h("a")).json()
    assert prog["sessions"][0]["session_id"] == sid
    assert prog["sessions"][0]["mean_peak_speed_m_s"] == 0.4
    r = world.client.get(f"{API}/sessions/{sid}/export.csv", headers=world.h("a"))
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert [row["trial_index"] for row in rows] == ["0", "1"]
    assert rows[1]["movement_time_s"] == "2.0" and rows[0]["patient_code"] == "P-001"
    assert rows[0]["ldlj"] == ""


def test_telemetry_range_and_trial_samples(world: World) -> None:
    _pid, sid = _patient_and_session(world)
    t = np.arange(0.0, 3.0, 1e-3)
    x = np.column_stack([0.1 * t, np.full_like(t, 0.4), np.zeros_like(t), np.zeros_like(t)])
    xd = np.column_stack([np.full_like(t, 0.1), np.zeros((t.size, 3))])
    with world.db() as db:
        for k in range(3):  # three 1-s chunks
            sl = slice(1000 * k, 1000 * (k + 1))
            db.add(
                encode_chunk(sid, {"t_s": t[sl], "x_hat": x[sl], "xd_hat": xd[sl], "x_des": x[sl]})
            )
        trial = _trial(sid, 0)
        trial.shown_at_s, trial.end_s = 0.5, 1.5
        db.add(trial)
        db.commit()
        tid = trial.id
    h = world.h("a")
    r = world.client.get(
        f"{API}/sessions/{sid}/telemetry?start_s=0.9995&end_s=2.5&points=50&columns=x_hat",
        headers=h,
    ).json()
    assert set(r) == {"t_s", "x_hat"} and len(r["t_s"]) == 50
    assert r["t_s"][0] >= 0.9995 and r["t_s"][-1] <= 2.5
    assert abs(r["t_s"][0] - 1.0) < 1e-6 and abs(r["t_s"][-1] - 2.5) < 1e-6
    np.testing.assert_allclose(np.array(r["x_hat"])[:, 0], 0.1 * np.array(r["t_s"]), atol=1e-6)
    whole = world.client.get(f"{API}/sessions/{sid}/telemetry?points=100000", headers=h).json()
    assert len(whole["t_s"]) == 3000 and set(whole) == {"t_s", "x_hat", "x_des"}
    for bad in (
        "columns=nope",
        "points=0",
        "start_s=2&end_s=1",
        "start_s=abc",
        "columns=x_hat;drop",
    ):
        resp = world.client.get(f"{API}/sessions/{sid}/telemetry?{bad}", headers=h)
        assert resp.status_code == 422, bad
    s = world.client.get(f"{API}/sessions/{sid}/trials/{tid}/samples", headers=h).json()
    assert s["t_s"][0] >= 0.5 and s["t_s"][-1] <= 1.5 and len(s["t_s"]) == 1001
    np.testing.assert_allclose(s["speed_m_s"], 0.1, atol=1e-6)
    assert s["target_m"] == [0.1, 0.4, 0.0]
    assert (
        world.client.get(f"{API}/sessions/{sid}/trials/999/samples", headers=h).status_code == 404
    )
    assert world.app.state.unexpected_errors == 0


def test_latest_map_prefers_the_newest_final(world: World) -> None:
    pid, sid = _patient_and_session(world)
    h = world.h("a")
    assert world.client.get(f"{API}/patients/{pid}/impairment-map", headers=h).status_code == 404
    assert world.client.get(f"{API}/sessions/{sid}/impairment-map", headers=h).status_code == 404
    grid = grid_spec((0.0, 0.4, -0.1))
    t0 = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
    with world.db() as db:
        session = db.get(TherapySession, sid)
        rows = []
        for i, final in enumerate((False, True, False)):
            learned = {**LEARNED, "a_hat": [float(i + 1)] * 360}
            row = new_map(session, learned, grid, final=final)
            row.created_at = t0 + dt.timedelta(minutes=i)
            rows.append(row)
        db.add_all(rows)
        db.commit()
    m = world.client.get(f"{API}/patients/{pid}/impairment-map", headers=h).json()
    assert m["is_final"] is True and m["a_hat"] == [2.0] * 360
    assert m["grid"] == {
        "centre_m": [0.0, 0.4, -0.1],
        "spacing_m": 0.1,
        "shape": [8, 5, 3],
        "sigma_m": 0.0762,
    }
    assert len(m["centres_m"]) == 120 and len(m["force_n"]) == 120
    assert m["summary"]["max_abs_force_n"] >= m["summary"]["mean_abs_force_n"] > 0
    assert world.client.get(f"{API}/sessions/{sid}/impairment-map", headers=h).json()["is_final"]


def test_valve_characterizations(world: World) -> None:
    h = world.h("a")
    body = {
        "rig": "sim",
        "valve_index": 3,
        "raw_points": [[6.0, 7.9e5, 1.0e5, 2e-3]],
        "constants": {"C": 1.2e-8},
        "residual": 0.01,
        "notes": "bench",
    }
    r = world.client.post(f"{API}/valve-characterizations", json=body, headers=h)
    assert r.status_code == 201
    vid = r.json()["id"]
    got = world.client.get(f"{API}/valve-characterizations/{vid}", headers=h).json()
    assert {k: got[k] for k in body} == body
    assert [
        v["id"] for v in world.client.get(f"{API}/valve-characterizations", headers=h).json()
    ] == [vid]
    for bad in (
        {**body, "residual": -1.0},
        {**body, "valve_index": 8},
        {**body, "extra": 1},
        {**body, "raw_points": [["a"]]},
    ):
        assert (
            world.client.post(f"{API}/valve-characterizations", json=bad, headers=h).status_code
            == 422
        )
    assert world.client.get(f"{API}/valve-characterizations/999", headers=h).status_code == 404


def test_alarms_list_and_acknowledge(world: World) -> None:
    _pid, sid = _patient_and_session(world)
    with world.db() as db:
        ev = SafetyEvent(session_id=sid, seq=1, t_s=3.0, kind="trip", data={"reason": "p"})
        db.add(ev)
        db.flush()
        db.add_all(
            [
                Alarm(
                    event_id=ev.id,
                    session_id=sid,
                    t_s=3.0,
                    priority="low",
                    kind="reset",
                    message="m1",
                ),
                Alarm(
                    event_id=ev.id,
                    session_id=sid,
                    t_s=3.0,
                    priority="high",
                    kind="trip",
                    message="m2",
                ),
                Alarm(
                    event_id=None,
                    session_id=None,
                    t_s=4.0,
                    priority="medium",
                    kind="rig",
                    message="m3",
                ),
            ]
        )
        db.commit()
    h = world.h("a")
    alarms = world.client.get(f"{API}/alarms?active=true", headers=h).json()
    assert [a["priority"] for a in alarms] == ["high", "medium", "low"]
    high = alarms[0]["id"]
    r = world.client.post(f"{API}/alarms/{high}/ack", headers=h).json()
    assert r["acknowledged_by"] == world.ids["a"] and r["acknowledged_at"]
    assert len(world.client.get(f"{API}/alarms?active=true", headers=h).json()) == 2
    assert [a["id"] for a in world.client.get(f"{API}/alarms?active=false", headers=h).json()] == [
        high
    ]
    # clinic B sees only the rig alarm that belongs to no session
    b_alarms = world.client.get(f"{API}/alarms", headers=world.h("b")).json()
    assert [a["kind"] for a in b_alarms] == ["rig"]
    assert world.client.post(f"{API}/alarms/{high}/ack", headers=world.h("b")).status_code == 404
    with world.db() as db:
        acks = db.scalars(select(AuditLog).where(AuditLog.action == "acknowledge")).all()
    assert [(a.record_id, a.user_id) for a in acks] == [(high, world.ids["a"])]
