"""SQLAlchemy 2 typed models of the therapy service.

Times are timezone-aware UTC datetimes (stored naive UTC where the database has no time
zones); runtime times (``*_s``) are seconds on the runtime's clock, as the facade reports
them. Patients are archived, never deleted; the audit log is append-only
(:mod:`server.audit` enforces it).
"""

from __future__ import annotations

import datetime as dt
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

__all__ = [
    "ALARM_PRIORITIES",
    "NAMING_CONVENTION",
    "ROLES",
    "SESSION_STATUSES",
    "Alarm",
    "AuditLog",
    "AuthToken",
    "Base",
    "Clinic",
    "ImpairmentMap",
    "Patient",
    "SafetyEvent",
    "TelemetryChunk",
    "TherapySession",
    "Trial",
    "User",
    "UtcDateTime",
    "ValveCharacterization",
    "utcnow",
]

#: Constraint names Alembic can rely on (same names on SQLite and PostgreSQL).
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

ROLES = ("clinician", "admin")
SESSION_STATUSES = ("planned", "running", "completed", "aborted", "interrupted")
ALARM_PRIORITIES = ("high", "medium", "low")
SIDES = ("left", "right")


def utcnow() -> dt.datetime:
    """The current time, timezone-aware UTC."""
    return dt.datetime.now(dt.UTC)


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(v) for v in values)})"


class UtcDateTime(TypeDecorator[dt.datetime]):
    """A datetime that always comes back timezone-aware UTC (SQLite drops the zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetimes are refused; use timezone-aware UTC")
        value = value.astimezone(dt.UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


class Base(DeclarativeBase):
    """Declarative base with the naming convention."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        dt.datetime: UtcDateTime,
        dict[str, Any]: JSON,
        list[Any]: JSON,
    }


