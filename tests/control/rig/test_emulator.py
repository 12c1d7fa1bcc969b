"""The emulated bridge and UdpRig together, over real sockets on 127.0.0.1.

Timing is judged on the programs' own timestamps (the driver's ``stats``, the
emulator's trip log), and every wait is a bounded loop that stops by itself.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from control.params.physical import P_ATM_PA
from control.rig import protocol as proto
from control.rig.base import Command, MockRig, RigLostError, RigState
from control.rig.emulator import BridgeState, EmulatorServer, Faults, make_rig
from control.rig.udp import RigHandshakeError, UdpRig

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture
def emulator():
    servers: list[EmulatorServer] = []

    def start(**kw) -> EmulatorServer:
        em = EmulatorServer(**kw).start()
        servers.append(em)
        return em

    yield start
    for em in servers:
        em.close()


def connect(em: EmulatorServer, **kw) -> UdpRig:
    """A configured driver. Tests that are not about the bridge watchdog ask for a long
    one (``watchdog_s=1.0``), so a loaded machine stalling this process cannot trip it."""
    host, port = em.address
    rig = UdpRig(host, port, **kw)
    rig.configure()
    return rig


def run_for(rig: UdpRig, duration_s: float, u: np.ndarray | None = None) -> list:
    """Tick the driver every ~1 ms for ``duration_s`` (writing ``u`` when given)."""
    out = []
    t_end = time.perf_counter() + duration_s
    while time.perf_counter() < t_end:
        out.append(rig.read())
        if u is not None:
            rig.write(Command(len(out), u))
        time.sleep(0.001)
    return out


def wait_for(pred, timeout_s: float = 3.0) -> bool:
    t_end = time.perf_counter() + timeout_s
    while time.perf_counter() < t_end:
        if pred():
            return True
        time.sleep(0.002)
    return pred()


def test_commands_reach_the_rig_and_the_watchdog_vents_when_they_stop(emulator):
    em = emulator(watchdog_s=0.050)
    rig = connect(em, lost_after_s=0.5)
    assert em.watchdog_s == pytest.approx(0.050)  # the HELLO asked for 50 ms
    # INACTIVE: heartbeats alone keep the session for four watchdog periods.
    run_for(rig, 0.2)
    assert em.state is BridgeState.INACTIVE and em.stats.trips == []
    assert rig.stats.heartbeats_tx >= 5

    rig.activate()
    u = np.array([7.0, 3.0, 6.0, 4.0, 7.5, 2.5, 5.0, 5.0])
    readings = run_for(rig, 0.2, u)
    assert em.state is BridgeState.ACTIVE and em.stats.trips == []
    np.testing.assert_array_equal(em.u_applied_v, u)
    # MockRig mirrors the applied voltages as pressures: the command came back.
    np.testing.assert_allclose(readings[-1].p_chamber_pa, P_ATM_PA + u * 1e4, rtol=1e-6)
    assert rig.stats.bridge_status & proto.Status.ACTIVE

    # The host falls silent: no write, no read, no heartbeat.
    assert wait_for(lambda: em.state is BridgeState.TRIPPED)
    t_trip, t_last_host = em.stats.trips[0]
    assert 0.050 <= t_trip - t_last_host < 0.050 + 0.040
    np.testing.assert_array_equal(em.u_applied_v, np.zeros(8))
    with pytest.raises(RigLostError, match="watchdog"):
        rig.read()
    em.stop()
    assert isinstance(em.rig, MockRig)
    np.testing.assert_array_equal(em.rig.read().p_chamber_pa, np.full(8, P_ATM_PA))
    rig.close()


def test_a_tripped_bridge_ignores_commands_until_a_new_hello(emulator):
    em = emulator(watchdog_s=0.100)
    rig = connect(em, lost_after_s=0.5, watchdog_s=0.100)
    rig.activate()
    rig.write(Command(1, np.full(8, 8.0)))
    assert wait_for(lambda: em.state is BridgeState.TRIPPED)
    # activate()'s 0 V and the 8 V command were applied, then the watchdog vented
    assert em.stats.commands_applied == 2
    # A late command from the old session must not move a valve.
    rig.write(Command(0, np.full(8, 9.0)))
    time.sleep(0.02)
    np.testing.assert_array_equal(em.u_applied_v, np.zeros(8))
    rig.deactivate()
    rig.configure()  # HELLO clears the trip
    assert em.state is BridgeState.INACTIVE and rig.state is RigState.INACTIVE
    rig.activate()
    run_for(rig, 0.03, np.full(8, 6.0))
    np.testing.assert_array_equal(em.u_applied_v, np.full(8, 6.0))
    rig.close()
    assert wait_for(lambda: em.state is BridgeState.INACTIVE)
    np.testing.assert_array_equal(em.u_applied_v, np.zeros(8))


def test_faults_are_counted_and_bad_packets_never_returned(emulator):
    kinds = ["drop", "duplicate", "reorder", "corrupt", "truncate", "stale"]
    # Faults well apart (every 11 seqs, from seq 100), so that no two interact.
    script = {100 + 11 * i: kinds[i % len(kinds)] for i in range(60)}
    em = emulator(faults=Faults(script=script), seed=3)
    rig = connect(em, lost_after_s=1.0, max_age_s=1.0, watchdog_s=1.0)
    returned = []
    t_end = time.perf_counter() + 10.0
    while em.stats.readings_sent < max(script) + 20 and time.perf_counter() < t_end:
        returned.append(rig.read())
        time.sleep(0.0005)
    returned += run_for(rig, 0.05)
    inj = em.stats.injected
    assert all(
        inj[k] == 10
        for k in ("dropped", "duplicated", "reordered", "corrupted", "truncated", "stale")
    ), inj
    st = rig.stats
    assert st.duplicates == 10
    assert st.reordered == 10
    assert st.corrupt == 20  # corrupted and truncated
    assert st.stale == 10
    assert st.lost == 30  # dropped, corrupted and truncated seqs never arrived intact
    assert st.wrong_version == st.unexpected == st.too_old == 0

    new = [r for i, r in enumerate(returned) if i == 0 or r.seq != returned[i - 1].seq]
    seqs = [r.seq for r in new]
    assert seqs == sorted(set(seqs))  # strictly increasing: no duplicate, no late one
    bad = set(em.stats.injected_seqs["dropped"]) | set(em.stats.injected_seqs["corrupted"])
    bad |= set(em.stats.injected_seqs["truncated"]) | set(em.stats.injected_seqs["stale"])
    assert not bad & set(seqs)
    # What came back is exactly what the emulator packed for that seq.
    for r in new:
        sent = proto.unpack(em.sent_log[r.seq])
        assert r.t_s == sent.header.timestamp_us * 1e-6
        np.testing.assert_array_equal(r.p_chamber_pa, sent.body.p_chamber_pa)
        np.testing.assert_array_equal(r.pot_v, sent.body.pot_v)
    rig.close()


def test_a_silent_bridge_is_lost_within_50_ms(emulator):
    em = emulator()
    # A loaded machine may starve the emulator thread while readings warm up; the
    # 20 ms limit under test applies from the moment the bridge falls silent.
    rig = connect(em, watchdog_s=1.0, lost_after_s=0.5)
    run_for(rig, 0.05)
    rig.lost_after_s = 0.020
    em.faults.silent = True
    with pytest.raises(RigLostError, match="no valid READING"):
        t_end = time.perf_counter() + 2.0
        while time.perf_counter() < t_end:
            rig.read()
            time.sleep(0.0005)
    st = rig.stats
    delay_s = st.lost_at_s - st.last_rx_s
    assert 0.020 < delay_s and delay_s - st.lost_poll_gap_s <= 0.020
    assert delay_s < 0.050 + max(0.0, st.lost_poll_gap_s - 0.010)
    rig.close()


def test_frozen_timestamps_are_stale_and_the_rig_is_lost(emulator):
    em = emulator()
    rig = connect(em, watchdog_s=1.0, lost_after_s=0.5)
    run_for(rig, 0.03)
    rig.lost_after_s = 0.1  # long enough for a starved emulator to send a few
    em.faults.freeze_timestamps = True
    with pytest.raises(RigLostError, match="no valid READING"):
        run_for(rig, 2.0)
    assert rig.stats.stale > 5
    rig.close()


def test_a_lagging_bridge_is_too_old(emulator):
    em = emulator()
    rig = connect(em, lost_after_s=0.5, max_age_s=0.010, watchdog_s=1.0)
    run_for(rig, 0.05)
    em.faults.lag_s = 0.030  # timestamps suddenly 30 ms behind the samples
    with pytest.raises(RigLostError):
        run_for(rig, 2.0)
    # A lagged timestamp is older than the last good one for the first 30 ms (stale),
    # then advances again but arrives 30 ms late (too old).
    assert rig.stats.too_old > 5
    rig.close()


def test_a_bridge_of_another_protocol_version_is_refused_clearly(emulator):
    em = emulator(version=2)
    host, port = em.address
    rig = UdpRig(host, port, handshake_timeout_s=1.0)
    with pytest.raises(RigHandshakeError) as e:
        rig.configure()
    msg = str(e.value)
    assert "speaks protocol version 2" in msg and "this host speaks version 1" in msg
    assert "versions 2-2" in msg
    assert rig.state is RigState.UNCONFIGURED
    assert em.state is BridgeState.IDLE  # the bridge never opened a session
    rig.close()


def test_a_second_host_is_refused_while_the_first_holds_the_session(emulator):
    em = emulator()
    first = connect(em)
    host, port = em.address
    second = UdpRig(host, port, handshake_timeout_s=1.0)
    with pytest.raises(RigHandshakeError, match="BUSY"):
        second.configure()
    first.read()
    first.close()
    second.close()


def test_hello_with_an_unusable_watchdog_is_refused(emulator):
    em = emulator()
    host, port = em.address
    rig = UdpRig(host, port, watchdog_s=5.0, handshake_timeout_s=1.0)
    with pytest.raises(RigHandshakeError, match="BAD_REQUEST"):
        rig.configure()
    rig.close()


def test_killing_the_emulator_process_is_lost_within_50_ms():
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "control.cli",
            "rig-emulator",
            "--port",
            "0",
            "--mock",
            "--duration",
            "20",
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("rig-emulator listening on 127.0.0.1:"), line
        port = int(line.split(":")[1].split()[0])
        # Warm up with a lenient limit (a loaded machine may starve the emulator
        # process); the default 20 ms limit applies from the kill on.
        rig = UdpRig("127.0.0.1", port, handshake_timeout_s=10.0, lost_after_s=0.5)
        rig.configure()
        rig.activate()
        readings = []
        t_end = time.perf_counter() + 5.0
        while rig.stats.returned_new < 50 and time.perf_counter() < t_end:
            readings += run_for(rig, 0.01, np.full(8, 6.0))
        assert rig.stats.returned_new >= 50
        np.testing.assert_allclose(readings[-1].p_chamber_pa, P_ATM_PA + 6e4, rtol=1e-6)
        rig.lost_after_s = 0.020
        proc.kill()
        proc.wait(5.0)
        with pytest.raises(RigLostError):
            t_end = time.perf_counter() + 2.0
            while time.perf_counter() < t_end:
                rig.read()
                time.sleep(0.0005)
        st = rig.stats
        delay_s = st.lost_at_s - st.last_rx_s
        assert delay_s > rig.lost_after_s
        # The driver took its first chance: the read() before was still inside the limit.
        assert delay_s - st.lost_poll_gap_s <= rig.lost_after_s
        # Within 50 ms of the last packet; a stall of this test's own loop (the poll gap
        # beyond 10 ms, on the driver's clock) is the machine's, not the driver's.
        assert delay_s < 0.050 + max(0.0, st.lost_poll_gap_s - 0.010)
        rig.close()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(5.0)
        proc.stdout.close()
        proc.stderr.close()


def test_make_rig_serves_a_mock_on_request():
    from control.clock import WallClock

    assert isinstance(make_rig(WallClock(), mock=True), MockRig)


class RawHost:
    """A host written with a bare socket, to test the bridge's side of the protocol."""

    def __init__(self, em: EmulatorServer) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.addr = em.address

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def recv_until(self, ptype: proto.PacketType, version: int = 1) -> proto.Packet:
        while True:
            pkt = proto.unpack(self.sock.recv(2048), version=version)
            if pkt.header.ptype is ptype:
                return pkt

    def status_after(self, em: EmulatorServer, cmd_seq: int) -> int:
        """Status word of the first READING that reports ``cmd_seq`` as applied or later."""
        for _ in range(2000):
            pkt = self.recv_until(proto.PacketType.READING)
            if pkt.body.cmd_seq >= cmd_seq:
                return pkt.body.status
        raise AssertionError("the bridge never reported the command")


