"""API benchmark: seed a database in bulk, time list, detail and telemetry queries.

``run_api_bench(url)`` is what ``pneuwrex bench --api`` runs. Requests go through the
whole app in-process (FastAPI TestClient: routing, auth, validation, database, JSON), so
the figures are the service's own cost without the network.
"""

from __future__ import annotations

import datetime as dt
import time
from typing import Any

import numpy as np
from sqlalchemy import func, insert, select, text

from server.config import Settings
from server.crud import new_map
from server.db import make_engine, make_session_factory
from server.impairment import default_grid
from server.migrate import upgrade
from server.models import (
    AuthToken,
    Clinic,
    ImpairmentMap,
    Patient,
    TelemetryChunk,
    TherapySession,
    Trial,
    User,
    utcnow,
)
from server.security import hash_password, hash_token
from server.telemetry import encode_chunk

__all__ = ["format_report", "run_api_bench"]

_TOKEN = "bench-token-not-secret"
_COLUMNS = {"x_hat": 4, "xd_hat": 4, "x_des": 4, "F_des": 4, "p_chamber_pa": 8, "u_spool_v": 8}


def _seed(
    url: str,
    n_patients: int,
    sessions_each: int,
    trials_each: int,
    telemetry_sessions: int,
    telemetry_s: int,
    settings: Settings,
) -> dict[str, Any]:
    upgrade(url)
    engine = make_engine(url)
    factory = make_session_factory(engine)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    with factory() as db:
        if (db.scalar(select(func.count(Patient.id))) or 0) > 0:
            raise ValueError("the API benchmark needs an empty database")
        clinic = Clinic(name="Bench clinic")
        db.add(clinic)
        db.flush()
        user = User(
            clinic_id=clinic.id,
            email="bench@example.org",
            password_hash=hash_password("bench-password"),
            role="clinician",
        )
        db.add(user)
        db.flush()
        db.add(
            AuthToken(
                user_id=user.id,
                token_hash=hash_token(_TOKEN, settings.secret_key),
                expires_at=utcnow() + dt.timedelta(hours=2),
            )
        )
        now = utcnow()
        db.execute(
            insert(Patient),
            [
                {
                    "id": i + 1,
                    "clinic_id": clinic.id,
                    "code": f"B-{i:05d}",
                    "affected_side": "left",
                    "upper_arm_length_m": 0.3,
                    "shoulder_offset_m": 0.1,
                    "arm_weight_n": 30.0,
                    "notes": "",
                    "archived": False,
                    "created_at": now,
                    "updated_at": now,
                }
                for i in range(n_patients)
            ],
        )
        sessions = []
        for i in range(n_patients * sessions_each):
            started = now - dt.timedelta(days=n_patients * sessions_each - i)
            sessions.append(
                {
                    "id": i + 1,
                    "patient_id": i // sessions_each + 1,
                    "clinician_id": user.id,
                    "status": "completed",
                    "planned_at": started,
                    "started_at": started,
                    "ended_at": started + dt.timedelta(minutes=30),
                    "task": {"kind": "reach_game", "options": {}},
                    "controller_params": {},
                    "software_version": "bench",
                }
            )
        db.execute(insert(TherapySession.__table__), sessions)
        trials = []
        for sid in range(1, len(sessions) + 1):
            for k in range(trials_each):
                v = rng.random(6)
                trials.append(
                    {
                        "session_id": sid,
                        "index": k,
                        "target_m": [0.1, 0.4, 0.0],
                        "start_m": [0.0, 0.4, 0.0],
                        "shown_at_s": 5.0 * k,
                        "end_s": 5.0 * k + 2,
                        "onset_s": 5.0 * k + 0.3,
                        "offset_s": 5.0 * k + 1.5,
                        "reached": True,
                        "reaction_time_s": 0.3,
                        "movement_time_s": 1.2 + v[0],
                        "path_length_ratio": 1.0 + v[1],
                        "peak_speed_m_s": 0.3 * v[2],
                        "speed_metric": 0.6,
                        "n_speed_peaks": 1 + int(3 * v[3]),
                        "initial_direction_error_deg": 10 * v[4],
                        "sparc": -1.5 - v[5],
                        "ldlj": -6.0,
                        "mean_robot_force_n": 8.0,
                        "robot_work_share": None,
                    }
                )
        for start in range(0, len(trials), 20_000):
            db.execute(insert(Trial.__table__), trials[start : start + 20_000])
        # full-rate telemetry (1 kHz, 1-s chunks) for the first sessions
        n = 1000
        for sid in range(1, telemetry_sessions + 1):
            for k in range(telemetry_s):
                t = k + np.arange(n) / n
                cols = {"t_s": t}
                for name, width in _COLUMNS.items():
                    cols[name] = rng.normal(size=(n, width))
                db.add(encode_chunk(sid, cols))
        grid = default_grid()
        learned = {
            "version": 1,
            "a_hat": rng.normal(size=360).tolist(),
            "leak_hat_kg_s": [0.0] * 8,
            "delta_v": [0.0] * 4,
        }
        first = db.get(TherapySession, 1)
        assert first is not None
        db.add(new_map(first, learned, grid, final=True))
        db.commit()
        if engine.dialect.name == "postgresql":
            # Fresh planner statistics after a bulk load, as autovacuum would gather later.
            with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
                conn.execute(text("ANALYZE"))
        counts = {
            "patients": db.scalar(select(func.count(Patient.id))),
            "sessions": db.scalar(select(func.count(TherapySession.id))),
            "trials": db.scalar(select(func.count(Trial.id))),
            "telemetry_chunks": db.scalar(select(func.count(TelemetryChunk.id))),
            "maps": db.scalar(select(func.count(ImpairmentMap.id))),
        }
    engine.dispose()
    return {"seed_s": time.perf_counter() - t0, **counts}


