"""``pneuwrex reproduce``: every experiment of section 4, the claims, figures and a report.

:func:`reproduce` runs the shipped scenarios (``control/experiments/scenarios``) with the
variations each figure needs (estimator, smoothing, frequency, arm on or off), checks
every claim of the paper (issue 5, "Must show") against what was measured, and writes
into the output directory:

- ``fig10.png`` ... ``fig15.png``, ``leakage.png``: laid out like the paper's figures;
- ``metrics.json``: every run's metrics, the claims, the harsher-rig sweep, timings;
- ``report.md``: a table "the paper says / we measured / held or not".

``--quick`` shortens every run and drops frequencies and the harsher-rig sweep.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from control.experiments.scenario import Scenario, load_scenario
from control.runtime.api import json_safe

__all__ = ["Claim", "Plan", "add_arguments", "jsonable", "main", "plan", "reproduce"]


#: Plain JSON values (the runtime's own converter): arrays to lists, NaN and infinities
#: to ``None``.
jsonable = json_safe


@dataclass(frozen=True)
class Claim:
    """One row of the report: what the paper (or issue 5) says and what we measured."""

    experiment: str
    paper: str
    measured: str
    held: bool | None  #: None: reported, nothing to hold

    def as_dict(self) -> dict[str, Any]:
        return {"experiment": self.experiment, "paper": self.paper,
                "measured": self.measured, "held": self.held}


@dataclass(frozen=True)
class Plan:
    """Durations and frequencies of one reproduction (full or quick)."""

    quick: bool
    osc_s: float
    effort_s: float
    force_s: float
    fig12_hz: tuple[float, ...]
    fig13_hz: tuple[float, ...]
    sine_s: float
    sine_hz: tuple[float, ...]
    minjerk_s: float
    hold_s: float
    reach_s: float
    zero_force_s: float
    harsh: bool
    harsh_s: float


def plan(quick: bool) -> Plan:
    """The full plan (the paper's durations) or the quick one (about a minute)."""
    if quick:
        return Plan(True, 4.0, 8.0, 2.0, (1.0, 2.0, 4.0), (1.0, 4.0, 20.0, 40.0), 15.0,
                    (0.5, 1.0, 2.0), 40.0, 8.0, 30.0, 5.0, False, 0.0)
    return Plan(False, 10.0, 20.0, 4.0, (1.0, 2.0, 4.0), (1.0, 2.0, 4.0, 10.0, 20.0, 40.0),
                90.0, (0.5, 1.0, 2.0), 90.0, 20.0, 300.0, 10.0, True, 30.0)


def _base(name: str) -> Scenario:
    from control.experiments import scenarios_dir

    return load_scenario(scenarios_dir() / f"{name}.toml")


def _trips(m: dict[str, Any]) -> str:
    """", 1 trip (hand_speed at 41.2 s)" or "" when the supervisor never tripped."""
    n = int(m.get("supervisor_trips", 0))
    if not n:
        return ""
    rules = ", ".join(str(r) for r in m.get("trip_rules", []))
    at = m.get("first_trip_s")
    when = f" at {at:.1f} s" if isinstance(at, float) else ""
    return f"; {n} trip{'s' if n > 1 else ''} ({rules}{when})"


def _fmt_mm(v: float) -> str:
    return f"{v * 1e3:.2f} mm"


def _fmt_bias(m: dict[str, Any]) -> str:
    """The mean offset of the controller's estimate from the true hand, x, y, z in mm."""
    b = [v * 1e3 for v in m["estimate_bias_m"]]
    return f"({b[0]:.1f}, {b[1]:.1f}, {b[2]:.1f}) mm, length {math.hypot(*b):.1f} mm"


def _measured_claim(title: str, m: dict[str, Any],
                    held: Callable[[float, float], bool]) -> Claim:
    """``title``'s claim judged again on the controller's own estimate against the
    reference (what the paper could measure with its sensors, like the leakage rows);
    ``held(last, first)`` takes the last- and first-window RMS errors, m."""
    mf, ml = m["rms_measured_error_first_m"], m["rms_measured_error_last_m"]
    return Claim(f"{title}, measured", "the same on the error the controller measures "
                 "(its estimate against the reference)",
                 f"last {_fmt_mm(ml)}, first {_fmt_mm(mf)} (ratio {ml / mf:.2f}); estimate "
                 f"bias {_fmt_bias(m)}{_trips(m)}",
                 bool(held(ml, mf) and m["supervisor_trips"] == 0))


def _run_job(job: tuple[str, Scenario, bool]) -> tuple[str, Any, float]:
    """Run one job (in a worker process or here); the result loses its series unless kept."""
    from control.experiments.runner import run_scenario

    key, scenario, keep = job
    t0 = time.perf_counter()
    try:
        r = run_scenario(scenario)
    except Exception as exc:  # reported in the table, the other runs go on
        return key, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0
    if not keep:
        r.series = {}
    return key, r, time.perf_counter() - t0


class _Runner:
    """Runs every job of a plan, in worker processes when asked, with one progress bar."""

    def __init__(self, total: int, progress: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="run", desc="reproduce", disable=not progress,
                        file=sys.stderr)
        self.metrics: dict[str, dict[str, Any]] = {}
        self.wall: dict[str, float] = {}
        self.results: dict[str, Any] = {}

    def _store(self, key: str, r: Any, wall: float) -> None:
        self.results[key] = r
        self.wall[key] = wall
        if not isinstance(r, str):
            self.metrics[key] = r.metrics
        self.bar.set_postfix_str(key)
        self.bar.update(1)

    def run_all(self, jobs: list[tuple[str, Scenario, bool]], workers: int) -> None:
        """Run ``jobs``; longest first when they go to a pool of ``workers`` processes."""
        if workers <= 1:
            for job in jobs:
                self._store(*_run_job(job))
            return
        import concurrent.futures as cf
        import multiprocessing as mp

        order = sorted(jobs, key=lambda j: -float(j[1].run["duration_s"]))
        ctx = mp.get_context("spawn")  # no fork of a process holding numba threads
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            for fut in cf.as_completed([pool.submit(_run_job, j) for j in order]):
                self._store(*fut.result())

    def get(self, key: str):
        """A finished run; raises with the run's error when it failed."""
        r = self.results[key]
        if isinstance(r, str):
            raise RuntimeError(f"run {key} failed: {r}")
        return r

    def close(self) -> None:
        self.bar.close()


def _jobs(p: Plan) -> list[tuple[str, Scenario, bool]]:
    """Every run of a plan: ``(key, scenario, keep the series for a figure)``."""
    jobs: list[tuple[str, Scenario, bool]] = []
    jobs.append(("fig10", _base("fig10_oscillate").replace(run={"duration_s": p.osc_s}), True))
    base = _base("fig11_effort").replace(run={"duration_s": p.effort_s})
    for est in ("kalman", "butterworth"):
        jobs.append((f"fig11_{est}", base.replace(controller={"estimator": est}), True))
        jobs.append((f"fig11_{est}{PAPER_LAW}", base.replace(
            controller={"estimator": est, **PAPER_LAW_GAINS}), False))
    base = _base("fig12_force_smoothing").replace(run={"duration_s": p.force_s})
    for f in p.fig12_hz:
        for on in (False, True):
            jobs.append((_fig12_key(f, on), base.replace(task={"frequency_hz": f},
                                                         controller={"smoothing": on}), True))
    base = _base("fig13_force_response")
    for f in p.fig13_hz:
        if f not in p.fig12_hz:
            dur = max(p.force_s / 2, 20.0 / f) if f >= 10 else p.force_s
            jobs.append((f"fig13_{f:g}hz", base.replace(task={"frequency_hz": f},
                                                       run={"duration_s": dur}), True))
    for f in (20.0, 40.0):
        if f in p.fig13_hz:
            for suffix, gains, _title, _paper in FIG13_VARIANTS:
                jobs.append((f"fig13_{f:g}hz{suffix}", base.replace(
                    task={"frequency_hz": f},
                    run={"duration_s": max(p.force_s / 2, 20.0 / f)}, controller=gains), False))
    # Figs. 14 and 15 start from the device+arm prior; the full plan runs them again
    # from a_hat = 0, the paper's start (no figure kept).
    starts = ("", FROM_ZERO) if not p.quick else ("",)
    base = _base("fig14_position_sine").replace(run={"duration_s": p.sine_s})
    for start in starts:
        for f in p.sine_hz:
            jobs.append((f"fig14_{f:g}hz{start}", _start(base, start).replace(
                task={"frequency_hz": f}), not start))
    base = _base("fig15_min_jerk").replace(run={"duration_s": p.minjerk_s})
    for start in starts:
        for attached, _ in FIG15_RUNS:
            jobs.append((_fig15_key(attached) + start,
                         _start(base, start).replace(patient={"attached": attached}),
                         not start))
    base = _base("leakage_hold").replace(run={"duration_s": p.hold_s})
    for on in (True, False):
        jobs.append((f"leak_adaptation_{'on' if on else 'off'}",
                     base.replace(controller={"leak_adaptation": on}), True))
    jobs.append(("compliance_push", _base("compliance_push"), False))
    jobs.append(("impairment_map",
                 _base("impairment_map").replace(run={"duration_s": p.reach_s}), False))
    # The same patient starting from the device's own map alone: the arm-weight prior
    # (not in the paper) adds support the adaptation must first unlearn.
    jobs.append(("impairment_map_device_prior", _base("impairment_map").replace(
        run={"duration_s": p.reach_s}, controller={"prior": "device"}), False))
    jobs.append(("zero_force",
                 _base("zero_force").replace(run={"duration_s": p.zero_force_s}), False))
    if p.harsh:
        base = _base("fig14_position_sine").replace(run={"duration_s": p.harsh_s},
                                                    task={"frequency_hz": 1.0})
        for pname, (table, levels) in HARSH_LEVELS.items():
            for lv in levels:
                changes: dict[str, Any] = {table: {pname: lv}}
                if table == "patient":
                    changes[table]["attached"] = True
                jobs.append((_harsh_key(pname, lv), base.replace(**changes), False))
    return jobs


#: Key suffix of the runs whose adaptive weights start at zero, as in the paper, and
#: what their rows add to the claim.
FROM_ZERO = "_from_zero"
FROM_ZERO_NOTE = " (a_hat starting at zero, the paper's start)"
#: Key suffix of the runs with the paper's force law: the controller's two additions to
#: it (the pressure pre-filter, the exhaust hand-over) switched off.
PAPER_LAW = "_paper_law"
PAPER_LAW_GAINS = {"p_filter_hz": 0.0, "exhaust_handover": 0.0}
PAPER_LAW_NOTE = " (the paper's force law: raw pressures, eq. (13) as printed)"
#: Fig. 13's fast sines run again (key suffix, controller keys, row title, claim): with a
#: higher floor f_0 (eq. 13: a chamber exhausts only as fast as its pressure above
#: atmosphere drives it), and with the paper's force law.
FIG13_VARIANTS = (
    ("_p0_50kpa", {"p0_margin_kpa": 50.0}, "f_0 at 50 kPa",
     "the same bounds with chambers kept 50 kPa above atmosphere (the default is 10 kPa)"),
    (PAPER_LAW, PAPER_LAW_GAINS, "the paper's force law", f"the same bounds{PAPER_LAW_NOTE}"),
)
#: Fig. 15's two runs: the patient's arm attached or not, and their labels.
FIG15_RUNS = ((False, "orthosis only"), (True, "with a relaxed arm"))


def _start(s: Scenario, start: str) -> Scenario:
    """``s`` as it is, or with a_hat starting at zero for the ``FROM_ZERO`` runs."""
    return s.replace(controller={"prior": "none"}) if start == FROM_ZERO else s


def _fig15_key(attached: bool) -> str:
    return f"fig15_{'arm' if attached else 'no_arm'}"


def _fig12_key(f: float, on: bool) -> str:
    return f"fig12_{f:g}hz_{'smoothing' if on else 'no_smoothing'}"


def _harsh_key(pname: str, level: float) -> str:
    return f"harsh_{pname}_{level:g}"


def reproduce(out_dir: Path, quick: bool = False, progress: bool = True,
              workers: int = 1) -> dict[str, Any]:
    """Run every experiment, check the claims, write figures, ``metrics.json``, ``report.md``.

    Parameters
    ----------
    out_dir
        Output directory (created).
    quick
        Shorter runs, fewer frequencies, no harsher-rig sweep.
    progress
        A tqdm bar over the runs on standard error.
    workers
        Worker processes for the runs (1: all in this process).

    Returns
    -------
    dict
        What ``metrics.json`` holds.
    """
    from control.experiments import figures as fg
    from control.experiments.runner import LEAD_IN_S

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    p = plan(quick)
    t_start = time.perf_counter()
    jobs = _jobs(p)
    R = _Runner(len(jobs) + 1, progress)  # + the valve characterization
    R.run_all(jobs, workers)
    claims: list[Claim] = []
    figs: dict[str, str] = {}
    errors: dict[str, str] = {}

    def guarded(name: str, fn: Callable[[], None]) -> None:
        """One experiment; a crash is reported, not fatal, so the others still run."""
        try:
            fn()
        except Exception as exc:  # the report must say what broke
            errors[name] = f"{type(exc).__name__}: {exc}"
            claims.append(Claim(name, "(experiment did not run)", errors[name], False))

    # ---------------------------------------------------------------- Fig. 10
    def exp_fig10() -> None:
        r = R.get("fig10")
        figs["fig10"] = str(fg.fig10(r, out_dir / "fig10.png"))
        k, b = r.metrics["kalman"], r.metrics["butterworth"]
        for q, unit, scale in (("position_noise_m", "mm", 1e3),
                               ("velocity_noise_m_s", "mm/s", 1e3),
                               ("position_lag_ms", "ms", 1.0), ("velocity_lag_ms", "ms", 1.0)):
            claims.append(Claim(
                "Fig. 10", f"Kalman {q} below Butterworth's",
                f"Kalman {k[q] * scale:.3g} {unit}, Butterworth {b[q] * scale:.3g} {unit}, "
                f"raw {r.metrics['raw'][q] * scale:.3g} {unit}",
                bool(k[q] < b[q])))

    # ---------------------------------------------------------------- Fig. 11
    def exp_fig11() -> None:
        rk, rb = R.get("fig11_kalman"), R.get("fig11_butterworth")
        figs["fig11"] = str(fg.fig11(rb, rk, out_dir / "fig11.png"))
        for title, note, suffix in (("Fig. 11", "", ""),
                                    ("Fig. 11, the paper's force law", PAPER_LAW_NOTE,
                                     PAPER_LAW)):
            ek = R.get(f"fig11_kalman{suffix}").metrics["control_effort_v_s"]
            eb = R.get(f"fig11_butterworth{suffix}").metrics["control_effort_v_s"]
            claims.append(Claim(title, "control effort with Kalman at most half of that with "
                                f"Butterworth{note}",
                                f"{ek:.1f} V/s vs {eb:.1f} V/s (ratio {ek / eb:.2f})",
                                bool(ek <= 0.5 * eb)))

    # ---------------------------------------------------------------- Figs. 12 and 13
    force_runs: dict[tuple[float, bool], Any] = {}

    def exp_fig12() -> None:
        for f in p.fig12_hz:
            for on in (False, True):
                force_runs[(f, on)] = R.get(_fig12_key(f, on))
        areas = None
        try:
            from control.rig.sim.params import BenchConfig

            bc = BenchConfig()
            a_A = math.pi / 4 * bc.bore_m**2
            areas = (a_A, a_A - math.pi / 4 * bc.rod_m**2)
        except ImportError:  # pragma: no cover
            pass
        figs["fig12"] = str(fg.fig12([force_runs[(f, False)] for f in p.fig12_hz],
                                     [force_runs[(f, True)] for f in p.fig12_hz], p.fig12_hz,
                                     out_dir / "fig12.png", areas))
        for f in p.fig12_hz:
            zon = force_runs[(f, True)].metrics["zero_crossing_error_n"]
            zoff = force_runs[(f, False)].metrics["zero_crossing_error_n"]
            claims.append(Claim("Fig. 12", f"smoothing lowers the force error near zero "
                                f"crossings at {f:g} Hz",
                                f"{zon:.2f} N with, {zoff:.2f} N without", bool(zon < zoff)))

    def exp_fig13() -> None:
        runs = []
        for f in p.fig13_hz:
            r = (R.get(_fig12_key(f, True)) if f in p.fig12_hz
                 else R.get(f"fig13_{f:g}hz"))
            runs.append(r)
            m = r.metrics
            ok = 0.8 <= m["amplitude_ratio"] <= 1.2 and m["phase_lag_deg"] <= 45.0
            paper = ("50 N p-p tracked: amplitude ratio 0.8-1.2, phase lag <= 45 deg"
                     if f <= 20 else "(our goal, beyond the paper's 20 Hz) same bounds")
            claims.append(Claim(f"Fig. 13, {f:g} Hz", paper,
                                f"ratio {m['amplitude_ratio']:.2f}, lag "
                                f"{m['phase_lag_deg']:.1f} deg, RMS error "
                                f"{m['rms_force_error_n']:.2f} N", bool(ok)))
        for f in (20.0, 40.0):
            for suffix, _gains, title, paper in FIG13_VARIANTS:
                if f"fig13_{f:g}hz{suffix}" not in R.results:
                    continue
                m = R.get(f"fig13_{f:g}hz{suffix}").metrics
                ok = 0.8 <= m["amplitude_ratio"] <= 1.2 and m["phase_lag_deg"] <= 45.0
                claims.append(Claim(f"Fig. 13, {f:g} Hz, {title}", paper,
                                    f"ratio {m['amplitude_ratio']:.2f}, lag "
                                    f"{m['phase_lag_deg']:.1f} deg, RMS error "
                                    f"{m['rms_force_error_n']:.2f} N", bool(ok)))
        figs["fig13"] = str(fg.fig13(runs, p.fig13_hz, out_dir / "fig13.png"))

    # ---------------------------------------------------------------- Fig. 14
    def exp_fig14() -> None:
        runs = []
        for f in p.sine_hz:
            r = R.get(f"fig14_{f:g}hz")
            runs.append(r)
            fig14_claims(f"Fig. 14, {f:g} Hz", r.metrics, f == 2.0)
        for f in p.sine_hz:
            if f"fig14_{f:g}hz{FROM_ZERO}" in R.results:
                fig14_claims(f"Fig. 14, {f:g} Hz, a_hat from 0",
                             R.get(f"fig14_{f:g}hz{FROM_ZERO}").metrics, False,
                             FROM_ZERO_NOTE)
        figs["fig14"] = str(fg.fig14(runs, p.sine_hz, out_dir / "fig14.png", LEAD_IN_S))
        for r in runs:
            r.series = {}

    def fig14_claims(title: str, m: dict[str, Any], five_mm: bool, note: str = "") -> None:
        first, last = m["rms_error_first_m"], m["rms_error_last_m"]
        claims.append(Claim(title, "last-2-s RMS error at most a third of the first-10-s "
                            f"error{note}",
                            f"last {_fmt_mm(last)}, first {_fmt_mm(first)} "
                            f"(ratio {last / first:.2f}){_trips(m)}",
                            bool(last <= first / 3 and m["supervisor_trips"] == 0)))
        if five_mm:
            claims.append(Claim(title, "last-2-s RMS error at most 5 mm", _fmt_mm(last),
                                bool(last <= 0.005)))
        if not note:  # the variants are judged on the truth alone
            claims.append(_measured_claim(title, m, lambda last, first: last <= first / 3))

    # ---------------------------------------------------------------- Fig. 15
    def exp_fig15() -> None:
        runs = []
        for attached, label in FIG15_RUNS:
            r = R.get(_fig15_key(attached))
            runs.append(r)
            fig15_claims(f"Fig. 15, {label}", r.metrics)
        for attached, label in FIG15_RUNS:
            key = _fig15_key(attached) + FROM_ZERO
            if key in R.results:
                fig15_claims(f"Fig. 15, {label}, a_hat from 0", R.get(key).metrics,
                             FROM_ZERO_NOTE)
        figs["fig15"] = str(fg.fig15(runs, [label for _, label in FIG15_RUNS],
                                     out_dir / "fig15.png", LEAD_IN_S))
        for r in runs:
            r.series = {}

    def fig15_claims(title: str, m: dict[str, Any], note: str = "") -> None:
        def held(last: float, first: float) -> bool:
            return last <= 0.01 and last <= 0.5 * first

        first, last = m["rms_error_first_m"], m["rms_error_last_m"]
        claims.append(Claim(title, "last-20-s RMS error at most 1 cm and well below (at most "
                            f"half) the first-20-s error{note}",
                            f"last {_fmt_mm(last)}, first {_fmt_mm(first)} (ratio "
                            f"{last / first:.2f}), max last "
                            f"{_fmt_mm(m['max_error_last_m'])}{_trips(m)}",
                            bool(held(last, first) and m["supervisor_trips"] == 0)))
        if not note:
            claims.append(_measured_claim(title, m, held))

    # ---------------------------------------------------------------- leakage
    def exp_leak() -> None:
        on, off = R.get("leak_adaptation_on"), R.get("leak_adaptation_off")
        figs["leakage"] = str(fg.fig_leak({"adaptation on": on, "adaptation off": off},
                                          out_dir / "leakage.png"))
        e_on, e_off = on.metrics["mean_force_error_n"], off.metrics["mean_force_error_n"]
        m_on = on.metrics["mean_measured_force_error_n"]
        m_off = off.metrics["mean_measured_force_error_n"]
        claims.append(Claim("Leakage", "with adaptation the held force's mean error (last 5 s, "
                            "true rod force) is at most 0.5 N",
                            f"{e_on:.3f} N (leak_scale {on.scenario.rig['leak_scale']:g}; l_hat "
                            f"{on.metrics['leak_estimates_kg_s']} kg/s)", bool(e_on <= 0.5)))
        claims.append(Claim("Leakage", "the same on the force the controller measures from its "
                            "pressure sensors (what eq. 18 acts on)", f"{m_on:.3f} N",
                            bool(m_on <= 0.5)))
        claims.append(Claim("Leakage", "without adaptation a bias remains (> 0.5 N and more "
                            "than twice the adapted error, true force)",
                            f"{e_off:.3f} N", bool(e_off > 0.5 and e_off > 2 * e_on)))
        claims.append(Claim("Leakage", "the same on the force the controller measures",
                            f"{m_off:.3f} N", bool(m_off > 0.5 and m_off > 2 * m_on)))

    # ---------------------------------------------------------------- valve map
    def exp_valve() -> None:
        R.bar.set_postfix_str("valve")
        t0 = time.perf_counter()
        m = _valve_characterization(quick)
        R.wall["valve_characterization"] = time.perf_counter() - t0
        R.metrics["valve_characterization"] = m
        R.bar.update(1)
        claims.append(Claim("Valve map (section 3.4)", "eqs. 20-25 fitted to the Fig. 7 "
                            "sweep (no number in the paper)",
                            f"fit residual {m['fit_rms_v']:.3f} V over {m['n_points']} points, "
                            f"held-out {m['held_out_rms_v']:.3f} V over "
                            f"{m['n_held_out']} points", None))

    # ---------------------------------------------------------------- compliance
    def exp_push() -> None:
        r = R.get("compliance_push")
        m = r.metrics
        k = m["effective_stiffness_n_m"]
        claims.append(Claim("Compliance (section 2.2)", "effective stiffness 109 N/m: a push "
                            "equal to the arm's weight (40 N) displaces about 37 cm "
                            "(compared within +/-50 %)",
                            f"{m['displacement_m'] * 100:.1f} cm for {m['push_n']:.0f} N, "
                            f"{k:.0f} N/m{_trips(m)}",
                            bool(109 / 1.5 <= k <= 109 * 1.5 and m["supervisor_trips"] == 0)))

    # ---------------------------------------------------------------- impairment map
    def exp_reach() -> None:
        r = R.get("impairment_map")
        m = r.metrics
        claims.append(Claim("Impairment map", f"after 5 min of reaching (gravity weakness) "
                            f"map_correlation >= 0.8 (ran {p.reach_s:g} s)",
                            f"correlation {m['map_correlation']:.2f}, RMSE "
                            f"{m['map_rmse_n']:.1f} N (after an offset of "
                            f"{m['map_offset_n']:.1f} N) over {m['map_centres']} centres, "
                            f"deficit range {m['deficit_range_n']:.1f} N; "
                            f"{m['targets_reached']}/{m['targets_shown']} targets{_trips(m)}",
                            bool(m["map_correlation"] >= 0.8)))
        r = R.get("impairment_map_device_prior")
        if r is not None:
            m = r.metrics
            claims.append(Claim("Impairment map, device prior only",
                                "the same, a_hat starting from the device's own map "
                                "(no arm-weight prior)",
                                f"correlation {m['map_correlation']:.2f}, RMSE "
                                f"{m['map_rmse_n']:.1f} N over {m['map_centres']} centres; "
                                f"{m['targets_reached']}/{m['targets_shown']} "
                                f"targets{_trips(m)}",
                                bool(m["map_correlation"] >= 0.8)))

    def exp_zero_force() -> None:
        r = R.get("zero_force")
        m = r.metrics
        claims.append(Claim("Zero force (transparency)", "(no number in the paper)",
                            f"backdrive force RMS {m['backdrive_force_rms_n']:.1f} N, max "
                            f"{m['backdrive_force_max_n']:.1f} N", None))

    for name, fn in (("Fig. 10", exp_fig10), ("Fig. 11", exp_fig11), ("Fig. 12", exp_fig12),
                     ("Fig. 13", exp_fig13), ("Fig. 14", exp_fig14), ("Fig. 15", exp_fig15),
                     ("Leakage", exp_leak), ("Valve map", exp_valve),
                     ("Compliance", exp_push), ("Impairment map", exp_reach),
                     ("Zero force", exp_zero_force)):
        guarded(name, fn)

    harsh: dict[str, Any] = {}
    if p.harsh:
        guarded("Harsher rigs", lambda: harsh.update(_harsh_sweep(R, p)))
        for pname, h in harsh.items():
            claims.append(Claim("Harsher rig", f"claims hold as {pname} grows",
                                h["summary"], None))

    trips = sum(int(m.get("supervisor_trips", 0)) for k, m in R.metrics.items()
                if isinstance(m, dict) and not k.startswith("harsh"))
    claims.append(Claim("Stability", "the controller stays within its limits on the default "
                        "rig (no supervisor trip in any experiment)", f"{trips} trips",
                        trips == 0))
    R.close()
    total = time.perf_counter() - t_start
    budget = 60.0 if quick else 600.0
    claims.append(Claim("Run time", f"{'--quick' if quick else 'the whole reproduce'} takes "
                        f"at most {budget:g} s", f"{total:.0f} s", bool(total <= budget)))
    result = {
        "quick": quick,
        "total_wall_s": total,
        "experiments": R.metrics,
        "wall_s": R.wall,
        "claims": [c.as_dict() for c in claims],
        "harsh": harsh,
        "figures": figs,
        "errors": errors,
    }
    (out_dir / "metrics.json").write_text(json.dumps(jsonable(result), indent=2) + "\n",
                                          encoding="utf-8")
    (out_dir / "report.md").write_text(_report_md(result, claims), encoding="utf-8")
    return result


def _valve_characterization(quick: bool) -> dict[str, Any]:
    """Fig. 7 sweep on the simulated valve bench: fit, then a held-out sweep between."""
    from control.clock import SimClock
    from control.laws.valve import map_from_points, rms_voltage_error
    from control.rig.characterize import SweepConfig, sweep_valve_bench
    from control.rig.sim import SimConfig, ValveBench

    train_cfg = SweepConfig.quick()
    offs = np.asarray(train_cfg.offsets_v)
    mid = tuple(np.round(np.sqrt(offs[:-1] * offs[1:]), 4))  # between the training steps
    if quick:
        mid = mid[::2]
    test_cfg = SweepConfig(offsets_v=mid, window_s=train_cfg.window_s,
                           settle_min_s=train_cfg.settle_min_s, timeout_s=train_cfg.timeout_s,
                           p_rate_tol_pa_s=train_cfg.p_rate_tol_pa_s,
                           flow_rate_tol_slpm_s=train_cfg.flow_rate_tol_slpm_s)
    out: dict[str, Any] = {}
    sweeps = {}
    for label, cfg in (("train", train_cfg), ("test", test_cfg)):
        clock = SimClock()
        rig = ValveBench(clock, SimConfig(), seed=0)
        rig.configure()
        rig.activate()
        try:
            sweeps[label] = sweep_valve_bench(rig, clock, cfg, progress=False)
        finally:
            rig.deactivate()
            rig.close()
    min_dp = 20e3
    vmap, fit = map_from_points(sweeps["train"].points, min_dp_pa=min_dp)
    out["fit_rms_v"] = float(fit["rms_v"])
    out["n_points"] = len(sweeps["train"].points)
    out["held_out_rms_v"] = rms_voltage_error(vmap, sweeps["test"].points, min_dp)
    out["n_held_out"] = len(sweeps["test"].points)
    out["min_dp_kpa"] = min_dp / 1e3
    out["sweep_sim_s"] = sweeps["train"].duration_s + sweeps["test"].duration_s
    return out


#: Harsher-rig sweep: parameter -> (table, levels, attached arm).
HARSH_LEVELS: dict[str, tuple[str, tuple[float, ...]]] = {
    "leak_scale": ("rig", (2.0, 3.0, 10.0)),
    "sensor_noise_scale": ("rig", (3.0, 10.0, 30.0)),
    "tube_length_m": ("rig", (3.0, 6.0, 12.0)),
    "arm_weight_n": ("patient", (20.0, 40.0, 60.0)),
}


def _harsh_ok(m: dict[str, Any]) -> tuple[bool, str]:
    """Stable (no trip) and the last-2-s RMS error at most 5 mm: the Fig. 14 claims the
    default rig meets at 1 Hz (the ratio to the first 10 s is reported, not judged,
    because the default rig already misses the paper's third)."""
    first, last = m["rms_error_first_m"], m["rms_error_last_m"]
    ok = m["supervisor_trips"] == 0 and last <= 0.005
    why = f"last-2-s {last * 1e3:.1f} mm, first-10-s {first * 1e3:.1f} mm{_trips(m)}"
    return ok, why


def _harsh_sweep(R: _Runner, p: Plan) -> dict[str, Any]:
    """Each parameter alone, growing, on the 1 Hz sine of Fig. 14 (the arm attached
    for the arm's weight): the largest level before the first at which the run is no
    longer stable with a last-2-s error of at most 5 mm (:func:`_harsh_ok`). Every
    level is run, so a failure that comes and goes shows in the table."""
    out: dict[str, Any] = {}
    for pname, (_table, levels) in HARSH_LEVELS.items():
        rows = []
        for lv in levels:
            r = R.results[_harsh_key(pname, lv)]
            ok, why = (False, r) if isinstance(r, str) else _harsh_ok(r.metrics)
            rows.append({"level": lv, "held": ok, "measured": why})
        failed = [row for row in rows if not row["held"]]
        first_fail = failed[0] if failed else None
        held_to = None
        for row in rows:
            if not row["held"]:
                break
            held_to = row["level"]
        if first_fail is None:
            summary = f"held at every level tried, up to {levels[-1]:g}"
        elif held_to is None:
            summary = (f"failed already at {first_fail['level']:g} "
                       f"({first_fail['measured']})")
        else:
            summary = (f"held up to {held_to:g}; failed at {first_fail['level']:g} "
                       f"({first_fail['measured']})")
        out[pname] = {"levels": rows, "held_to": held_to,
                      "failed_at": None if first_fail is None else first_fail["level"],
                      "summary": summary}
    return out


def _report_md(result: dict[str, Any], claims: list[Claim]) -> str:
    mark = {True: "held", False: "**not held**", None: "reported"}
    lines = [
        "# Reproduction of the paper's section 4 on the simulated rig",
        "",
        f"Mode: {'quick' if result['quick'] else 'full'}; total wall time "
        f"{result['total_wall_s']:.0f} s. Every number below comes from this run "
        "(`metrics.json` beside this file holds them all).",
        "",
        "| experiment | the paper says | we measured | held |",
        "|---|---|---|---|",
    ]
    for c in claims:
        lines.append(f"| {c.experiment} | {c.paper} | {c.measured} | {mark[c.held]} |")
    lines += ["", f"Held: {sum(c.held is True for c in claims)}, not held: "
              f"{sum(c.held is False for c in claims)}, reported only: "
              f"{sum(c.held is None for c in claims)}.", ""]
    if result["harsh"]:
        lines += ["## Harsher rigs", "",
                  "Each parameter grown alone on the 1 Hz, 5 cm peak-to-peak sine (30 s); a "
                  "level holds when no supervisor rule trips and the last-2-s RMS error is "
                  "at most 5 mm (the default rig meets both; it misses the paper's "
                  "last/first ratio of a third already, so that ratio is shown, not "
                  "judged).", "",
                  "| parameter | level | held | measured |", "|---|---|---|---|"]
        for pname, h in result["harsh"].items():
            for row in h["levels"]:
                lines.append(f"| {pname} | {row['level']:g} | {mark[row['held']]} "
                             f"| {row['measured']} |")
        lines.append("")
    if result["figures"]:
        lines += ["## Figures", ""]
        for name, path in result["figures"].items():
            lines.append(f"- `{Path(path).name}` ({name})")
        lines.append("")
    if result["errors"]:
        lines += ["## Experiments that did not run", ""]
        for name, err in result["errors"].items():
            lines.append(f"- {name}: `{err}`")
        lines.append("")
    lines += ["## Run times (wall, s)", "", "| run | s | realtime factor |", "|---|---|---|"]
    for k, w in result["wall_s"].items():
        rt = result["experiments"].get(k, {}).get("realtime_factor")
        lines.append(f"| {k} | {w:.1f} | {rt:.1f} |" if isinstance(rt, float)
                     else f"| {k} | {w:.1f} | |")
    lines.append("")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``pneuwrex reproduce``."""
    parser.add_argument("--out", type=Path, default=Path("reproduction"),
                        help="output directory (default: ./reproduction)")
    parser.add_argument("--quick", action="store_true",
                        help="shorter runs, fewer frequencies, no harsher-rig sweep (~1 min)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--workers", type=int, default=2,
                        help="worker processes for the runs (default 2; 1 runs them here)")


def main(args: argparse.Namespace) -> int:
    """Run ``pneuwrex reproduce``; 0 when every claim held, 1 otherwise."""
    result = reproduce(args.out, quick=args.quick, progress=not args.no_progress,
                       workers=max(1, args.workers))
    held = [c["held"] for c in result["claims"]]
    print(json.dumps({"out": str(args.out), "total_wall_s": round(result["total_wall_s"], 1),
                      "held": held.count(True), "not_held": held.count(False),
                      "reported": held.count(None), "errors": list(result["errors"])}))
    return 0 if False not in held else 1
