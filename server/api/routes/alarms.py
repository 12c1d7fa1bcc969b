"""Alarms raised from runtime events; they stay active until acknowledged."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, status
from sqlalchemy import or_, select

from server import audit
from server.api.deps import CurrentUser, DbDep
from server.models import Alarm, Patient, TherapySession, User, utcnow
from server.schemas import AlarmOut

__all__ = ["alarm_out", "router", "visible_alarms"]

router = APIRouter(prefix="/alarms", tags=["alarms"])


def alarm_out(a: Alarm) -> dict[str, Any]:
    """An alarm as the API returns it."""
    return {
        "id": a.id,
        "t": a.t_s,
        "priority": a.priority,
        "kind": a.kind,
        "message": a.message,
        "session_id": a.session_id,
        "created_at": a.created_at,
        "acknowledged_at": a.acknowledged_at,
        "acknowledged_by": a.acknowledged_by_id,
    }


def visible_alarms(user: User):
    """Alarms of the user's clinic's sessions, and rig alarms outside any session."""
    clinic_sessions = (
        select(TherapySession.id)
        .join(Patient, Patient.id == TherapySession.patient_id)
        .where(Patient.clinic_id == user.clinic_id)
    )
    return select(Alarm).where(
        or_(Alarm.session_id.is_(None), Alarm.session_id.in_(clinic_sessions))
    )


@router.get("", response_model=list[AlarmOut])
def list_alarms(
    user: CurrentUser,
    db: DbDep,
    active: Annotated[bool | None, Query(description="true: unacknowledged only")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
) -> list[dict[str, Any]]:
    """Alarms, high priority first, newest first within a priority."""
    stmt = visible_alarms(user)
    if active is True:
        stmt = stmt.where(Alarm.acknowledged_at.is_(None))
    elif active is False:
        stmt = stmt.where(Alarm.acknowledged_at.is_not(None))
    rows = db.scalars(stmt.order_by(Alarm.id.desc()).limit(limit))
    rank = {"high": 0, "medium": 1, "low": 2}
    return sorted((alarm_out(a) for a in rows), key=lambda a: rank[a["priority"]])


@router.post("/{alarm_id}/ack", response_model=AlarmOut)
def acknowledge(alarm_id: int, user: CurrentUser, db: DbDep) -> dict[str, Any]:
    """Acknowledge an alarm (idempotent: the first acknowledgement is kept)."""
    alarm = db.scalar(visible_alarms(user).where(Alarm.id == alarm_id))
    if alarm is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"alarm {alarm_id} not found")
    if alarm.acknowledged_at is None:
        alarm.acknowledged_at = utcnow()
        alarm.acknowledged_by_id = user.id
        audit.record(
            db,
            user_id=user.id,
            action="acknowledge",
            table_name="alarm",
            record_id=alarm.id,
            change={"priority": alarm.priority, "kind": alarm.kind},
        )
        db.commit()
    return alarm_out(alarm)
