"""A small in-memory stand-in for the pneuwrex JSON API, for the console's browser tests.

It keeps the contract the console and the service agreed on (paths, shapes, bearer
tokens, ``{"detail"}`` errors) with a fake runtime whose hand moves on a circle while a
task is active, so the pages can be exercised before (and independently of) the real
service. It is test scaffolding, not a second implementation of the service.
"""

from __future__ import annotations

import asyncio
import math
import socket
import threading
import time
from datetime import UTC, datetime
from typing import Any

import uvicorn
from fastapi import FastAPI, Header, HTTPException, WebSocket, WebSocketDisconnect
from fastapi.responses import PlainTextResponse
from pydantic import BaseModel, Field

from web.pages import mount_pages

__all__ = ["EMAIL", "PASSWORD", "ServerThread", "StubState", "free_port", "make_stub_app"]

EMAIL = "clin@example.org"
PASSWORD = "correct horse"


def _now() -> str:
    return datetime.now(UTC).isoformat()


def free_port() -> int:
    """An ephemeral port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PatientIn(BaseModel):
    code: str = Field(min_length=1)
    affected_side: str = Field(pattern="^(left|right)$")
    upper_arm_length_m: float = Field(gt=0.1, lt=0.5)
    shoulder_offset_m: float = Field(ge=0.0, lt=0.4)
    arm_weight_n: float = Field(ge=0.0, le=150.0)
    notes: str = ""


class StubState:
    """What the stub remembers: patients, sessions, alarms, the fake runtime."""

    def __init__(self) -> None:
        self.tokens: set[str] = set()
        self.patients: dict[int, dict[str, Any]] = {}
        self.sessions: dict[int, dict[str, Any]] = {}
        self.alarms: list[dict[str, Any]] = []
        self.calls: list[tuple[str, str]] = []
        self.mode = "inactive"
        self.session_id: int | None = None
        self.t0 = time.monotonic()
        self.started_at = 0.0

    def t_s(self) -> float:
        return time.monotonic() - self.t0


def _trial(i: int) -> dict[str, Any]:
    angle = i * math.pi / 4.0
    return {
        "id": 100 + i,
        "index": i,
        "target_m": [0.15 * math.cos(angle), 0.45 + 0.15 * math.sin(angle), -0.1],
        "start_m": [0.0, 0.45, -0.1],
        "shown_at_s": 2.0 * i,
        "onset_s": 2.0 * i + 0.3,
        "offset_s": 2.0 * i + 1.5,
        "reached": i % 3 != 2,
        "reaction_time_s": 0.3,
        "movement_time_s": 1.2,
        "path_length_ratio": 1.1 + 0.01 * i,
        "peak_speed_m_s": 0.25,
        "speed_metric": 0.6,
        "n_speed_peaks": 2,
        "initial_direction_error_deg": 8.0,
        "sparc": -1.8,
        "ldlj": -6.5,
        "mean_robot_force_n": 4.0,
        "robot_work_share": 0.3,
    }


def _impairment_map(session_id: int) -> dict[str, Any]:
    centre = (0.0, 0.45, -0.1)
    centres = []
    force = []
    for iz in range(3):
        for iy in range(5):
            for ix in range(8):
                c = [
                    centre[0] + (ix - 3.5) * 0.1,
                    centre[1] + (iy - 2) * 0.1,
                    centre[2] + (iz - 1) * 0.1,
                ]
                centres.append(c)
                force.append([0.0, 0.0, 2.0 + 6.0 * ix / 7.0 - 3.0 * iz])
    return {
        "session_id": session_id,
        "created_at": _now(),
        "grid": {"centre_m": list(centre), "spacing_m": 0.1, "shape": [8, 5, 3], "sigma_m": 0.0762},
        "centres_m": centres,
        "force_n": force,
        "a_hat": [0.0] * 360,
        "summary": {"mean_abs_force_n": 3.0, "max_abs_force_n": 8.0},
    }


def make_stub_app(state: StubState, *, viewer_port: int = 1) -> FastAPI:
    """The stub API under /api/v1 plus the console's pages (``web.pages.mount_pages``)."""
    app = FastAPI()
    api = "/api/v1"

    def auth(authorization: str | None) -> None:
        if not authorization or authorization.removeprefix("Bearer ") not in state.tokens:
            raise HTTPException(401, "not signed in")

    @app.post(f"{api}/auth/login")
    def login(body: dict[str, str]) -> dict[str, Any]:
        if body.get("email") != EMAIL or body.get("password") != PASSWORD:
            raise HTTPException(400, "wrong email or password")
        token = f"tok{len(state.tokens) + 1}"
        state.tokens.add(token)
        return {"access_token": token, "token_type": "bearer", "expires_at": _now()}

    @app.post(f"{api}/auth/logout")
    def logout(authorization: str | None = Header(None)) -> dict[str, str]:
        auth(authorization)
        state.tokens.discard(authorization.removeprefix("Bearer "))
        return {"status": "ok"}

    @app.get(f"{api}/auth/me")
    def me(authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        return {
            "id": 1,
            "email": EMAIL,
            "role": "clinician",
            "clinic": {"id": 1, "name": "Test clinic"},
        }

    @app.get(f"{api}/patients")
    def patients(
        q: str = "", offset: int = 0, limit: int = 20, authorization: str | None = Header(None)
    ) -> dict[str, Any]:
        auth(authorization)
        items = [
            p for p in state.patients.values() if q.lower() in (p["code"] + p["notes"]).lower()
        ]
        return {"items": items[offset : offset + limit], "total": len(items)}

    @app.post(f"{api}/patients", status_code=201)
    def create_patient(body: PatientIn, authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        if any(p["code"] == body.code for p in state.patients.values()):
            raise HTTPException(409, f"a patient with code {body.code} exists")
        pid = len(state.patients) + 1
        p = {
            **body.model_dump(),
            "id": pid,
            "archived": False,
            "created_at": _now(),
            "updated_at": _now(),
            "session_count": 0,
            "last_session_at": None,
        }
        state.patients[pid] = p
        return p

    @app.get(f"{api}/patients/{{pid}}")
    def get_patient(pid: int, authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        if pid not in state.patients:
            raise HTTPException(404, "no such patient")
        return state.patients[pid]

    @app.patch(f"{api}/patients/{{pid}}")
    def patch_patient(
        pid: int, body: dict[str, Any], authorization: str | None = Header(None)
    ) -> dict[str, Any]:
        auth(authorization)
        state.patients[pid].update(body)
        return state.patients[pid]

    @app.get(f"{api}/patients/{{pid}}/sessions")
    def patient_sessions(
        pid: int, authorization: str | None = Header(None)
    ) -> list[dict[str, Any]]:
        auth(authorization)
        return [s for s in state.sessions.values() if s["patient_id"] == pid]

    @app.get(f"{api}/patients/{{pid}}/progress")
    def progress(pid: int, authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        rows = []
        for s in state.sessions.values():
            if s["patient_id"] == pid and s["status"] == "completed":
                rows.append(
                    {
                        "session_id": s["id"],
                        "started_at": s["started_at"],
                        "trials": len(s["trials"]),
                        "mean_movement_time_s": 1.2,
                        "mean_peak_speed_m_s": 0.25,
                        "mean_sparc": -1.8,
                        "mean_ldlj": -6.5,
                        "mean_path_length_ratio": 1.1,
                        "mean_robot_force_n": 4.0,
                        "success_rate": 0.67,
                    }
                )
        return {"sessions": rows}

    @app.get(f"{api}/patients/{{pid}}/impairment-map")
    def patient_map(pid: int, authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        done = [
            s
            for s in state.sessions.values()
            if s["patient_id"] == pid and s["status"] == "completed"
        ]
        if not done:
            raise HTTPException(404, "no impairment map yet")
        return _impairment_map(done[-1]["id"])

    @app.post(f"{api}/sessions", status_code=201)
    def create_session(
        body: dict[str, Any], authorization: str | None = Header(None)
    ) -> dict[str, Any]:
        auth(authorization)
        if body.get("patient_id") not in state.patients:
            raise HTTPException(404, "no such patient")
        sid = len(state.sessions) + 1
        s = {
            "id": sid,
            "patient_id": body["patient_id"],
            "clinician_id": 1,
            "status": "planned",
            "planned_at": _now(),
            "started_at": None,
            "ended_at": None,
            "task": body["task"],
            "controller_params": {},
            "software_version": "stub",
            "trials": [],
            "metrics": {},
        }
        state.sessions[sid] = s
        return s

    @app.get(f"{api}/sessions/{{sid}}")
    def get_session(sid: int, authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        if sid not in state.sessions:
            raise HTTPException(404, "no such session")
        return state.sessions[sid]

    @app.get(f"{api}/sessions/{{sid}}/trials/{{tid}}/samples")
    def samples(sid: int, tid: int, authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        trial = next(t for t in state.sessions[sid]["trials"] if t["id"] == tid)
        n = 60
        t = [k / 50.0 for k in range(n)]
        s0, s1 = trial["start_m"], trial["target_m"]
        tau = [k / (n - 1) for k in range(n)]
        shape = [10 * u**3 - 15 * u**4 + 6 * u**5 for u in tau]
        x = [[s0[i] + (s1[i] - s0[i]) * v for i in range(3)] for v in shape]
        speed = [30 * u**2 * (1 - u) ** 2 * 0.15 / 1.2 for u in tau]
        return {"t_s": t, "x_m": x, "speed_m_s": speed, "target_m": s1, "start_m": s0}

    @app.get(f"{api}/sessions/{{sid}}/export.csv")
    def export(sid: int, authorization: str | None = Header(None)) -> PlainTextResponse:
        auth(authorization)
        return PlainTextResponse("trial,reached\n0,true\n", media_type="text/csv")

    @app.get(f"{api}/alarms")
    def alarms(
        active: bool = False, authorization: str | None = Header(None)
    ) -> list[dict[str, Any]]:
        auth(authorization)
        return [a for a in state.alarms if not active or a["acknowledged_at"] is None]

    @app.post(f"{api}/alarms/{{aid}}/ack")
    def ack(aid: int, authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        a = next(a for a in state.alarms if a["id"] == aid)
        a["acknowledged_at"] = _now()
        a["acknowledged_by"] = 1
        state.calls.append(("ack", str(aid)))
        return a

    @app.get(f"{api}/runtime")
    def runtime(authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        return {
            "mode": state.mode,
            "task": None,
            "session_id": state.session_id,
            "supervisor": "ok",
            "loop": {},
            "rig": "sim",
            "viewer_port": viewer_port,
        }

    def finish_session() -> None:
        if state.session_id is None:
            return
        s = state.sessions[state.session_id]
        s["status"] = "completed"
        s["ended_at"] = _now()
        s["trials"] = [_trial(i) for i in range(6)]
        s["metrics"] = {"trials": 6, "success_rate": 4 / 6, "mean_movement_time_s": 1.2}
        p = state.patients[s["patient_id"]]
        p["session_count"] += 1
        p["last_session_at"] = s["started_at"]

    @app.post(f"{api}/runtime/start")
    def start(body: dict[str, Any], authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        if state.mode != "inactive":
            raise HTTPException(409, f"runtime is {state.mode}")
        sid = body["session_id"]
        state.sessions[sid]["status"] = "running"
        state.sessions[sid]["started_at"] = _now()
        state.session_id = sid
        state.mode = "active"
        state.started_at = state.t_s()
        state.calls.append(("start", str(sid)))
        return {"mode": state.mode}

    @app.post(f"{api}/runtime/stop")
    def stop(authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        finish_session()
        state.mode = "inactive"
        state.calls.append(("stop", ""))
        return {"mode": state.mode}

    @app.post(f"{api}/runtime/estop")
    def estop(authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        finish_session()
        state.mode = "estopped"
        state.calls.append(("estop", ""))
        state.alarms.append(
            {
                "id": len(state.alarms) + 1,
                "t": _now(),
                "priority": "high",
                "kind": "estop",
                "message": "Emergency stop by the operator",
                "acknowledged_at": None,
                "acknowledged_by": None,
            }
        )
        return {"mode": state.mode}

    @app.post(f"{api}/runtime/reset")
    def reset(authorization: str | None = Header(None)) -> dict[str, Any]:
        auth(authorization)
        state.mode = "inactive"
        state.calls.append(("reset", ""))
        return {"mode": state.mode}

    @app.websocket(f"{api}/runtime/ws")
    async def ws(websocket: WebSocket, token: str = "") -> None:
        if token not in state.tokens:
            await websocket.close(code=1008)
            return
        await websocket.accept()
        try:
            while True:
                t = state.t_s()
                active = state.mode == "active"
                w = 2 * math.pi * 0.5
                tau = t - state.started_at
                x_des = (
                    [0.1 * math.sin(w * tau), 0.45 + 0.1 * math.cos(w * tau), -0.1, 0.0]
                    if active
                    else [0.0, 0.45, -0.1, 0.0]
                )
                x_hat = [v + (0.005 if i < 3 and active else 0.0) for i, v in enumerate(x_des)]
                msg = {
                    "t_s": t,
                    "mode": state.mode,
                    "task": "reach_game" if active else None,
                    "session_id": state.session_id,
                    "x_hat": x_hat,
                    "x_des": x_des,
                    "xd_hat": [0.0] * 4,
                    "F_des": [5 * math.sin(tau), 2.0, 12.0, 0.0] if active else [0.0] * 4,
                    "f_des": [0.0] * 4,
                    "f_meas": [0.0] * 4,
                    "p_chamber_kpa": [
                        101.3 + (200 + 20 * k + 30 * math.sin(tau)) * active for k in range(8)
                    ],
                    "u_spool_v": [5.0] * 8,
                    "supervisor": "ok",
                    "loop": {},
                    "game": {
                        "target_m": [0.1, 0.5, -0.1],
                        "score": int(tau),
                        "reached": int(tau / 2),
                        "shown": int(tau / 2) + 1,
                        "time_left_s": 60 - tau,
                    }
                    if active
                    else None,
                    "alarms_active": sum(a["acknowledged_at"] is None for a in state.alarms),
                }
                await websocket.send_json(msg)
                await asyncio.sleep(1 / 30)
        except (WebSocketDisconnect, RuntimeError):
            return

    mount_pages(app, viewer_port=viewer_port)
    return app


class ServerThread:
    """uvicorn serving ``app`` on 127.0.0.1:<ephemeral port> in a daemon thread."""

    def __init__(self, app: FastAPI) -> None:
        self.port = free_port()
        config = uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def __enter__(self) -> ServerThread:
        self.thread.start()
        deadline = time.monotonic() + 20.0
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10.0)
