"""``pneuwrex characterize``: measure and fit a servovalve flow map (section 3.4, Fig. 7).

Two sources of points, one fit (eqs. 20-22 and 24, :func:`control.laws.valve.map_from_points`):

- ``--from-csv TRAIN.csv [--check-csv TEST.csv]``: points measured elsewhere, one per
  line, columns ``direction`` (``in`` or ``out``), ``u_v`` (0-10 V as sent; above 5 V
  fills, below 5 V exhausts), ``p_chamber_kpa`` and ``p_supply_kpa`` (absolute) and
  ``mdot_g_s`` (flow magnitude). A malformed file is refused with its line and column.
- ``--rig sim`` or ``--rig udp://host:port``: the automated sweep of Fig. 7 on a valve
  bench (two valves in series around one chamber; valve 0 from supply into the chamber,
  valve 1 from the chamber to the exhaust through the flow sensor). Both voltages are
  stepped over a grid; at each steady state the chamber pressure and the exhaust flow
  are recorded, and by conservation of mass the point is an inflow point of valve 0
  and an outflow point of valve 1.

The map is written as JSON (:meth:`control.laws.valve.ValveMap.to_json`) with its
constants, units, fit residuals, raw points and provenance.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import datetime as dt
import json
import math
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm  # imported up front: not between activate() and a command

from control.clock import Clock, SimClock, WallClock
from control.laws.valve import (
    FLOW_UNITS,
    PUBLISHED_FESTO_MPYE_LF,
    ValveMap,
    map_from_points,
    rms_voltage_error,
)
from control.params.physical import KG_S_PER_SLPM, P_ATM_PA, U_CENTRE_V, U_MAX_V, U_MIN_V
from control.rig.base import Command, Rig, RigLostError

__all__ = [
    "CHARACTERIZED_MAP_PATH",
    "CSV_COLUMNS",
    "MIN_DP_KPA_DEFAULT",
    "RATIO_TOLERANCE",
    "CsvError",
    "Point",
    "SweepConfig",
    "SweepResult",
    "add_arguments",
    "load_valve_map",
    "main",
    "read_points_csv",
    "sweep_valve_bench",
]

#: The map characterized from the simulated valve bench (the simulated rig's default).
CHARACTERIZED_MAP_PATH = Path(__file__).resolve().parent.parent / "data" / "valve_map_sim.json"

#: Columns every points CSV must have.
CSV_COLUMNS = ("direction", "u_v", "p_chamber_kpa", "p_supply_kpa", "mdot_g_s")

#: Pressure ratios may exceed 1 by this much (transducer error at a vented chamber or
#: at a chamber that has reached supply); beyond it a point is not physical.
RATIO_TOLERANCE = 0.03

#: Points with less pressure drop than this across their valve are left out of the fit
#: and of the check, kPa: there the flow is set by the pressures, and the transducers'
#: errors (about 1.5 kPa each, physics.md) move the needed voltage by volts.
MIN_DP_KPA_DEFAULT = 20.0

#: One point: (direction, u_v, p_chamber_pa, p_supply_pa, mdot_kg_s).
Point = tuple[str, float, float, float, float]


class CsvError(ValueError):
    """A points CSV is malformed; the message names the file, line and column."""


def load_valve_map(name_or_path: str | Path) -> ValveMap:
    """A valve map by name (``"published"``, ``"characterized"``) or from a JSON file.

    Parameters
    ----------
    name_or_path
        ``"published"``: :data:`control.laws.valve.PUBLISHED_FESTO_MPYE_LF`;
        ``"characterized"``: the map fitted to the simulated valve bench
        (``control/data/valve_map_sim.json``); anything else: a path to a map JSON.

    Returns
    -------
    ValveMap
    """
    if name_or_path == "published":
        return PUBLISHED_FESTO_MPYE_LF
    path = CHARACTERIZED_MAP_PATH if name_or_path == "characterized" else Path(name_or_path)
    return ValveMap.from_json(path.read_text(encoding="utf-8"))


# --------------------------------------------------------------------------- CSV


def read_points_csv(path: str | Path) -> list[Point]:
    """Read and check a points CSV (columns :data:`CSV_COLUMNS`, any order, extra ignored).

    Raises
    ------
    CsvError
        With ``<file> line <n>, column '<name>': <what>`` for a missing column, a value
        that is not a finite number, ``u_v`` outside 0-10 V, a direction other than
        ``in``/``out`` or inconsistent with ``u_v``, a negative flow, or a pressure
        ratio outside physical bounds (non-positive pressures; ``p_c / p_supply`` above
        1 or, for outflow, ``p_atm / p_c`` above 1, each beyond
        :data:`RATIO_TOLERANCE`).
    """
    path = Path(path)
    name = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise CsvError(f"{name}: cannot read: {exc.strerror or exc}") from exc
    reader = csv.reader(text.splitlines())
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise CsvError(f"{name} line 1: empty file (expected a header)") from None
    for col in CSV_COLUMNS:
        if col not in header:
            raise CsvError(f"{name} line 1, column '{col}': missing column")
    index = {col: header.index(col) for col in CSV_COLUMNS}
    points: list[Point] = []
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not cell.strip() for cell in row):
            continue

        def where(col: str, line_no: int = line_no) -> str:
            return f"{name} line {line_no}, column '{col}'"

        if len(row) < len(header):
            missing = header[len(row)]
            raise CsvError(f"{where(missing)}: missing value")
        direction = row[index["direction"]].strip()
        if direction not in ("in", "out"):
            raise CsvError(f"{where('direction')}: must be 'in' or 'out', not {direction!r}")
        values: dict[str, float] = {}
        for col in CSV_COLUMNS[1:]:
            cell = row[index[col]].strip()
            try:
                value = float(cell)
            except ValueError:
                raise CsvError(f"{where(col)}: not a number: {cell!r}") from None
            if not math.isfinite(value):
                raise CsvError(f"{where(col)}: not a finite number: {cell!r}")
            values[col] = value
        u_v = values["u_v"]
        p_c = values["p_chamber_kpa"] * 1e3
        p_s = values["p_supply_kpa"] * 1e3
        mdot = values["mdot_g_s"]
        if not U_MIN_V <= u_v <= U_MAX_V:
            raise CsvError(f"{where('u_v')}: {u_v} V is outside 0-10 V")
        if direction == "in" and u_v < U_CENTRE_V:
            raise CsvError(f"{where('direction')}: 'in' needs u_v >= 5 V (got {u_v} V)")
        if direction == "out" and u_v > U_CENTRE_V:
            raise CsvError(f"{where('direction')}: 'out' needs u_v <= 5 V (got {u_v} V)")
        if mdot < 0.0:
            raise CsvError(f"{where('mdot_g_s')}: negative flow {mdot} (give the magnitude)")
        if p_s <= 0.0:
            raise CsvError(f"{where('p_supply_kpa')}: absolute pressure must be positive")
        if p_c <= 0.0:
            raise CsvError(f"{where('p_chamber_kpa')}: absolute pressure must be positive")
        if p_c / p_s > 1.0 + RATIO_TOLERANCE:
            raise CsvError(
                f"{where('p_chamber_kpa')}: p_c/p_supply = {p_c / p_s:.3f} is above 1 "
                "(chamber above supply; are the pressures absolute?)"
            )
        if direction == "out" and P_ATM_PA / p_c > 1.0 + RATIO_TOLERANCE:
            raise CsvError(
                f"{where('p_chamber_kpa')}: p_atm/p_c = {P_ATM_PA / p_c:.3f} is above 1 "
                "(outflow from a chamber below atmosphere; are the pressures absolute?)"
            )
        points.append((direction, u_v, p_c, p_s, mdot * 1e-3))
    if not points:
        raise CsvError(f"{name}: no data lines")
    return points


# --------------------------------------------------------------------------- sweep


@dataclass(frozen=True)
class SweepConfig:
    """Settings of the automated sweep of Fig. 7.

    Attributes
    ----------
    offsets_v
        Voltage offsets from 5 V stepped on both valves (valve 0 at ``5 + a``, valve 1
        at ``5 - b`` for every pair), V.
    sample_s
        Sampling period of the sweep, s.
    window_s
        Length of the window over which steadiness is judged and the point averaged, s.
    settle_min_s
        Wait after each step before steadiness is first judged, s.
    timeout_s
        Give up on a step (record nothing) after this long, s.
    p_rate_tol_pa_s
        Steady when the fitted pressure slope over the window is below this, Pa/s.
    flow_rate_tol_slpm_s
        ... and the fitted flow slope is below this, SLPM/s.
    flow_full_scale_slpm
        Flow-sensor full scale (AWM720P1: 200 SLPM); points within
        ``saturation_margin`` of it are dropped as saturated.
    saturation_margin
        Fraction of full scale.
    """

    offsets_v: tuple[float, ...] = tuple(np.round(np.geomspace(0.25, 5.0, 13), 4))
    sample_s: float = 0.001
    window_s: float = 0.4
    settle_min_s: float = 0.1
    timeout_s: float = 6.0
    p_rate_tol_pa_s: float = 1500.0
    flow_rate_tol_slpm_s: float = 3.0
    flow_full_scale_slpm: float = 200.0
    saturation_margin: float = 0.02

    @classmethod
    def quick(cls) -> SweepConfig:
        """A coarse, short sweep (tests, a first look)."""
        return cls(
            offsets_v=tuple(np.round(np.geomspace(0.3, 5.0, 7), 4)),
            window_s=0.2,
            settle_min_s=0.05,
            timeout_s=3.0,
            p_rate_tol_pa_s=3000.0,
            flow_rate_tol_slpm_s=6.0,
        )


@dataclass
class SweepResult:
    """What a sweep measured.

    Attributes
    ----------
    points
        Inflow and outflow points (see :func:`control.laws.valve.map_from_points`).
    steady
        Per step ``(u0_v, u1_v, p_chamber_pa, p_supply_pa, flow_slpm)`` kept.
    n_steps, n_saturated, n_timeout
        Steps taken, dropped for a saturated flow sensor, dropped for never settling.
    duration_s
        Rig time the sweep took, s.
    """

    points: list[Point]
    steady: list[tuple[float, float, float, float, float]]
    n_steps: int
    n_saturated: int
    n_timeout: int
    duration_s: float


def _slope(y: np.ndarray, dt_s: float) -> float:
    """Least-squares slope of evenly spaced samples, units of y per s."""
    n = y.shape[0]
    t = (np.arange(n) - 0.5 * (n - 1)) * dt_s
    return float(t @ (y - y.mean()) / (t @ t))


def sweep_valve_bench(
    rig: Rig,
    clock: Clock,
    config: SweepConfig | None = None,
    *,
    progress: bool = True,
) -> SweepResult:
    """Run the automated flow sweep of Fig. 7 on a valve bench through the Rig interface.

    The rig must be a valve bench (``info.kind == "valve_bench"``) in the ACTIVE state;
    valve 0 feeds the chamber from supply, valve 1 vents it through the flow sensor.
    Every step holds valve 0 at ``5 + a`` and valve 1 at ``5 - b``; the pressure and
    flow are sampled every ``sample_s`` (the command is re-sent each sample, so a
    bridge watchdog stays fed) until the fitted slopes of both over the last
    ``window_s`` fall below their tolerances; the window's means are the point. The
    grid is walked in a serpentine so that consecutive steps are close.

    Parameters
    ----------
    rig
        An ACTIVE valve bench.
    clock
        The clock the rig runs on (``SimClock`` for the simulated bench).
    config
        Sweep settings (default :class:`SweepConfig`).
    progress
        Show a tqdm progress bar on standard error.

    Returns
    -------
    SweepResult
    """

    cfg = config or SweepConfig()
    if rig.info.kind != "valve_bench":
        raise ValueError(f"the sweep needs a valve bench, not a rig of kind {rig.info.kind!r}")
    n_valves = rig.info.n_chambers
    if n_valves < 2:
        raise ValueError("a valve bench needs two valves")
    n_window = max(5, round(cfg.window_s / cfg.sample_s))
    n_min = max(n_window, round(cfg.settle_min_s / cfg.sample_s))
    n_max = max(n_min + 1, round(cfg.timeout_s / cfg.sample_s))
    sat_slpm = cfg.flow_full_scale_slpm * (1.0 - cfg.saturation_margin)

    offsets = list(cfg.offsets_v)
    steps = [
        (a, b) for i, a in enumerate(offsets) for b in (offsets if i % 2 == 0 else offsets[::-1])
    ]
    result = SweepResult([], [], 0, 0, 0, 0.0)
    p_buf = np.empty(n_max)
    f_buf = np.empty(n_max)
    s_buf = np.empty(n_max)
    t_start = clock.now()
    t_next = t_start
    seq = 0
    bar = tqdm(steps, desc="valve sweep", unit="step", disable=not progress, file=sys.stderr)
    for a, b in bar:
        u = np.full(n_valves, U_CENTRE_V)
        u[0] = U_CENTRE_V + a
        u[1] = U_CENTRE_V - b
        steady = False
        k = 0
        for k in range(n_max):
            seq += 1
            rig.write(Command(seq, u))
            t_next += cfg.sample_s
            clock.sleep_until(t_next)
            reading = rig.read()
            p_buf[k] = reading.p_chamber_pa[0]
            f_buf[k] = reading.flow_slpm
            s_buf[k] = reading.p_supply_pa
            n = k + 1
            if n >= n_min and n % 10 == 0:
                w = slice(n - n_window, n)
                if (
                    abs(_slope(p_buf[w], cfg.sample_s)) < cfg.p_rate_tol_pa_s
                    and abs(_slope(f_buf[w], cfg.sample_s)) < cfg.flow_rate_tol_slpm_s
                ):
                    steady = True
                    break
        result.n_steps += 1
        if not steady:
            result.n_timeout += 1
            continue
        n = k + 1
        w = slice(n - n_window, n)
        p_c, p_s, flow = float(p_buf[w].mean()), float(s_buf[w].mean()), float(f_buf[w].mean())
        if float(f_buf[w].max()) >= sat_slpm:
            result.n_saturated += 1
            continue
        mdot = max(flow, 0.0) * KG_S_PER_SLPM
        result.steady.append((float(u[0]), float(u[1]), p_c, p_s, flow))
        result.points.append(("in", float(u[0]), p_c, p_s, mdot))
        result.points.append(("out", float(u[1]), p_c, p_s, mdot))
    bar.close()
    result.duration_s = clock.now() - t_start
    return result


# --------------------------------------------------------------------------- command


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``pneuwrex characterize``."""
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--from-csv", metavar="TRAIN.csv", help="fit points from a CSV file")
    src.add_argument("--rig", metavar="RIG", help="sweep a valve bench: 'sim' or udp://host:port")
    parser.add_argument("--check-csv", metavar="TEST.csv", help="held-out points to check")
    parser.add_argument("--out", metavar="MAP.json", required=True, help="where to write")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated bench")
    parser.add_argument("--quick", action="store_true", help="a coarse, short sweep")
    parser.add_argument(
        "--flow-unit-in", default="g/s", choices=sorted(FLOW_UNITS), help="unit of eq. 20"
    )
    parser.add_argument(
        "--flow-unit-out", default="SLPM", choices=sorted(FLOW_UNITS), help="unit of eq. 24"
    )
    parser.add_argument(
        "--min-dp-kpa",
        type=float,
        default=MIN_DP_KPA_DEFAULT,
        help="leave out points with less pressure drop across the valve (default %(default)s)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _open_rig(spec: str, seed: int) -> tuple[Rig, Clock]:
    """The rig named on the command line and the clock it runs on."""
    if spec == "sim":
        from control.rig.sim import ValveBench

        clock: Clock = SimClock()
        return ValveBench(clock, config=None, seed=seed), clock
    if spec.startswith("udp://"):
        from control.rig.udp import UdpRig

        host, _, port = spec.removeprefix("udp://").rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"expected udp://host:port, got {spec!r}")
        clock = WallClock(spin_s=0.0003)  # a short spin: the host must not hog a core
        return UdpRig(host, int(port), clock=clock), clock
    raise ValueError(f"unknown rig {spec!r} (expected 'sim' or udp://host:port)")


