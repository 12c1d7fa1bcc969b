"""``pneuwrex rig-emulator``: a hardware bridge emulated in software.

:class:`EmulatorServer` plays the bridge of ``docs/rig-protocol.md`` in front of any
:class:`~control.rig.base.Rig` (the simulated Pneu-WREX when ``control.rig.sim`` is
installed, else :class:`~control.rig.base.MockRig`), on the wall clock
(:class:`control.clock.WallClock`): it answers HELLO with CONFIG, streams READINGs at
1 kHz, applies COMMANDs while ACTIVE and runs the bridge watchdog (every valve to 0 V
when the host goes silent). :class:`Faults` injects what a bad network or a sick bridge
does, for tests: dropped, duplicated, reordered, corrupted, truncated and stale packets,
and silence.

Run it as a process (``pneuwrex rig-emulator --port 0`` prints the port it took;
``--bench arm|cylinder|valve`` picks the simulated rig, ``--realtime`` asks for a
real-time priority) or in a thread (``EmulatorServer(...).start()``).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import enum
import gc
import math
import os
import select
import signal
import socket
import sys
import threading
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from control.clock import WallClock
from control.params.physical import U_MAX_V, U_MIN_V
from control.rig import protocol as proto
from control.rig.base import SAFE_VOLTAGE_V, Command, MockRig, Rig

__all__ = [
    "BENCHES",
    "BridgeState",
    "EmulatorServer",
    "EmulatorStats",
    "Faults",
    "add_arguments",
    "main",
    "make_rig",
    "raise_priority",
]

#: Watchdog limits the bridge accepts from a HELLO, ms.
WATCHDOG_MIN_MS = 5
WATCHDOG_MAX_MS = 2000


class BridgeState(enum.Enum):
    """The bridge's own state machine (docs/rig-protocol.md, section 5)."""

    IDLE = "idle"  #: no host; not streaming; valves at 0 V
    INACTIVE = "inactive"  #: a host holds the session; streaming; valves at 0 V
    ACTIVE = "active"  #: applying the host's voltages
    TRIPPED = "tripped"  #: the watchdog fired; valves at 0 V until the next HELLO


@dataclass
class Faults:
    """Faults to inject into the READING stream (0 disables a counter-based fault).

    Attributes may be changed while the server runs; the server reads them per packet.
    """

    drop_every: int = 0  #: do not send every n-th READING
    duplicate_every: int = 0  #: send every n-th READING twice
    reorder_every: int = 0  #: hold every n-th READING back and send it after the next
    corrupt_every: int = 0  #: flip one byte (seeded position) of every n-th READING
    truncate_every: int = 0  #: cut every n-th READING short
    stale_every: int = 0  #: every n-th READING repeats the previous timestamp
    freeze_timestamps: bool = False  #: all READINGs carry the same timestamp
    lag_s: float = 0.0  #: READING timestamps this much older than the sample
    silent: bool = False  #: send nothing at all (the bridge hangs)
    deaf: bool = False  #: ignore everything the host sends
    #: READING seq -> one fault ("drop", "duplicate", "reorder", "corrupt", "truncate",
    #: "stale") for that packet alone, on top of the periodic ones
    script: dict[int, str] = field(default_factory=dict)

    def hits(self, kind: str, every: int, seq: int) -> bool:
        """Whether fault ``kind`` (period ``every``) applies to READING ``seq``."""
        return bool(every and seq % every == 0) or self.script.get(seq) == kind


@dataclass
class EmulatorStats:
    """What the emulated bridge did (times on its clock, s)."""

    readings_sent: int = 0
    host_packets: int = 0
    host_rejected: int = 0  #: host datagrams that failed a check
    host_out_of_order: int = 0  #: host packets not newer than the last one (dropped)
    commands_applied: int = 0
    overruns: int = 0
    injected: collections.Counter[str] = field(default_factory=collections.Counter)
    #: fault kind -> READING seqs it hit ("dropped", "corrupted", "reordered", ...)
    injected_seqs: dict[str, list[int]] = field(
        default_factory=lambda: collections.defaultdict(list)
    )
    last_host_rx_s: float = math.nan  #: when the last valid host packet arrived
    trips: list[tuple[float, float]] = field(default_factory=list)  #: (trip, last host rx)


