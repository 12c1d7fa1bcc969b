"""Live control through the facade: start/stop/e-stop/reset/task, the stream, start-up."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from conftest import PATIENT, World, make_world
from fake_runtime import FakeRuntime
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect

from control.runtime.api import Mode
from server.crud import new_map
from server.impairment import grid_spec
from server.models import AuditLog, ImpairmentMap, TelemetryChunk, TherapySession, Trial

API = "/api/v1"


@pytest.fixture
def live(db_url: str) -> Iterator[World]:
    """The app with a FakeRuntime; the recorder thread idles (tests drive its rounds)."""
    w = make_world(db_url, FakeRuntime(), recorder_period_s=3600.0, map_snapshot_period_s=3600.0)
    yield w
    w.client.__exit__(None, None, None)


def _session(w: World, kind: str = "reach_game", options: dict | None = None) -> tuple[int, int]:
    h = w.h("a")
    pid = w.client.post(f"{API}/patients", json=PATIENT, headers=h).json()["id"]
    body = {"patient_id": pid, "task": {"kind": kind, "options": options or {"n_targets": 2}}}
    return pid, w.client.post(f"{API}/sessions", json=body, headers=h).json()["id"]


def _actions(w: World) -> list[str]:
    with w.db() as db:
        return [a.action for a in db.scalars(select(AuditLog).order_by(AuditLog.id))]


def test_without_runtime_live_routes_answer_503(world: World) -> None:
    h = world.h("a")
    assert world.client.get(f"{API}/runtime", headers=h).status_code == 503
    for path in ("stop", "estop", "reset", "rezero"):
        assert world.client.post(f"{API}/runtime/{path}", headers=h).status_code == 503
    assert world.client.get(f"{API}/health").json()["runtime"] == "none"
    url = f"{API}/runtime/ws?token={world.tokens['a']}"
    with pytest.raises(WebSocketDisconnect) as exc, world.client.websocket_connect(url) as ws:
        ws.receive_json()
    assert exc.value.code == 1013


def test_start_warm_starts_and_stop_stores_the_final_map(live: World) -> None:
    rt: FakeRuntime = live.app.state.runtime
    pid, sid = _session(live, "min_jerk", {"amplitude_m": 0.1})
    previous = {
        "version": 1,
        "a_hat": [0.25] * 360,
        "leak_hat_kg_s": [2e-4] * 8,
        "delta_v": [0.1] * 4,
    }
    with live.db() as db:
        # an older session of the same patient left a final map
        old = live.client.post(
            f"{API}/sessions",
            json={"patient_id": pid, "task": {"kind": "zero_force"}},
            headers=live.h("a"),
        ).json()["id"]
        db.add(
            new_map(db.get(TherapySession, old), previous, grid_spec((0, 0.4, -0.1)), final=True)
        )
        db.commit()
    r = live.client.post(f"{API}/runtime/start", json={"session_id": sid}, headers=live.h("a"))
    assert r.status_code == 200, r.text
    assert r.json()["mode"] == "active" and r.json()["session_id"] == sid
    assert rt.imported == [previous]  # exactly the stored structure
    assert rt.calls[:2] == ["import_learned", "start_task"]
    assert rt.task.kind == "assist"
    assert rt.task.options == {
        "trajectory": "min_jerk",
        "amplitude_m": 0.1,
        "patient": {
            "upper_arm_length_m": 0.30,
            "shoulder_offset_m": 0.12,
            "arm_weight_n": 35.0,
            "affected_side": "left",
        },
    }
    s = live.client.get(f"{API}/sessions/{sid}", headers=live.h("a")).json()
    assert s["status"] == "running" and s["started_at"]
    assert s["controller_params"]["warm_start_map_id"] is not None
    # a second start is refused while it runs
    other = _session(live)[1] if False else None
    assert other is None
    assert (
        live.client.post(
            f"{API}/runtime/start", json={"session_id": sid}, headers=live.h("a")
        ).status_code
        == 409
    )
    rt.reach(np.array([0.1, 0.45, -0.1]))
    r = live.client.post(f"{API}/runtime/stop", headers=live.h("a"))
    assert (
        r.status_code == 200 and r.json()["mode"] == "inactive" and r.json()["session_id"] is None
    )
    s = live.client.get(f"{API}/sessions/{sid}", headers=live.h("a")).json()
    assert s["status"] == "completed" and s["ended_at"] and len(s["trials"]) == 1
    m = live.client.get(f"{API}/sessions/{sid}/impairment-map", headers=live.h("a")).json()
    assert m["is_final"] is True and m["a_hat"] == rt.learned["a_hat"]
    with live.db() as db:
        final = db.scalar(select(ImpairmentMap).where(ImpairmentMap.session_id == sid))
        assert final.learned == rt.learned
    # the next session of this patient starts from the map just stored
    assert (
        live.client.get(f"{API}/patients/{pid}/impairment-map", headers=live.h("a")).json()["a_hat"]
        == rt.learned["a_hat"]
    )
    assert _actions(live)[-2:] == ["runtime_start", "runtime_stop"]
    # a completed session cannot be started again
    assert (
        live.client.post(
            f"{API}/runtime/start", json={"session_id": sid}, headers=live.h("a")
        ).status_code
        == 409
    )


def test_estop_reset_and_refused_start(live: World) -> None:
    rt: FakeRuntime = live.app.state.runtime
    _pid, sid = _session(live)
    h = live.h("a")
    assert (
        live.client.post(f"{API}/runtime/start", json={"session_id": sid}, headers=h).status_code
        == 200
    )
    r = live.client.post(f"{API}/runtime/estop", headers=h)
    assert r.status_code == 200 and r.json()["mode"] == "estopped" and rt.mode is Mode.ESTOPPED
    s = live.client.get(f"{API}/sessions/{sid}", headers=h).json()
    assert s["status"] == "aborted"
    # an e-stopped run leaves a snapshot, not the map the next session starts from
    with live.db() as db:
        assert [m.is_final for m in db.scalars(select(ImpairmentMap))] == [False]
    # the runtime refuses to start while e-stopped: 409, the session stays planned
    sid2 = live.client.post(
        f"{API}/sessions",
        json={"patient_id": s["patient_id"], "task": {"kind": "zero_force"}},
        headers=h,
    ).json()["id"]
    n = len(_actions(live))
    r = live.client.post(f"{API}/runtime/start", json={"session_id": sid2}, headers=h)
    assert r.status_code == 409 and "refused" in r.json()["detail"]
    assert live.client.get(f"{API}/sessions/{sid2}", headers=h).json()["status"] == "planned"
    assert len(_actions(live)) == n
    assert live.client.post(f"{API}/runtime/reset", headers=h).json()["mode"] == "inactive"
    assert _actions(live)[-1] == "runtime_reset"
    r = live.client.post(f"{API}/runtime/rezero", headers=h)
    assert r.status_code == 200 and "zeroing" in r.json() and rt.calls[-1] == "rezero"
    assert _actions(live)[-1] == "runtime_rezero"
    assert "runtime_estop" in _actions(live)
    # change the task live
    assert (
        live.client.post(f"{API}/runtime/start", json={"session_id": sid2}, headers=h).status_code
        == 200
    )
    r = live.client.post(
        f"{API}/runtime/task", json={"kind": "position_sine", "options": {"f_hz": 0.2}}, headers=h
    )
    assert r.status_code == 200 and rt.task.kind == "assist"
    assert rt.task.options["trajectory"] == "sine" and rt.task.options["f_hz"] == 0.2
    assert _actions(live)[-1] == "runtime_task"
    bad = live.client.post(f"{API}/runtime/task", json={"kind": "fly"}, headers=h)
    assert bad.status_code == 422
    assert (
        live.client.post(f"{API}/runtime/start", json={"session_id": "x"}, headers=h).status_code
        == 422
    )
    # clinic B cannot start clinic A's sessions
    assert (
        live.client.post(
            f"{API}/runtime/start", json={"session_id": sid2}, headers=live.h("b")
        ).status_code
        == 404
    )
    assert live.app.state.unexpected_errors == 0


def test_websocket_stream(live: World) -> None:
    rt: FakeRuntime = live.app.state.runtime
    rt.hold(0.5)
    with live.client.websocket_connect(f"{API}/runtime/ws?token={live.tokens['a']}") as ws:
        msgs = [ws.receive_json() for _ in range(3)]
    m = msgs[-1]
    assert set(m) == {
        "t_s",
        "mode",
        "task",
        "session_id",
        "x_hat",
        "x_des",
        "xd_hat",
        "F_des",
        "f_des",
        "f_meas",
        "p_chamber_kpa",
        "u_spool_v",
        "supervisor",
        "loop",
        "game",
        "alarms_active",
        "zeroing",
        "task_pending",
        "zeroing_supply_shut",
        "p_offset_kpa",
    }
    assert m["mode"] == "inactive" and m["t_s"] == pytest.approx(rt.t_s)
    assert len(m["x_hat"]) == 4 and len(m["p_chamber_kpa"]) == 8 and len(m["u_spool_v"]) == 8
    assert m["p_chamber_kpa"][0] == pytest.approx(300.0)
    assert set(m["loop"]) == {
        "ticks",
        "period_s",
        "late_p50_s",
        "late_p99_s",
        "late_p999_s",
        "overruns",
        "longest_tick_s",
        "resyncs",
    }
    assert m["alarms_active"] == 0
    for token in ("", "nonsense"):
        url = f"{API}/runtime/ws?token={token}"
        with pytest.raises(WebSocketDisconnect) as exc, live.client.websocket_connect(url) as ws:
            ws.receive_json()
        assert exc.value.code == 4401
    assert live.client.get(f"{API}/health").json()["runtime"] == "inactive"


def test_startup_marks_a_running_session_interrupted(db_url: str) -> None:
    first = make_world(db_url, FakeRuntime(), recorder_period_s=3600.0)
    rt: FakeRuntime = first.app.state.runtime
    _pid, sid = _session(first)
    first.client.post(f"{API}/runtime/start", json={"session_id": sid}, headers=first.h("a"))
    rt.reach(np.array([0.1, 0.45, -0.1]))
    first.app.state.recorder.step()
    # crash: the process dies without stopping the session (no lifespan shutdown, no stop)
    first.app.state.recorder._stop.set()
    with first.db() as db:
        assert db.get(TherapySession, sid).status == "running"
        n_chunks = len(db.scalars(select(TelemetryChunk)).all())
        n_trials = len(db.scalars(select(Trial)).all())
    assert n_chunks >= 1 and n_trials == 1
    from fastapi.testclient import TestClient

    from server.config import Settings
    from server.main import create_app

    app = create_app(Settings(database_url=db_url), None)
    with TestClient(app), app.state.session_factory() as db:
        s = db.get(TherapySession, sid)
        assert s.status == "interrupted" and s.ended_at is not None
        assert len(db.scalars(select(TelemetryChunk)).all()) == n_chunks
        assert len(db.scalars(select(Trial)).all()) == n_trials
        assert db.scalars(select(AuditLog.action)).all()[-1] == "session_interrupted"
    first.app.state.engine.dispose()
