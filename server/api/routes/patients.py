"""Patients of the user's clinic: list, create, read, change, archive; history and maps."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, status
from sqlalchemy import func, or_, select
from sqlalchemy.orm import lazyload

from server import audit
from server.api.deps import CurrentUser, DbDep, own_patient
from server.crud import (
    PATIENT_FIELDS,
    latest_map,
    map_out,
    patient_out,
    session_metrics,
    session_summary,
)
from server.models import Patient, TherapySession, Trial, utcnow
from server.schemas import (
    ImpairmentMapOut,
    PatientCreate,
    PatientOut,
    PatientPage,
    PatientUpdate,
    ProgressOut,
    SessionSummary,
)

__all__ = ["router"]

router = APIRouter(prefix="/patients", tags=["patients"])
_NOT_FOUND = {404: {"description": "no such patient in your clinic"}}


def _code_taken(db: DbDep, clinic_id: int, code: str, exclude_id: int | None = None) -> bool:
    stmt = select(Patient.id).where(Patient.clinic_id == clinic_id, Patient.code == code)
    if exclude_id is not None:
        stmt = stmt.where(Patient.id != exclude_id)
    return db.scalar(stmt) is not None


@router.get("", response_model=PatientPage)
def list_patients(
    user: CurrentUser,
    db: DbDep,
    q: Annotated[str, Query(max_length=64, description="code or notes contain")] = "",
    offset: Annotated[int, Query(ge=0)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    archived: Annotated[bool, Query(description="include archived patients")] = False,
) -> dict[str, Any]:
    """Patients of your clinic, newest first, with paging."""
    where = [Patient.clinic_id == user.clinic_id]
    if not archived:
        where.append(Patient.archived.is_(False))
    if q:
        pattern = "%" + q.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
        where.append(
            or_(Patient.code.ilike(pattern, escape="\\"), Patient.notes.ilike(pattern, escape="\\"))
        )
    total = db.scalar(select(func.count(Patient.id)).where(*where)) or 0
    rows = db.scalars(
        select(Patient).where(*where).order_by(Patient.id.desc()).offset(offset).limit(limit)
    )
    return {"items": [patient_out(db, p) for p in rows], "total": int(total)}


@router.post("", response_model=PatientOut, status_code=201)
def create_patient(body: PatientCreate, user: CurrentUser, db: DbDep) -> dict[str, Any]:
    """Register a patient in your clinic (the code must be new in the clinic)."""
    if _code_taken(db, user.clinic_id, body.code):
        raise HTTPException(status.HTTP_409_CONFLICT, f"patient code {body.code} exists")
    patient = Patient(clinic_id=user.clinic_id, **body.model_dump())
    db.add(patient)
    db.flush()
    audit.record(
        db,
        user_id=user.id,
        action="create",
        table_name="patient",
        record_id=patient.id,
        change=audit.snapshot(patient, PATIENT_FIELDS),
    )
    db.commit()
    return patient_out(db, patient)


@router.get("/{patient_id}", response_model=PatientOut, responses=_NOT_FOUND)
def get_patient(patient_id: int, user: CurrentUser, db: DbDep) -> dict[str, Any]:
    """One patient."""
    return patient_out(db, own_patient(db, user, patient_id))


@router.patch("/{patient_id}", response_model=PatientOut, responses=_NOT_FOUND)
def update_patient(
    patient_id: int, body: PatientUpdate, user: CurrentUser, db: DbDep
) -> dict[str, Any]:
    """Change some fields of a patient; the audit entry keeps old and new values."""
    patient = own_patient(db, user, patient_id)
    changes = body.model_dump(exclude_unset=True)
    for name, value in changes.items():
        if value is None:
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"{name}: may not be null")
    if "code" in changes and _code_taken(db, user.clinic_id, changes["code"], patient.id):
        raise HTTPException(status.HTTP_409_CONFLICT, f"patient code {changes['code']} exists")
    diff = {
        name: [getattr(patient, name), value]
        for name, value in changes.items()
        if getattr(patient, name) != value
    }
    if diff:
        for name, (_old, new) in diff.items():
            setattr(patient, name, new)
        patient.updated_at = utcnow()
        audit.record(
            db,
            user_id=user.id,
            action="update",
            table_name="patient",
            record_id=patient.id,
            change=diff,
        )
        db.commit()
    return patient_out(db, patient)


@router.post("/{patient_id}/archive", response_model=PatientOut, responses=_NOT_FOUND)
def archive_patient(patient_id: int, user: CurrentUser, db: DbDep) -> dict[str, Any]:
    """Archive a patient (records are never deleted)."""
    patient = own_patient(db, user, patient_id)
    if not patient.archived:
        patient.archived = True
        patient.updated_at = utcnow()
        audit.record(
            db,
            user_id=user.id,
            action="archive",
            table_name="patient",
            record_id=patient.id,
            change={"archived": [False, True]},
        )
        db.commit()
    return patient_out(db, patient)


@router.get("/{patient_id}/sessions", response_model=list[SessionSummary], responses=_NOT_FOUND)
def patient_sessions(patient_id: int, user: CurrentUser, db: DbDep) -> list[dict[str, Any]]:
    """The patient's sessions, newest first."""
    own_patient(db, user, patient_id)
    rows = db.execute(
        select(TherapySession, func.count(Trial.id))
        .outerjoin(Trial, Trial.session_id == TherapySession.id)
        .where(TherapySession.patient_id == patient_id)
        .group_by(TherapySession.id)
        .order_by(TherapySession.planned_at.desc(), TherapySession.id.desc())
        .options(lazyload(TherapySession.trials))
    )
    return [session_summary(s, n) for s, n in rows]


@router.get("/{patient_id}/progress", response_model=ProgressOut, responses=_NOT_FOUND)
def patient_progress(patient_id: int, user: CurrentUser, db: DbDep) -> dict[str, Any]:
    """Per-session means of the reach metrics, oldest session first."""
    own_patient(db, user, patient_id)
    rows = db.scalars(
        select(TherapySession)
        .where(TherapySession.patient_id == patient_id)
        .order_by(TherapySession.planned_at, TherapySession.id)
    )
    out = []
    for s in rows:
        m = session_metrics(list(s.trials))
        out.append(
            {
                "session_id": s.id,
                "started_at": s.started_at,
                "status": s.status,
                **{
                    k: m[k]
                    for k in (
                        "trials",
                        "mean_movement_time_s",
                        "mean_peak_speed_m_s",
                        "mean_sparc",
                        "mean_ldlj",
                        "mean_path_length_ratio",
                        "mean_robot_force_n",
                        "success_rate",
                    )
                },
            }
        )
    return {"sessions": out}


@router.get(
    "/{patient_id}/impairment-map",
    response_model=ImpairmentMapOut,
    responses={404: {"description": "no such patient, or no map yet"}},
)
def patient_map(patient_id: int, user: CurrentUser, db: DbDep) -> dict[str, Any]:
    """The map the next session starts from (newest final map, else newest snapshot)."""
    own_patient(db, user, patient_id)
    row = latest_map(db, patient_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"patient {patient_id} has no map yet")
    return map_out(row)
