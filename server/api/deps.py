"""Request dependencies as ``Annotated`` type aliases (``db: DbDep``, ``user: CurrentUser``)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from sqlalchemy import select
from sqlalchemy.orm import Session

from control.runtime.api import RuntimeFacade
from server.config import Settings
from server.live import LiveState
from server.models import AuthToken, Patient, TherapySession, User, utcnow
from server.security import hash_token

__all__ = [
    "AdminUser",
    "CurrentUser",
    "DbDep",
    "LiveDep",
    "RuntimeDep",
    "SettingsDep",
    "TokenDep",
    "get_db",
    "own_patient",
    "own_session",
    "user_for_token",
]


def get_db(request: Request) -> Iterator[Session]:
    """A database session for one request; uncommitted work is rolled back at the end."""
    db = request.app.state.session_factory()
    try:
        yield db
    finally:
        db.close()


def _settings(request: Request) -> Settings:
    return request.app.state.settings


def _live(request: Request) -> LiveState:
    return request.app.state.live


DbDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(_settings)]
LiveDep = Annotated[LiveState, Depends(_live)]


def _unauthorized(message: str) -> HTTPException:
    return HTTPException(
        status.HTTP_401_UNAUTHORIZED, message, headers={"WWW-Authenticate": "Bearer"}
    )


def _bearer(request: Request) -> str:
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise _unauthorized("not authenticated: send Authorization: Bearer <token>")
    return token.strip()


TokenDep = Annotated[str, Depends(_bearer)]


def user_for_token(db: Session, token: str, secret_key: str) -> User | None:
    """The active user of an unexpired, unrevoked token, or None."""
    row = db.scalar(select(AuthToken).where(AuthToken.token_hash == hash_token(token, secret_key)))
    if row is None or row.revoked_at is not None or row.expires_at <= utcnow():
        return None
    user = db.get(User, row.user_id)
    return user if user is not None and user.is_active else None


def _current_user(db: DbDep, token: TokenDep, settings: SettingsDep) -> User:
    user = user_for_token(db, token, settings.secret_key)
    if user is None:
        raise _unauthorized("invalid, expired or revoked token")
    return user


CurrentUser = Annotated[User, Depends(_current_user)]


def _admin_user(user: CurrentUser) -> User:
    if user.role != "admin":
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this action needs the admin role")
    return user


AdminUser = Annotated[User, Depends(_admin_user)]


def _runtime(request: Request) -> RuntimeFacade:
    runtime = request.app.state.runtime
    if runtime is None:
        raise HTTPException(
            status.HTTP_503_SERVICE_UNAVAILABLE, "no runtime: the rig is not attached"
        )
    return runtime


RuntimeDep = Annotated[RuntimeFacade, Depends(_runtime)]


def own_patient(db: Session, user: User, patient_id: int) -> Patient:
    """The patient if it belongs to the user's clinic; 404 otherwise (no existence leak)."""
    patient = db.get(Patient, patient_id)
    if patient is None or patient.clinic_id != user.clinic_id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"patient {patient_id} not found")
    return patient


def own_session(db: Session, user: User, session_id: int) -> TherapySession:
    """The session if its patient belongs to the user's clinic; 404 otherwise."""
    session = db.get(TherapySession, session_id)
    if session is None or session.patient.clinic_id != user.clinic_id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"session {session_id} not found")
    return session
