"""The UDP wire protocol between the host and a rig's hardware bridge (version 1).

``docs/rig-protocol.md`` is the specification firmware is written against; this module
is its reference implementation. Every datagram is one packet::

    header (24 bytes) | payload (payload_len bytes) | CRC32 (4 bytes)

little-endian throughout, the CRC (``zlib.crc32``) taken over header and payload. The
first six bytes (magic, version, type) and the place of the CRC (the last four bytes of
the datagram) are frozen across versions, and so is the REJECT payload, so that either
end can tell, and say, that the other speaks another version.

Packing uses precompiled :class:`struct.Struct` objects; a READING's floats are decoded
in one ``numpy.frombuffer`` over the float block. Every decoding failure raises
:class:`ProtocolError` with a :class:`Reason`.
"""

from __future__ import annotations

import enum
import math
import struct
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = [
    "COMMAND_FLAG_HOST_ACTIVE",
    "COMMAND_FLAG_SAFE_STATE",
    "CRC_SIZE",
    "HEADER_SIZE",
    "KIND_CODES",
    "MAGIC",
    "N_COMMAND_VALVES",
    "PROTOCOL_VERSION",
    "READING_FLAG_FLOW_VALID",
    "READING_FLAG_FORCE_VALID",
    "CommandBody",
    "ConfigBody",
    "Header",
    "HeartbeatBody",
    "HelloBody",
    "Packet",
    "PacketType",
    "ProtocolError",
    "ReadingBody",
    "Reason",
    "RejectBody",
    "RejectCode",
    "Status",
    "bench_cases",
    "pack_command",
    "pack_config",
    "pack_heartbeat",
    "pack_hello",
    "pack_reading",
    "pack_reject",
    "peek",
    "unpack",
]

#: First four bytes of every packet.
MAGIC = b"PWRX"
#: The protocol version this module speaks (byte 4 of every packet).
PROTOCOL_VERSION = 1
#: Header: magic, version, type, flags, payload_len, reserved, seq, timestamp_us.
_HEADER = struct.Struct("<4sBBHHHIQ")
HEADER_SIZE = _HEADER.size  # 24
_CRC = struct.Struct("<I")
CRC_SIZE = _CRC.size  # 4
_OVERHEAD = HEADER_SIZE + CRC_SIZE
_U32 = 0xFFFF_FFFF
_U64 = 0xFFFF_FFFF_FFFF_FFFF

#: Spool voltages in every COMMAND; a rig with fewer valves uses the first n_chambers.
N_COMMAND_VALVES = 8

#: COMMAND and HEARTBEAT header flags (host -> bridge).
COMMAND_FLAG_HOST_ACTIVE = 0x0001  #: the host is ACTIVE: apply the voltages
COMMAND_FLAG_SAFE_STATE = 0x0002  #: vent every chamber now, ignore the voltages
#: READING header flags (bridge -> host).
READING_FLAG_FORCE_VALID = 0x0001  #: force_n holds a load-cell value
READING_FLAG_FLOW_VALID = 0x0002  #: flow_slpm holds a flow-sensor value

#: Rig kind <-> code in CONFIG.
KIND_CODES: dict[str, int] = {"arm": 0, "cylinder": 1, "valve_bench": 2}
_KIND_NAMES = {v: k for k, v in KIND_CODES.items()}


class PacketType(enum.IntEnum):
    """Byte 5 of the header."""

    HELLO = 1  #: host -> bridge: start a session
    CONFIG = 2  #: bridge -> host: answer to HELLO
    READING = 3  #: bridge -> host: one sample of every sensor, 1 kHz
    COMMAND = 4  #: host -> bridge: eight spool voltages
    HEARTBEAT = 5  #: both ways: keep-alive (host) and its echo (bridge)
    REJECT = 6  #: bridge -> host: HELLO refused (version, busy, bad request)


class Status(enum.IntFlag):
    """Status word of a READING: the bridge's state and its own faults."""

    ACTIVE = 0x0001  #: applying the host's voltages
    SAFE = 0x0002  #: every valve at 0 V right now
    WATCHDOG_TRIPPED = 0x0004  #: host went silent; latched until the next HELLO
    OVERRUN = 0x0008  #: the bridge missed a sample deadline since the last reading
    ADC_FAULT = 0x0010  #: a converter failed or read out of range
    SUPPLY_LOW = 0x0020  #: supply pressure below the bridge's limit
    ESTOP = 0x0040  #: the hardware emergency-stop chain is open
    CMD_CLIPPED = 0x0080  #: the last command had a voltage outside 0-10 V (clipped)
    CMD_REJECTED = 0x0100  #: a host packet was dropped (CRC, length, NaN voltage)


