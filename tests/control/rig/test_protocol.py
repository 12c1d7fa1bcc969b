"""The wire format: round trips, the byte layout of docs/rig-protocol.md, every refusal."""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.rig import protocol as proto

U32 = st.integers(0, 2**32 - 1)
U64 = st.integers(0, 2**64 - 1)
U16 = st.integers(0, 2**16 - 1)
# Values exactly representable in float32, so a round trip must be exact.
F32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def f32_arrays(n_min: int, n_max: int) -> st.SearchStrategy[np.ndarray]:
    return st.lists(F32, min_size=n_min, max_size=n_max).map(
        lambda v: np.asarray(v, dtype=np.float64)
    )


@settings(max_examples=60, deadline=None)
@given(
    seq=U32,
    ts=U64,
    status=U32,
    cmd_seq=U32,
    pot=f32_arrays(0, 6),
    acc=f32_arrays(0, 6),
    pch=f32_arrays(0, 10),
    sup=F32,
    force=st.one_of(st.just(math.nan), F32),
    flow=st.one_of(st.just(math.nan), F32),
)
def test_reading_round_trip(seq, ts, status, cmd_seq, pot, acc, pch, sup, force, flow):
    body = proto.ReadingBody(status, cmd_seq, pot, acc, pch, sup, force, flow)
    data = proto.pack_reading(seq, ts, body)
    assert len(data) == 24 + 12 + 4 * (len(pot) + len(acc) + len(pch) + 3) + 4
    pkt = proto.unpack(data)
    h, b = pkt.header, pkt.body
    assert (h.version, h.ptype, h.seq, h.timestamp_us) == (1, proto.PacketType.READING, seq, ts)
    assert h.flags & proto.READING_FLAG_FORCE_VALID == (0 if math.isnan(force) else 1)
    assert bool(h.flags & proto.READING_FLAG_FLOW_VALID) == (not math.isnan(flow))
    assert isinstance(b, proto.ReadingBody)
    assert (b.status, b.cmd_seq) == (status, cmd_seq)
    np.testing.assert_array_equal(b.pot_v, pot)
    np.testing.assert_array_equal(b.accel_v, acc)
    np.testing.assert_array_equal(b.p_chamber_pa, pch)
    assert b.p_supply_pa == sup
    assert (math.isnan(b.force_n) and math.isnan(force)) or b.force_n == force
    assert (math.isnan(b.flow_slpm) and math.isnan(flow)) or b.flow_slpm == flow


@settings(max_examples=60, deadline=None)
@given(seq=U32, ts=U64, u=f32_arrays(8, 8), flags=U16)
def test_command_round_trip(seq, ts, u, flags):
    pkt = proto.unpack(proto.pack_command(seq, ts, u, flags))
    assert (pkt.header.ptype, pkt.header.seq, pkt.header.timestamp_us, pkt.header.flags) == (
        proto.PacketType.COMMAND,
        seq,
        ts,
        flags,
    )
    assert isinstance(pkt.body, proto.CommandBody)
    np.testing.assert_array_equal(pkt.body.u_spool_v, u)


def test_command_pads_fewer_valves_with_zero_volts():
    pkt = proto.unpack(proto.pack_command(1, 2, [6.0, 4.0], 0))
    np.testing.assert_array_equal(pkt.body.u_spool_v, [6.0, 4.0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="8 voltages"):
        proto.pack_command(1, 2, np.zeros(9), 0)


@settings(max_examples=40, deadline=None)
@given(seq=U32, ts=U64, nonce=U32, wd=U16, rate=U16)
def test_hello_round_trip(seq, ts, nonce, wd, rate):
    pkt = proto.unpack(proto.pack_hello(seq, ts, proto.HelloBody(nonce, wd, rate)))
    assert pkt.header.ptype is proto.PacketType.HELLO
    assert pkt.body == proto.HelloBody(nonce, wd, rate)


NAME = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), max_size=16)