def _time(client: Any, urls: list[str], headers: dict[str, str]) -> dict[str, float]:
    lat = []
    t_all = time.perf_counter()
    for url in urls:
        t = time.perf_counter()
        r = client.get(url, headers=headers)
        lat.append(time.perf_counter() - t)
        if r.status_code != 200:
            raise RuntimeError(f"GET {url} answered {r.status_code}: {r.text[:200]}")
    total = time.perf_counter() - t_all
    a = np.array(lat)
    return {
        "n": len(urls),
        "p50_ms": 1e3 * float(np.percentile(a, 50)),
        "p99_ms": 1e3 * float(np.percentile(a, 99)),
        "throughput_rps": len(urls) / total,
    }


def run_api_bench(
    database_url: str,
    n_patients: int = 1000,
    sessions_each: int = 20,
    *,
    trials_each: int = 10,
    requests: int = 300,
    telemetry_sessions: int = 5,
    telemetry_s: int = 60,
) -> dict[str, Any]:
    """Seed an empty database and time three queries through the app.

    Parameters
    ----------
    database_url
        An empty database (it is migrated to head first).
    n_patients, sessions_each, trials_each
        Size of the seeded data.
    requests
        Requests timed per endpoint (after 10 warm-up requests).
    telemetry_sessions, telemetry_s
        Sessions that get full-rate telemetry, and seconds of it each.

    Returns
    -------
    dict
        ``{"database", "seed": {...counts, seed_s}, "endpoints": {name: {n, p50_ms,
        p99_ms, throughput_rps}}}``.
    """
    from fastapi.testclient import TestClient

    from server.main import create_app

    settings = Settings(database_url=database_url)
    seed = _seed(
        database_url,
        n_patients,
        sessions_each,
        trials_each,
        telemetry_sessions,
        telemetry_s,
        settings,
    )
    rng = np.random.default_rng(1)
    n_sessions = n_patients * sessions_each
    pids = rng.integers(1, n_patients + 1, requests + 10)
    sids = rng.integers(1, n_sessions + 1, requests + 10)
    tsids = rng.integers(1, telemetry_sessions + 1, requests + 10)
    starts = rng.uniform(0, max(telemetry_s - 10, 0), requests + 10)
    queries = {
        "session_list": [f"/api/v1/patients/{p}/sessions" for p in pids],
        "session_detail": [f"/api/v1/sessions/{s}" for s in sids],
        "telemetry_range": [
            f"/api/v1/sessions/{s}/telemetry?start_s={a:.3f}&end_s={a + 10:.3f}"
            f"&points=1000&columns=x_hat,x_des"
            for s, a in zip(tsids, starts, strict=True)
        ],
    }
    headers = {"Authorization": f"Bearer {_TOKEN}"}
    app = create_app(settings)
    out: dict[str, Any] = {}
    with TestClient(app) as client:
        for name, urls in queries.items():
            _time(client, urls[:10], headers)  # warm-up: caches, prepared statements
            out[name] = _time(client, urls[10:], headers)
    backend = database_url.split(":", 1)[0]
    return {"database": backend, "seed": seed, "endpoints": out}


def format_report(result: dict[str, Any]) -> str:
    """A short table of a ``run_api_bench`` result."""
    s = result["seed"]
    lines = [
        f"API benchmark on {result['database']}: {s['patients']} patients, {s['sessions']} "
        f"sessions, {s['trials']} trials, {s['telemetry_chunks']} telemetry chunks "
        f"(seeded in {s['seed_s']:.1f} s)",
        f"{'query':<18}{'p50 ms':>10}{'p99 ms':>10}{'req/s':>10}",
    ]
    for name, r in result["endpoints"].items():
        lines.append(
            f"{name:<18}{r['p50_ms']:>10.2f}{r['p99_ms']:>10.2f}{r['throughput_rps']:>10.0f}"
        )
    return "\n".join(lines)


def run_api_benches(n_patients: int = 1000, sessions_each: int = 20) -> dict[str, Any]:
    """``pneuwrex bench --api``: the same queries on SQLite and on PostgreSQL.

    SQLite in a temporary file; PostgreSQL in a scratch database created from ``test``
    on 127.0.0.1:5432 (skipped, with the reason, when the server cannot be reached).
    """
    import tempfile
    import uuid

    from sqlalchemy import create_engine, text

    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out["sqlite"] = run_api_bench(f"sqlite:///{tmp}/bench.db", n_patients, sessions_each)
    admin_url = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
    name = f"pneuwrex_bench_{uuid.uuid4().hex[:8]}"
    try:
        admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
    except Exception as exc:  # no server: say so instead of failing the whole bench
        out["postgresql"] = {"skipped": f"PostgreSQL unreachable: {exc.__class__.__name__}"}
        return out
    try:
        out["postgresql"] = run_api_bench(
            f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}", n_patients, sessions_each
        )
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()
    return out