class Clinic(Base):
    """A site: users and patients belong to one."""

    __tablename__ = "clinic"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class User(Base):
    """A clinician or an administrator of one clinic; the password is an argon2 hash."""

    __tablename__ = "user_account"
    __table_args__ = (CheckConstraint(_in("role", ROLES), name="role"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    clinic_id: Mapped[int] = mapped_column(ForeignKey("clinic.id"), index=True)
    email: Mapped[str] = mapped_column(String(320), unique=True)
    password_hash: Mapped[str] = mapped_column(String(200))
    role: Mapped[str] = mapped_column(String(20))
    is_active: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)

    clinic: Mapped[Clinic] = relationship(lazy="joined")


class AuthToken(Base):
    """An issued access token, stored only as a keyed hash; logout sets ``revoked_at``."""

    __tablename__ = "auth_token"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("user_account.id"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[dt.datetime]
    revoked_at: Mapped[dt.datetime | None]


class Patient(Base):
    """A pseudonymous patient of one clinic (the code is unique within the clinic)."""

    __tablename__ = "patient"
    __table_args__ = (
        UniqueConstraint("clinic_id", "code", name="uq_patient_clinic_code"),
        CheckConstraint(_in("affected_side", SIDES), name="affected_side"),
        CheckConstraint(
            "upper_arm_length_m >= 0.15 AND upper_arm_length_m <= 0.45", name="upper_arm"
        ),
        CheckConstraint("shoulder_offset_m >= 0 AND shoulder_offset_m <= 0.3", name="offset"),
        CheckConstraint("arm_weight_n >= 5 AND arm_weight_n <= 150", name="arm_weight"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    clinic_id: Mapped[int] = mapped_column(ForeignKey("clinic.id"), index=True)
    code: Mapped[str] = mapped_column(String(64))
    affected_side: Mapped[str] = mapped_column(String(5))
    upper_arm_length_m: Mapped[float] = mapped_column(Float)
    shoulder_offset_m: Mapped[float] = mapped_column(Float)
    arm_weight_n: Mapped[float] = mapped_column(Float)
    notes: Mapped[str] = mapped_column(Text, default="")
    archived: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class TherapySession(Base):
    """One therapy session: a patient, a clinician, a task and what was run."""

    __tablename__ = "therapy_session"
    __table_args__ = (CheckConstraint(_in("status", SESSION_STATUSES), name="status"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patient.id"), index=True)
    clinician_id: Mapped[int] = mapped_column(ForeignKey("user_account.id"), index=True)
    status: Mapped[str] = mapped_column(String(20), default="planned", index=True)
    planned_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    started_at: Mapped[dt.datetime | None]
    ended_at: Mapped[dt.datetime | None]
    task: Mapped[dict[str, Any]] = mapped_column(JSON)
    controller_params: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    software_version: Mapped[str] = mapped_column(String(50))

    patient: Mapped[Patient] = relationship()
    trials: Mapped[list[Trial]] = relationship(
        back_populates="session", order_by="Trial.index", lazy="selectin"
    )


class Trial(Base):
    """One reach: from a target being shown to it being reached or replaced.

    Metrics follow ``docs/service.md`` and :mod:`control.analysis.reaching`; a metric that
    cannot be computed (too few samples, no movement) is NULL.
    """

    __tablename__ = "trial"
    __table_args__ = (UniqueConstraint("session_id", "index", name="uq_trial_session_index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("therapy_session.id"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    target_m: Mapped[list[Any]] = mapped_column(JSON)
    start_m: Mapped[list[Any]] = mapped_column(JSON)
    shown_at_s: Mapped[float] = mapped_column(Float)
    end_s: Mapped[float] = mapped_column(Float)
    onset_s: Mapped[float | None] = mapped_column(Float)
    offset_s: Mapped[float | None] = mapped_column(Float)
    reached: Mapped[bool] = mapped_column(Boolean, default=False)
    speed_threshold_m_s: Mapped[float | None] = mapped_column(Float)
    reaction_time_s: Mapped[float | None] = mapped_column(Float)
    movement_time_s: Mapped[float | None] = mapped_column(Float)
    path_length_ratio: Mapped[float | None] = mapped_column(Float)
    peak_speed_m_s: Mapped[float | None] = mapped_column(Float)
    speed_metric: Mapped[float | None] = mapped_column(Float)
    n_speed_peaks: Mapped[int | None] = mapped_column(Integer)
    initial_direction_error_deg: Mapped[float | None] = mapped_column(Float)
    sparc: Mapped[float | None] = mapped_column(Float)
    ldlj: Mapped[float | None] = mapped_column(Float)
    mean_robot_force_n: Mapped[float | None] = mapped_column(Float)
    robot_work_share: Mapped[float | None] = mapped_column(Float)

    session: Mapped[TherapySession] = relationship(back_populates="trials")


class ImpairmentMap(Base):
    """A snapshot of the learned state (``learned`` exactly as the runtime exported it).

    Several snapshots per session are kept during a run; the one stored at stop is
    ``is_final``. ``grid`` describes the RBF grid the forces were evaluated on.
    """

    __tablename__ = "impairment_map"
    __table_args__ = (Index("ix_impairment_map_patient_created", "patient_id", "created_at"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("therapy_session.id"), index=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patient.id"))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    is_final: Mapped[bool] = mapped_column(Boolean, default=False)
    learned: Mapped[dict[str, Any]] = mapped_column(JSON)
    grid: Mapped[dict[str, Any]] = mapped_column(JSON)
    mean_abs_force_n: Mapped[float] = mapped_column(Float)
    max_abs_force_n: Mapped[float] = mapped_column(Float)


class ValveCharacterization(Base):
    """A measured and fitted servovalve flow map of one rig."""

    __tablename__ = "valve_characterization"

    id: Mapped[int] = mapped_column(primary_key=True)
    rig: Mapped[str] = mapped_column(String(200))
    valve_index: Mapped[int | None] = mapped_column(Integer)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("user_account.id"))
    raw_points: Mapped[list[Any]] = mapped_column(JSON)
    constants: Mapped[dict[str, Any]] = mapped_column(JSON)
    residual: Mapped[float] = mapped_column(Float)
    notes: Mapped[str] = mapped_column(Text, default="")


class TelemetryChunk(Base):
    """About a second of full-rate samples of one session, compressed.

    ``data`` concatenates one zlib stream per column of float32 values; ``columns`` maps
    each column name to ``[width, byte_offset, byte_length]`` in ``data``. The time column
    is stored relative to ``t_start_s`` so float32 keeps microseconds in long sessions.
    """

    __tablename__ = "telemetry_chunk"
    __table_args__ = (Index("ix_telemetry_chunk_session_t", "session_id", "t_start_s"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("therapy_session.id"))
    t_start_s: Mapped[float] = mapped_column(Float)
    t_end_s: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    columns: Mapped[dict[str, Any]] = mapped_column(JSON)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class SafetyEvent(Base):
    """A runtime event that matters for safety: trip, e-stop, reset, task start/stop."""

    __tablename__ = "safety_event"

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int | None] = mapped_column(ForeignKey("therapy_session.id"), index=True)
    seq: Mapped[int] = mapped_column(Integer)
    t_s: Mapped[float] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(50))
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Alarm(Base):
    """An alarm raised from a safety event; it stays active until acknowledged."""

    __tablename__ = "alarm"
    __table_args__ = (CheckConstraint(_in("priority", ALARM_PRIORITIES), name="priority"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    event_id: Mapped[int | None] = mapped_column(ForeignKey("safety_event.id"))
    session_id: Mapped[int | None] = mapped_column(ForeignKey("therapy_session.id"), index=True)
    t_s: Mapped[float] = mapped_column(Float)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    priority: Mapped[str] = mapped_column(String(10))
    kind: Mapped[str] = mapped_column(String(50))
    message: Mapped[str] = mapped_column(Text)
    acknowledged_at: Mapped[dt.datetime | None]
    acknowledged_by_id: Mapped[int | None] = mapped_column(ForeignKey("user_account.id"))


class AuditLog(Base):
    """Append-only trail: who did what, when, to which record, and the change."""

    __tablename__ = "audit_log"

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[dt.datetime] = mapped_column(default=utcnow, index=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("user_account.id"))
    action: Mapped[str] = mapped_column(String(50))
    table_name: Mapped[str | None] = mapped_column(String(50))
    record_id: Mapped[int | None] = mapped_column(Integer)
    change: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
