"""End to end on the real runtime: the service, the simulated rig, two reaching sessions.

``server.compose.build_services`` builds the real pieces (SimRig with its simulated
patient, the 1 kHz Runtime, the app, the recorder) on a :class:`control.clock.SimClock`.
The test drives the simulated time itself with ``runtime.run_for`` in one-second steps
and runs one recorder round after each step (the recorder's own wall-clock thread is
given a period it never reaches), while it calls the API through a ``TestClient``. The
recorder needs no wall time: its map period is the only wall-clock part, and the final
map is written by ``POST /runtime/stop``.

Session 1: a new patient (the simulated patient's geometry and arm weight) plays 60 s
of the reaching game from the console's options; after stop the trials, their metrics
and the final impairment map are stored. Session 2 warm-starts from that map and
tracks better over its first 5 s than session 1 did over its first 5 s.
"""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from control.clock import SimClock
from server.bootstrap import create_user
from server.compose import build_services, game_targets
from server.config import Settings
from server.db import make_engine
from server.models import Base, SafetyEvent, TelemetryChunk

API = "/api/v1"
EMAIL = "clinician@example.org"
PASSWORD = "correct-horse-battery"
#: The console's options for a game (docs/console.md), as the session page sends them.
GAME = {
    "kind": "reach_game",
    "options": {
        "duration_s": 600,
        "assistance": {"kp_scale": 1.0, "kd_scale": 1.0},
        "forgetting": 0.0,
        "reach_range_m": 0.12,
        "n_targets": 16,
        "target_time_s": 6.0,
        "target_set": "centre_out",
    },
}
PLAY_S = 60.0
WINDOW_S = 5.0
IDLE_S = 3.0  # the arm rests (vented) before each session, so both start alike


def _run(services, seconds: float) -> None:
    """Advance simulated time in 1 s steps, one recorder round after each."""
    recorder = services.app.state.recorder
    left = seconds
    while left > 1e-9:
        step = min(1.0, left)
        services.runtime.run_for(step)
        recorder.step()
        left -= step


def _tracking_rms_m(runtime, t0: float, window_s: float) -> float:
    """RMS over the window of |x_hat - x_des| (x, y, z), m, active ticks only."""
    tel = runtime.telemetry_since(t0)
    t = tel["t_s"]
    keep = (t >= t0) & (t < t0 + window_s) & (tel["mode"] == tel["mode"][-1])
    e = tel["x_hat"][keep, :3] - tel["x_des"][keep, :3]
    assert keep.sum() > 0.9 * window_s * 1000  # the window is really there, tick by tick
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def _task_start_t(runtime, after_seq: int) -> float:
    started = [e for e in runtime.events_since(after_seq) if e.kind == "task_started"]
    assert len(started) == 1, [e.kind for e in runtime.events_since(after_seq)]
    return started[0].t_s


def _session(client: TestClient, h: dict, services, pid: int) -> tuple[int, float, dict]:
    """Plan and start a game session; returns (session id, task start time, start body)."""
    r = client.post(f"{API}/sessions", json={"patient_id": pid, "task": GAME}, headers=h)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    seq = max((e.seq for e in services.runtime.events_since(0)), default=0)
    r = client.post(f"{API}/runtime/start", json={"session_id": sid}, headers=h)
    assert r.status_code == 200, r.text
    services.runtime.run_for(0.002)  # the loop takes the commands at a tick boundary
    assert services.runtime.snapshot().mode.value == "active"
    return sid, _task_start_t(services.runtime, seq), r.json()


@pytest.fixture
def e2e(tmp_path):
    # SQLite only: the PostgreSQL variant doubles a minute-long test for no new path (the
    # stores and routes are tested on both databases in the other server tests).
    db_url = f"sqlite:///{tmp_path / 'e2e.db'}"
    engine = make_engine(db_url)
    Base.metadata.create_all(engine)
    engine.dispose()
    settings = Settings(
        database_url=db_url,
        rig="sim",
        recorder_period_s=3600.0,  # rounds are the test's own (see the module docstring)
        map_snapshot_period_s=3600.0,
    )
    services = build_services(settings, with_scene=False, seed=0, clock=SimClock())
    with TestClient(services.app) as client:
        with services.app.state.session_factory() as db:
            create_user(db, EMAIL, PASSWORD, "Clinic E2E", admin=False)
            db.commit()
        r = client.post(f"{API}/auth/login", json={"email": EMAIL, "password": PASSWORD})
        assert r.status_code == 200, r.text
        h = {"Authorization": f"Bearer {r.json()['access_token']}"}
        yield services, client, h
    services.runtime.close()


