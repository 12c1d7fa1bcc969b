"""UdpRig against a scripted bridge on 127.0.0.1: exact counts on a simulated clock.

The test plays the bridge with a plain socket and sends one packet at a time; the
driver's clock is a SimClock, so ages and the LOST deadline are exact.
"""

from __future__ import annotations

import select
import socket
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.clock import SimClock
from control.rig import protocol as proto
from control.rig.base import Command, RigInfo, RigLostError, RigState
from control.rig.udp import RigHandshakeError, UdpRig

T0_S = 100.0  # driver clock at the handshake
BRIDGE_OFFSET_US = 7_000_000  # the bridge's clock runs 7 s behind the host's


class FakeBridge:
    """A socket that answers one HELLO and then sends what the test tells it."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.host_addr: tuple[str, int] | None = None
        self.seq = 0

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def recv(self) -> proto.Packet:
        data, self.host_addr = self.sock.recvfrom(2048)
        return proto.unpack(data)

    def recv_until(self, ptype: proto.PacketType) -> proto.Packet:
        while True:
            pkt = self.recv()
            if pkt.header.ptype is ptype:
                return pkt

    def send(self, data: bytes) -> None:
        assert self.host_addr is not None
        self.sock.sendto(data, self.host_addr)

    def reading(self, seq: int, ts_us: int, status: int = 0) -> bytes:
        """A READING whose pot_v[0] carries its seq, so a test can see which one came."""
        body = proto.ReadingBody(
            status,
            0,
            np.array([float(seq), 1.0, 2.0, 3.0]),
            np.full(4, 1.5),
            np.full(8, 2.0e5),
            7.9e5,
        )
        return proto.pack_reading(seq, ts_us, body)

    def close(self) -> None:
        self.sock.close()


def bridge_ts(t_s: float) -> int:
    return round(t_s * 1e6) - BRIDGE_OFFSET_US


def wait_readable(rig: UdpRig) -> None:
    ready, _, _ = select.select([rig.fileno()], [], [], 2.0)
    assert ready, "the packet never reached the driver's socket"


@pytest.fixture
def bridge():
    b = FakeBridge()
    yield b
    b.close()


def handshake(
    bridge: FakeBridge, rig: UdpRig, first_seq: int = 10, config: proto.ConfigBody | None = None
) -> None:
    errors: list[BaseException] = []

    def run() -> None:
        try:
            rig.configure()
        except BaseException as e:  # handed to the test thread
            errors.append(e)

    t = threading.Thread(target=run)
    t.start()
    hello = bridge.recv_until(proto.PacketType.HELLO)
    assert isinstance(hello.body, proto.HelloBody)
    assert hello.body.watchdog_ms == 50
    cfg = config or proto.ConfigBody(
        hello.body.nonce, "arm", 4, 8, 4, 4, False, False, 1000, 50, (1, 2, 3), "bench-7"
    )
    if config is not None:
        cfg = proto.ConfigBody(
            hello.body.nonce,
            *[
                getattr(config, f)
                for f in (
                    "kind",
                    "n_cylinders",
                    "n_chambers",
                    "n_joints",
                    "n_accel",
                    "has_force",
                    "has_flow",
                    "reading_rate_hz",
                    "watchdog_ms",
                    "fw_version",
                    "name",
                )
            ],
        )
    bridge.send(proto.pack_config(1, 0, cfg))
    bridge.send(bridge.reading(first_seq, bridge_ts(T0_S)))
    t.join(3.0)
    if errors:
        raise errors[0]


def make_rig(bridge: FakeBridge, clock: SimClock, **kw) -> UdpRig:
    return UdpRig("127.0.0.1", bridge.port, clock=clock, handshake_timeout_s=2.0, **kw)


def test_counts_every_bad_packet_and_never_returns_one(bridge):
    clock = SimClock(T0_S)
    rig = make_rig(bridge, clock, lost_after_s=1.0, max_age_s=0.010)
    handshake(bridge, rig)
    assert rig.state is RigState.INACTIVE
    assert rig.info.name == f"udp://127.0.0.1:{bridge.port} bench-7 fw 1.2.3"
    st = rig.stats
    t = T0_S

    def step(data: bytes | None, dt_s: float = 0.001):
        nonlocal t
        t += dt_s
        clock.sleep_until(t)
        if data is not None:
            bridge.send(data)
            wait_readable(rig)
        return rig.read()

    r = step(bridge.reading(11, bridge_ts(t + 0.001)))
    assert (r.seq, r.pot_v[0]) == (11, 11.0)
    assert r.t_s == pytest.approx((bridge_ts(t)) * 1e-6)
    assert st.returned_new == 1 and st.returned_again == 0

    r = step(bridge.reading(11, bridge_ts(t + 0.001)))  # duplicate
    assert r.seq == 11 and (st.duplicates, st.returned_again) == (1, 1)

    r = step(bridge.reading(13, bridge_ts(t + 0.001)))  # 12 missing
    assert r.seq == 13 and r.pot_v[0] == 13.0 and st.lost == 1

    r = step(bridge.reading(12, bridge_ts(t + 0.001)))  # 12 arrives late
    assert r.seq == 13 and (st.reordered, st.lost) == (1, 0)

    r = step(bridge.reading(12, bridge_ts(t + 0.001)))  # and again: now a duplicate
    assert r.seq == 13 and (st.duplicates, st.reordered) == (2, 1)

    bad = bytearray(bridge.reading(14, bridge_ts(t + 0.001)))
    bad[40] ^= 0x10  # a pot byte: without the CRC this would read as a new reading
    r = step(bytes(bad))
    assert r.seq == 13 and st.corrupt == 1

    r = step(bridge.reading(14, bridge_ts(t + 0.001))[:50])  # truncated
    assert r.seq == 13 and st.corrupt == 2

    ts_13 = bridge_ts(T0_S + 0.003)
    r = step(bridge.reading(15, ts_13))  # new seq, timestamp did not advance
    assert r.seq == 13 and st.stale == 1

    # 20 ms later, a reading that spent 15 ms on the way (its timestamp still advances)
    r = step(bridge.reading(16, bridge_ts(t + 0.020 - 0.015)), dt_s=0.020)
    assert r.seq == 13 and st.too_old == 1

    other = proto.pack_reading(
        17,
        bridge_ts(t + 0.001),
        proto.ReadingBody(0, 0, np.full(4, 99.0), np.ones(4), np.ones(8), 1.0),
        version=2,
    )
    r = step(other)
    assert r.seq == 13 and st.wrong_version == 1

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        stranger.sendto(bridge.reading(17, bridge_ts(t + 0.001)), rig.local_address)
        wait_readable(rig)
    r = step(None)
    assert r.seq == 13 and st.unexpected == 1

    r = step(bridge.reading(17, bridge_ts(t + 0.001)))
    assert (r.seq, r.pot_v[0]) == (17, 17.0)
    # 14 never arrived intact (its corrupted and truncated copies are not trusted);
    # 15 and 16 arrived (stale, too old) and 12 late: one seq lost.
    assert st.lost == 1
    assert st.returned_new == 3
    assert st.readings == 5  # 10, 11, 13, 16 (then too old), 17


def test_newest_of_a_burst_is_returned_and_the_rest_superseded(bridge):
    clock = SimClock(T0_S)
    rig = make_rig(bridge, clock)
    handshake(bridge, rig)
    clock.sleep_until(T0_S + 0.003)
    for k in (11, 12, 13):
        bridge.send(bridge.reading(k, bridge_ts(T0_S + 0.001 * (k - 10))))
    wait_readable(rig)
    r = rig.read()
    if r.seq != 13:  # the last datagram was still on its way: read once more
        wait_readable(rig)
        r = rig.read()
    assert r.seq == 13 and rig.stats.superseded == 2 and rig.stats.lost == 0


def test_sequence_numbers_wrap(bridge):
    clock = SimClock(T0_S)
    rig = make_rig(bridge, clock)
    handshake(bridge, rig, first_seq=2**32 - 2)
    seqs = []
    for i, wire in enumerate((2**32 - 1, 0, 1), start=1):
        clock.sleep_until(T0_S + 0.001 * i)
        bridge.send(bridge.reading(wire, bridge_ts(T0_S + 0.001 * i)))
        wait_readable(rig)
        seqs.append(rig.read().seq)
    assert seqs == [2**32 - 1, 2**32, 2**32 + 1]
    assert rig.stats.lost == 0 and rig.stats.reordered == 0


def test_lost_after_the_silence_limit_on_the_drivers_clock(bridge):
    clock = SimClock(T0_S)
    rig = make_rig(bridge, clock, lost_after_s=0.020)
    handshake(bridge, rig)
    clock.sleep_until(T0_S + 0.0199)  # just inside the limit: still there
    assert rig.read().seq == 10
    clock.sleep_until(T0_S + 0.0201)
    with pytest.raises(RigLostError, match="no valid READING"):
        rig.read()
    assert rig.state is RigState.LOST
    assert rig.stats.lost_at_s - rig.stats.last_rx_s == pytest.approx(0.0201)
    with pytest.raises(RigLostError):
        rig.read()
    # On the way out the driver asked the bridge for the safe state.
    pkt = bridge.recv_until(proto.PacketType.COMMAND)
    assert pkt.header.flags == proto.COMMAND_FLAG_SAFE_STATE
    np.testing.assert_array_equal(pkt.body.u_spool_v, np.zeros(8))


def test_stale_readings_do_not_keep_the_rig_alive(bridge):
    """Frozen timestamps: packets keep coming but none is fresh, so the rig is LOST."""
    clock = SimClock(T0_S)
    rig = make_rig(bridge, clock)
    handshake(bridge, rig)
    frozen = bridge_ts(T0_S)
    with pytest.raises(RigLostError):
        for k in range(11, 40):
            clock.sleep_until(T0_S + 0.001 * (k - 10) - 0.0005)
            bridge.send(bridge.reading(k, frozen))
            wait_readable(rig)
            assert rig.read().seq == 10
    # seqs 11..31 arrived stale; at 20.5 ms (seq 31) the limit had passed
    assert rig.stats.stale == 21
    assert rig.stats.lost_at_s == pytest.approx(T0_S + 0.0205)


def test_bridge_watchdog_status_loses_the_rig(bridge):
    clock = SimClock(T0_S)
    rig = make_rig(bridge, clock)
    handshake(bridge, rig)
    clock.sleep_until(T0_S + 0.001)
    bridge.send(
        bridge.reading(
            11, bridge_ts(T0_S + 0.001), status=proto.Status.WATCHDOG_TRIPPED | proto.Status.SAFE
        )
    )
    wait_readable(rig)
    with pytest.raises(RigLostError, match="watchdog"):
        rig.read()


def test_lifecycle_flags_on_the_wire(bridge):
    clock = SimClock(T0_S)
    rig = make_rig(bridge, clock)
    handshake(bridge, rig)
    hb = bridge.recv_until(proto.PacketType.HEARTBEAT)
    assert hb.header.flags == 0  # INACTIVE says so in every heartbeat

    rig.write(Command(1, np.full(8, 9.0)))  # INACTIVE: not sent
    rig.activate()
    pkt = bridge.recv_until(proto.PacketType.COMMAND)
    assert pkt.header.flags == proto.COMMAND_FLAG_HOST_ACTIVE
    np.testing.assert_array_equal(pkt.body.u_spool_v, np.zeros(8))

    u = np.array([6.0, 4.0, 5.5, 4.5, 7.0, 3.0, 5.0, 5.0])
    rig.write(Command(2, u))
    pkt2 = bridge.recv_until(proto.PacketType.COMMAND)
    assert pkt2.header.flags == proto.COMMAND_FLAG_HOST_ACTIVE
    assert pkt2.header.seq == (pkt.header.seq + 1) & 0xFFFF_FFFF
    np.testing.assert_array_equal(pkt2.body.u_spool_v, u)

    rig.safe_state()
    pkt = bridge.recv_until(proto.PacketType.COMMAND)
    assert pkt.header.flags == proto.COMMAND_FLAG_SAFE_STATE | proto.COMMAND_FLAG_HOST_ACTIVE
    assert rig.state is RigState.ACTIVE

    rig.deactivate()
    pkt = bridge.recv_until(proto.PacketType.COMMAND)
    assert pkt.header.flags == proto.COMMAND_FLAG_SAFE_STATE
    assert rig.state is RigState.INACTIVE

    # Idle for a heartbeat period: read() sends one, still saying INACTIVE.
    clock.sleep_until(T0_S + 0.015)
    bridge.send(bridge.reading(11, bridge_ts(T0_S + 0.015)))
    wait_readable(rig)
    rig.read()
    hb = bridge.recv_until(proto.PacketType.HEARTBEAT)
    assert hb.header.flags == 0 and hb.body.echo_seq == 11
    n_cmd = rig.stats.commands_tx
    rig.close()
    assert rig.stats.commands_tx == n_cmd + 1 and rig.state is RigState.UNCONFIGURED


def test_handshake_times_out_clearly(bridge):
    rig = UdpRig("127.0.0.1", bridge.port, handshake_timeout_s=0.2)
    with pytest.raises(RigHandshakeError, match=r"no CONFIG .* within 0\.2 s"):
        rig.configure()
    assert rig.state is RigState.UNCONFIGURED
    rig.close()


def test_handshake_refuses_another_rig(bridge):
    rig = make_rig(bridge, SimClock(T0_S), info=RigInfo("cylinder", 1, 2, 0, 0))
    with pytest.raises(RigHandshakeError, match=r"is a arm .* expected a cylinder"):
        handshake(bridge, rig)
    assert rig.state is RigState.UNCONFIGURED
    rig.close()


def test_handshake_accepts_the_expected_rig(bridge):
    info = RigInfo("cylinder", 1, 2, 1, 0, name="one cylinder")
    rig = make_rig(bridge, SimClock(T0_S), info=info)
    cfg = proto.ConfigBody(0, "cylinder", 1, 2, 1, 0, True, False, 1000, 50, (0, 0, 1), "c")
    errors = []
    t = threading.Thread(target=lambda: errors.append(rig.configure()))
    t.start()
    hello = bridge.recv_until(proto.PacketType.HELLO)
    cfg = proto.ConfigBody(hello.body.nonce, *[getattr(cfg, f) for f in cfg.__slots__][1:])
    bridge.send(proto.pack_config(1, 0, cfg))
    body = proto.ReadingBody(
        0, 0, np.array([4.0]), np.zeros(0), np.array([2e5, 3e5]), 7e5, force_n=12.5
    )
    bridge.send(proto.pack_reading(1, bridge_ts(T0_S), body))
    t.join(3.0)
    assert errors == [None] and rig.info is info
    r = rig.read()
    assert r.force_n == 12.5 and np.isnan(r.flow_slpm) and r.accel_v.shape == (0,)


def test_a_config_for_another_nonce_is_ignored(bridge):
    rig = UdpRig("127.0.0.1", bridge.port, handshake_timeout_s=0.3)
    errors: list[BaseException] = []

    def run() -> None:
        try:
            rig.configure()
        except RigHandshakeError as e:
            errors.append(e)

    t = threading.Thread(target=run)
    t.start()
    hello = bridge.recv_until(proto.PacketType.HELLO)
    wrong = proto.ConfigBody(
        (hello.body.nonce + 1) & 0xFFFF_FFFF,
        "arm",
        4,
        8,
        4,
        4,
        False,
        False,
        1000,
        50,
        (0, 1, 0),
        "old session",
    )
    bridge.send(proto.pack_config(1, 0, wrong))
    t.join(3.0)
    assert len(errors) == 1 and "no CONFIG" in str(errors[0])
    assert rig.state is RigState.UNCONFIGURED
    rig.close()


@st.composite
def arrivals(draw) -> list[int]:
    """READING seqs as a network delivers them: some dropped, some doubled, some swapped
    with a neighbour (every packet ends up only a few places from where it was sent)."""
    n = draw(st.integers(1, 100))
    first = draw(st.integers(0, 2**32 - 1))
    out: list[int] = []
    for k in range(n):
        fate = draw(st.sampled_from(["ok"] * 6 + ["drop", "dup"]))
        s = (first + k) & 0xFFFF_FFFF
        if fate == "ok" or (fate == "drop" and k == 0):
            out.append(s)
        elif fate == "dup":
            out += [s, s]
    for i in draw(st.lists(st.integers(0, max(len(out) - 2, 0)), max_size=40)):
        if i + 1 < len(out):
            out[i], out[i + 1] = out[i + 1], out[i]
    return out


@settings(max_examples=80, deadline=None)
@given(arr=arrivals())
def test_seq_bookkeeping_adds_up(arr):
    """Every arrival is accepted, a duplicate or late; lost counts the seqs never seen."""
    rig = UdpRig("127.0.0.1", 9)  # the socket opens in configure(); none is needed here
    unwrapped: list[int] = []
    accepted = []
    base = arr[0]
    for s in arr:
        u = base + ((s - base + 2**31) & 0xFFFF_FFFF) - 2**31  # independent unwrapping
        unwrapped.append(u)
        got = rig._classify(s, 1_000 * (u - base + 1))
        if got is not None:
            assert got == u
            accepted.append(got)
    st_ = rig.stats
    assert accepted == sorted(set(accepted))
    assert len(accepted) + st_.duplicates + st_.reordered == len(arr)
    assert st_.duplicates == len(arr) - len(set(arr))
    first = unwrapped[0]
    never = set(range(first + 1, max(unwrapped) + 1)) - set(unwrapped)
    assert st_.lost == len(never)
    assert st_.readings == len(accepted) and st_.stale == 0


def test_bridge_fault_bits_become_the_readings_fault_text():
    from control.rig.protocol import Status
    from control.rig.udp import _fault_text

    assert _fault_text(int(Status.ACTIVE | Status.CMD_CLIPPED)) == ""
    assert _fault_text(int(Status.ACTIVE | Status.ESTOP | Status.ADC_FAULT)) == "adc_fault,estop"