def test_bridge_drops_late_commands_and_flags_bad_ones(emulator):
    em = emulator(watchdog_s=1.0)
    host = RawHost(em)
    try:
        host.send(proto.pack_hello(1, 0, proto.HelloBody(77, 1000, 0)))
        cfg = host.recv_until(proto.PacketType.CONFIG).body
        assert (cfg.nonce, cfg.watchdog_ms, cfg.reading_rate_hz, cfg.kind) == (
            77,
            1000,
            1000,
            "arm",
        )
        on = proto.COMMAND_FLAG_HOST_ACTIVE
        host.send(proto.pack_command(5, 0, np.full(8, 6.0), on))
        host.send(proto.pack_command(4, 0, np.full(8, 9.0), on))  # older: dropped
        status = host.status_after(em, 5)
        assert status & proto.Status.ACTIVE and not status & proto.Status.SAFE
        assert wait_for(lambda: em.stats.host_out_of_order == 1)
        np.testing.assert_array_equal(em.u_applied_v, np.full(8, 6.0))

        host.send(proto.pack_command(6, 0, np.array([12.0, -1.0, 5, 5, 5, 5, 5, 5]), on))
        assert host.status_after(em, 6) & proto.Status.CMD_CLIPPED
        np.testing.assert_array_equal(em.u_applied_v, [10.0, 0.0, 5, 5, 5, 5, 5, 5])

        host.send(proto.pack_command(7, 0, np.array([np.nan, 5, 5, 5, 5, 5, 5, 5]), on))
        assert wait_for(lambda: np.all(em.u_applied_v == 0.0))  # NaN: vent, do not guess
        host.send(proto.pack_heartbeat(8, 0, proto.HeartbeatBody(0, 0), flags=0))
        assert wait_for(lambda: em.state is BridgeState.INACTIVE)  # host said INACTIVE
    finally:
        host.sock.close()


