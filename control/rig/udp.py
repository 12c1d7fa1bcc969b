"""The real rig: a :class:`~control.rig.base.Rig` spoken to over UDP through its bridge.

``UdpRig`` implements the same interface as the simulated rig, so the runtime cannot
tell them apart. The wire format is ``docs/rig-protocol.md`` (:mod:`control.rig.protocol`).

Per tick the runtime calls ``read`` then ``write``. ``read`` drains the non-blocking
socket (at most ``max_drain`` datagrams), checks each one, keeps the newest valid
READING and returns it; when nothing new arrived it returns the previous reading again,
recognisable by its unchanged ``seq``. It never waits on the network. Once no valid new
reading has arrived for ``lost_after_s`` the rig is LOST and ``read`` raises
:class:`~control.rig.base.RigLostError` until ``configure`` succeeds again.

Only ``configure`` blocks (up to ``handshake_timeout_s``): it is a lifecycle call, not
a tick.
"""

from __future__ import annotations

import contextlib
import math
import secrets
import select
import socket
import time
from dataclasses import dataclass

import numpy as np

from control.clock import Clock, WallClock
from control.rig import protocol as proto
from control.rig.base import (
    SAFE_VOLTAGE_V,
    Command,
    Reading,
    RigInfo,
    RigLostError,
    RigState,
)

__all__ = ["RigHandshakeError", "UdpRig", "UdpRigStats"]

#: Bridge-to-host clock drift the staleness check tolerates (crystals are ~50 ppm).
MAX_CLOCK_DRIFT = 2e-4
#: Seq numbers remembered to tell a duplicate from a late (reordered) packet.
_WINDOW = 64
_U32 = 0xFFFF_FFFF


class RigHandshakeError(RuntimeError):
    """``configure`` failed: no answer, a refusal, another protocol version, wrong rig."""


@dataclass
class UdpRigStats:
    """Counters of a :class:`UdpRig` since it was built (times on the driver's clock, s).

    A packet is counted once, under the first check it fails. ``lost`` counts READING
    seq numbers that never arrived intact (a corrupted packet's seq cannot be trusted,
    so it also shows up as lost); a late packet that fills a gap moves from ``lost`` to
    ``reordered``.
    """

    rx_datagrams: int = 0  #: datagrams taken off the socket
    readings: int = 0  #: intact READINGs, new seq, timestamp advancing (too_old among them)
    superseded: int = 0  #: accepted READINGs overtaken by a newer one in the same drain
    returned_new: int = 0  #: read() calls that returned a new reading
    returned_again: int = 0  #: read() calls that returned the previous reading again
    lost: int = 0  #: READING seq numbers never received
    reordered: int = 0  #: READINGs older than the newest (dropped)
    duplicates: int = 0  #: READINGs with a seq already seen (dropped)
    corrupt: int = 0  #: bad magic, length or CRC (dropped)
    wrong_version: int = 0  #: another protocol version (dropped)
    unexpected: int = 0  #: bad type, foreign sender, or a packet not expected now
    stale: int = 0  #: new seq but the timestamp did not advance (dropped)
    too_old: int = 0  #: older than ``max_age_s`` on arrival (dropped)
    heartbeats_rx: int = 0  #: heartbeat echoes from the bridge
    commands_tx: int = 0
    heartbeats_tx: int = 0
    send_errors: int = 0
    rtt_s: float = math.nan  #: newest heartbeat round-trip time
    bridge_status: int = 0  #: status word of the newest accepted READING
    last_seq: int = -1  #: unwrapped seq of the newest accepted READING
    last_rx_s: float = math.nan  #: when the newest valid READING was taken off the socket
    lost_at_s: float = math.nan  #: when the driver declared the rig LOST
    lost_reason: str = ""
    #: time between the read() that declared LOST and the read() before it: the part
    #: of the detection delay that is the caller's (a stalled loop), not the driver's
    lost_poll_gap_s: float = math.nan


