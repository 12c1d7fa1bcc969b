"""Queries and response builders shared by routes, recorder and benchmark."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.impairment import grid_centres, map_forces, map_summary
from server.models import ImpairmentMap, Patient, TherapySession, Trial

__all__ = [
    "PATIENT_FIELDS",
    "TRIAL_METRICS",
    "latest_map",
    "map_out",
    "new_map",
    "patient_out",
    "session_detail",
    "session_metrics",
    "session_summary",
    "trial_out",
]

PATIENT_FIELDS = (
    "code",
    "affected_side",
    "upper_arm_length_m",
    "shoulder_offset_m",
    "arm_weight_n",
    "notes",
    "archived",
)
#: Per-trial metrics, as stored on Trial and returned in the API.
TRIAL_METRICS = (
    "reaction_time_s",
    "movement_time_s",
    "path_length_ratio",
    "peak_speed_m_s",
    "speed_metric",
    "n_speed_peaks",
    "initial_direction_error_deg",
    "sparc",
    "ldlj",
    "mean_robot_force_n",
    "robot_work_share",
)


def patient_out(db: Session, patient: Patient) -> dict[str, Any]:
    """The patient with its session count and last session time."""
    count, last = db.execute(
        select(
            func.count(TherapySession.id),
            func.max(func.coalesce(TherapySession.started_at, TherapySession.planned_at)),
        ).where(TherapySession.patient_id == patient.id)
    ).one()
    out = {name: getattr(patient, name) for name in ("id", *PATIENT_FIELDS)}
    out.update(created_at=patient.created_at, updated_at=patient.updated_at)
    out["session_count"] = int(count)
    out["last_session_at"] = _aware(last)
    return out


def _aware(value: Any) -> Any:
    # Aggregates bypass the UtcDateTime type on SQLite and come back naive or as text.
    import datetime as dt

    if value is None:
        return None
    if isinstance(value, str):
        value = dt.datetime.fromisoformat(value)
    return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value


def trial_out(trial: Trial) -> dict[str, Any]:
    """A trial as the API returns it."""
    out = {
        name: getattr(trial, name)
        for name in ("id", "index", "target_m", "start_m", "shown_at_s", "onset_s", "offset_s")
    }
    out["reached"] = bool(trial.reached)
    out.update({name: getattr(trial, name) for name in TRIAL_METRICS})
    return out


def _mean(values: list[float | None]) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.mean(vals)) if vals else None


def session_metrics(trials: list[Trial]) -> dict[str, Any]:
    """Session summary: trial count, success rate and the mean of each metric."""
    out: dict[str, Any] = {
        "trials": len(trials),
        "success_rate": (sum(bool(t.reached) for t in trials) / len(trials)) if trials else None,
    }
    for name in TRIAL_METRICS:
        key = "mean_" + name.removeprefix("mean_")
        out[key] = _mean([getattr(t, name) for t in trials])
    return out


def session_summary(session: TherapySession, n_trials: int | None = None) -> dict[str, Any]:
    """A session without trials (lists)."""
    out = {
        name: getattr(session, name)
        for name in (
            "id",
            "patient_id",
            "clinician_id",
            "status",
            "planned_at",
            "started_at",
            "ended_at",
            "task",
            "software_version",
        )
    }
    out["n_trials"] = len(session.trials) if n_trials is None else n_trials
    return out


def session_detail(session: TherapySession) -> dict[str, Any]:
    """A session with its trials and summary metrics."""
    out = session_summary(session)
    out.pop("n_trials")
    out["controller_params"] = session.controller_params
    out["trials"] = [trial_out(t) for t in session.trials]
    out["metrics"] = session_metrics(list(session.trials))
    return out


def new_map(
    session: TherapySession, learned: dict[str, Any], grid: dict[str, Any], *, final: bool
) -> ImpairmentMap:
    """A map row from an exported learned state, with its summary figures."""
    summary = map_summary(map_forces(learned["a_hat"], grid))
    return ImpairmentMap(
        session_id=session.id,
        patient_id=session.patient_id,
        is_final=final,
        learned=learned,
        grid=grid,
        **summary,
    )


def latest_map(db: Session, patient_id: int) -> ImpairmentMap | None:
    """What the next session starts from: the newest final map, else the newest snapshot."""
    for final_only in (True, False):
        stmt = select(ImpairmentMap).where(ImpairmentMap.patient_id == patient_id)
        if final_only:
            stmt = stmt.where(ImpairmentMap.is_final.is_(True))
        row = db.scalar(stmt.order_by(ImpairmentMap.created_at.desc(), ImpairmentMap.id.desc()))
        if row is not None:
            return row
    return None


def map_out(row: ImpairmentMap) -> dict[str, Any]:
    """A map as the API returns it: grid, centres, forces Y(mu_n) a_hat, a_hat, summary."""
    forces = map_forces(row.learned["a_hat"], row.grid)
    return {
        "session_id": row.session_id,
        "created_at": row.created_at,
        "is_final": bool(row.is_final),
        "grid": row.grid,
        "centres_m": grid_centres(row.grid).tolist(),
        "force_n": forces.tolist(),
        "a_hat": [float(a) for a in row.learned["a_hat"]],
        "summary": {
            "mean_abs_force_n": row.mean_abs_force_n,
            "max_abs_force_n": row.max_abs_force_n,
        },
    }
