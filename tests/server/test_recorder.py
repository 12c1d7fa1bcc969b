"""The recorder files telemetry, trials, safety events, alarms and maps from the runtime."""

from __future__ import annotations

import numpy as np
import pytest
from fake_runtime import FakeRuntime
from sqlalchemy import select

from server.config import Settings
from server.db import make_engine, make_session_factory
from server.live import LiveState
from server.models import (
    Alarm,
    Clinic,
    ImpairmentMap,
    Patient,
    SafetyEvent,
    TelemetryChunk,
    TherapySession,
    Trial,
    User,
)
from server.recorder import Recorder
from server.telemetry import decode_chunk


class Clock:
    """A settable monotonic clock."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def rig(db_url: str):
    engine = make_engine(db_url)
    factory = make_session_factory(engine)
    with factory() as db:
        c = Clinic(name="C")
        db.add(c)
        db.flush()
        u = User(clinic_id=c.id, email="u@x.org", password_hash="x", role="clinician")
        p = Patient(
            clinic_id=c.id,
            code="P",
            affected_side="right",
            upper_arm_length_m=0.3,
            shoulder_offset_m=0.1,
            arm_weight_n=30.0,
        )
        db.add_all([u, p])
        db.flush()
        s = TherapySession(
            patient_id=p.id,
            clinician_id=u.id,
            status="running",
            task={"kind": "reach_game"},
            software_version="t",
        )
        db.add(s)
        db.commit()
        sid = s.id
    runtime, live, clock = FakeRuntime(rate_hz=250.0), LiveState(), Clock()
    rec = Recorder(runtime, factory, live, Settings(database_url=db_url), clock=clock)
    yield runtime, rec, live, clock, factory, sid
    engine.dispose()


def test_telemetry_trials_events_and_maps(rig) -> None:
    runtime, rec, live, clock, factory, sid = rig
    runtime.hold(0.3)
    rec.step()  # no session yet: nothing is filed
    with factory() as db:
        assert db.scalars(select(TelemetryChunk)).all() == []
    live.session_id = sid
    rec.session_started(sid)
    targets = [np.array([0.15, 0.45, -0.1]), np.array([0.0, 0.55, 0.0])]
    start0 = runtime.hand_m.copy()
    runtime.reach(targets[0], T_s=1.0, reaction_s=0.2)
    rec.step()
    runtime.reach(targets[1], T_s=0.8, reaction_s=0.3)
    runtime._emit("target_shown", target_m=[0.1, 0.4, 0.0])  # replaced before being reached
    runtime.hold(0.5)
    runtime._emit("target_shown", target_m=[0.2, 0.4, 0.0])
    runtime.hold(0.2)
    runtime.trip("chamber pressure above limit")
    clock.t = 10.0
    rec.step()
    with factory() as db:
        chunks = db.scalars(select(TelemetryChunk).order_by(TelemetryChunk.t_start_s)).all()
        t = np.concatenate([decode_chunk(c)["t_s"] for c in chunks])
        trials = db.scalars(select(Trial).order_by(Trial.index)).all()
        events = db.scalars(select(SafetyEvent)).all()
        alarms = db.scalars(select(Alarm)).all()
        maps = db.scalars(select(ImpairmentMap)).all()
    # every sample after the session started is stored once, in order
    n_session = round((runtime.t_s - 0.3) * 250)
    assert len(t) == n_session and np.all(np.diff(t) > 0)
    assert [tr.index for tr in trials] == [0, 1, 2, 3]
    assert [tr.reached for tr in trials] == [True, True, False, False]
    first, second = trials[0], trials[1]
    D0 = float(np.linalg.norm(targets[0] - start0))
    assert first.start_m == pytest.approx(start0.tolist())
    assert first.peak_speed_m_s == pytest.approx(1.875 * D0 / 1.0, rel=2e-3)
    assert first.path_length_ratio == pytest.approx(1.0, abs=1e-3)
    assert first.n_speed_peaks == 1 and first.reaction_time_s > 0.2
    assert first.mean_robot_force_n == pytest.approx(12.0, rel=1e-5)
    D1 = float(np.linalg.norm(targets[1] - targets[0]))
    assert second.peak_speed_m_s == pytest.approx(1.875 * D1 / 0.8, rel=2e-3)
    assert second.start_m == pytest.approx(targets[0].tolist(), abs=1e-6)
    assert trials[2].peak_speed_m_s in (None, 0.0)  # the hand never moved
    assert {e.kind for e in events} == {"trip"}
    assert [(a.priority, a.kind) for a in alarms] == [("high", "trip")]
    assert "chamber pressure above limit" in alarms[0].message
    assert len(maps) == 1 and maps[0].is_final is False
    assert maps[0].learned == runtime.export_learned()
    # a round with nothing new adds nothing; the map waits for its period
    rec.step()
    with factory() as db:
        assert len(db.scalars(select(TelemetryChunk)).all()) == len(chunks)
        assert len(db.scalars(select(ImpairmentMap)).all()) == 1
    clock.t = 20.5
    rec.step()
    with factory() as db:
        assert len(db.scalars(select(ImpairmentMap)).all()) == 2


def test_flush_closes_the_open_reach(rig) -> None:
    runtime, rec, live, _clock, factory, sid = rig
    live.session_id = sid
    rec.session_started(sid)
    runtime._emit("target_shown", target_m=[0.1, 0.4, -0.1])
    runtime.hold(0.4)
    rec.step()
    with factory() as db:
        assert db.scalars(select(Trial)).all() == []
    rec.flush()
    with factory() as db:
        trials = db.scalars(select(Trial)).all()
    assert len(trials) == 1 and trials[0].reached is False
    assert trials[0].end_s == pytest.approx(runtime.t_s)


def test_background_thread_starts_and_stops(rig) -> None:
    runtime, rec, live, _clock, factory, sid = rig
    live.session_id = sid
    rec.session_started(sid)
    runtime.hold(0.2)
    rec.start()
    rec.stop()  # the final flush stores what the thread had not yet drained
    with factory() as db:
        chunks = db.scalars(select(TelemetryChunk)).all()
    assert sum(c.n_samples for c in chunks) == 50
