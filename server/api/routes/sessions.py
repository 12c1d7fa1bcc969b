"""Therapy sessions: plan, read, export; their trials, samples, telemetry and maps."""

from __future__ import annotations

import csv
import io
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, HTTPException, Query, status
from fastapi.responses import Response
from sqlalchemy import func, select
from sqlalchemy.orm import lazyload

from server import audit
from server.api.deps import CurrentUser, DbDep, own_patient, own_session
from server.crud import TRIAL_METRICS, map_out, session_detail, session_summary
from server.models import ImpairmentMap, Patient, TherapySession, Trial
from server.schemas import (
    ImpairmentMapOut,
    SessionCreate,
    SessionDetail,
    SessionSummary,
    TrialSamples,
)
from server.telemetry import query_range
from server.version import software_version

__all__ = ["router"]

router = APIRouter(prefix="/sessions", tags=["sessions"])
_NOT_FOUND = {404: {"description": "no such session in your clinic"}}


@router.get("", response_model=list[SessionSummary])
def list_sessions(
    user: CurrentUser,
    db: DbDep,
    patient_id: Annotated[int | None, Query(ge=1)] = None,
    status_: Annotated[str | None, Query(alias="status", max_length=20)] = None,
    offset: Annotated[int, Query(ge=0)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
) -> list[dict[str, Any]]:
    """Sessions of your clinic, newest first (filter by patient or status)."""
    stmt = (
        select(TherapySession, func.count(Trial.id))
        .join(Patient, Patient.id == TherapySession.patient_id)
        .outerjoin(Trial, Trial.session_id == TherapySession.id)
        .where(Patient.clinic_id == user.clinic_id)
        .group_by(TherapySession.id)
        .order_by(TherapySession.id.desc())
        .offset(offset)
        .limit(limit)
        .options(lazyload(TherapySession.trials))
    )
    if patient_id is not None:
        stmt = stmt.where(TherapySession.patient_id == patient_id)
    if status_ is not None:
        stmt = stmt.where(TherapySession.status == status_)
    return [session_summary(s, n) for s, n in db.execute(stmt)]


@router.post("", response_model=SessionDetail, status_code=201)
def create_session(body: SessionCreate, user: CurrentUser, db: DbDep) -> dict[str, Any]:
    """Plan a session for a patient of your clinic (status ``planned``)."""
    patient = own_patient(db, user, body.patient_id)
    if patient.archived:
        raise HTTPException(status.HTTP_409_CONFLICT, f"patient {patient.id} is archived")
    session = TherapySession(
        patient_id=patient.id,
        clinician_id=user.id,
        status="planned",
        task=body.task.model_dump(),
        controller_params={},
        software_version=software_version(),
    )
    db.add(session)
    db.flush()
    audit.record(
        db,
        user_id=user.id,
        action="create",
        table_name="therapy_session",
        record_id=session.id,
        change={"patient_id": patient.id, "task": session.task},
    )
    db.commit()
    db.refresh(session)
    return session_detail(session)


@router.get("/{session_id}", response_model=SessionDetail, responses=_NOT_FOUND)
def get_session(session_id: int, user: CurrentUser, db: DbDep) -> dict[str, Any]:
    """A session with its trials and summary metrics."""
    return session_detail(own_session(db, user, session_id))


@router.get(
    "/{session_id}/export.csv",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}}, **_NOT_FOUND},
)
def export_csv(session_id: int, user: CurrentUser, db: DbDep) -> Response:
    """The session's trials as spreadsheet-ready CSV (units in the column names)."""
    session = own_session(db, user, session_id)
    buf = io.StringIO()
    writer = csv.writer(buf)
    head = ["session_id", "patient_code", "session_started_at", "trial_index"]
    head += ["target_x_m", "target_y_m", "target_z_m", "shown_at_s", "onset_s", "offset_s"]
    head += ["reached", *TRIAL_METRICS]
    writer.writerow(head)
    started = session.started_at.isoformat() if session.started_at else ""
    for t in session.trials:
        row: list[Any] = [session.id, session.patient.code, started, t.index, *t.target_m]
        row += [t.shown_at_s, t.onset_s, t.offset_s, int(bool(t.reached))]
        row += ["" if getattr(t, m) is None else getattr(t, m) for m in TRIAL_METRICS]
        writer.writerow(row)
    return Response(
        buf.getvalue(),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="session-{session.id}.csv"'},
    )


@router.get(
    "/{session_id}/trials/{trial_id}/samples", response_model=TrialSamples, responses=_NOT_FOUND
)
def trial_samples(
    session_id: int,
    trial_id: int,
    user: CurrentUser,
    db: DbDep,
    points: Annotated[int, Query(ge=2, le=20_000)] = 2000,
) -> dict[str, Any]:
    """The hand path and speed of one reach, from the stored telemetry."""
    session = own_session(db, user, session_id)
    trial = db.get(Trial, trial_id)
    if trial is None or trial.session_id != session.id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"trial {trial_id} not found")
    data = query_range(db, session.id, trial.shown_at_s, trial.end_s, ["x_hat", "xd_hat"], points)
    x = data["x_hat"].reshape(-1, 4)[:, :3] if data["x_hat"].size else np.zeros((0, 3))
    xd = data["xd_hat"].reshape(-1, 4)[:, :3] if data["xd_hat"].size else np.zeros((0, 3))
    return {
        "t_s": data["t_s"].tolist(),
        "x_m": x.tolist(),
        "speed_m_s": np.linalg.norm(xd, axis=1).tolist(),
        "target_m": trial.target_m,
        "start_m": trial.start_m,
    }


@router.get(
    "/{session_id}/telemetry",
    responses={
        200: {
            "content": {
                "application/json": {
                    "example": {"t_s": [0.0, 0.5], "x_hat": [[0.1, 0.4, -0.1, 0.0]] * 2}
                }
            }
        },
        **_NOT_FOUND,
    },
)
def telemetry(
    session_id: int,
    user: CurrentUser,
    db: DbDep,
    start_s: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    end_s: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    points: Annotated[int, Query(ge=1, le=100_000)] = 1000,
    columns: Annotated[str, Query(max_length=500, pattern=r"^[A-Za-z_,]+$")] = "x_hat,x_des",
) -> dict[str, Any]:
    """Stored samples in ``[start_s, end_s]`` (runtime seconds), at most ``points`` rows."""
    session = own_session(db, user, session_id)
    if start_s is not None and end_s is not None and end_s < start_s:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, "end_s is before start_s")
    names = [c for c in dict.fromkeys(columns.split(",")) if c and c != "t_s"]
    if not names:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, "columns: name at least one")
    try:
        data = query_range(db, session.id, start_s, end_s, names, points)
    except KeyError as exc:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT, f"columns: unknown column {exc.args[0]}"
        ) from None
    return {name: values.tolist() for name, values in data.items()}


@router.get(
    "/{session_id}/impairment-map",
    response_model=ImpairmentMapOut,
    responses={404: {"description": "no such session, or no map stored for it"}},
)
def session_map(session_id: int, user: CurrentUser, db: DbDep) -> dict[str, Any]:
    """The session's final map, else its newest snapshot."""
    session = own_session(db, user, session_id)
    row = db.scalar(
        select(ImpairmentMap)
        .where(ImpairmentMap.session_id == session.id)
        .order_by(
            ImpairmentMap.is_final.desc(), ImpairmentMap.created_at.desc(), ImpairmentMap.id.desc()
        )
    )
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"session {session_id} has no map")
    return map_out(row)
