"""Run one scenario through the runtime on the simulated clock and measure it.

:func:`run_scenario` builds the rig and runtime with :func:`control.compose.build_sim_runtime`,
lets the runtime zero its pressure transducers on the vented rig (the arm held at its
start pose meanwhile, see :func:`control.compose.zero_transducers`), starts the
scenario's task, ticks the loop itself so that the plant's truth (``rig.true_state()``)
and the controller's state are recorded side by side at every tick, and computes the
metrics of issue 5 from those arrays (:mod:`control.experiments.metrics`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from control.experiments import metrics as mt
from control.experiments.scenario import (
    Scenario,
    controller_options,
    rig_overrides,
    task_spec,
)
from control.params import geometry as geo
from control.params.physical import P_ATM_PA

__all__ = ["LEAD_IN_S", "RunResult", "run_scenario"]

#: The runtime's trajectory tasks first move to the trajectory's start in this long, s.
LEAD_IN_S = 2.0
#: Hold before the push of the compliance test, s.
PUSH_SETTLE_S = 3.0


@dataclass
class RunResult:
    """What one run produced.

    Attributes
    ----------
    scenario
        The scenario that ran.
    metrics
        Metric name -> value (floats, ints, lists; JSON-ready).
    series
        Recorded arrays (``t_s`` first), one row per recorded tick.
    events
        The runtime's events as plain dicts.
    wall_s
        Wall-clock seconds the tick loop took.
    """

    scenario: Scenario
    metrics: dict[str, Any]
    series: dict[str, np.ndarray]
    events: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    t_task_s: float = 0.0  #: plant time at which the task started (trajectory t = 0 later)


class _Recorder:
    """Per-tick (or every k-th tick) arrays of the controller's state and the plant's truth.

    What the telemetry ring already holds at every tick (time, desired trajectory, valve
    voltages, mode) is taken from it after the run; this records what it does not: the
    plant's truth and the estimator baselines.
    """

    def __init__(self, n: int, arm: bool) -> None:
        self.n = n
        self.i = 0
        self.arm = arm
        z = np.zeros
        self.tick = np.zeros(n, dtype=np.int64)
        self.p = z((n, 8))
        self.f_des = z(n) if not arm else z((n, 4))
        self.f_true = z(n) if not arm else z((n, 4))
        self.f_meas = z(n) if not arm else z((n, 4))
        self.leak_hat = z((n, 8))
        if arm:
            for name in ("x", "xd", "q", "x_hat", "x_kf", "xd_kf", "x_bw", "x_raw", "F_des"):
                setattr(self, name, z((n, 4)))

    def add(self, tick: int, runtime, rig) -> None:
        i = self.i
        if i >= self.n:
            return
        s = runtime.state
        ts = rig.true_state()
        nch = rig.info.n_chambers
        self.tick[i] = tick
        self.p[i, :nch] = ts["pressures_pa"]
        self.leak_hat[i, :nch] = s.leak_hat[:nch]
        if self.arm:
            self.f_des[i] = s.f_des
            self.f_meas[i] = s.f_meas
            self.f_true[i] = ts["cylinder_force_n"]
            self.x[i] = ts["x"]
            self.xd[i] = ts["x_dot"]
            self.q[i] = ts["q"]
            self.x_hat[i] = s.x_hat  # the estimate the position law used (eq. 2)
            r = s.r_hat  # the Kalman estimate is always computed, whichever one is used
            self.x_kf[i] = r[:, 1]
            self.xd_kf[i] = r[:, 2]
            self.x_bw[i] = s.x_butterworth
            self.x_raw[i] = s.x_raw
            self.F_des[i] = s.F_des
        else:
            self.f_des[i] = s.f_des[0]
            self.f_meas[i] = s.f_meas[0]
            self.f_true[i] = float(np.asarray(ts["cylinder_force_n"])[0])
        self.i += 1

    def arrays(self, tel: dict[str, np.ndarray] | None, dt: float) -> dict[str, np.ndarray]:
        """The recorded arrays; ``t_s`` and ``x_des`` at the recorded ticks, and the
        full-rate ``u`` and ``t_u_s`` from the telemetry ring when it holds every tick."""
        n = self.i
        names = ["p", "f_des", "f_true", "f_meas", "leak_hat"]
        if self.arm:
            names += ["x", "xd", "q", "x_hat", "x_kf", "xd_kf", "x_bw", "x_raw", "F_des"]
        out = {k: getattr(self, k)[:n].copy() for k in names}
        ticks = self.tick[:n]
        if tel is not None and tel["t_s"].shape[0] > int(ticks[-1]):
            out["t_s"] = tel["t_s"][ticks]
            out["mode"] = tel["mode"][ticks]
            if self.arm:
                out["x_des"] = tel["x_des"][ticks]
            else:
                # the force asked for at each tick, as the ring records it; the controller
                # may be handed the reference ahead of time (the force tasks' preview),
                # and that previewed value is kept as f_des_ctl
                out["f_des_ctl"] = out["f_des"]
                out["f_des"] = tel["f_des"][ticks, 0]
            out["t_u_s"] = tel["t_s"]
            out["u"] = tel["u_spool_v"]
        else:
            out["t_s"] = ticks * dt
        return {"t_s": out.pop("t_s"), **out}


def run_scenario(s: Scenario, progress: bool = False) -> RunResult:
    """Run ``s`` on the simulated rig and measure it.

    Parameters
    ----------
    s
        A validated scenario.
    progress
        Show a tqdm bar over simulated seconds on standard error.

    Returns
    -------
    RunResult
    """
    from control.compose import build_sim_runtime, zero_transducers
    from control.runtime.api import TaskSpec

    rate = float(s.run["rate_hz"])
    dt = 1.0 / rate
    arm = s.rig["kind"] == "arm"
    kind = s.kind
    lead = LEAD_IN_S if kind in ("position_sine", "min_jerk") else 0.0
    total_s = float(s.run["duration_s"]) + lead
    n = round(total_s * rate)
    # the ring keeps every tick (time, reference, valve voltages) except in the long
    # reaching game, whose metrics need neither
    capacity = 20_000 if kind == "reach_game" else n + 10
    runtime, rig = build_sim_runtime(
        seed=int(s.run["seed"]), kind=s.rig["kind"], rig_overrides=rig_overrides(s),
        controller=controller_options(s), rate_hz=rate, telemetry_capacity=capacity,
    )
    runtime.run_for(0.0)  # configure and activate the rig
    if kind == "oscillate":
        rig.patient.set_oscillation(s.task["amplitude_m"], s.task["frequency_hz"])
    zero = zero_transducers(runtime, rig)
    # the telemetry of the zeroing ticks is not the run's
    pre = runtime.telemetry_since(-math.inf)["t_s"]
    t_pre = float(pre[-1]) if pre.shape[0] else -math.inf
    spec = task_spec(s)
    if spec is not None:
        runtime.start_task(TaskSpec(spec[0], spec[1]))
    # the plant's truth is sampled every tick where lags and force phases are measured,
    # and more sparsely where RMS errors and maps are (the ring has every tick's voltages)
    every = {"oscillate": 1, "force_sine": 1, "force_hold": 1, "reach_game": 20}.get(kind, 5)
    every = max(1, round(every * rate / 1000.0)) if every > 1 else 1
    rec = _Recorder(n // every + 1, arm)
    push_tick = round(PUSH_SETTLE_S * rate) if kind == "push" else -1
    push_dir = np.zeros(3)
    if kind == "push":
        push_dir[{"x": 0, "y": 1, "z": 2}[s.task["axis"]]] = 1.0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(total_s), unit="sim s", desc=s.name or kind, leave=False)
    wall0 = time.perf_counter()
    for i in range(n):
        if i == push_tick:
            rig.push(s.task["push_n"] * push_dir, total_s - PUSH_SETTLE_S + 1.0)
        runtime.tick()
        if i % every == 0:
            rec.add(i, runtime, rig)
        if bar is not None and i % round(rate) == 0 and i:
            bar.update(1)
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    events = [{"seq": e.seq, "t_s": e.t_s, "kind": e.kind, "data": e.data}
              for e in runtime.events_since(0)]
    tel = None if kind == "reach_game" else runtime.telemetry_since(t_pre)
    series = rec.arrays(tel, dt)
    started = [e["t_s"] for e in events if e["kind"] == "task_started"]
    t_task = started[0] if started else float(series["t_s"][0])
    metrics = _common_metrics(series, events, total_s, wall, rig)
    metrics.update(zero)
    if kind in ("position_sine", "min_jerk"):
        metrics.update(_tracking_metrics(series, t_task + lead, kind, dt))
    elif kind == "oscillate":
        metrics.update(_estimator_metrics(series, dt))
    elif kind == "force_sine":
        metrics.update(_force_sine_metrics(series, t_task, s.task["frequency_hz"]))
    elif kind == "force_hold":
        metrics.update(_force_hold_metrics(series))
    elif kind == "reach_game":
        metrics.update(_reach_metrics(series, events, runtime, rig))
    elif kind == "zero_force":
        metrics.update(_backdrive_metrics(series, rig))
    elif kind == "push":
        metrics.update(_push_metrics(series, push_dir, s.task["push_n"], PUSH_SETTLE_S))
    runtime.close()
    return RunResult(s, metrics, series, events, wall, t_task)


# --------------------------------------------------------------------- metric groups
def _common_metrics(series, events, total_s, wall, rig) -> dict[str, Any]:
    nch = rig.info.n_chambers
    ts = rig.true_state()
    return {
        "realtime_factor": float(total_s / wall) if wall > 0 else float("inf"),
        "air_used_g": float(ts["air_used_g"]),
        "mean_chamber_pressure_kpa": float(np.mean(series["p"][:, :nch]) - P_ATM_PA) / 1e3,
        "supervisor_trips": sum(1 for e in events if e["kind"] == "trip"),
        "trip_rules": [e["data"].get("rule") for e in events if e["kind"] == "trip"],
        "first_trip_s": next((float(e["t_s"] - series["t_s"][0]) for e in events
                              if e["kind"] == "trip"), None),
        "simulated_s": float(total_s),
    }


def _tracking_metrics(series, t0, kind, dt) -> dict[str, Any]:
    t = series["t_s"] - t0
    e = series["x"][:, :3] - series["x_des"][:, :3]
    first_s, last_s = (20.0, 20.0) if kind == "min_jerk" else (10.0, 2.0)
    on = t >= 0
    end = float(t[-1]) + float(t[1] - t[0])  # the end of the last recorded interval
    first = mt.window(t, 0.0, first_s)
    last = mt.window(t, end - last_s)
    err_norm = np.linalg.norm(e, axis=1)
    # The controller's own view: its estimate x_hat (from its potentiometers and
    # accelerometers) against the reference, which is all the paper could measure. It
    # differs from the truth by the sensors' calibration errors (estimate_bias_m).
    e_hat = series["x_hat"][:, :3] - series["x_des"][:, :3]
    u_on = series["u"][series["t_u_s"] >= t0]
    bias = series["x_hat"][on, :3] - series["x"][on, :3]
    return {
        "rms_error_m": mt.rms(e[on]),
        "rms_error_first_m": mt.rms(e[first]),
        "rms_error_last_m": mt.rms(e[last]),
        "max_error_last_m": float(err_norm[last].max()),
        "rms_measured_error_m": mt.rms(e_hat[on]),
        "rms_measured_error_first_m": mt.rms(e_hat[first]),
        "rms_measured_error_last_m": mt.rms(e_hat[last]),
        "estimate_bias_m": [float(v) for v in bias.mean(axis=0)],
        "control_effort_v_s": mt.control_effort_v_s(u_on, dt),
        "control_effort_by_valve_v_s": mt.control_effort_by_valve_v_s(u_on, dt),
    }


def _estimator_metrics(series, dt) -> dict[str, Any]:
    t = series["t_s"]
    keep = t >= t[0] + 1.0  # let the filters and the patient's motion settle
    x_true = series["x"][keep, 0]
    v_true = series["xd"][keep, 0]
    out: dict[str, Any] = {}
    candidates = {
        "kalman": (series["x_kf"][:, 0], series["xd_kf"][:, 0]),
        # the baselines' velocities are the backward differences their filters compute
        "butterworth": (series["x_bw"][:, 0], _backward_difference(series["x_bw"][:, 0], dt)),
        "raw": (series["x_raw"][:, 0], _backward_difference(series["x_raw"][:, 0], dt)),
    }
    for name, (x, v) in candidates.items():
        lag_x, noise_x = mt.lag_and_noise(x[keep], x_true, dt)
        lag_v, noise_v = mt.lag_and_noise(v[keep], v_true, dt)
        out[name] = {
            # mean offset from the truth (calibration), beside the noise and lag
            "position_bias_m": float(np.mean(x[keep] - x_true)),
            "position_noise_m": noise_x,
            "velocity_noise_m_s": noise_v,
            "position_lag_ms": lag_x * 1e3,
            "velocity_lag_ms": lag_v * 1e3,
        }
    out["motion_amplitude_m"] = float(0.5 * (x_true.max() - x_true.min()))
    return out


def _force_sine_metrics(series, t_task, f_hz) -> dict[str, Any]:
    t = series["t_s"] - t_task
    # skip the start-up transient: 0.5 s or two periods, but never more than half the run
    keep = t >= min(max(0.5, 2.0 / f_hz), 0.5 * float(t[-1]))
    out = mt.force_tracking(t[keep], series["f_true"][keep], series["f_des"][keep], f_hz)
    out["frequency_hz"] = float(f_hz)
    return out


def _force_hold_metrics(series) -> dict[str, Any]:
    t = series["t_s"]
    last = t >= t[-1] - 5.0
    err = series["f_true"][last] - series["f_des"][last]
    # the controller's own view (forces from its pressure sensors, which carry offsets):
    # the error eq. (18) drives to zero
    err_meas = series["f_meas"][last] - series["f_des"][last]
    return {
        "mean_force_error_n": float(abs(np.mean(err))),
        "signed_mean_force_error_n": float(np.mean(err)),
        "mean_measured_force_error_n": float(abs(np.mean(err_meas))),
        "leak_estimates_kg_s": [float(v) for v in series["leak_hat"][-1, :2]],
    }


def _true_task_force(q: np.ndarray, f: np.ndarray, g_packed: np.ndarray) -> np.ndarray:
    """Eq. (41) on the plant's truth: ``F_r = J_e^-T J_c^T f`` per sample, N."""
    from control.laws.kinematics import arm_kinematics

    out = np.zeros((q.shape[0], 4))
    for i in range(q.shape[0]):
        _, J_e, _, J_c = arm_kinematics(q[i], g_packed)
        out[i] = np.linalg.solve(J_e.T, J_c.T @ f[i])
    return out


