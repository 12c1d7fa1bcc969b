"""Request and response bodies of the REST API (the contract in docs/service.md).

Request bodies forbid unknown fields, refuse non-finite numbers and check physical
ranges, so bad input is a 422 with a message and never reaches the database.
"""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "AlarmOut",
    "Health",
    "ImpairmentMapOut",
    "LoginIn",
    "MeOut",
    "PatientCreate",
    "PatientOut",
    "PatientPage",
    "PatientUpdate",
    "ProgressOut",
    "RuntimeStart",
    "RuntimeStatus",
    "SessionCreate",
    "SessionDetail",
    "SessionSummary",
    "TaskIn",
    "TokenOut",
    "TrialOut",
    "TrialSamples",
    "UserCreate",
    "UserOut",
    "ValveCharacterizationIn",
    "ValveCharacterizationOut",
]

TaskKind = Literal["reach_game", "position_sine", "min_jerk", "zero_force"]


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class _Out(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class LoginIn(_In):
    """Credentials."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"email": "kim@clinic.example", "password": "s3cret-pass"}]}
    )
    email: str = Field(min_length=3, max_length=320)
    password: str = Field(min_length=1, max_length=1000)


class TokenOut(BaseModel):
    """An access token; send it as ``Authorization: Bearer <access_token>``."""

    access_token: str
    token_type: Literal["bearer"] = "bearer"
    expires_at: dt.datetime


class ClinicOut(_Out):
    id: int
    name: str


class MeOut(_Out):
    """The signed-in user."""

    id: int
    email: str
    role: Literal["clinician", "admin"]
    clinic: ClinicOut


class UserCreate(_In):
    """A new user in the admin's clinic."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"email": "lee@clinic.example", "password": "long-enough-1", "role": "clinician"}
            ]
        }
    )
    email: str = Field(min_length=3, max_length=320, pattern=r"^[^@\s]+@[^@\s]+$")
    password: str = Field(min_length=10, max_length=1000)
    role: Literal["clinician", "admin"] = "clinician"


class UserOut(_Out):
    id: int
    email: str
    role: str
    clinic_id: int
    is_active: bool
    created_at: dt.datetime


_CODE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]*$"


def _code(default: object = ...) -> Any:
    return Field(default, min_length=1, max_length=64, pattern=_CODE_PATTERN)


def _upper_arm(default: object = ...) -> Any:
    return Field(default, ge=0.15, le=0.45, description="upper-arm length, m (0.15-0.45)")


def _offset(default: object = ...) -> Any:
    return Field(default, ge=0.0, le=0.30, description="shoulder offset, m (0-0.30)")


def _weight(default: object = ...) -> Any:
    return Field(default, ge=5.0, le=150.0, description="arm weight, N (5-150)")


class PatientCreate(_In):
    """A new pseudonymous patient (no names: the code is the clinic's key)."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "code": "P-0042",
                    "affected_side": "left",
                    "upper_arm_length_m": 0.30,
                    "shoulder_offset_m": 0.12,
                    "arm_weight_n": 35.0,
                    "notes": "",
                }
            ]
        }
    )
    code: str = _code()
    affected_side: Literal["left", "right"]
    upper_arm_length_m: float = _upper_arm()
    shoulder_offset_m: float = _offset()
    arm_weight_n: float = _weight()
    notes: str = Field("", max_length=10_000)


class PatientUpdate(_In):
    """Fields to change; omitted fields stay as they are."""

    model_config = ConfigDict(json_schema_extra={"examples": [{"arm_weight_n": 32.5}]})
    code: str | None = _code(None)
    affected_side: Literal["left", "right"] | None = None
    upper_arm_length_m: float | None = _upper_arm(None)
    shoulder_offset_m: float | None = _offset(None)
    arm_weight_n: float | None = _weight(None)
    notes: str | None = Field(None, max_length=10_000)


class PatientOut(_Out):
    id: int
    code: str
    affected_side: str
    upper_arm_length_m: float
    shoulder_offset_m: float
    arm_weight_n: float
    notes: str
    archived: bool
    created_at: dt.datetime
    updated_at: dt.datetime
    session_count: int = 0
    last_session_at: dt.datetime | None = None


class PatientPage(BaseModel):
    items: list[PatientOut]
    total: int


class TaskIn(_In):
    """A task as the console names it."""

    kind: TaskKind
    options: dict[str, Any] = Field(default_factory=dict)


class SessionCreate(_In):
    """A planned session."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"patient_id": 1, "task": {"kind": "reach_game", "options": {"n_targets": 20}}}
            ]
        }
    )
    patient_id: int = Field(ge=1)
    task: TaskIn


