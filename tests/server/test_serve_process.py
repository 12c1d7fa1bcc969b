"""Durability of ``pneuwrex serve``: SIGKILL the process mid-session, start it again.

The real process (``python -m control.cli serve --demo --no-scene``) on 127.0.0.1 with
SQLite in a temporary directory: sign in with the first-run credentials it writes to
``data/first-admin.txt``, start a reaching game for the demo patient, let the recorder
write for a few seconds of wall time, SIGKILL. On the next start the session is
``interrupted`` and its trials and telemetry up to the last recorder period are there.

The runtime's clock (``time.perf_counter``) and this test's ``time.monotonic`` are the
same CLOCK_MONOTONIC on Linux, so the stored telemetry's last sample time is compared
with the moment of the kill directly. Every wait is bounded; the start-up bound allows
for numba compiling the controller when its cache is cold.

A second test stops the server with SIGTERM, as a service manager does: it shuts down in
order (exit status 143), and its loop process leaves no shared memory behind.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import sqlite3
import stat
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="CLOCK_MONOTONIC shared")

ROOT = Path(__file__).resolve().parents[2]
API = "/api/v1"
STARTUP_S = 240.0  # cold numba cache on a loaded machine; warm it takes a few seconds
RECORDER_PERIOD_S = 1.0  # Settings' default


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(tmp: Path, port: int, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "control.cli", "serve", "--no-scene", "--host", "127.0.0.1",
           "--port", str(port), "--database-url", f"sqlite:///{tmp / 'db.sqlite'}", *extra]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    log = open(tmp / f"serve-{len(list(tmp.glob('serve-*.log')))}.log", "w")  # noqa: SIM115
    return subprocess.Popen(cmd, cwd=tmp, env=env, stdout=log, stderr=subprocess.STDOUT)


def _wait_healthy(proc: subprocess.Popen, base: str) -> None:
    deadline = time.monotonic() + STARTUP_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"serve exited with {proc.returncode}"
        try:
            r = httpx.get(f"{base}{API}/health", timeout=2.0)
            if r.status_code == 200 and r.json().get("runtime") not in (None, "none"):
                return
        except httpx.TransportError:
            pass
        time.sleep(0.5)
    pytest.fail(f"pneuwrex serve did not answer within {STARTUP_S:.0f} s")


def _wait(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.25)
    pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def test_sigkill_mid_session_leaves_an_interrupted_session_with_its_data(tmp_path) -> None:
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    proc = _serve(tmp_path, port, "--demo")
    try:
        _wait_healthy(proc, base)
        creds = tmp_path / "data" / "first-admin.txt"
        assert stat.S_IMODE(creds.stat().st_mode) == 0o600
        text = creds.read_text()
        email = re.search(r"email:\s+(\S+)", text).group(1)
        password = re.search(r"password:\s+(\S+)", text).group(1)
        c = httpx.Client(base_url=base + API, timeout=10.0)
        r = c.post("/auth/login", json={"email": email, "password": password})
        assert r.status_code == 200, r.text
        h = {"Authorization": f"Bearer {r.json()['access_token']}"}
        patients = c.get("/patients", headers=h).json()["items"]
        assert [p["code"] for p in patients] == ["DEMO-01"]
        task = {"kind": "reach_game", "options": {"reach_range_m": 0.10, "n_targets": 8,
                                                   "target_time_s": 4.0}}
        r = c.post("/sessions", json={"patient_id": patients[0]["id"], "task": task}, headers=h)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        r = c.post("/runtime/start", json={"session_id": sid}, headers=h)
        assert r.status_code == 200, r.text
        _wait(lambda: c.get("/runtime", headers=h).json()["mode"] == "active", 10, "active")

        # Wait for two stored trials (each ends within its 4 s timeout), then a bit more.
        def trials() -> list:
            return c.get(f"/sessions/{sid}", headers=h).json()["trials"]

        before = _wait(lambda: (t := trials()) and len(t) >= 2 and t, 40, "two trials")
        time.sleep(2.0)
        assert c.get("/runtime", headers=h).json()["mode"] == "active"
        proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        assert proc.wait(timeout=10) == -signal.SIGKILL
        c.close()

        # What the database holds now is all a restart can find.
        with sqlite3.connect(tmp_path / "db.sqlite") as db:
            n_chunks, t_last = db.execute(
                "SELECT count(*), max(t_end_s) FROM telemetry_chunk WHERE session_id = ?", (sid,)
            ).fetchone()
        assert n_chunks >= 3
        # At most one recorder period (plus a round's own time) was lost to the kill.
        assert t_kill - t_last < RECORDER_PERIOD_S + 1.5, (t_kill, t_last)

        proc = _serve(tmp_path, port)
        _wait_healthy(proc, base)
        c = httpx.Client(base_url=base + API, timeout=10.0)
        r = c.post("/auth/login", json={"email": email, "password": password})
        assert r.status_code == 200, r.text
        h = {"Authorization": f"Bearer {r.json()['access_token']}"}
        s = c.get(f"/sessions/{sid}", headers=h).json()
        assert s["status"] == "interrupted" and s["ended_at"] is not None
        after = s["trials"]
        assert len(after) >= len(before)
        assert [t["index"] for t in after] == list(range(len(after)))
        assert after[: len(before)] == before
        assert c.get("/runtime", headers=h).json()["session_id"] is None
        with sqlite3.connect(tmp_path / "db.sqlite") as db:
            (n_after,) = db.execute(
                "SELECT count(*) FROM telemetry_chunk WHERE session_id = ?", (sid,)
            ).fetchone()
        assert n_after == n_chunks  # nothing new is filed under the dead session
        print(f"killed {t_kill - t_last:.2f} s after the last stored sample; "
              f"{n_chunks} chunks, {len(before)} -> {len(after)} trials kept")
        c.close()
    finally:
        _stop(proc)


def _descendants(pid: int) -> set[int]:
    """The processes started by ``pid`` and by those, from ``/proc``'s parent links."""
    parents: dict[int, int] = {}
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended while we looked
            continue
        parents[int(stat_file.parent.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def test_sigterm_stops_the_console_in_order_and_leaves_no_shared_memory(tmp_path) -> None:
    port = _free_port()
    proc = _serve(tmp_path, port, "--demo")
    try:
        _wait_healthy(proc, f"http://127.0.0.1:{port}")
        # the telemetry block as the server maps it, and the processes it started
        # (the loop process and multiprocessing's resource tracker)
        maps = Path(f"/proc/{proc.pid}/maps").read_text()
        blocks = set(re.findall(r"/dev/shm/(psm_\w+)", maps))
        assert len(blocks) == 1, maps
        helpers = _descendants(proc.pid)
        assert len(helpers) >= 2, helpers
        proc.send_signal(signal.SIGTERM)
        returncode = proc.wait(timeout=30)
        # The tracker reports leaks when its last user has gone: wait for all of them.
        _wait(lambda: not any(Path(f"/proc/{p}").exists() for p in helpers), 15,
              "the loop process and the resource tracker to end")
    finally:
        _stop(proc)
    log = (tmp_path / "serve-0.log").read_text()
    assert "leaked shared_memory" not in log, log
    assert "==> stopped: the controller is closed and the rig vented" in log, log
    assert not any((Path("/dev/shm") / name).exists() for name in blocks)
    assert returncode == 128 + signal.SIGTERM  # ended by its handler, not by the signal