def test_two_sessions_store_trials_and_warm_start(e2e) -> None:
    services, client, h = e2e
    runtime, rig = services.runtime, services.rig
    geometry = rig.patient_geometry()
    patient = {
        "code": "E2E-01",
        "affected_side": "right",
        "upper_arm_length_m": round(geometry["upper_arm_length_m"], 4),
        "shoulder_offset_m": round(geometry["shoulder_offset_m"], 4),
        "arm_weight_n": rig.config.patient.arm_weight_n,
        "notes": "",
    }
    r = client.post(f"{API}/patients", json=patient, headers=h)
    assert r.status_code == 201, r.text
    pid = r.json()["id"]

    _run(services, IDLE_S)
    sid1, t1, _ = _session(client, h, services, pid)
    # The controller runs on this patient's geometry and prior.
    assert runtime.params.arm.ua_m == pytest.approx(patient["upper_arm_length_m"])
    assert runtime.params.arm.v_m == pytest.approx(patient["shoulder_offset_m"])
    assert [e.kind for e in runtime.events_since(0)].count("patient") == 1
    # The console's options became the runtime's game: its targets and timeout.
    started = [e for e in runtime.events_since(0) if e.kind == "task_started"][-1]
    expected = game_targets("centre_out", 0.12, 16)
    assert started.data["options"]["targets"] == expected
    assert started.data["options"]["timeout_s"] == 6.0
    _run(services, WINDOW_S)
    rms1 = _tracking_rms_m(runtime, t1, WINDOW_S)
    _run(services, PLAY_S - WINDOW_S)
    game = runtime.snapshot().game
    assert game["reached"] >= 5 and game["score"] > 0  # the simulated patient plays
    r = client.post(f"{API}/runtime/stop", headers=h)
    assert r.status_code == 200, r.text
    services.runtime.run_for(0.002)

    s1 = client.get(f"{API}/sessions/{sid1}", headers=h).json()
    assert s1["status"] == "completed"
    assert s1["controller_params"]["warm_start_map_id"] is None  # a new patient
    trials = s1["trials"]
    # Every target shown became a trial; the reached ones have movement metrics.
    assert len(trials) in (game["shown"], game["shown"] - 1)
    assert [tr["index"] for tr in trials] == list(range(len(trials)))
    reached = [tr for tr in trials if tr["reached"]]
    assert len(reached) >= game["reached"] - 1
    for tr in reached:
        assert tr["movement_time_s"] is not None and tr["movement_time_s"] > 0
        # The reach ends inside the target radius, so the ratio may dip just below 1.
        assert tr["path_length_ratio"] is not None and 0.0 < tr["path_length_ratio"] < 10.0
        assert tr["peak_speed_m_s"] is not None and tr["peak_speed_m_s"] > 0
    with services.app.state.session_factory() as db:
        chunks = db.scalars(
            select(TelemetryChunk).where(TelemetryChunk.session_id == sid1)
        ).all()
        kinds = db.scalars(select(SafetyEvent.kind).where(SafetyEvent.session_id == sid1)).all()
    assert len(chunks) >= PLAY_S - 1  # one chunk a recorder round
    # (task_stopped is not among them: POST /runtime/stop flushes the recorder before the
    # loop has taken the stop, so that event is filed without a session; see docs/service.md)
    assert "task_started" in kinds and "trip" not in kinds
    m = client.get(f"{API}/patients/{pid}/impairment-map", headers=h)
    assert m.status_code == 200, m.text
    map1 = m.json()
    assert map1["session_id"] == sid1 and map1["is_final"]
    assert map1["a_hat"] == pytest.approx(runtime.export_learned()["a_hat"])

    # Session 2 starts from that map and tracks better from its first seconds.
    _run(services, IDLE_S)
    sid2, t2, _ = _session(client, h, services, pid)
    s2 = client.get(f"{API}/sessions/{sid2}", headers=h).json()
    assert s2["controller_params"]["warm_start_map_id"] is not None
    # At the tick boundary: this patient's parameters, then the map, then the session's
    # gains (the console's assistance and forgetting), then the game.
    kinds2 = [e.kind for e in runtime.events_since(0)]
    last = len(kinds2) - 1 - kinds2[::-1].index("task_started")
    before = [k for k in kinds2[last - 3 : last] if k != "params"]
    assert before[-2:] == ["patient", "learned_imported"]
    _run(services, WINDOW_S)
    rms2 = _tracking_rms_m(runtime, t2, WINDOW_S)
    assert rms2 < rms1, (rms1, rms2)
    client.post(f"{API}/runtime/stop", headers=h)
    print(f"tracking RMS over the first {WINDOW_S:.0f} s: cold {rms1 * 1e3:.1f} mm, "
          f"warm {rms2 * 1e3:.1f} mm")
