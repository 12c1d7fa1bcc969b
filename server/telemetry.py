"""Telemetry chunks: encode runtime samples compactly, query a time range decimated."""

from __future__ import annotations

import zlib
from collections.abc import Iterable

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import TelemetryChunk

__all__ = ["decimate_indices", "decode_chunk", "encode_chunk", "query_range"]


def encode_chunk(session_id: int, samples: dict[str, np.ndarray]) -> TelemetryChunk:
    """A chunk holding ``samples`` (columns as ``telemetry_since`` returns them).

    Each column is stored as float32, zlib-compressed; ``t_s`` is stored relative to the
    chunk's first time (float32 would lose milliseconds at absolute times of hours).
    """
    t = np.asarray(samples["t_s"], dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError("a chunk needs at least one sample")
    t0 = float(t[0])
    index: dict[str, list[int]] = {}
    blobs: list[bytes] = []
    offset = 0
    for name, values in samples.items():
        arr = np.asarray(values, dtype=np.float64)
        if arr.shape[0] != t.size:
            raise ValueError(f"column {name} has {arr.shape[0]} rows, t_s has {t.size}")
        if name == "t_s":
            arr = arr - t0
        width = 1 if arr.ndim == 1 else int(arr.shape[1])
        blob = zlib.compress(np.ascontiguousarray(arr, dtype="<f4").tobytes(), 6)
        index[name] = [width, offset, len(blob)]
        blobs.append(blob)
        offset += len(blob)
    return TelemetryChunk(
        session_id=session_id,
        t_start_s=t0,
        t_end_s=float(t[-1]),
        n_samples=int(t.size),
        columns=index,
        data=b"".join(blobs),
    )


def decode_chunk(
    chunk: TelemetryChunk, columns: Iterable[str] | None = None
) -> dict[str, np.ndarray]:
    """The chunk's columns as float64 arrays (``t_s`` absolute again)."""
    names = list(chunk.columns) if columns is None else ["t_s", *[c for c in columns if c != "t_s"]]
    out: dict[str, np.ndarray] = {}
    for name in names:
        if name not in chunk.columns:
            raise KeyError(name)
        width, offset, length = chunk.columns[name]
        raw = zlib.decompress(chunk.data[offset : offset + length])
        arr = np.frombuffer(raw, dtype="<f4").astype(np.float64)
        if width > 1:
            arr = arr.reshape(-1, width)
        if name == "t_s":
            arr = arr + chunk.t_start_s
        out[name] = arr
    return out


def decimate_indices(n: int, points: int) -> np.ndarray:
    """At most ``points`` indices spread evenly over ``range(n)``, first and last included."""
    if n <= points:
        return np.arange(n)
    if points == 1:
        return np.array([0])
    return np.unique(np.round(np.linspace(0, n - 1, points)).astype(np.int64))


def query_range(
    db: Session,
    session_id: int,
    start_s: float | None,
    end_s: float | None,
    columns: list[str],
    points: int,
) -> dict[str, np.ndarray]:
    """Samples of ``columns`` with ``start_s <= t_s <= end_s``, at most ``points`` rows.

    Raises KeyError for a column the stored chunks do not hold.
    """
    stmt = select(TelemetryChunk).where(TelemetryChunk.session_id == session_id)
    if start_s is not None:
        stmt = stmt.where(TelemetryChunk.t_end_s >= start_s)
    if end_s is not None:
        stmt = stmt.where(TelemetryChunk.t_start_s <= end_s)
    stmt = stmt.order_by(TelemetryChunk.t_start_s)
    parts = [decode_chunk(c, columns) for c in db.scalars(stmt)]
    if not parts:
        return {name: np.zeros(0) for name in ["t_s", *columns]}
    merged = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    t = merged["t_s"]
    keep = np.ones(t.size, dtype=bool)
    if start_s is not None:
        keep &= t >= start_s
    if end_s is not None:
        keep &= t <= end_s
    idx = np.flatnonzero(keep)[decimate_indices(int(keep.sum()), points)]
    return {name: values[idx] for name, values in merged.items()}