def test_bridge_answers_a_hello_of_another_version_with_its_own(emulator):
    em = emulator()
    host = RawHost(em)
    try:
        host.send(proto.pack_hello(1, 0, proto.HelloBody(0xBEEF, 50, 0), version=9))
        data = host.sock.recv(2048)
        assert proto.peek(data) == (1, proto.PacketType.REJECT)
        rej = proto.unpack(data).body
        assert (rej.code, rej.version_min, rej.version_max, rej.nonce) == (
            proto.RejectCode.VERSION,
            1,
            1,
            0xBEEF,
        )
        assert em.state is BridgeState.IDLE
    finally:
        host.sock.close()


def test_a_scenario_needs_the_simulated_rig(tmp_path):
    from control.clock import WallClock

    scenario = tmp_path / "s.toml"
    scenario.write_text("# no overrides\n")
    try:
        from control.rig.sim import SimRig
    except ImportError:
        SimRig = None
    if SimRig is None:
        with pytest.raises(RuntimeError, match="SimRig"):
            make_rig(WallClock(), scenario)
        assert isinstance(make_rig(WallClock()), MockRig)  # without one: the mock
    else:
        assert isinstance(make_rig(WallClock(), scenario, seed=1), SimRig)


# ------------------------------------------------------------------ every simulated rig


