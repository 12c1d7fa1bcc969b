"""Sign in, sign out, who am I."""

from __future__ import annotations

import datetime as dt
from typing import Any

from fastapi import APIRouter, HTTPException, status
from sqlalchemy import select

from server import audit
from server.api.deps import CurrentUser, DbDep, SettingsDep, TokenDep
from server.models import AuthToken, User, utcnow
from server.schemas import LoginIn, MeOut, TokenOut
from server.security import hash_token, new_token, verify_password

__all__ = ["router"]

router = APIRouter(prefix="/auth", tags=["auth"])


@router.post("/login", response_model=TokenOut, responses={401: {"description": "bad credentials"}})
def login(body: LoginIn, db: DbDep, settings: SettingsDep) -> dict[str, Any]:
    """Exchange e-mail and password for a bearer token that expires."""
    user = db.scalar(select(User).where(User.email == body.email.strip().lower()))
    ok = verify_password(user.password_hash if user else None, body.password)
    if not ok or user is None or not user.is_active:
        audit.record(
            db,
            user_id=user.id if user else None,
            action="login_failed",
            table_name="user_account",
            record_id=user.id if user else None,
            change={"email": body.email},
        )
        db.commit()
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong e-mail or password")
    token = new_token()
    expires_at = utcnow() + dt.timedelta(seconds=settings.token_lifetime_s)
    row = AuthToken(
        user_id=user.id, token_hash=hash_token(token, settings.secret_key), expires_at=expires_at
    )
    db.add(row)
    db.flush()
    audit.record(
        db,
        user_id=user.id,
        action="login",
        table_name="auth_token",
        record_id=row.id,
        change={"expires_at": expires_at},
    )
    db.commit()
    return {"access_token": token, "token_type": "bearer", "expires_at": expires_at}


@router.post("/logout", status_code=204)
def logout(user: CurrentUser, token: TokenDep, db: DbDep, settings: SettingsDep) -> None:
    """Revoke the token this request was made with."""
    row = db.scalar(
        select(AuthToken).where(AuthToken.token_hash == hash_token(token, settings.secret_key))
    )
    assert row is not None  # CurrentUser has just found it
    row.revoked_at = utcnow()
    audit.record(db, user_id=user.id, action="logout", table_name="auth_token", record_id=row.id)
    db.commit()


@router.get("/me", response_model=MeOut)
def me(user: CurrentUser) -> User:
    """The signed-in user and their clinic."""
    return user