class TrialOut(_Out):
    id: int
    index: int
    target_m: list[float]
    start_m: list[float]
    shown_at_s: float
    onset_s: float | None
    offset_s: float | None
    reached: bool
    reaction_time_s: float | None
    movement_time_s: float | None
    path_length_ratio: float | None
    peak_speed_m_s: float | None
    speed_metric: float | None
    n_speed_peaks: int | None
    initial_direction_error_deg: float | None
    sparc: float | None
    ldlj: float | None
    mean_robot_force_n: float | None
    robot_work_share: float | None


class SessionSummary(_Out):
    id: int
    patient_id: int
    clinician_id: int
    status: str
    planned_at: dt.datetime
    started_at: dt.datetime | None
    ended_at: dt.datetime | None
    task: dict[str, Any]
    software_version: str
    n_trials: int = 0


class SessionDetail(_Out):
    id: int
    patient_id: int
    clinician_id: int
    status: str
    planned_at: dt.datetime
    started_at: dt.datetime | None
    ended_at: dt.datetime | None
    task: dict[str, Any]
    controller_params: dict[str, Any]
    software_version: str
    trials: list[TrialOut]
    metrics: dict[str, Any]


class ProgressOut(BaseModel):
    sessions: list[dict[str, Any]]


class GridOut(BaseModel):
    centre_m: list[float]
    spacing_m: float
    shape: list[int]
    sigma_m: float


class ImpairmentMapOut(BaseModel):
    session_id: int
    created_at: dt.datetime
    is_final: bool
    grid: GridOut
    centres_m: list[list[float]]
    force_n: list[list[float]]
    a_hat: list[float]
    summary: dict[str, float]


class TrialSamples(BaseModel):
    t_s: list[float]
    x_m: list[list[float]]
    speed_m_s: list[float]
    target_m: list[float]
    start_m: list[float]


class ValveCharacterizationIn(_In):
    """A measured and fitted valve map of one rig."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "rig": "sim",
                    "valve_index": 0,
                    "raw_points": [[6.0, 791325.0, 101325.0, 0.0021]],
                    "constants": {"C_m3_s_pa": 1.2e-8, "b": 0.3},
                    "residual": 0.0001,
                    "notes": "",
                }
            ]
        }
    )
    rig: str = Field(min_length=1, max_length=200)
    valve_index: int | None = Field(None, ge=0, le=7)
    raw_points: list[list[float]] = Field(max_length=100_000)
    constants: dict[str, float]
    residual: float = Field(ge=0.0)
    notes: str = Field("", max_length=10_000)


class ValveCharacterizationOut(_Out):
    id: int
    rig: str
    valve_index: int | None
    created_at: dt.datetime
    created_by_id: int | None
    raw_points: list[list[float]]
    constants: dict[str, float]
    residual: float
    notes: str


class AlarmOut(BaseModel):
    id: int
    t: float
    priority: Literal["high", "medium", "low"]
    kind: str
    message: str
    session_id: int | None
    created_at: dt.datetime
    acknowledged_at: dt.datetime | None
    acknowledged_by: int | None


class RuntimeStart(_In):
    model_config = ConfigDict(json_schema_extra={"examples": [{"session_id": 1}]})
    session_id: int = Field(ge=1)


class RuntimeStatus(BaseModel):
    mode: str
    task: str | None
    session_id: int | None
    supervisor: str
    loop: dict[str, float | int]
    rig: str
    #: Chamber transducer zeroing: "off", "venting", "averaging", "done" or "failed".
    zeroing: str = "off"
    #: A task that waits for the zeroing to finish (its kind), else None.
    task_pending: str | None = None
    #: The zero was taken with the supply shut, so no valve leakage is in it.
    zeroing_supply_shut: bool = False


class Health(BaseModel):
    status: str
    database: str
    runtime: str
    version: str