#: ``--bench`` name -> (RigInfo kind, class name in ``control.rig.sim``).
BENCHES: dict[str, tuple[str, str]] = {
    "arm": ("arm", "SimRig"),
    "cylinder": ("cylinder", "CylinderBench"),
    "valve": ("valve_bench", "ValveBench"),
}


def make_rig(
    clock: WallClock,
    scenario: str | Path | None = None,
    seed: int = 0,
    mock: bool = False,
    bench: str = "arm",
) -> Rig:
    """The rig behind the emulated bridge.

    Parameters
    ----------
    clock
        The bridge's clock; the simulated plant integrates up to it on every sample.
    scenario
        TOML file whose ``[rig]`` and ``[patient]`` tables configure the simulation.
    seed
        Seed of the simulated rig.
    mock
        Serve a :class:`~control.rig.base.MockRig` instead of a simulation.
    bench
        Which simulated rig (a key of :data:`BENCHES`; ``valve_bench`` is accepted for
        ``valve``): the arm (``SimRig``), the cylinder bench or the valve bench.

    Returns
    -------
    Rig
        ``control.rig.sim``'s rig of that kind when it is importable and ``mock`` is
        false; else a ``MockRig``.
    """
    bench = "valve" if bench == "valve_bench" else bench
    if bench not in BENCHES:
        raise ValueError(f"bench must be one of {', '.join(BENCHES)}, not {bench!r}")
    overrides: dict[str, Any] = {}
    if scenario is not None:
        with open(scenario, "rb") as f:
            data = tomllib.load(f)
        overrides = {k: data[k] for k in ("rig", "patient") if k in data}
    if not mock:
        try:
            from control.rig import sim
        except ImportError:
            if scenario is not None or bench != "arm":
                raise RuntimeError(
                    "--scenario and --bench need control.rig.sim (SimRig and the benches), "
                    "which is not available"
                ) from None
        else:
            cls = getattr(sim, BENCHES[bench][1])
            return cls(clock, config=sim.SimConfig.from_overrides(overrides), seed=seed)
    return MockRig()