@settings(max_examples=40, deadline=None)
@given(
    seq=U32,
    ts=U64,
    nonce=U32,
    kind=st.sampled_from(list(proto.KIND_CODES)),
    counts=st.tuples(*[st.integers(0, 255)] * 4),
    force=st.booleans(),
    flow=st.booleans(),
    rate=U16,
    wd=U16,
    fw=st.tuples(U16, U16, U16),
    name=NAME,
)
def test_config_round_trip(seq, ts, nonce, kind, counts, force, flow, rate, wd, fw, name):
    body = proto.ConfigBody(nonce, kind, *counts, force, flow, rate, wd, fw, name)
    pkt = proto.unpack(proto.pack_config(seq, ts, body))
    assert pkt.header.ptype is proto.PacketType.CONFIG
    assert pkt.body == body


@settings(max_examples=40, deadline=None)
@given(seq=U32, ts=U64, echo=U32, echo_ts=U64, flags=U16)
def test_heartbeat_round_trip(seq, ts, echo, echo_ts, flags):
    pkt = proto.unpack(proto.pack_heartbeat(seq, ts, proto.HeartbeatBody(echo, echo_ts), flags))
    assert (pkt.header.ptype, pkt.header.flags) == (proto.PacketType.HEARTBEAT, flags)
    assert pkt.body == proto.HeartbeatBody(echo, echo_ts)


TEXT = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), max_size=32)


@settings(max_examples=40, deadline=None)
@given(
    seq=U32,
    ts=U64,
    code=st.sampled_from(list(proto.RejectCode)),
    vmin=st.integers(0, 255),
    vmax=st.integers(0, 255),
    nonce=U32,
    text=TEXT,
)
def test_reject_round_trip_in_any_version(seq, ts, code, vmin, vmax, nonce, text):
    body = proto.RejectBody(code, vmin, vmax, nonce, text)
    data = proto.pack_reject(seq, ts, body, version=7)
    with pytest.raises(proto.ProtocolError) as e:
        proto.unpack(data)
    assert (e.value.reason, e.value.version, e.value.ptype) == (
        proto.Reason.VERSION,
        7,
        proto.PacketType.REJECT,
    )
    assert proto.unpack(data, version=None).body == body
    assert proto.peek(data) == (7, proto.PacketType.REJECT)


def test_reading_layout_matches_the_document():
    """Offsets of docs/rig-protocol.md, read back with an independent format string."""
    body = proto.ReadingBody(
        0x0102,
        77,
        np.array([1.0, 2.0, 3.0, 4.0]),
        np.array([5.0, 6.0, 7.0, 8.0]),
        np.arange(8.0) * 1e5,
        7.5e5,
    )
    data = proto.pack_reading(0xA1B2C3D4, 123_456_789, body)
    assert len(data) == 116
    assert data[0:4] == b"PWRX" and data[4] == 1 and data[5] == 3
    flags, plen, reserved, seq, ts = struct.unpack_from("<HHHIQ", data, 6)
    assert (flags, plen, reserved, seq, ts) == (0, 88, 0, 0xA1B2C3D4, 123_456_789)
    status, cmd_seq, nj, na, nc, pad = struct.unpack_from("<IIBBBB", data, 24)
    assert (status, cmd_seq, nj, na, nc, pad) == (0x0102, 77, 4, 4, 8, 0)
    floats = struct.unpack_from("<19f", data, 36)
    assert floats[:8] == (1, 2, 3, 4, 5, 6, 7, 8)
    assert floats[8:16] == tuple(np.arange(8.0) * 1e5)
    assert floats[16] == 7.5e5 and math.isnan(floats[17]) and math.isnan(floats[18])
    assert struct.unpack_from("<I", data, 112)[0] == zlib.crc32(data[:112])