def _release(rig: Rig) -> None:
    """Safe state and close, even on a rig that has stopped answering."""
    try:
        rig.deactivate()
    except Exception:
        # A lost rig may refuse the lifecycle call; still try to vent (a real bridge's
        # watchdog vents on its own once the host falls silent).
        with contextlib.suppress(Exception):
            rig.safe_state()
    with contextlib.suppress(Exception):
        rig.close()


def _points_json(points: Sequence[Point]) -> list[list[Any]]:
    return [[d, u, p_c, p_s, m] for d, u, p_c, p_s, m in points]


def main(args: argparse.Namespace) -> int:
    """Run ``pneuwrex characterize``; 0 on success, 2 on bad input, 1 on a rig failure."""
    command = "pneuwrex characterize " + " ".join(
        shlex.quote(a) for a in getattr(args, "argv", None) or _argv_of(args)
    )
    provenance: dict[str, Any] = {
        "command": command,
        "created_utc": dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat(),
    }
    try:
        if args.from_csv:
            points = read_points_csv(args.from_csv)
            provenance["source"] = f"csv:{args.from_csv}"
            sweep_info: dict[str, Any] = {}
        else:
            rig, clock = _open_rig(args.rig, args.seed)
            cfg = SweepConfig.quick() if args.quick else SweepConfig()
            try:
                rig.configure()
                rig.activate()
                sweep = sweep_valve_bench(rig, clock, cfg, progress=not args.no_progress)
            except (RigLostError, RuntimeError, OSError) as exc:
                print(f"pneuwrex characterize: rig failure: {exc}", file=sys.stderr)
                return 1
            finally:
                _release(rig)
            points = sweep.points
            provenance["source"] = f"rig:{args.rig}"
            provenance["rig"] = rig.info.name
            sweep_info = {
                "offsets_v": list(cfg.offsets_v),
                "n_steps": sweep.n_steps,
                "n_saturated": sweep.n_saturated,
                "n_timeout": sweep.n_timeout,
                "duration_s": sweep.duration_s,
            }
        check = read_points_csv(args.check_csv) if args.check_csv else None
        vmap, report = map_from_points(
            points,
            name=f"characterized: {provenance['source']}",
            flow_unit_in=args.flow_unit_in,
            flow_unit_out=args.flow_unit_out,
            min_dp_pa=args.min_dp_kpa * 1e3,
        )
        check_rms = (
            rms_voltage_error(vmap, check, args.min_dp_kpa * 1e3) if check is not None else None
        )
    except (CsvError, ValueError) as exc:
        print(f"pneuwrex characterize: {exc}", file=sys.stderr)
        return 2
    summary: dict[str, Any] = {
        "out": str(args.out),
        "n_points": len(points),
        "rms_v": report["rms_v"],
        "rms_v_in": report["in"]["rms_v"],
        "rms_v_out": report["out"]["rms_v"],
        "converged": bool(report["in"]["converged"] and report["out"]["converged"]),
        "n_excluded": report["in"]["n_excluded"] + report["out"]["n_excluded"],
    }
    metadata: dict[str, Any] = {"provenance": provenance, "fit": report}
    if sweep_info:
        metadata["sweep"] = sweep_info
        summary.update(
            {k: sweep_info[k] for k in ("n_steps", "n_saturated", "n_timeout", "duration_s")}
        )
    if check is not None:
        metadata["check"] = {"csv": str(args.check_csv), "n_points": len(check)}
        metadata["check_rms_v"] = check_rms
        summary["check_rms_v"] = check_rms
    metadata["points_columns"] = ["direction", "u_v", "p_chamber_pa", "p_supply_pa", "mdot_kg_s"]
    metadata["points"] = _points_json(points)
    vmap = ValveMap(
        name=vmap.name,
        inflow=vmap.inflow,
        outflow=vmap.outflow,
        p_exhaust_pa=vmap.p_exhaust_pa,
        ratio_max=vmap.ratio_max,
        metadata=metadata,
    )
    Path(args.out).write_text(vmap.to_json() + "\n", encoding="utf-8")
    print(json.dumps(summary))
    return 0


def _argv_of(args: argparse.Namespace) -> list[str]:
    """Rebuild the command line from parsed arguments (for the provenance record)."""
    out: list[str] = []
    if args.from_csv:
        out += ["--from-csv", str(args.from_csv)]
    else:
        out += ["--rig", str(args.rig), "--seed", str(args.seed)]
        if args.quick:
            out.append("--quick")
    if args.check_csv:
        out += ["--check-csv", str(args.check_csv)]
    if args.flow_unit_in != "g/s":
        out += ["--flow-unit-in", args.flow_unit_in]
    if args.flow_unit_out != "SLPM":
        out += ["--flow-unit-out", args.flow_unit_out]
    if args.min_dp_kpa != MIN_DP_KPA_DEFAULT:
        out += ["--min-dp-kpa", f"{args.min_dp_kpa:g}"]
    out += ["--out", str(args.out)]
    return out
