"""Figures laid out like the paper's (Figs. 10-15), from recorded runs, as PNG.

Each ``fig*`` function takes the :class:`control.experiments.runner.RunResult` objects
it needs and a path, draws with matplotlib's Agg backend (no display) and returns the
path written. :func:`plot_run` draws a generic overview of any single run
(``pneuwrex simulate --out``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["fig10", "fig11", "fig12", "fig13", "fig14", "fig15", "fig_leak", "plot_run"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def _rel_t(r) -> np.ndarray:
    return r.series["t_s"] - r.series["t_s"][0]


def fig10(r, path: Path) -> Path:
    """Fig. 10: raw, 50 Hz Butterworth and Kalman x position and velocity, with zooms."""
    plt = _plt()
    s = r.series
    t = _rel_t(r)
    dt = float(np.median(np.diff(t)))
    v_raw = np.r_[0.0, np.diff(s["x_raw"][:, 0]) / dt]
    v_bw = np.r_[0.0, np.diff(s["x_bw"][:, 0]) / dt]
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    # zoom on a quarter period around a zero crossing of the velocity, late in the run
    t_mid = t[-1] - 1.0
    zoom = (t >= t_mid) & (t < t_mid + 0.15)
    rows = [
        ("x position (m)", s["x_raw"][:, 0], s["x_bw"][:, 0], s["x_kf"][:, 0], s["x"][:, 0]),
        ("x velocity (m/s)", v_raw, v_bw, s["xd_kf"][:, 0], s["xd"][:, 0]),
    ]
    for i, (label, raw, bw, kf, truth) in enumerate(rows):
        for j, m in enumerate((np.ones_like(t, dtype=bool), zoom)):
            a = ax[i, j]
            a.plot(t[m], raw[m], color="0.7", lw=0.7, label="unfiltered")
            a.plot(t[m], bw[m], color="tab:orange", lw=1.0, label="50 Hz Butterworth")
            a.plot(t[m], kf[m], color="tab:blue", lw=1.2, label="Kalman")
            a.plot(t[m], truth[m], "k--", lw=0.8, label="true (simulated)")
            a.set_xlabel("time (s)")
            a.set_ylabel(label)
            if j == 1:
                a.set_title("magnified")
        ax[i, 0].axvspan(t_mid, t_mid + 0.15, color="y", alpha=0.3)
    ax[0, 0].legend(fontsize=8, loc="upper right")
    fig.suptitle("Fig. 10: filtering comparison, end effector oscillated in x")
    return _save(fig, path)


def fig11(r_bw, r_kf, path: Path, valve: int = 0, seconds: float = 4.0) -> Path:
    """Fig. 11: the voltage sent to one chamber's valve, Butterworth (left) vs Kalman."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True)
    for a, r, title in ((ax[0], r_bw, "50 Hz low-pass filtered signals"),
                        (ax[1], r_kf, "Kalman state estimator")):
        t = r.series["t_u_s"] - r.series["t_u_s"][0]
        m = t >= t[-1] - seconds
        a.plot(t[m], r.series["u"][m, valve], lw=0.7)
        eff = r.metrics.get("control_effort_v_s", float("nan"))
        a.set_title(f"{title}\nmean |du/dt| = {eff:.0f} V/s (all valves)")
        a.set_xlabel("time (s)")
    ax[0].set_ylabel(f"valve {valve} voltage (V)")
    fig.suptitle("Fig. 11: controller effort, 1 Hz 5 cm peak-to-peak sine in x")
    return _save(fig, path)


def _force_cell(fig, gs_cell, r, periods: float, f_hz: float, areas: tuple[float, float] | None):
    t = _rel_t(r)
    m = t >= t[-1] - periods / f_hz
    sub = gs_cell.subgridspec(2, 1, hspace=0.05)
    a_top = fig.add_subplot(sub[0])
    a_bot = fig.add_subplot(sub[1], sharex=a_top)
    if areas is not None:
        p = r.series["p"]
        a_top.plot(t[m], p[m, 0] * areas[0], lw=0.9, label="f_A (cap side)")
        a_top.plot(t[m], p[m, 1] * areas[1], lw=0.9, label="f_B (rod side)")
        a_top.set_ylabel("chamber (N)", fontsize=8)
    a_top.tick_params(labelbottom=False, labelsize=7)
    a_bot.plot(t[m], r.series["f_des"][m], "k--", lw=0.9, label="desired")
    a_bot.plot(t[m], r.series["f_true"][m], color="tab:red", lw=0.9, label="actual")
    a_bot.set_ylabel("total (N)", fontsize=8)
    a_bot.tick_params(labelsize=7)
    return a_top, a_bot