class EmulatorServer:
    """A software bridge serving one host over UDP.

    Parameters
    ----------
    rig
        The rig to serve (its lifecycle is driven by the bridge state); default MockRig.
    host, port
        Where to listen; port 0 picks a free port (see :attr:`address`).
    clock
        Wall clock for sampling, timestamps and the watchdog.
    rate_hz
        READING rate.
    watchdog_s
        Watchdog time when the HELLO asks for the default (0 ms).
    version
        The protocol version this bridge speaks (another value tests version refusal).
    faults
        Faults to inject (see :class:`Faults`).
    seed
        Seeds the corruption positions.
    linger_s
        How long a TRIPPED bridge keeps streaming before it forgets the host.
    log_size
        How many intact READINGs (by seq) the server keeps in :attr:`sent_log`.
    """

    def __init__(
        self,
        rig: Rig | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        clock: WallClock | None = None,
        rate_hz: float = 1000.0,
        watchdog_s: float = 0.050,
        version: int = proto.PROTOCOL_VERSION,
        faults: Faults | None = None,
        seed: int = 0,
        fw_version: tuple[int, int, int] = (0, 1, 0),
        name: str = "emulator",
        linger_s: float = 1.0,
        log_size: int = 20_000,
    ) -> None:
        self.rig: Rig = rig if rig is not None else MockRig()
        self.clock = clock if clock is not None else WallClock(spin_s=0.0)
        self.period_s = 1.0 / rate_hz
        self.default_watchdog_s = watchdog_s
        self.watchdog_s = watchdog_s
        self.version = version
        self.faults = faults if faults is not None else Faults()
        self.fw_version = fw_version
        self.name = name
        self.linger_s = linger_s
        self.stats = EmulatorStats()
        #: seq -> the intact READING bytes as packed (before any fault)
        self.sent_log: collections.OrderedDict[int, bytes] = collections.OrderedDict()
        self._log_size = log_size
        self._rng = np.random.default_rng(seed)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self._state = BridgeState.IDLE
        self._host_addr: tuple[str, int] | None = None
        self._host_seq = 0  # seq of the newest host packet accepted
        self._tripped_at_s = math.nan
        self._seq = 0  # READING seq (u32 on the wire)
        self._ctl_seq = 0  # CONFIG, HEARTBEAT, REJECT seq
        self._cmd_seq = 0  # seq of the newest COMMAND
        self._cmd_seq_applied = 0  # seq of the COMMAND whose voltages the valves hold
        self._status_extra = 0
        self._held: bytes | None = None  # a READING held back for reordering
        self._last_ts_us = 0
        self._u_v = np.full(self.rig.info.n_chambers, SAFE_VOLTAGE_V)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.rig.configure()
        # Integrate and sample once now, so the first HELLO is not answered a second
        # late: a simulated rig compiles (or loads from numba's cache) its plant the
        # first time it integrates, which needs a sample period to have gone by.
        self.clock.sleep_until(self.clock.now() + 2 * self.period_s)
        self.rig.read()

    # -- public -------------------------------------------------------------------------

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the server listens on."""
        return self._sock.getsockname()

    @property
    def state(self) -> BridgeState:
        """The bridge state."""
        return self._state

    @property
    def u_applied_v(self) -> np.ndarray:
        """The voltages the bridge holds on its valves right now (a copy)."""
        return self._u_v.copy()

    def start(self) -> EmulatorServer:
        """Serve in a daemon thread; returns self."""
        self._stop.clear()
        self._thread = threading.Thread(target=self.serve, name="rig-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop serving (and join the thread when started with :meth:`start`)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def close(self) -> None:
        """Stop, put the rig in its safe state, close the socket."""
        self.stop()
        self.rig.close()
        self._sock.close()

    def serve(self, duration_s: float | None = None) -> None:
        """Run the bridge until :meth:`stop` (or for ``duration_s``)."""
        clock = self.clock
        t_end = math.inf if duration_s is None else clock.now() + duration_s
        next_t = clock.now()
        while not self._stop.is_set():
            now = clock.now()
            if now >= t_end:
                break
            if self._state is BridgeState.IDLE:
                self._wait(0.05)
                self._handle_host_packets()
                next_t = clock.now()
                continue
            wait = next_t - now - clock.spin_s
            if wait > 0:
                self._wait(min(wait, 0.05))
                self._handle_host_packets()
                continue
            clock.sleep_until(next_t)
            self._handle_host_packets()
            now = clock.now()
            self._watchdog(now)
            if self._state is not BridgeState.IDLE:
                self._sample_and_send(now)
            next_t += self.period_s
            if clock.now() - next_t > 5 * self.period_s:
                # Far behind (the machine took the CPU away): resynchronise, say so.
                self.stats.overruns += 1
                self._status_extra |= proto.Status.OVERRUN
                next_t = clock.now()

    # -- internals ----------------------------------------------------------------------

    def _wait(self, timeout_s: float) -> None:
        if timeout_s > 0:
            select.select([self._sock], [], [], timeout_s)

    def _send(self, data: bytes) -> None:
        if self._host_addr is None or self.faults.silent:
            return
        with contextlib.suppress(OSError):
            self._sock.sendto(data, self._host_addr)

    def _send_to(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.faults.silent:
            return
        with contextlib.suppress(OSError):
            self._sock.sendto(data, addr)

    def _ctl(self) -> int:
        self._ctl_seq += 1
        return self._ctl_seq

    def _now_us(self) -> int:
        return int(self.clock.now() * 1e6)

    def _set_valves(self, u_v: np.ndarray | None) -> None:
        """Hold ``u_v`` on the valves; ``None`` is the safe state (0 V everywhere)."""
        if u_v is None:
            self._u_v = np.full(self.rig.info.n_chambers, SAFE_VOLTAGE_V)
            self.rig.safe_state()
        else:
            self._u_v = u_v
            self._cmd_seq_applied = self._cmd_seq
            self.rig.write(Command(self._cmd_seq, u_v))

    def _go(self, state: BridgeState) -> None:
        """Change state; the underlying rig follows (ACTIVE only while ACTIVE)."""
        if state is self._state:
            return
        if self._state is BridgeState.ACTIVE:
            self.rig.deactivate()
        if state is BridgeState.ACTIVE:
            self.rig.activate()
        else:
            self._set_valves(None)
        self._state = state

    def _handle_host_packets(self) -> None:
        for _ in range(256):
            try:
                data, addr = self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            if self.faults.deaf:
                continue
            self._handle(data, addr)

    def _handle(self, data: bytes, addr: tuple[str, int]) -> None:
        st = self.stats
        now = self.clock.now()
        try:
            pkt = proto.unpack(data, version=self.version)
        except proto.ProtocolError as e:
            st.host_rejected += 1
            if e.reason is proto.Reason.VERSION and e.ptype == proto.PacketType.HELLO:
                self._reject(
                    addr,
                    proto.RejectCode.VERSION,
                    f"speaks v{self.version} only",
                    nonce=_hello_nonce(data),
                )
            elif addr == self._host_addr:
                self._status_extra |= proto.Status.CMD_REJECTED
            return
        h, body = pkt.header, pkt.body
        if isinstance(body, proto.HelloBody):
            self._hello(h, body, addr, now)
            return
        if addr != self._host_addr:
            st.host_rejected += 1
            return
        if self._state is BridgeState.TRIPPED:
            return  # only a HELLO clears a trip
        # Host packets must come in order: a late COMMAND must not undo a newer one.
        d = (h.seq - self._host_seq) & 0xFFFF_FFFF
        if d == 0 or d >= 1 << 31:
            st.host_out_of_order += 1
            return
        self._host_seq = h.seq
        st.host_packets += 1
        st.last_host_rx_s = now
        host_active = bool(h.flags & proto.COMMAND_FLAG_HOST_ACTIVE)
        if isinstance(body, proto.CommandBody):
            self._cmd_seq = h.seq
            u = body.u_spool_v[: self.rig.info.n_chambers]
            if not np.all(np.isfinite(u)):
                self._status_extra |= proto.Status.CMD_REJECTED
                self._set_valves(None)
                return
            if np.any((u < U_MIN_V) | (u > U_MAX_V)):
                self._status_extra |= proto.Status.CMD_CLIPPED
                u = np.clip(u, U_MIN_V, U_MAX_V)
            self._go(BridgeState.ACTIVE if host_active else BridgeState.INACTIVE)
            if h.flags & proto.COMMAND_FLAG_SAFE_STATE or not host_active:
                self._set_valves(None)
            else:
                self._set_valves(u)
                st.commands_applied += 1
        elif isinstance(body, proto.HeartbeatBody):
            if not host_active:
                self._go(BridgeState.INACTIVE)
            echo = proto.HeartbeatBody(h.seq, h.timestamp_us)
            self._send(
                proto.pack_heartbeat(self._ctl(), self._now_us(), echo, version=self.version)
            )

    def _hello(
        self, h: proto.Header, body: proto.HelloBody, addr: tuple[str, int], now: float
    ) -> None:
        st = self.stats
        busy = (
            self._host_addr is not None
            and addr != self._host_addr
            and self._state in (BridgeState.INACTIVE, BridgeState.ACTIVE)
        )
        if busy:
            self._reject(
                addr, proto.RejectCode.BUSY, "another host holds the session", nonce=body.nonce
            )
            return
        wd_ms = body.watchdog_ms or round(self.default_watchdog_s * 1000)
        if not WATCHDOG_MIN_MS <= wd_ms <= WATCHDOG_MAX_MS or body.reading_rate_hz not in (
            0,
            round(1.0 / self.period_s),
        ):
            self._reject(
                addr,
                proto.RejectCode.BAD_REQUEST,
                f"watchdog {WATCHDOG_MIN_MS}-{WATCHDOG_MAX_MS} ms, rate "
                f"{round(1.0 / self.period_s)} Hz",
                nonce=body.nonce,
            )
            return
        self.watchdog_s = wd_ms / 1000.0
        self._host_addr = addr
        self._host_seq = h.seq
        self._go(BridgeState.INACTIVE)
        self._status_extra = 0
        st.host_packets += 1
        st.last_host_rx_s = now
        info = self.rig.info
        cfg = proto.ConfigBody(
            body.nonce,
            info.kind,
            info.n_cylinders,
            info.n_chambers,
            info.n_joints,
            info.n_accel,
            info.kind == "cylinder",
            info.kind == "valve_bench",
            round(1.0 / self.period_s),
            wd_ms,
            self.fw_version,
            self.name,
        )
        self._send(proto.pack_config(self._ctl(), self._now_us(), cfg, version=self.version))

    def _reject(self, addr: tuple[str, int], code: proto.RejectCode, text: str, nonce: int) -> None:
        body = proto.RejectBody(code, self.version, self.version, nonce, text)
        self._send_to(
            proto.pack_reject(self._ctl(), self._now_us(), body, version=self.version), addr
        )

    def _watchdog(self, now: float) -> None:
        st = self.stats
        if self._state in (BridgeState.INACTIVE, BridgeState.ACTIVE):
            if now - st.last_host_rx_s > self.watchdog_s:
                self._go(BridgeState.TRIPPED)
                self._tripped_at_s = now
                st.trips.append((now, st.last_host_rx_s))
        elif self._state is BridgeState.TRIPPED and now - self._tripped_at_s > self.linger_s:
            self._state = BridgeState.IDLE
            self._host_addr = None

    def _status(self) -> int:
        s = int(self._status_extra)
        self._status_extra = 0
        if self._state is BridgeState.ACTIVE:
            s |= proto.Status.ACTIVE
        if np.all(self._u_v == SAFE_VOLTAGE_V):
            s |= proto.Status.SAFE
        if self._state is BridgeState.TRIPPED:
            s |= proto.Status.WATCHDOG_TRIPPED
        return s

    def _mark(self, kind: str, seq: int) -> None:
        self.stats.injected[kind] += 1
        self.stats.injected_seqs[kind].append(seq)

    def _sample_and_send(self, now: float) -> None:
        r = self.rig.read()
        self._seq = (self._seq + 1) & 0xFFFF_FFFF
        ts_us = int(now * 1e6)
        f = self.faults
        n = self._seq
        if f.freeze_timestamps:
            ts_us = self._last_ts_us or ts_us
            self.stats.injected["frozen"] += 1
        elif f.hits("stale", f.stale_every, n):
            ts_us = self._last_ts_us
            self._mark("stale", n)
        if f.lag_s:
            ts_us -= int(f.lag_s * 1e6)
            self.stats.injected["lagged"] += 1
        self._last_ts_us = max(self._last_ts_us, ts_us)
        body = proto.ReadingBody(
            self._status(),
            self._cmd_seq_applied,
            r.pot_v,
            r.accel_v,
            r.p_chamber_pa,
            r.p_supply_pa,
            r.force_n,
            r.flow_slpm,
        )
        data = proto.pack_reading(self._seq, ts_us, body, version=self.version)
        self.sent_log[self._seq] = data
        if len(self.sent_log) > self._log_size:
            self.sent_log.popitem(last=False)
        self.stats.readings_sent += 1
        if f.hits("drop", f.drop_every, n):
            self._mark("dropped", n)
            return
        if f.hits("corrupt", f.corrupt_every, n):
            buf = bytearray(data)
            i = int(self._rng.integers(len(buf)))
            buf[i] ^= 1 << int(self._rng.integers(8))
            data = bytes(buf)
            self._mark("corrupted", n)
        elif f.hits("truncate", f.truncate_every, n):
            data = data[: int(self._rng.integers(1, len(data)))]
            self._mark("truncated", n)
        if f.hits("reorder", f.reorder_every, n) and self._held is None:
            self._held = data
            self._mark("reordered", n)
            return
        self._send(data)
        if f.hits("duplicate", f.duplicate_every, n):
            self._send(data)
            self._mark("duplicated", n)
        if self._held is not None:
            self._send(self._held)
            self._held = None


def _hello_nonce(data: bytes) -> int:
    """The nonce of a HELLO of any version (its first payload word), 0 if too short."""
    if len(data) >= proto.HEADER_SIZE + 4 + proto.CRC_SIZE:
        return int.from_bytes(data[proto.HEADER_SIZE : proto.HEADER_SIZE + 4], "little")
    return 0


def raise_priority(fifo_priority: int = 10) -> str:
    """Ask for a real-time scheduling class, else a raised nice level, for this process.

    A hardware bridge samples from a timer interrupt; an emulator in a process competes
    with everything else on the machine, and on a loaded machine the scheduler can keep
    it off the CPU for longer than the host's 20 ms LOST limit. ``SCHED_FIFO`` (Linux,
    needs ``CAP_SYS_NICE``) wakes it within microseconds; the sampler sleeps most of
    each period, so it cannot monopolise a CPU (and the kernel throttles real-time
    tasks at 95 % anyway).

    Returns
    -------
    str
        What was obtained, for the start-up line.
    """
    with contextlib.suppress(AttributeError, OSError, PermissionError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
        return f"SCHED_FIFO {fifo_priority}"
    with contextlib.suppress(AttributeError, OSError, PermissionError):
        os.setpriority(os.PRIO_PROCESS, 0, -10)
        return "nice -10"
    return "normal priority (no permission to raise it)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pneuwrex rig-emulator``."""
    parser.add_argument(
        "--port",
        type=int,
        required=True,
        help="UDP port to listen on (0: any free port, printed at start)",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="TOML file whose [rig] and [patient] tables set up the sim",
    )
    parser.add_argument(
        "--bench",
        choices=sorted(BENCHES),
        default="arm",
        help="which simulated rig to serve: the arm, the cylinder bench or the valve bench",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated rig")
    parser.add_argument(
        "--mock", action="store_true", help="serve a MockRig (mirrors commands) instead of the sim"
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="stop after this many seconds (default: run until killed)",
    )
    parser.add_argument("--rate-hz", type=float, default=1000.0, help="READING rate")
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="ask the OS for a real-time (SCHED_FIFO) or raised priority, when permitted, "
        "so a loaded machine does not starve the 1 kHz sampler",
    )
    parser.add_argument(
        "--spin-us",
        type=float,
        default=300.0,
        help="spin this long before each sample instead of sleeping",
    )
    for name in ("drop", "duplicate", "reorder", "corrupt", "truncate", "stale"):
        parser.add_argument(
            f"--{name}-every",
            type=int,
            default=0,
            metavar="N",
            help=f"fault injection: {name} every N-th READING",
        )