class RejectCode(enum.IntEnum):
    """Why a bridge refused a HELLO."""

    VERSION = 1  #: the HELLO's protocol version is not one the bridge speaks
    BUSY = 2  #: another host holds the session (its watchdog has not expired)
    BAD_REQUEST = 3  #: a requested rate or watchdog time is out of range


class Reason(enum.StrEnum):
    """Why a datagram could not be decoded."""

    MAGIC = "magic"
    VERSION = "version"
    LENGTH = "length"
    CRC = "crc"
    TYPE = "type"


class ProtocolError(ValueError):
    """A datagram that is not a valid packet of this protocol version.

    Attributes
    ----------
    reason
        Which check failed.
    version
        The version byte of the packet when it could be read, else ``None``.
    ptype
        The type byte of the packet when it could be read, else ``None``.
    """

    def __init__(
        self,
        reason: Reason,
        message: str,
        *,
        version: int | None = None,
        ptype: int | None = None,
    ) -> None:
        super().__init__(f"{reason.value}: {message}")
        self.reason = reason
        self.version = version
        self.ptype = ptype


@dataclass(frozen=True, slots=True)
class Header:
    """The fixed 24-byte header (magic and CRC are checked, not kept)."""

    version: int
    ptype: PacketType
    flags: int
    payload_len: int
    seq: int  #: u32, per sender and packet type
    timestamp_us: int  #: sender's monotonic clock, microseconds, u64


@dataclass(frozen=True, slots=True)
class HelloBody:
    """HELLO payload: the host asks for a session."""

    nonce: int  #: u32 chosen by the host, echoed in CONFIG or REJECT
    watchdog_ms: int  #: host silence after which the bridge vents; 0 = bridge default
    reading_rate_hz: int  #: requested READING rate; 0 = bridge default (1000)


@dataclass(frozen=True, slots=True)
class ConfigBody:
    """CONFIG payload: what the bridge is and how it will run."""

    nonce: int
    kind: str  #: "arm", "cylinder" or "valve_bench"
    n_cylinders: int
    n_chambers: int
    n_joints: int
    n_accel: int
    has_force: bool
    has_flow: bool
    reading_rate_hz: int
    watchdog_ms: int  #: the watchdog time the bridge applies
    fw_version: tuple[int, int, int]
    name: str  #: up to 16 ASCII characters (serial number, board name)


@dataclass(frozen=True, slots=True)
class ReadingBody:
    """READING payload: one sample of every sensor (floats are float32 on the wire)."""

    status: int  #: :class:`Status` bits
    cmd_seq: int  #: seq of the last COMMAND the bridge applied (0 before any)
    pot_v: np.ndarray
    accel_v: np.ndarray
    p_chamber_pa: np.ndarray
    p_supply_pa: float
    force_n: float = math.nan
    flow_slpm: float = math.nan


@dataclass(frozen=True, slots=True)
class CommandBody:
    """COMMAND payload: eight spool voltages, V (flags travel in the header)."""

    u_spool_v: np.ndarray


@dataclass(frozen=True, slots=True)
class HeartbeatBody:
    """HEARTBEAT payload: the host sends its newest READING seq, the bridge echoes."""

    echo_seq: int
    echo_timestamp_us: int


@dataclass(frozen=True, slots=True)
class RejectBody:
    """REJECT payload (frozen layout in every version)."""

    code: RejectCode
    version_min: int  #: oldest protocol version the bridge speaks
    version_max: int  #: newest protocol version the bridge speaks
    nonce: int
    text: str  #: up to 32 ASCII characters


Body = HelloBody | ConfigBody | ReadingBody | CommandBody | HeartbeatBody | RejectBody


@dataclass(frozen=True, slots=True)
class Packet:
    """A decoded packet: its header and its typed payload."""

    header: Header
    body: Body


