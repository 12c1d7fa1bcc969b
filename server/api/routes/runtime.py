"""Live control through the runtime facade: status, start, stop, e-stop, reset, task, stream."""

from __future__ import annotations

import asyncio
import dataclasses
from typing import Any

from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect, status
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from control.runtime.api import RuntimeFacade, Snapshot, TaskSpec
from server import audit
from server.api.deps import CurrentUser, DbDep, LiveDep, RuntimeDep, SettingsDep, own_session
from server.api.routes.alarms import visible_alarms
from server.crud import latest_map, new_map
from server.impairment import grid_of
from server.models import Alarm, TherapySession, User, utcnow
from server.schemas import RuntimeStart, RuntimeStatus, TaskIn

__all__ = ["WS_PERIOD_S", "router", "snapshot_message", "task_spec"]

router = APIRouter(prefix="/runtime", tags=["runtime"])
#: Period of the live WebSocket stream (about 30 Hz).
WS_PERIOD_S = 1.0 / 30.0
_503 = {503: {"description": "no runtime attached"}}


def task_spec(task: dict[str, Any], patient: dict[str, Any] | None) -> TaskSpec:
    """The runtime's TaskSpec for a console task.

    The console names trajectory tasks ``position_sine`` and ``min_jerk``; the runtime runs
    both as ``assist`` (adaptive tracking) with the trajectory in the options.
    """
    kind = task["kind"]
    options = dict(task.get("options") or {})
    if patient is not None:
        options["patient"] = patient
    if kind == "position_sine":
        return TaskSpec("assist", {"trajectory": "sine", **options})
    if kind == "min_jerk":
        return TaskSpec("assist", {"trajectory": "min_jerk", **options})
    return TaskSpec(kind, options)


def _patient_options(session: TherapySession) -> dict[str, Any]:
    p = session.patient
    return {
        "upper_arm_length_m": p.upper_arm_length_m,
        "shoulder_offset_m": p.shoulder_offset_m,
        "arm_weight_n": p.arm_weight_n,
        "affected_side": p.affected_side,
    }


def _vec(a: Any) -> list[float]:
    return [float(v) for v in a]


def snapshot_message(snap: Snapshot, session_id: int | None, alarms_active: int) -> dict[str, Any]:
    """The live stream message built from one snapshot (see docs/service.md)."""
    return {
        "t_s": float(snap.t_s),
        "mode": snap.mode.value,
        "task": snap.task,
        "session_id": session_id,
        "x_hat": _vec(snap.x_hat),
        "x_des": _vec(snap.x_des),
        "xd_hat": _vec(snap.xd_hat),
        "F_des": _vec(snap.F_des),
        "f_des": _vec(snap.f_des),
        "f_meas": _vec(snap.f_meas),
        "p_chamber_kpa": [float(p) / 1000.0 for p in snap.p_chamber_pa],
        "u_spool_v": _vec(snap.u_spool_v),
        "supervisor": snap.supervisor,
        "loop": dataclasses.asdict(snap.loop),
        "game": snap.game,
        **_zeroing_fields(snap),
        "p_offset_kpa": None if snap.p_offset_pa is None
        else [float(p) / 1000.0 for p in snap.p_offset_pa],
        "alarms_active": alarms_active,
    }


def _zeroing_fields(snap: Snapshot) -> dict[str, Any]:
    """What the status and the stream both say about the transducers' zeroing."""
    return {"zeroing": snap.zeroing, "task_pending": snap.task_pending,
            "zeroing_supply_shut": snap.zeroing_supply_shut}


def _refused(exc: Exception) -> HTTPException:
    return HTTPException(status.HTTP_409_CONFLICT, f"the runtime refused: {exc}")


def _running_session(db: Session, user: User, live_id: int | None) -> TherapySession:
    if live_id is None:
        raise HTTPException(status.HTTP_409_CONFLICT, "no session is running")
    return own_session(db, user, live_id)


@router.get("", response_model=RuntimeStatus, responses=_503)
def get_status(
    _user: CurrentUser, runtime: RuntimeDep, live: LiveDep, settings: SettingsDep
) -> dict[str, Any]:
    """The runtime's mode, task, supervisor state and loop timing."""
    return runtime_status(runtime, live, settings)


def runtime_status(runtime: RuntimeFacade, live: Any, settings: Any) -> dict[str, Any]:
    """The status body built from the newest snapshot."""
    snap = runtime.snapshot()
    return {
        "mode": snap.mode.value,
        "task": snap.task,
        "session_id": live.session_id,
        "supervisor": snap.supervisor,
        "loop": dataclasses.asdict(snap.loop),
        "rig": settings.rig,
        **_zeroing_fields(snap),
    }


