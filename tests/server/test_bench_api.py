"""The API benchmark seeds what it says and times every query (figures are not asserted)."""

from __future__ import annotations

import pytest

from server.bench_api import format_report, run_api_bench


def test_small_api_bench(empty_db_url: str) -> None:
    r = run_api_bench(
        empty_db_url,
        n_patients=6,
        sessions_each=3,
        trials_each=2,
        requests=5,
        telemetry_sessions=2,
        telemetry_s=12,
    )
    assert r["seed"]["patients"] == 6 and r["seed"]["sessions"] == 18
    assert r["seed"]["trials"] == 36 and r["seed"]["telemetry_chunks"] == 24
    assert set(r["endpoints"]) == {"session_list", "session_detail", "telemetry_range"}
    for e in r["endpoints"].values():
        assert e["n"] == 5 and 0 < e["p50_ms"] <= e["p99_ms"]
    assert "session_detail" in format_report(r)
    with pytest.raises(ValueError, match="empty"):
        run_api_bench(empty_db_url, n_patients=1, sessions_each=1, requests=1)