# Payload layouts (offsets in docs/rig-protocol.md).
_HELLO = struct.Struct("<IHH")  # nonce, watchdog_ms, reading_rate_hz
_CONFIG = struct.Struct("<I6BHH3H16s")  # nonce, kind, n_cyl, n_ch, n_j, n_acc, sensors, ...
_READING_FIXED = struct.Struct("<IIBBBB")  # status, cmd_seq, n_joints, n_accel, n_chambers
_COMMAND = struct.Struct(f"<{N_COMMAND_VALVES}f")
_HEARTBEAT = struct.Struct("<IQ")  # echo_seq, echo_timestamp_us
_REJECT = struct.Struct("<BBBBI32s")  # code, version_min, version_max, 0, nonce, text
_COMMAND_PACKET = struct.Struct("<4sBBHHHIQ" + f"{N_COMMAND_VALVES}f")


@lru_cache(maxsize=16)
def _reading_struct(n_joints: int, n_accel: int, n_chambers: int) -> struct.Struct:
    """Header plus READING payload for these channel counts (cached, compiled once)."""
    n_float = n_joints + n_accel + n_chambers + 3
    return struct.Struct("<4sBBHHHIQ" + "IIBBBB" + f"{n_float}f")


def _finish(buf: bytearray, n: int) -> bytes:
    """Write the CRC32 of ``buf[:n]`` at ``n`` and return the packet."""
    _CRC.pack_into(buf, n, zlib.crc32(memoryview(buf)[:n]))
    return bytes(buf)


def _packet(
    ptype: PacketType,
    seq: int,
    timestamp_us: int,
    flags: int,
    payload: bytes,
    version: int,
) -> bytes:
    n = HEADER_SIZE + len(payload)
    buf = bytearray(n + CRC_SIZE)
    _HEADER.pack_into(
        buf, 0, MAGIC, version, ptype, flags, len(payload), 0, seq & _U32, timestamp_us & _U64
    )
    buf[HEADER_SIZE:n] = payload
    return _finish(buf, n)


def _ascii(text: str, size: int) -> bytes:
    return text.encode("ascii", "replace")[:size]


def pack_hello(
    seq: int, timestamp_us: int, body: HelloBody, *, version: int = PROTOCOL_VERSION
) -> bytes:
    """Pack a HELLO (host -> bridge)."""
    payload = _HELLO.pack(body.nonce & _U32, body.watchdog_ms, body.reading_rate_hz)
    return _packet(PacketType.HELLO, seq, timestamp_us, 0, payload, version)


def pack_config(
    seq: int, timestamp_us: int, body: ConfigBody, *, version: int = PROTOCOL_VERSION
) -> bytes:
    """Pack a CONFIG (bridge -> host)."""
    sensors = (1 if body.has_force else 0) | (2 if body.has_flow else 0)
    payload = _CONFIG.pack(
        body.nonce & _U32,
        KIND_CODES[body.kind],
        body.n_cylinders,
        body.n_chambers,
        body.n_joints,
        body.n_accel,
        sensors,
        body.reading_rate_hz,
        body.watchdog_ms,
        *body.fw_version,
        _ascii(body.name, 16),
    )
    return _packet(PacketType.CONFIG, seq, timestamp_us, 0, payload, version)


def pack_reading(
    seq: int, timestamp_us: int, body: ReadingBody, *, version: int = PROTOCOL_VERSION
) -> bytes:
    """Pack a READING (bridge -> host); force and flow flags follow from finiteness."""
    pot, acc, pch = body.pot_v, body.accel_v, body.p_chamber_pa
    nj, na, nc = len(pot), len(acc), len(pch)
    st = _reading_struct(nj, na, nc)
    flags = (READING_FLAG_FORCE_VALID if math.isfinite(body.force_n) else 0) | (
        READING_FLAG_FLOW_VALID if math.isfinite(body.flow_slpm) else 0
    )
    buf = bytearray(st.size + CRC_SIZE)
    st.pack_into(
        buf,
        0,
        MAGIC,
        version,
        PacketType.READING,
        flags,
        st.size - HEADER_SIZE,
        0,
        seq & _U32,
        timestamp_us & _U64,
        body.status,
        body.cmd_seq & _U32,
        nj,
        na,
        nc,
        0,
        *pot.tolist(),
        *acc.tolist(),
        *pch.tolist(),
        body.p_supply_pa,
        body.force_n,
        body.flow_slpm,
    )
    return _finish(buf, st.size)