@router.post("/start", response_model=RuntimeStatus, responses=_503)
def start(
    body: RuntimeStart,
    request: Request,
    user: CurrentUser,
    db: DbDep,
    runtime: RuntimeDep,
    live: LiveDep,
    settings: SettingsDep,
) -> dict[str, Any]:
    """Run a planned session: warm-start from the patient's latest map, start its task."""
    session = own_session(db, user, body.session_id)
    if session.status != "planned":
        raise HTTPException(status.HTTP_409_CONFLICT, f"session is {session.status}, not planned")
    if live.session_id is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"session {live.session_id} is running")
    warm = latest_map(db, session.patient_id)
    spec = task_spec(session.task, _patient_options(session))
    recorder = request.app.state.recorder
    # File the samples under the session from the first tick of its task.
    live.session_id = session.id
    if recorder is not None:
        recorder.session_started(session.id)
    patient = _patient_options(session)
    try:
        # The controller on this patient's geometry and prior (arm weight) before the map:
        # the Runtime has set_patient; a facade without it (the tests' fakes) keeps its own.
        set_patient = getattr(runtime, "set_patient", None)
        if set_patient is not None:
            set_patient(patient)
        if warm is not None:
            runtime.import_learned(warm.learned)
        runtime.start_task(spec)
    except Exception as exc:  # the facade's refusals are plain exceptions
        live.session_id = None
        if recorder is not None:
            recorder.session_stopped()
        raise _refused(exc) from exc
    on_patient = getattr(request.app.state, "on_patient", None)
    if on_patient is not None:  # the composition root's hook: the 3D scene redraws the arm
        on_patient(patient)
    session.status = "running"
    session.started_at = utcnow()
    session.controller_params = {
        "task_spec": {"kind": spec.kind, "options": spec.options},
        "warm_start_map_id": warm.id if warm is not None else None,
        "learned_version": warm.learned.get("version") if warm is not None else None,
        "rig": settings.rig,
    }
    audit.record(
        db,
        user_id=user.id,
        action="runtime_start",
        table_name="therapy_session",
        record_id=session.id,
        change={
            "status": ["planned", "running"],
            "warm_start_map_id": session.controller_params["warm_start_map_id"],
        },
    )
    db.commit()
    return runtime_status(runtime, live, settings)


def _finish(
    request: Request,
    db: Session,
    user: User,
    runtime: RuntimeFacade,
    live: Any,
    *,
    new_status: str,
    action: str,
) -> TherapySession | None:
    """Drain the recorder, store the learned map and close the running session."""
    session_id = live.session_id
    recorder = request.app.state.recorder
    if recorder is not None:
        recorder.flush()
    if session_id is None:
        return None
    session = db.get(TherapySession, session_id)
    assert session is not None
    learned = runtime.export_learned()
    grid = grid_of(learned)
    # A stopped session's map is final (the next session starts from it); after an
    # e-stop it is kept only as a snapshot, so a run that ended in alarm is not the default.
    row = new_map(session, learned, grid, final=new_status == "completed")
    db.add(row)
    old = session.status
    session.status = new_status
    session.ended_at = utcnow()
    db.flush()
    audit.record(
        db,
        user_id=user.id,
        action=action,
        table_name="therapy_session",
        record_id=session.id,
        change={"status": [old, new_status], "map_id": row.id},
    )
    db.commit()
    live.session_id = None
    if recorder is not None:
        recorder.session_stopped()
    return session


@router.post("/stop", response_model=RuntimeStatus, responses=_503)
def stop(
    request: Request,
    user: CurrentUser,
    db: DbDep,
    runtime: RuntimeDep,
    live: LiveDep,
    settings: SettingsDep,
) -> dict[str, Any]:
    """Stop the task; the learned state becomes the session's final map; session completed."""
    if live.session_id is not None:
        _running_session(db, user, live.session_id)  # 404 for another clinic's session
    try:
        runtime.stop_task()
    except Exception as exc:
        raise _refused(exc) from exc
    session = _finish(
        request, db, user, runtime, live, new_status="completed", action="runtime_stop"
    )
    if session is None:
        audit.record(db, user_id=user.id, action="runtime_stop")
        db.commit()
    return runtime_status(runtime, live, settings)


