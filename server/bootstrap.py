"""Create users outside the API: the CLI's ``user create`` and the first run's admin."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server import audit
from server.db import make_engine, make_session_factory
from server.models import Clinic, Patient, User
from server.security import MIN_PASSWORD_LENGTH, hash_password

__all__ = ["create_first_admin", "create_user"]


def create_user(db: Session, email: str, password: str, clinic: str, *, admin: bool) -> User:
    """Create a user in clinic ``clinic`` (created if new); audited; caller commits.

    Raises ValueError for a short password or an e-mail that exists.
    """
    email = email.strip().lower()
    if len(password) < MIN_PASSWORD_LENGTH:
        raise ValueError(f"the password must have at least {MIN_PASSWORD_LENGTH} characters")
    if "@" not in email:
        raise ValueError(f"{email!r} is not an e-mail address")
    if db.scalar(select(User.id).where(User.email == email)) is not None:
        raise ValueError(f"a user with e-mail {email} exists")
    row = db.scalar(select(Clinic).where(Clinic.name == clinic))
    if row is None:
        row = Clinic(name=clinic)
        db.add(row)
        db.flush()
        audit.record(
            db,
            user_id=None,
            action="create",
            table_name="clinic",
            record_id=row.id,
            change={"name": clinic, "via": "cli"},
        )
    user = User(
        clinic_id=row.id,
        email=email,
        password_hash=hash_password(password),
        role="admin" if admin else "clinician",
    )
    db.add(user)
    db.flush()
    audit.record(
        db,
        user_id=None,
        action="create",
        table_name="user_account",
        record_id=user.id,
        change={"email": email, "role": user.role, "clinic_id": row.id, "via": "cli"},
    )
    return user


def create_first_admin(
    database_url: str, email: str, password: str, *, clinic: str, demo_patient: bool = False
) -> bool:
    """Create an admin (and optionally a demo patient) if the database has no user yet.

    Returns True if it created them, False if users exist already.
    """
    engine = make_engine(database_url)
    try:
        with make_session_factory(engine)() as db:
            if (db.scalar(select(func.count(User.id))) or 0) > 0:
                return False
            user = create_user(db, email, password, clinic, admin=True)
            if demo_patient:
                p = Patient(
                    clinic_id=user.clinic_id,
                    code="DEMO-01",
                    affected_side="right",
                    # the simulated patient's own measurements (11 in, 6 in, 40 N), so the
                    # controller's geometry matches the plant on the demo rig
                    upper_arm_length_m=0.2794,
                    shoulder_offset_m=0.1524,
                    arm_weight_n=40.0,
                    notes="demo patient for the simulated rig",
                )
                db.add(p)
                db.flush()
                audit.record(
                    db,
                    user_id=None,
                    action="create",
                    table_name="patient",
                    record_id=p.id,
                    change={"code": p.code, "via": "first run"},
                )
            db.commit()
            return True
    finally:
        engine.dispose()