def _backdrive_metrics(series, rig) -> dict[str, Any]:
    t = series["t_s"]
    keep = np.nonzero(t >= t[0] + 1.0)[0]
    F = _true_task_force(series["q"][keep], series["f_true"][keep], rig._g)
    # zero-force mode still applies the learned model Y a_hat (F_des); what the patient
    # has to push against beyond it is the actuators' departure from that
    E = F[:, :3] - series["F_des"][keep, :3]
    mag = np.linalg.norm(E, axis=1)
    return {
        "backdrive_force_rms_n": mt.rms(E),
        "backdrive_force_max_n": float(mag.max()),
        "model_force_rms_n": mt.rms(series["F_des"][keep, :3]),
        "hand_speed_rms_m_s": mt.rms(series["xd"][keep, :3]),
    }


def _push_metrics(series, direction, push_n, settle_s) -> dict[str, Any]:
    t = series["t_s"] - series["t_s"][0]
    before = mt.window(t, settle_s - 0.5, settle_s)
    after = t >= settle_s
    x0 = series["x"][before, :3].mean(axis=0)
    disp = (series["x"][after, :3] - x0) @ direction
    d = float(disp.max())
    return {
        "displacement_m": d,
        "effective_stiffness_n_m": mt.effective_stiffness(push_n, d),
        "final_displacement_m": float(disp[-1]),
        "push_n": float(push_n),
    }