@router.post("/estop", response_model=RuntimeStatus, responses=_503)
def estop(
    request: Request,
    user: CurrentUser,
    db: DbDep,
    runtime: RuntimeDep,
    live: LiveDep,
    settings: SettingsDep,
) -> dict[str, Any]:
    """Emergency stop: safe state now; a running session is aborted. Never refused."""
    runtime.estop(f"operator {user.email}")
    session = _finish(
        request, db, user, runtime, live, new_status="aborted", action="runtime_estop"
    )
    if session is None:
        audit.record(db, user_id=user.id, action="runtime_estop")
        db.commit()
    return runtime_status(runtime, live, settings)


def _audited(db, user, command, action: str) -> None:
    """Run a runtime ``command`` (a refusal becomes a 409) and audit it as ``action``."""
    try:
        command()
    except Exception as exc:
        raise _refused(exc) from exc
    audit.record(db, user_id=user.id, action=action)
    db.commit()


@router.post("/reset", response_model=RuntimeStatus, responses=_503)
def reset(
    user: CurrentUser, db: DbDep, runtime: RuntimeDep, live: LiveDep, settings: SettingsDep
) -> dict[str, Any]:
    """Leave FAULT or ESTOPPED for INACTIVE (an explicit operator action)."""
    _audited(db, user, runtime.reset, "runtime_reset")
    return runtime_status(runtime, live, settings)


@router.post("/rezero", response_model=RuntimeStatus, responses=_503)
def rezero(
    user: CurrentUser, db: DbDep, runtime: RuntimeDep, live: LiveDep, settings: SettingsDep
) -> dict[str, Any]:
    """Zero the chamber pressure transducers again (vented; refused while a task runs:
    the refusal arrives as an event)."""
    _audited(db, user, runtime.rezero, "runtime_rezero")
    return runtime_status(runtime, live, settings)


@router.post("/task", response_model=RuntimeStatus, responses=_503)
def change_task(
    body: TaskIn,
    user: CurrentUser,
    db: DbDep,
    runtime: RuntimeDep,
    live: LiveDep,
    settings: SettingsDep,
) -> dict[str, Any]:
    """Change the running task live (the session keeps a log of the changes)."""
    session = _running_session(db, user, live.session_id)
    task = body.model_dump()
    spec = task_spec(task, _patient_options(session))
    try:
        runtime.start_task(spec)
    except Exception as exc:
        raise _refused(exc) from exc
    params = dict(session.controller_params or {})
    params["task_changes"] = [*params.get("task_changes", []), {"at": utcnow().isoformat(), **task}]
    session.controller_params = params
    audit.record(
        db,
        user_id=user.id,
        action="runtime_task",
        table_name="therapy_session",
        record_id=session.id,
        change={"task": task},
    )
    db.commit()
    return runtime_status(runtime, live, settings)


def _ws_user(app: Any, token: str) -> tuple[User | None, int]:
    from server.api.deps import user_for_token

    with app.state.session_factory() as db:
        user = user_for_token(db, token, app.state.settings.secret_key)
        if user is None:
            return None, 0
        db.expunge(user)
        return user, _active_alarms(db, user)


def _active_alarms(db: Session, user: User) -> int:
    sub = visible_alarms(user).where(Alarm.acknowledged_at.is_(None)).subquery()
    return int(db.scalar(select(func.count()).select_from(sub)) or 0)


def _count_alarms(app: Any, user: User) -> int:
    with app.state.session_factory() as db:
        return _active_alarms(db, user)


@router.websocket("/ws")
async def stream(websocket: WebSocket, token: str = "") -> None:
    """Live telemetry at about 30 Hz; authenticate with ``?token=<access_token>``.

    Closes with code 4401 for a missing or bad token and 1013 when no runtime is attached.
    """
    app = websocket.app
    user, alarms = await run_in_threadpool(_ws_user, app, token) if token else (None, 0)
    if user is None:
        await websocket.close(code=4401, reason="invalid, expired or revoked token")
        return
    runtime = app.state.runtime
    if runtime is None:
        await websocket.close(code=1013, reason="no runtime attached")
        return
    await websocket.accept()
    loop = asyncio.get_running_loop()
    next_t = loop.time()
    frames = 0
    try:
        while True:
            if frames % 30 == 29:  # the alarm count once a second is plenty
                alarms = await run_in_threadpool(_count_alarms, app, user)
            msg = snapshot_message(runtime.snapshot(), app.state.live.session_id, alarms)
            await websocket.send_json(msg)
            frames += 1
            # After a stall (a slow client, a busy loop) restart the schedule from now
            # instead of sending the missed frames back to back.
            next_t = max(next_t + WS_PERIOD_S, loop.time())
            await asyncio.sleep(max(0.0, next_t - loop.time()))
    except (WebSocketDisconnect, RuntimeError):
        return