def pack_command(
    seq: int,
    timestamp_us: int,
    u_spool_v: Sequence[float] | np.ndarray,
    flags: int,
    *,
    version: int = PROTOCOL_VERSION,
) -> bytes:
    """Pack a COMMAND (host -> bridge); fewer than eight voltages are padded with 0 V."""
    u = u_spool_v.tolist() if isinstance(u_spool_v, np.ndarray) else list(u_spool_v)
    if len(u) < N_COMMAND_VALVES:
        u = u + [0.0] * (N_COMMAND_VALVES - len(u))
    elif len(u) > N_COMMAND_VALVES:
        raise ValueError(f"a COMMAND carries {N_COMMAND_VALVES} voltages, got {len(u)}")
    buf = bytearray(_COMMAND_PACKET.size + CRC_SIZE)
    _COMMAND_PACKET.pack_into(
        buf,
        0,
        MAGIC,
        version,
        PacketType.COMMAND,
        flags,
        _COMMAND.size,
        0,
        seq & _U32,
        timestamp_us & _U64,
        *u,
    )
    return _finish(buf, _COMMAND_PACKET.size)


def pack_heartbeat(
    seq: int,
    timestamp_us: int,
    body: HeartbeatBody,
    flags: int = 0,
    *,
    version: int = PROTOCOL_VERSION,
) -> bytes:
    """Pack a HEARTBEAT (either way); the host puts its ACTIVE flag in ``flags``."""
    payload = _HEARTBEAT.pack(body.echo_seq & _U32, body.echo_timestamp_us & _U64)
    return _packet(PacketType.HEARTBEAT, seq, timestamp_us, flags, payload, version)


def pack_reject(
    seq: int, timestamp_us: int, body: RejectBody, *, version: int = PROTOCOL_VERSION
) -> bytes:
    """Pack a REJECT (bridge -> host), in the bridge's own version."""
    payload = _REJECT.pack(
        body.code,
        body.version_min,
        body.version_max,
        0,
        body.nonce & _U32,
        _ascii(body.text, 32),
    )
    return _packet(PacketType.REJECT, seq, timestamp_us, 0, payload, version)


def peek(buf: bytes | bytearray | memoryview) -> tuple[int, int]:
    """``(version, type)`` of a datagram whose magic is right; :class:`ProtocolError` else."""
    if len(buf) < 6:
        raise ProtocolError(Reason.LENGTH, f"{len(buf)} bytes is shorter than a header")
    if bytes(buf[:4]) != MAGIC:
        raise ProtocolError(Reason.MAGIC, f"magic {bytes(buf[:4])!r}, expected {MAGIC!r}")
    return buf[4], buf[5]


def _length(ptype: PacketType, got: int, want: int, version: int) -> ProtocolError:
    return ProtocolError(
        Reason.LENGTH,
        f"{ptype.name} payload of {got} bytes, expected {want}",
        version=version,
        ptype=ptype,
    )