def _reach_metrics(series, events, runtime, rig) -> dict[str, Any]:
    from control.laws import position

    reached = [e for e in events if e["kind"] == "target_reached"]
    # (runtime gives a_hat; rig gives the patient's true deficit)
    shown = [e for e in events if e["kind"] == "target_shown"]
    centres = position.rbf_centres(geo.RBF_GRID_CENTRE_M, geo.RBF_SPACING_M,
                                   geo.RBF_GRID_SHAPE)
    # a centre is inside the visited region when the hand came within one sigma of it,
    # at any recorded sample (the series is already every 20th tick: 3 mm apart at
    # 0.15 m/s)
    visited = series["x"][:, :3]
    d = np.sqrt(((centres[:, None, :] - visited[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
    inside = centres[d <= geo.RBF_SIGMA_M]
    a_hat = np.asarray(runtime.state.a_hat, dtype=float)
    learned = np.array([position.model_force(position.rbf_vector(c, centres, geo.RBF_SIGMA_M),
                                             a_hat) for c in inside]).reshape(-1, 3)
    deficit = np.array([rig.patient.impairment_force(c) for c in inside]).reshape(-1, 3)
    # The deficit is vertical; a_hat also learns the orthosis's own weight (17-24 N over
    # the centres the impairment-map scenario visits). Compare the vertical component
    # with that taken out as a constant offset. (The plant's static_support_force at the
    # working theta_z is not better: the map holds the weight at the postures actually
    # used, and the inverse statics return ~1e9 N at near-singular centres; see
    # docs/scenarios.md.)
    corr, rmse, offset = mt.map_agreement_vertical(learned[:, 2], deficit[:, 2])
    times = [e["data"]["elapsed_s"] for e in reached]
    return {
        "targets_reached": len(reached),
        "targets_shown": len(shown),
        "mean_movement_time_s": float(np.mean(times)) if times else float("nan"),
        "map_correlation": corr,
        "map_rmse_n": rmse,
        "map_offset_n": offset,
        "map_centres": len(inside),
        "deficit_range_n": float(np.ptp(deficit[:, 2])) if len(inside) else float("nan"),
        "mean_robot_force_n": float(np.mean(np.linalg.norm(series["F_des"][:, :3], axis=1))),
    }


def _backward_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """``(x[k] - x[k-1]) / dt`` (first sample 0): the baselines' velocity (eq.-free)."""
    return np.r_[0.0, np.diff(x) / dt]