def fig12(runs_off: Sequence, runs_on: Sequence, freqs: Sequence[float], path: Path,
          areas: tuple[float, float] | None = None) -> Path:
    """Fig. 12: force tracking without (left) and with (right) the smoothing term."""
    plt = _plt()
    fig = plt.figure(figsize=(11, 3.2 * len(freqs)))
    gs = fig.add_gridspec(len(freqs), 2)
    for i, f in enumerate(freqs):
        for j, (r, label) in enumerate(((runs_off[i], "without smoothing, eq. (26)"),
                                        (runs_on[i], "with smoothing, eq. (13)"))):
            a_top, a_bot = _force_cell(fig, gs[i, j], r, 2.0, f, areas)
            zc = r.metrics.get("zero_crossing_error_n", float("nan"))
            a_top.set_title(f"{f:g} Hz, {label}; zero-crossing error {zc:.2f} N", fontsize=9)
            if i == 0 and j == 0:
                a_top.legend(fontsize=7)
                a_bot.legend(fontsize=7)
    fig.suptitle("Fig. 12: 50 N peak-to-peak force sine, single cylinder, rod held")
    return _save(fig, path)


def fig13(runs: Sequence, freqs: Sequence[float], path: Path) -> Path:
    """Fig. 13: force tracking at several frequencies, two columns."""
    plt = _plt()
    rows = (len(freqs) + 1) // 2
    fig, ax = plt.subplots(rows, 2, figsize=(11, 2.8 * rows), squeeze=False)
    for k, (r, f) in enumerate(zip(runs, freqs, strict=True)):
        a = ax[k // 2, k % 2]
        t = _rel_t(r)
        m = t >= t[-1] - 3.0 / f
        a.plot(t[m], r.series["f_des"][m], "k--", lw=0.9, label="desired")
        a.plot(t[m], r.series["f_true"][m], color="tab:red", lw=0.9, label="actual")
        mm = r.metrics
        a.set_title(f"{f:g} Hz: amplitude ratio {mm['amplitude_ratio']:.2f}, "
                    f"lag {mm['phase_lag_deg']:.0f} deg", fontsize=9)
        a.set_xlabel("time (s)")
        a.set_ylabel("force (N)")
    for k in range(len(freqs), rows * 2):
        ax[k // 2, k % 2].set_visible(False)
    ax[0, 0].legend(fontsize=8)
    fig.suptitle("Fig. 13: single-cylinder force tracking, 50 N peak-to-peak")
    return _save(fig, path)


def _track_cell(a, r, start_s: float, stop_s: float, axis: int, lead_s: float) -> None:
    t = r.series["t_s"] - r.t_task_s - lead_s
    m = (t >= start_s) & (t < stop_s)
    a.plot(t[m], r.series["x_des"][m, axis] * 100, "k--", lw=0.9, label="desired")
    a.plot(t[m], r.series["x"][m, axis] * 100, color="tab:blue", lw=0.9, label="actual")
    a.set_xlabel("time (s)")
    a.set_ylabel("x (cm, shoulder frame)")


def fig14(runs: Sequence, freqs: Sequence[float], path: Path, lead_s: float) -> Path:
    """Fig. 14: position sine, first 10 s (left) and last 2 s (right), one row per frequency."""
    plt = _plt()
    fig, ax = plt.subplots(len(freqs), 2, figsize=(11, 2.8 * len(freqs)), squeeze=False)
    for i, (r, f) in enumerate(zip(runs, freqs, strict=True)):
        end = float(r.series["t_s"][-1] - r.t_task_s - lead_s)
        _track_cell(ax[i, 0], r, 0.0, 10.0, 0, lead_s)
        _track_cell(ax[i, 1], r, end - 2.0, end + 1.0, 0, lead_s)
        m = r.metrics
        ax[i, 0].set_title(f"{f:g} Hz, first 10 s: RMS {m['rms_error_first_m'] * 1e3:.1f} mm",
                           fontsize=9)
        ax[i, 1].set_title(f"{f:g} Hz, last 2 s: RMS {m['rms_error_last_m'] * 1e3:.1f} mm",
                           fontsize=9)
    ax[0, 0].legend(fontsize=8)
    fig.suptitle("Fig. 14: adaptive position tracking, 5 cm peak-to-peak sine in x")
    return _save(fig, path)


def fig15(runs: Sequence, labels: Sequence[str], path: Path, lead_s: float) -> Path:
    """Fig. 15: minimum jerk -20 to 20 cm, first 20 s and the last 20 s, per condition."""
    plt = _plt()
    fig, ax = plt.subplots(len(runs), 2, figsize=(11, 3.0 * len(runs)), squeeze=False)
    for i, (r, label) in enumerate(zip(runs, labels, strict=True)):
        end = float(r.series["t_s"][-1] - r.t_task_s - lead_s)
        _track_cell(ax[i, 0], r, 0.0, 20.0, 0, lead_s)
        _track_cell(ax[i, 1], r, end - 20.0, end + 1.0, 0, lead_s)
        m = r.metrics
        ax[i, 0].set_title(f"{label}, first 20 s: RMS {m['rms_error_first_m'] * 1e3:.1f} mm",
                           fontsize=9)
        ax[i, 1].set_title(f"{label}, last 20 s: RMS {m['rms_error_last_m'] * 1e3:.1f} mm",
                           fontsize=9)
    ax[0, 0].legend(fontsize=8)
    fig.suptitle("Fig. 15: minimum-jerk tracking, 14.8 cm/s peak")
    return _save(fig, path)


def fig_leak(runs: Mapping[str, object], path: Path) -> Path:
    """Held force with leakage adaptation on and off: force error over time."""
    plt = _plt()
    fig, ax = plt.subplots(1, 1, figsize=(8, 3.5))
    for label, r in runs.items():
        t = _rel_t(r)
        e = r.series["f_true"] - r.series["f_des"]
        k = max(1, len(e) // 2000)
        ax.plot(t[::k], e[::k], lw=0.8,
                label=f"{label}: mean error last 5 s {r.metrics['mean_force_error_n']:.2f} N")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("force error (N)")
    ax.legend(fontsize=8)
    ax.set_title("Held force, leakage adaptation (eq. 18) on and off")
    return _save(fig, path)


def plot_run(r, path: Path) -> Path:
    """A generic overview of one run: what was tracked and what the valves did."""
    plt = _plt()
    s = r.series
    t = _rel_t(r)
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    if "x" in s:
        for k, name in enumerate("xyz"):
            ax[0].plot(t, s["x"][:, k], lw=0.8, label=f"{name} true")
            ax[0].plot(t, s["x_des"][:, k], "--", lw=0.6, label=f"{name} desired")
        ax[0].set_ylabel("position (m)")
        ax[1].plot(t, s["F_des"][:, :3], lw=0.7)
        ax[1].set_ylabel("F_des (N)")
    else:
        ax[0].plot(t, s["f_des"], "k--", lw=0.8, label="desired")
        ax[0].plot(t, s["f_true"], lw=0.8, label="actual")
        ax[0].set_ylabel("force (N)")
        ax[1].plot(t, s["p"][:, :2] / 1e3, lw=0.8)
        ax[1].set_ylabel("pressure (kPa abs)")
    ax[0].legend(fontsize=7, ncol=3)
    if "u" in s:
        n = int(np.count_nonzero(np.any(s["u"] != 0, axis=0))) or s["u"].shape[1]
        ax[2].plot(s["t_u_s"] - s["t_s"][0], s["u"][:, :n], lw=0.5)
    ax[2].set_ylabel("valve voltage (V)")
    ax[2].set_xlabel("time (s)")
    fig.suptitle(r.scenario.name or r.scenario.kind)
    return _save(fig, path)