@pytest.mark.parametrize(
    ("bench", "kind", "counts", "sensors"),
    [
        # (n_cylinders, n_chambers, n_joints, n_accel) of docs/rig-protocol.md 3.2 and the
        # paper's benches: the arm, one cylinder with its rod held, two valves in series
        ("arm", "arm", (4, 8, 4, 4), (False, False)),
        ("cylinder", "cylinder", (1, 2, 0, 0), (True, False)),
        ("valve", "valve_bench", (0, 2, 0, 0), (False, True)),
    ],
)
def test_every_simulated_rig_is_served_with_its_kind_and_channels(
    emulator, bench, kind, counts, sensors
):
    sim = pytest.importorskip("control.rig.sim")
    from control.clock import WallClock

    clock = WallClock(spin_s=3e-4)
    em = emulator(rig=make_rig(clock, bench=bench, seed=2), clock=clock)
    rig = connect(em, watchdog_s=1.0, lost_after_s=0.5, max_age_s=0.5)
    try:
        c = rig.config
        assert (c.kind, c.n_cylinders, c.n_chambers, c.n_joints, c.n_accel) == (kind, *counts)
        assert (c.has_force, c.has_flow) == sensors
        assert rig.info.kind == kind and rig.info.n_chambers == counts[1]
        r = run_for(rig, 0.05)[-1]
        assert (len(r.pot_v), len(r.accel_v), len(r.p_chamber_pa)) == (
            counts[2], counts[3], counts[1]
        )
        # Sensible values: the supply at its configured pressure (the transducers are
        # good to a few kPa), vented chambers near atmosphere, and a load cell or flow
        # sensor value exactly where the bench has one.
        p_supply_pa = sim.SimConfig().rig.supply_kpa * 1e3 + P_ATM_PA
        assert r.p_supply_pa == pytest.approx(p_supply_pa, rel=0.02)
        np.testing.assert_allclose(r.p_chamber_pa, P_ATM_PA, atol=15e3)
        assert np.isfinite(r.force_n) == sensors[0]
        assert np.isfinite(r.flow_slpm) == sensors[1]
        assert np.all((r.pot_v > 0.0) & (r.pot_v < 10.0))
        # Commands reach the plant: valve 0 open to supply, the rest held at the null,
        # fills chamber 0 towards the supply within a second.
        rig.activate()
        u = np.full(counts[1], 5.0)
        u[0] = 7.0
        target_pa = P_ATM_PA + 0.8 * (p_supply_pa - P_ATM_PA)
        t_end = time.perf_counter() + 1.5
        r_new = r
        while time.perf_counter() < t_end and r_new.p_chamber_pa[0] < target_pa:
            r_new = run_for(rig, 0.01, u)[-1]
        assert r_new.p_chamber_pa[0] > target_pa
        assert r_new.seq > r.seq
        if sensors[0]:  # the cap side filled: the rod pushes out
            assert r_new.force_n > r.force_n + 100.0
    finally:
        rig.close()


def test_make_rig_names_the_benches():
    pytest.importorskip("control.rig.sim")
    from control.clock import WallClock
    from control.rig.emulator import add_arguments

    assert make_rig(WallClock(), bench="valve_bench").info.kind == "valve_bench"
    with pytest.raises(ValueError, match="arm, cylinder, valve"):
        make_rig(WallClock(), bench="wrist")
    import argparse

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert parser.parse_args(["--port", "0"]).bench == "arm"
    assert parser.parse_args(["--port", "0", "--bench", "cylinder"]).bench == "cylinder"
    with pytest.raises(SystemExit):
        parser.parse_args(["--port", "0", "--bench", "wrist"])