def main(args: argparse.Namespace) -> int:
    """Run the emulator until SIGINT/SIGTERM (or ``--duration``); exit code 0."""
    clock = WallClock(spin_s=args.spin_us * 1e-6)
    rig = make_rig(clock, args.scenario, args.seed, mock=args.mock, bench=args.bench)
    faults = Faults(
        drop_every=args.drop_every,
        duplicate_every=args.duplicate_every,
        reorder_every=args.reorder_every,
        corrupt_every=args.corrupt_every,
        truncate_every=args.truncate_every,
        stale_every=args.stale_every,
    )
    server = EmulatorServer(
        rig,
        host=args.host,
        port=args.port,
        clock=clock,
        rate_hz=args.rate_hz,
        faults=faults,
        seed=args.seed,
    )
    priority = raise_priority() if args.realtime else "normal priority"
    # Everything built so far (numba, numpy, the rig) lives as long as the process: move
    # it out of the collector's sight, so a full collection does not scan it and stall
    # the sampler for tens of milliseconds.
    gc.collect()
    gc.freeze()
    host, port = server.address
    print(
        f"rig-emulator listening on {host}:{port} ({type(rig).__name__}, {rig.info.kind}, "
        f"{priority})",
        flush=True,
    )

    def _stop(signum: int, frame: object) -> None:
        server.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        server.serve(args.duration)
    finally:
        server.rig.close()
        print(
            f"rig-emulator stopped: {server.stats.readings_sent} readings sent",
            file=sys.stderr,
            flush=True,
        )
    return 0


if __name__ == "__main__":
    from control.cli import main as _cli_main

    raise SystemExit(_cli_main(["rig-emulator", *sys.argv[1:]]))