def test_command_layout_matches_the_document():
    data = proto.pack_command(5, 6, np.arange(8.0), proto.COMMAND_FLAG_SAFE_STATE)
    assert len(data) == 60 and data[5] == 4
    assert struct.unpack_from("<HH", data, 6) == (2, 32)
    assert struct.unpack_from("<8f", data, 24) == tuple(range(8))
    assert struct.unpack_from("<I", data, 56)[0] == zlib.crc32(data[:56])


def _good() -> bytes:
    return proto.pack_command(1, 2, np.full(8, 5.0), 1)


def _recrc(buf: bytearray) -> bytes:
    struct.pack_into("<I", buf, len(buf) - 4, zlib.crc32(bytes(buf[:-4])))
    return bytes(buf)


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda: _good()[:27], proto.Reason.LENGTH),
        (lambda: b"XWRX" + _good()[4:], proto.Reason.MAGIC),
        (lambda: _good()[:-1] + bytes([_good()[-1] ^ 0x01]), proto.Reason.CRC),
        (lambda: _good()[:30] + bytes([_good()[30] ^ 0x80]) + _good()[31:], proto.Reason.CRC),
        (lambda: _recrc(bytearray(_good()[:4] + b"\x02" + _good()[5:])), proto.Reason.VERSION),
        (lambda: _recrc(bytearray(_good()[:5] + b"\x63" + _good()[6:])), proto.Reason.TYPE),
        # payload_len says 32 but four bytes are missing (CRC recomputed over the rest)
        (lambda: _recrc(bytearray(_good()[:52] + b"\0\0\0\0")), proto.Reason.LENGTH),
    ],
    ids=["short", "magic", "crc-trailer", "crc-payload", "version", "type", "length-field"],
)
def test_refusals_carry_their_reason(make, reason):
    with pytest.raises(proto.ProtocolError) as e:
        proto.unpack(make())
    assert e.value.reason is reason


def test_payload_length_must_fit_the_type():
    """A HEARTBEAT-typed packet with a COMMAND's payload is refused for its length."""
    buf = bytearray(_good())
    buf[5] = proto.PacketType.HEARTBEAT
    with pytest.raises(proto.ProtocolError) as e:
        proto.unpack(_recrc(buf))
    assert e.value.reason is proto.Reason.LENGTH


def test_reading_channel_counts_must_match_its_length():
    body = proto.ReadingBody(0, 0, np.ones(4), np.ones(4), np.ones(8), 1.0)
    buf = bytearray(proto.pack_reading(1, 1, body))
    buf[24 + 10] = 9  # claims nine chambers
    with pytest.raises(proto.ProtocolError) as e:
        proto.unpack(_recrc(buf))
    assert e.value.reason is proto.Reason.LENGTH


@settings(max_examples=200, deadline=None)
@given(pos=st.integers(0, 115), bit=st.integers(0, 7))
def test_every_single_bit_flip_is_caught(pos, bit):
    body = proto.ReadingBody(1, 2, np.ones(4), np.ones(4), np.ones(8), 1.0)
    buf = bytearray(proto.pack_reading(3, 4, body))
    buf[pos] ^= 1 << bit
    with pytest.raises(proto.ProtocolError):
        proto.unpack(bytes(buf))


def test_bench_cases_run():
    cases = dict(proto.bench_cases())
    assert set(cases) == {
        "protocol.pack_reading",
        "protocol.unpack_reading",
        "protocol.pack_command",
        "protocol.unpack_command",
    }
    assert len(cases["protocol.pack_reading"]()) == 116
    assert cases["protocol.unpack_command"]().header.ptype is proto.PacketType.COMMAND


def test_crc_is_the_documented_crc32():
    """docs/rig-protocol.md gives firmware the check value of CRC-32/ISO-HDLC."""
    assert zlib.crc32(b"123456789") == 0xCBF43926
    data = proto.pack_heartbeat(1, 2, proto.HeartbeatBody(3, 4))
    assert struct.unpack_from("<I", data, len(data) - 4)[0] == zlib.crc32(data[:-4])