def unpack(
    buf: bytes | bytearray | memoryview, *, version: int | None = PROTOCOL_VERSION
) -> Packet:
    """Check and decode one datagram.

    Parameters
    ----------
    buf
        The datagram, exactly as received.
    version
        The protocol version to accept; ``None`` accepts any (meaningful only for the
        frozen REJECT layout, used to read another version's refusal).

    Returns
    -------
    Packet
        The header and the typed payload.

    Raises
    ------
    ProtocolError
        Checks run in this order: length (shorter than header plus CRC), magic, CRC,
        version, length (``payload_len`` against the datagram), type, payload length
        for the type (and for READING, against its channel counts).
    """
    n = len(buf)
    if n < _OVERHEAD:
        raise ProtocolError(Reason.LENGTH, f"{n} bytes is shorter than header and CRC")
    magic, ver, ptype_b, flags, plen, _reserved, seq, ts_us = _HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        raise ProtocolError(Reason.MAGIC, f"magic {magic!r}, expected {MAGIC!r}")
    (crc,) = _CRC.unpack_from(buf, n - CRC_SIZE)
    if zlib.crc32(memoryview(buf)[: n - CRC_SIZE]) != crc:
        raise ProtocolError(Reason.CRC, "CRC32 mismatch", version=ver, ptype=ptype_b)
    if version is not None and ver != version:
        raise ProtocolError(
            Reason.VERSION,
            f"protocol version {ver}, this end speaks {version}",
            version=ver,
            ptype=ptype_b,
        )
    if plen != n - _OVERHEAD:
        raise ProtocolError(
            Reason.LENGTH,
            f"payload_len {plen} but datagram holds {n - _OVERHEAD}",
            version=ver,
            ptype=ptype_b,
        )
    try:
        ptype = PacketType(ptype_b)
    except ValueError:
        raise ProtocolError(
            Reason.TYPE, f"unknown packet type {ptype_b}", version=ver, ptype=ptype_b
        ) from None
    header = Header(ver, ptype, flags, plen, seq, ts_us)
    off = HEADER_SIZE
    body: Body
    if ptype is PacketType.READING:
        if plen < _READING_FIXED.size:
            raise _length(ptype, plen, _READING_FIXED.size, ver)
        status, cmd_seq, nj, na, nc, _r = _READING_FIXED.unpack_from(buf, off)
        n_float = nj + na + nc + 3
        want = _READING_FIXED.size + 4 * n_float
        if plen != want:
            raise _length(ptype, plen, want, ver)
        f = np.frombuffer(buf, dtype="<f4", count=n_float, offset=off + _READING_FIXED.size).astype(
            np.float64
        )
        k = nj + na + nc
        body = ReadingBody(
            status,
            cmd_seq,
            f[:nj],
            f[nj : nj + na],
            f[nj + na : k],
            float(f[k]),
            float(f[k + 1]),
            float(f[k + 2]),
        )
    elif ptype is PacketType.COMMAND:
        if plen != _COMMAND.size:
            raise _length(ptype, plen, _COMMAND.size, ver)
        body = CommandBody(
            np.frombuffer(buf, dtype="<f4", count=N_COMMAND_VALVES, offset=off).astype(np.float64)
        )
    elif ptype is PacketType.HEARTBEAT:
        if plen != _HEARTBEAT.size:
            raise _length(ptype, plen, _HEARTBEAT.size, ver)
        body = HeartbeatBody(*_HEARTBEAT.unpack_from(buf, off))
    elif ptype is PacketType.HELLO:
        if plen != _HELLO.size:
            raise _length(ptype, plen, _HELLO.size, ver)
        body = HelloBody(*_HELLO.unpack_from(buf, off))
    elif ptype is PacketType.CONFIG:
        if plen != _CONFIG.size:
            raise _length(ptype, plen, _CONFIG.size, ver)
        nonce, kind, ncyl, nch, nj, na, sensors, rate, wd, fa, fb, fc, name = _CONFIG.unpack_from(
            buf, off
        )
        if kind not in _KIND_NAMES:
            raise ProtocolError(Reason.TYPE, f"unknown rig kind {kind}", version=ver, ptype=ptype_b)
        body = ConfigBody(
            nonce,
            _KIND_NAMES[kind],
            ncyl,
            nch,
            nj,
            na,
            bool(sensors & 1),
            bool(sensors & 2),
            rate,
            wd,
            (fa, fb, fc),
            name.rstrip(b"\0").decode("ascii", "replace"),
        )
    else:  # REJECT
        if plen != _REJECT.size:
            raise _length(ptype, plen, _REJECT.size, ver)
        code, vmin, vmax, _r, nonce, text = _REJECT.unpack_from(buf, off)
        try:
            code_e = RejectCode(code)
        except ValueError:
            raise ProtocolError(
                Reason.TYPE, f"unknown reject code {code}", version=ver, ptype=ptype_b
            ) from None
        body = RejectBody(code_e, vmin, vmax, nonce, text.rstrip(b"\0").decode("ascii", "replace"))
    return Packet(header, body)


def bench_cases() -> list[tuple[str, Callable[[], object]]]:
    """Benchmarks for ``pneuwrex bench``: pack and unpack an arm READING and a COMMAND."""
    reading = ReadingBody(
        Status.ACTIVE, 41, np.full(4, 5.0), np.full(4, 1.5), np.full(8, 3.0e5), 7.9e5
    )
    u = np.linspace(0.0, 10.0, N_COMMAND_VALVES)
    reading_bytes = pack_reading(42, 1_000_000, reading)
    command_bytes = pack_command(7, 1_000_000, u, COMMAND_FLAG_HOST_ACTIVE)
    return [
        ("protocol.pack_reading", lambda: pack_reading(42, 1_000_000, reading)),
        ("protocol.unpack_reading", lambda: unpack(reading_bytes)),
        ("protocol.pack_command", lambda: pack_command(7, 1_000_000, u, COMMAND_FLAG_HOST_ACTIVE)),
        ("protocol.unpack_command", lambda: unpack(command_bytes)),
    ]
