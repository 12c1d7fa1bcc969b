"""Servovalve characterizations (measured points and fitted constants per rig)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status
from sqlalchemy import select

from server import audit
from server.api.deps import CurrentUser, DbDep
from server.models import ValveCharacterization
from server.schemas import ValveCharacterizationIn, ValveCharacterizationOut

__all__ = ["router"]

router = APIRouter(prefix="/valve-characterizations", tags=["valves"])


@router.get("", response_model=list[ValveCharacterizationOut])
def list_characterizations(_user: CurrentUser, db: DbDep) -> list[ValveCharacterization]:
    """All stored characterizations, newest first."""
    stmt = select(ValveCharacterization).order_by(ValveCharacterization.id.desc())
    return list(db.scalars(stmt))


@router.post("", response_model=ValveCharacterizationOut, status_code=201)
def create_characterization(
    body: ValveCharacterizationIn, user: CurrentUser, db: DbDep
) -> ValveCharacterization:
    """Store a characterization."""
    row = ValveCharacterization(created_by_id=user.id, **body.model_dump())
    db.add(row)
    db.flush()
    audit.record(
        db,
        user_id=user.id,
        action="create",
        table_name="valve_characterization",
        record_id=row.id,
        change={"rig": row.rig, "valve_index": row.valve_index, "residual": row.residual},
    )
    db.commit()
    return row


@router.get("/{char_id}", response_model=ValveCharacterizationOut)
def get_characterization(char_id: int, _user: CurrentUser, db: DbDep) -> ValveCharacterization:
    """One characterization."""
    row = db.get(ValveCharacterization, char_id)
    if row is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"valve characterization {char_id} not found"
        )
    return row