class UdpRig:
    """A rig behind a hardware bridge that speaks ``docs/rig-protocol.md``.

    Parameters
    ----------
    host, port
        The bridge's address (it answers from the same port).
    lost_after_s
        Silence (no valid new READING) after which the rig is LOST, s.
    local_port
        Local UDP port; 0 lets the system choose.
    info
        The rig expected; ``configure`` fails when the bridge reports another kind or
        other channel counts. ``None`` takes what the bridge reports.
    max_age_s
        A READING older than this on arrival (beyond the smallest delay seen) is stale.
    watchdog_s
        Host silence after which the bridge vents every chamber; sent in HELLO.
    heartbeat_period_s
        The driver sends a HEARTBEAT when it has sent nothing for this long.
    handshake_timeout_s
        How long ``configure`` waits for CONFIG and for the first READING.
    clock
        Where the driver takes its own timestamps (default :class:`WallClock`).
    max_drain
        At most this many datagrams are read per ``read`` call.
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        lost_after_s: float = 0.020,
        local_port: int = 0,
        info: RigInfo | None = None,
        max_age_s: float = 0.010,
        watchdog_s: float = 0.050,
        heartbeat_period_s: float = 0.010,
        handshake_timeout_s: float = 1.0,
        clock: Clock | None = None,
        max_drain: int = 512,
    ) -> None:
        self.host = host
        self.port = int(port)
        self.lost_after_s = float(lost_after_s)
        self.local_port = int(local_port)
        self.max_age_s = float(max_age_s)
        self.watchdog_s = float(watchdog_s)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.handshake_timeout_s = float(handshake_timeout_s)
        self.clock: Clock = clock if clock is not None else WallClock()
        self.max_drain = int(max_drain)
        self._expected = info
        self.info: RigInfo = (
            info if info is not None else RigInfo("arm", 4, 8, 4, 4, name=f"udp://{host}:{port}")
        )
        self.config: proto.ConfigBody | None = None
        self.stats = UdpRigStats()
        self._addr = (socket.gethostbyname(host), self.port)
        self._sock: socket.socket | None = None
        self._state = RigState.UNCONFIGURED
        self._tx_seq = 0
        self._last_tx_s = -math.inf
        self._last: Reading | None = None
        self._prev_read_s = math.nan
        self._read_gap_s = math.nan
        self._counts = (self.info.n_joints, self.info.n_accel, self.info.n_chambers)
        self._reset_tracking()

    # -- lifecycle ----------------------------------------------------------------------

    @property
    def state(self) -> RigState:
        """The lifecycle state."""
        return self._state

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The driver's own (address, port), once the socket is open."""
        return None if self._sock is None else self._sock.getsockname()

    def fileno(self) -> int:
        """The socket's descriptor, for a caller that wants to ``select`` on new data."""
        if self._sock is None:
            raise RuntimeError("the socket opens in configure()")
        return self._sock.fileno()

    def configure(self) -> None:
        """Handshake (HELLO -> CONFIG) and wait for the first READING; -> INACTIVE.

        Raises
        ------
        RigHandshakeError
            No CONFIG within ``handshake_timeout_s``, a REJECT, a bridge speaking
            another protocol version, another rig than ``info``, or no READING.
        """
        if self._state is RigState.ACTIVE:
            raise RuntimeError("configure() on an ACTIVE rig: deactivate() first")
        self._open()
        self._flush()
        self._reset_tracking()
        self._last = None
        nonce = secrets.randbits(32)
        hello = proto.HelloBody(nonce, max(1, round(self.watchdog_s * 1000)), 0)
        deadline = time.monotonic() + self.handshake_timeout_s
        config: proto.ConfigBody | None = None
        pending: list[bytes] = []
        next_hello = 0.0
        while config is None:
            now = time.monotonic()
            if now >= deadline:
                raise RigHandshakeError(
                    f"no CONFIG from the bridge at udp://{self.host}:{self.port} within "
                    f"{self.handshake_timeout_s:g} s: is it running and reachable?"
                )
            if now >= next_hello:
                self._send(proto.pack_hello(self._next_seq(), self._now_us(), hello))
                next_hello = now + 0.05
            self._wait(min(deadline, next_hello) - now)
            batch = self._recv_all()
            for i, data in enumerate(batch):
                config = self._handshake_packet(data, nonce)
                if config is not None:
                    pending = batch[i + 1 :]  # READINGs right behind the CONFIG
                    break
        self._check_config(config)
        self.config = config
        self._counts = (config.n_joints, config.n_accel, config.n_chambers)
        self._drain(self.clock.now(), pending)
        while self._last is None:
            if time.monotonic() >= deadline:
                raise RigHandshakeError(
                    f"the bridge at udp://{self.host}:{self.port} sent CONFIG but no "
                    f"READING within {self.handshake_timeout_s:g} s"
                )
            self._wait(0.005)
            self._drain(self.clock.now())
        self._state = RigState.INACTIVE
        self._prev_read_s = self.clock.now()
        self._heartbeat_if_idle(self._prev_read_s, force=True)

    def activate(self) -> None:
        """INACTIVE -> ACTIVE: tell the bridge to apply commands (valves start at 0 V)."""
        if self._state is not RigState.INACTIVE:
            raise RuntimeError(f"activate() needs an INACTIVE rig, not {self._state.value}")
        self._state = RigState.ACTIVE
        self._send_command(
            np.full(proto.N_COMMAND_VALVES, SAFE_VOLTAGE_V), proto.COMMAND_FLAG_HOST_ACTIVE
        )

    def deactivate(self) -> None:
        """Safe state, then ACTIVE -> INACTIVE (heartbeats keep saying INACTIVE after)."""
        if self._state is RigState.ACTIVE:
            self._state = RigState.INACTIVE
        self.safe_state()

    def safe_state(self) -> None:
        """Send a COMMAND with the SAFE_STATE flag; the lifecycle state is kept."""
        if self._sock is None:
            return
        flags = proto.COMMAND_FLAG_SAFE_STATE
        if self._state is RigState.ACTIVE:
            flags |= proto.COMMAND_FLAG_HOST_ACTIVE
        self._send_command(np.full(proto.N_COMMAND_VALVES, SAFE_VOLTAGE_V), flags)

    def close(self) -> None:
        """Safe state (best effort), close the socket; -> UNCONFIGURED."""
        if self._sock is not None:
            if self._state in (RigState.ACTIVE, RigState.INACTIVE):
                self._state = RigState.INACTIVE
                self.safe_state()
            self._sock.close()
            self._sock = None
        self._state = RigState.UNCONFIGURED

    # -- the tick -----------------------------------------------------------------------

    def read(self) -> Reading:
        """The newest valid reading; the previous one again when nothing new arrived.

        Raises
        ------
        RigLostError
            No valid new READING for ``lost_after_s``, or the bridge reports that its
            watchdog tripped; also on every call while LOST.
        RuntimeError
            Before ``configure``.
        """
        if self._state is RigState.LOST:
            raise RigLostError(
                f"rig at udp://{self.host}:{self.port} is lost: {self.stats.lost_reason}"
            )
        if self._state is RigState.UNCONFIGURED or self._last is None:
            raise RuntimeError("read() on an unconfigured rig: configure() first")
        now = self.clock.now()
        self._read_gap_s = now - self._prev_read_s
        self._prev_read_s = now
        fresh = self._drain(now)
        st = self.stats
        if fresh and st.bridge_status & proto.Status.WATCHDOG_TRIPPED:
            self._lose(now, "the bridge's watchdog tripped (it vented every chamber)")
        if not fresh and now - st.last_rx_s > self.lost_after_s:
            self._lose(
                now,
                f"no valid READING for {1e3 * (now - st.last_rx_s):.1f} ms "
                f"(limit {1e3 * self.lost_after_s:g} ms)",
            )
        self._heartbeat_if_idle(now)
        if fresh:
            st.returned_new += 1
        else:
            st.returned_again += 1
        return self._last

    def write(self, command: Command) -> None:
        """Send the spool voltages in a COMMAND (ignored unless ACTIVE)."""
        if self._state is RigState.ACTIVE:
            self._send_command(command.u_spool_v, proto.COMMAND_FLAG_HOST_ACTIVE)

    # -- internals ----------------------------------------------------------------------

    def _reset_tracking(self) -> None:
        self._newest: int | None = None  # unwrapped seq of the newest READING seen intact
        self._first = 0  # unwrapped seq of the first READING of the session
        self._window = 0  # bit i set: seq newest - i has been seen
        self._last_ts_us = -1
        self._floor_s = math.inf  # smallest (arrival - bridge timestamp) seen, drift-aged
        self._floor_at_s = 0.0

    def _open(self) -> None:
        if self._sock is not None:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        bind_ip = "127.0.0.1" if self._addr[0].startswith("127.") else "0.0.0.0"
        sock.bind((bind_ip, self.local_port))
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sock.setblocking(False)
        self._sock = sock

    def _now_us(self) -> int:
        return int(self.clock.now() * 1e6) & 0xFFFF_FFFF_FFFF_FFFF

    def _next_seq(self) -> int:
        self._tx_seq = (self._tx_seq + 1) & _U32
        return self._tx_seq

    def _send(self, data: bytes) -> bool:
        assert self._sock is not None
        try:
            self._sock.sendto(data, self._addr)
        except OSError:
            self.stats.send_errors += 1
            return False
        self._last_tx_s = self.clock.now()
        return True

    def _send_command(self, u_spool_v: np.ndarray, flags: int) -> None:
        if self._sock is None:
            return
        if self._send(proto.pack_command(self._next_seq(), self._now_us(), u_spool_v, flags)):
            self.stats.commands_tx += 1

    def _heartbeat_if_idle(self, now: float, force: bool = False) -> None:
        if self._sock is None or not (force or now - self._last_tx_s >= self.heartbeat_period_s):
            return
        flags = proto.COMMAND_FLAG_HOST_ACTIVE if self._state is RigState.ACTIVE else 0
        body = proto.HeartbeatBody(max(self.stats.last_seq, 0), 0)
        if self._send(proto.pack_heartbeat(self._next_seq(), self._now_us(), body, flags)):
            self.stats.heartbeats_tx += 1

    def _wait(self, timeout_s: float) -> None:
        assert self._sock is not None
        if timeout_s > 0:
            select.select([self._sock], [], [], timeout_s)

    def _recv_all(self, limit: int | None = None) -> list[bytes]:
        """Datagrams from the bridge's address waiting on the socket (non-blocking)."""
        assert self._sock is not None
        out: list[bytes] = []
        n = self.max_drain if limit is None else limit
        for _ in range(n):
            try:
                data, addr = self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable reported on the socket
                continue
            self.stats.rx_datagrams += 1
            if addr != self._addr:
                self.stats.unexpected += 1
                continue
            out.append(data)
        return out

    def _flush(self) -> None:
        while self._recv_all():
            pass

    def _handshake_packet(self, data: bytes, nonce: int) -> proto.ConfigBody | None:
        try:
            pkt = proto.unpack(data)
        except proto.ProtocolError as e:
            if e.reason is proto.Reason.VERSION:
                detail = ""
                if e.ptype == proto.PacketType.REJECT:
                    rej = proto.unpack(data, version=None).body
                    assert isinstance(rej, proto.RejectBody)
                    detail = (
                        f" (it speaks versions {rej.version_min}-{rej.version_max}: {rej.text})"
                    )
                raise RigHandshakeError(
                    f"the bridge at udp://{self.host}:{self.port} speaks protocol version "
                    f"{e.version}; this host speaks version {proto.PROTOCOL_VERSION}{detail}"
                ) from e
            self.stats.corrupt += 1
            return None
        body = pkt.body
        if isinstance(body, proto.RejectBody) and body.nonce == nonce:
            raise RigHandshakeError(
                f"the bridge at udp://{self.host}:{self.port} refused the session: "
                f"{body.code.name} ({body.text})"
            )
        if isinstance(body, proto.ConfigBody) and body.nonce == nonce:
            return body
        return None  # readings of an earlier session, old CONFIGs: ignore

    def _check_config(self, c: proto.ConfigBody) -> None:
        fw = ".".join(str(v) for v in c.fw_version)
        got = RigInfo(
            c.kind,
            c.n_cylinders,
            c.n_chambers,
            c.n_joints,
            c.n_accel,
            name=f"udp://{self.host}:{self.port} {c.name} fw {fw}".strip(),
        )
        exp = self._expected
        if exp is not None:
            want = (exp.kind, exp.n_cylinders, exp.n_chambers, exp.n_joints, exp.n_accel)
            have = (c.kind, c.n_cylinders, c.n_chambers, c.n_joints, c.n_accel)
            if want != have:
                raise RigHandshakeError(
                    f"the bridge at udp://{self.host}:{self.port} is a {c.kind} with "
                    f"(cylinders, chambers, joints, accel) = {have[1:]}, expected a "
                    f"{exp.kind} with {want[1:]}"
                )
            self.info = exp
        else:
            self.info = got

    def _lose(self, now: float, reason: str) -> None:
        self._state = RigState.LOST
        self.stats.lost_at_s = now
        self.stats.lost_reason = reason
        self.stats.lost_poll_gap_s = self._read_gap_s
        # Best effort: the bridge's own watchdog vents anyway once we fall silent.
        self._send_command(
            np.full(proto.N_COMMAND_VALVES, SAFE_VOLTAGE_V), proto.COMMAND_FLAG_SAFE_STATE
        )
        raise RigLostError(f"rig at udp://{self.host}:{self.port} is lost: {reason}")

    def _drain(self, now: float, pending: list[bytes] | None = None) -> bool:
        """Check every waiting datagram; keep the newest valid READING. True if one came."""
        st = self.stats
        best: tuple[int, proto.Packet] | None = None
        datagrams = (pending or []) + self._recv_all()
        # The arrival time is taken after the socket is drained: taken before, a host
        # preempted in between would see readings "from the future", lower its delay
        # floor, and then count nearly every later reading as too old.
        now = max(now, self.clock.now())
        for data in datagrams:
            try:
                pkt = proto.unpack(data)
            except proto.ProtocolError as e:
                if e.reason is proto.Reason.VERSION:
                    st.wrong_version += 1
                elif e.reason is proto.Reason.TYPE:
                    st.unexpected += 1
                else:
                    st.corrupt += 1
                continue
            h = pkt.header
            if h.ptype is proto.PacketType.READING:
                b = pkt.body
                assert isinstance(b, proto.ReadingBody)
                if (len(b.pot_v), len(b.accel_v), len(b.p_chamber_pa)) != self._counts:
                    st.unexpected += 1  # not the channel counts CONFIG announced
                    continue
                seq = self._classify(h.seq, h.timestamp_us)
                if seq is not None:
                    if best is not None:
                        st.superseded += 1
                    best = (seq, pkt)
            elif h.ptype is proto.PacketType.HEARTBEAT:
                st.heartbeats_rx += 1
                hb = pkt.body
                assert isinstance(hb, proto.HeartbeatBody)
                if hb.echo_timestamp_us:
                    st.rtt_s = now - hb.echo_timestamp_us * 1e-6
            else:
                st.unexpected += 1
        if best is None:
            return False
        seq, pkt = best
        if not self._fresh_enough(pkt.header.timestamp_us, now):
            return False
        body = pkt.body
        assert isinstance(body, proto.ReadingBody)
        self._last = Reading(
            seq=seq,
            t_s=pkt.header.timestamp_us * 1e-6,
            pot_v=body.pot_v,
            accel_v=body.accel_v,
            p_chamber_pa=body.p_chamber_pa,
            p_supply_pa=body.p_supply_pa,
            force_n=body.force_n,
            flow_slpm=body.flow_slpm,
            fault=_fault_text(body.status),
        )
        st.bridge_status = body.status
        st.last_seq = seq
        st.last_rx_s = now
        return True

    def _classify(self, seq32: int, ts_us: int) -> int | None:
        """Track one intact READING's seq and timestamp; its unwrapped seq if accepted."""
        st = self.stats
        if self._newest is None:
            seq = seq32
            self._newest, self._window, self._first = seq, 1, seq
        else:
            # Serial-number arithmetic (RFC 1982) so the u32 seq may wrap.
            d = (seq32 - self._newest) & _U32
            if d >= 1 << 31:
                d -= 1 << 32
            seq = self._newest + d
            if d <= 0:
                age = -d
                if age < _WINDOW and self._window >> age & 1:
                    st.duplicates += 1
                else:
                    st.reordered += 1
                    if age < _WINDOW:
                        self._window |= 1 << age
                        if seq > self._first:
                            st.lost -= 1  # counted as lost when the gap was seen
                return None
            st.lost += d - 1
            self._window = ((self._window << d) | 1) & ((1 << _WINDOW) - 1)
            self._newest = seq
        if ts_us <= self._last_ts_us:
            st.stale += 1
            return None
        self._last_ts_us = ts_us
        st.readings += 1
        return seq

    def _fresh_enough(self, ts_us: int, now: float) -> bool:
        """Age check of the newest READING of a drain (older ones are superseded anyway).

        The bridge's clock is not the host's: the age is the one-way delay beyond the
        smallest seen, and that floor may creep up only by the clock-drift allowance,
        so a sudden lag (a queue somewhere, a bridge replaying old samples) shows.
        """
        sample = now - ts_us * 1e-6
        if math.isinf(self._floor_s):
            self._floor_s = sample
        else:
            self._floor_s = min(self._floor_s + MAX_CLOCK_DRIFT * (now - self._floor_at_s), sample)
        self._floor_at_s = now
        if sample - self._floor_s > self.max_age_s:
            self.stats.too_old += 1
            return False
        return True


#: Status bits that are faults of the bridge itself (the supervisor trips on them).
_FAULT_BITS = (
    proto.Status.WATCHDOG_TRIPPED,
    proto.Status.ADC_FAULT,
    proto.Status.SUPPLY_LOW,
    proto.Status.ESTOP,
)


def _fault_text(status: int) -> str:
    """Names of the fault bits set in a READING's status word ("" for none)."""
    if not status & sum(_FAULT_BITS):
        return ""
    return ",".join(b.name.lower() for b in _FAULT_BITS if status & b)
