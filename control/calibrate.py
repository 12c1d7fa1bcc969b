"""``pneuwrex calibrate``: the device's own weight map, and the potentiometers on a jig.

The orthosis carries its own weight; a new patient's session starts from this map
plus the patient's arm weight (``control.controller.prior_weights``) instead of from
zero. The calibration runs the reaching game for a minute with nobody in the
orthosis and saves the learned state, like the valve characterization is saved.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from control import controller as ctl
from control.params import geometry as geo
from control.runtime.api import Mode, TaskSpec

__all__ = ["add_arguments", "calibrate_device", "fit_pot_calibration", "jig_poses", "main"]


def calibrate_device(runtime, seconds: float = 60.0, progress: bool = True,
                     rig=None) -> dict:
    """Run the reaching game on ``runtime`` for ``seconds`` and return the learned state.

    The pressure transducers are zeroed first (``control.compose.zero_transducers``;
    ``rig``, when the simulated arm, is held at its start pose meanwhile).
    """
    from tqdm import tqdm

    from control.compose import zero_transducers

    zero_transducers(runtime, rig)
    runtime.start_task(TaskSpec("reach_game", {"peak_speed_m_s": 0.15, "rest_s": 0.3}))
    steps = max(1, int(seconds))
    for _ in tqdm(range(steps), desc="calibrating", unit="s", disable=not progress):
        runtime.run_for(seconds / steps)
        if runtime.mode is not Mode.ACTIVE:
            trip = runtime.last_trip.message if runtime.last_trip else runtime.mode.value
            raise RuntimeError(f"calibration stopped: {trip}")
    game = runtime.snapshot().game or {}
    learned = runtime.export_learned()
    learned["provenance"] = {
        "made_by": "pneuwrex calibrate",
        "seconds": seconds,
        "targets_reached": game.get("reached"),
        "targets_shown": game.get("shown"),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return learned


def jig_poses(n: int = 3, margin: float = 0.2) -> np.ndarray:
    """Joint angles of ``n`` jig poses, (n, 4), rad: every joint at the same fractions
    ``margin .. 1 - margin`` of its range, so each pose calibrates all four joints."""
    lo, hi = np.asarray(geo.JOINT_MIN_RAD, float), np.asarray(geo.JOINT_MAX_RAD, float)
    f = np.linspace(margin, 1.0 - margin, n)[:, None]
    return lo + f * (hi - lo)


def fit_pot_calibration(q_rad: np.ndarray, pot_v: np.ndarray) -> dict[str, Any]:
    """Each potentiometer's zero-angle voltage and gain from known poses (least squares).

    A real rig is put into the poses by a jig (or against its joint stops); each
    potentiometer then reads ``v = v0 + g q`` for its own joint. Replaces the nominal
    ``POT_V0`` / ``POT_V_PER_RAD`` shared by all four, whose spread between real
    potentiometers (0.25-1 % of gain, physics.md) puts the hand millimetres from where
    the controller believes it is.

    Parameters
    ----------
    q_rad, pot_v : (K, 4) arrays
        The poses' joint angles and the mean potentiometer voltages measured at each.

    Returns
    -------
    dict
        ``v0_v`` and ``v_per_rad`` (four each), ``max_residual_v`` and ``poses``; checked
        by :func:`control.controller.pot_calibration`.
    """
    q = np.asarray(q_rad, dtype=float)
    v = np.asarray(pot_v, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4 or v.shape != q.shape:
        raise ValueError("expected (K, 4) joint angles and (K, 4) potentiometer voltages")
    if np.any(np.ptp(q, axis=0) < 0.1):
        raise ValueError("each joint needs poses at least 0.1 rad apart")
    v0, gain, worst = np.empty(4), np.empty(4), 0.0
    for j in range(4):
        A = np.c_[np.ones(q.shape[0]), q[:, j]]
        (v0[j], gain[j]), *_ = np.linalg.lstsq(A, v[:, j], rcond=None)
        worst = max(worst, float(np.max(np.abs(A @ np.r_[v0[j], gain[j]] - v[:, j]))))
    out = {"v0_v": v0.tolist(), "v_per_rad": gain.tolist(), "max_residual_v": worst,
           "poses": int(q.shape[0])}
    ctl.pot_calibration(out)  # refuses what cannot be a calibration
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", default="sim", help="'sim' (default)")
    parser.add_argument("--seconds", type=float, default=60.0, help="calibration time")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated rig")
    parser.add_argument("--out", type=Path, default=ctl.DEVICE_MAP_PATH, help="map file")


def main(args: argparse.Namespace) -> int:
    if args.rig != "sim":
        print("pneuwrex calibrate: only --rig sim is supported so far", file=sys.stderr)
        return 2
    from control.compose import build_sim_runtime

    runtime, _rig = build_sim_runtime(
        seed=args.seed,
        rig_overrides={"patient": {"attached": False}},
        controller={"prior": "none"},
    )
    try:
        learned = calibrate_device(runtime, args.seconds, rig=_rig)
    except RuntimeError as exc:
        print(f"pneuwrex calibrate: {exc}", file=sys.stderr)
        return 1
    finally:
        runtime.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(learned, indent=1) + "\n")
    print(f"wrote {args.out} ({learned['provenance']['targets_reached']} targets reached)")
    return 0
