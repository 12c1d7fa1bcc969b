"""Users of the admin's clinic (admin only)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status
from sqlalchemy import select

from server import audit
from server.api.deps import AdminUser, DbDep
from server.models import User
from server.schemas import UserCreate, UserOut
from server.security import hash_password

__all__ = ["router"]

router = APIRouter(prefix="/users", tags=["users"])


@router.get("", response_model=list[UserOut])
def list_users(admin: AdminUser, db: DbDep) -> list[User]:
    """Users of the admin's clinic."""
    return list(db.scalars(select(User).where(User.clinic_id == admin.clinic_id).order_by(User.id)))


@router.post("", response_model=UserOut, status_code=201)
def create_user(body: UserCreate, admin: AdminUser, db: DbDep) -> User:
    """Create a clinician or admin in the admin's clinic."""
    email = body.email.strip().lower()
    if db.scalar(select(User.id).where(User.email == email)) is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"a user with e-mail {email} exists")
    user = User(
        clinic_id=admin.clinic_id,
        email=email,
        password_hash=hash_password(body.password),
        role=body.role,
    )
    db.add(user)
    db.flush()
    audit.record(
        db,
        user_id=admin.id,
        action="create",
        table_name="user_account",
        record_id=user.id,
        change={"email": email, "role": body.role, "clinic_id": admin.clinic_id},
    )
    db.commit()
    return user
