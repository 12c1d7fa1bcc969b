"""The append-only audit trail: write entries in the caller's transaction, never change them.

:func:`record` adds an :class:`~server.models.AuditLog` row to the caller's session, so the
entry commits or rolls back together with the change it describes. Listeners installed
at import refuse any ORM update or delete of an audit row, including bulk
``update()``/``delete()`` statements run through a session.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import Delete, Update, event
from sqlalchemy.orm import ORMExecuteState, Session

from server.models import AuditLog

__all__ = ["AuditImmutableError", "record", "snapshot"]


class AuditImmutableError(RuntimeError):
    """Raised when code tries to change or delete an audit entry."""


def _jsonable(value: Any) -> Any:
    if isinstance(value, dt.datetime):
        return value.isoformat()
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def snapshot(obj: Any, fields: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """The named attributes of ``obj`` as plain JSON (for the ``change`` of an entry)."""
    return {name: _jsonable(getattr(obj, name)) for name in fields}


def record(
    db: Session,
    *,
    user_id: int | None,
    action: str,
    table_name: str | None = None,
    record_id: int | None = None,
    change: dict[str, Any] | None = None,
) -> AuditLog:
    """Add one audit entry to ``db`` (committed with the caller's transaction)."""
    entry = AuditLog(
        user_id=user_id,
        action=action,
        table_name=table_name,
        record_id=record_id,
        change=_jsonable(change or {}),
    )
    db.add(entry)
    return entry


@event.listens_for(AuditLog, "before_update")
def _refuse_update(_mapper: Any, _conn: Any, target: AuditLog) -> None:
    raise AuditImmutableError(f"audit entry {target.id} is append-only")


@event.listens_for(AuditLog, "before_delete")
def _refuse_delete(_mapper: Any, _conn: Any, target: AuditLog) -> None:
    raise AuditImmutableError(f"audit entry {target.id} is append-only")


@event.listens_for(Session, "do_orm_execute")
def _refuse_bulk(state: ORMExecuteState) -> None:
    stmt = state.statement
    if (
        isinstance(stmt, Update | Delete)
        and getattr(stmt.table, "name", None) == AuditLog.__tablename__
    ):
        raise AuditImmutableError("audit entries are append-only")
